"""HumanTeacher: a person answering preference queries through the labelling page, never blocking the training loop."""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_lemur.human.log import FeedbackLog, encode_query
from sb3_lemur.preferences.datasets import SEGMENT_FIELDS, PreferenceDataset
from sb3_lemur.preferences.segments import SegmentBatch
from sb3_lemur.preferences.teachers import EQUAL, PREFERS_FIRST, PREFERS_SECOND, SKIPPED
from sb3_lemur.scalarization import check_weight

SKIP = "skip"
ANSWERS = (PREFERS_FIRST, EQUAL, PREFERS_SECOND)
PADDING_MASK_ATTRIBUTES = ("absorbing", "padding_mask")  # what segments of episodes that ended early may carry


class QueryError(Exception):
    """A labeller's request that cannot be carried out (the server turns it into a 4xx)."""

    status = 400


class UnknownQuery(QueryError):
    status = 404


class AlreadyAnswered(QueryError):
    status = 409


class NothingToUndo(QueryError):
    status = 409


class NotShown(QueryError):
    """An answer to a query the page did not show (its lease is another tab's, or its clips were not loaded), or
    given sooner than the minimum viewing time."""

    status = 409

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


def padding_mask(segments: SegmentBatch) -> np.ndarray | None:
    """(B, H) bool mask of the steps after an episode ended (absorbing padding), if the segments carry one."""
    for attribute in PADDING_MASK_ATTRIBUTES:
        mask = getattr(segments, attribute, None)
        if mask is not None:
            return np.asarray(mask, dtype=bool).reshape(len(segments), segments.length)
    return None


@dataclass
class Query:
    """One pair of segments waiting for (or given) a human answer.

    :param query_id: unique within the teacher (the dataset's ``query_id``)
    :param segments: ``{"0": {...}, "1": {...}}`` field name -> (H, ·) arrays of the first and second segment, with
        ``padding_mask`` (H,) when known
    :param step: env step at which it was asked
    :param weight: the weight it was asked at, or None
    """

    query_id: int
    segments: dict[str, dict[str, np.ndarray]]
    step: int
    weight: np.ndarray | None = None
    state: str = "queued"  # queued, labelled or skipped
    leased_until: float = 0.0
    served_at: float | None = None
    lease_tab: str | None = None  # the page (tab) the query is leased to
    clips_sent: set[str] = field(default_factory=set)  # sides whose clip was delivered under the current lease
    shown_at: float | None = None  # when the page reported both clips loaded (the viewing time starts)
    answered_by: str | None = None  # the tab that answered it
    prediction: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def batch(self, side: str) -> SegmentBatch:
        """The side ``"0"`` or ``"1"`` as a batch of one segment (with its absorbing mask when it has one)."""
        mask = self.mask(side)
        return SegmentBatch(
            **{f: self.segments[side][f][None] for f in SEGMENT_FIELDS}, absorbing=None if mask is None else mask[None]
        )

    def mask(self, side: str) -> np.ndarray | None:
        """(H,) padding mask of a side, or None."""
        return self.segments[side].get("padding_mask")


class HumanTeacher:
    """A person who answers pairwise queries in the browser; implements :class:`~sb3_lemur.preferences.Teacher`.

    The LEMUR learner does not call :meth:`label` (which would wait for the person): it calls :meth:`enqueue`, which
    records the queries durably and returns at once. The labelling server leases queries with :meth:`next_query`
    (one labeller, possibly several tabs; a lease not answered within ``lease_timeout_s`` goes back to the queue) and
    stores answers with :meth:`answer`, which writes the label to the teacher's dataset (fsynced) before it returns;
    :meth:`undo` takes the last answer back. Skips store no label but are recorded, with who skipped, in the teacher's
    feedback log (:mod:`sb3_lemur.human.log`).

    A person answers at their own preferences: the weight a query is asked at is recorded (``weight_asked``), the
    answer is treated as given at the anchor (``weight_used``).

    :param name: unique teacher name (names the dataset and the reward model)
    :param anchor: the declared anchor on the simplex of native objectives; None lets LEMUR use the simplex centre
    :param labeller: who answers (recorded with every answer); default: ``name``
    :param lease_timeout_s: seconds before an unanswered shown query is served again
    :param min_view_s: seconds a query must be on screen (both clips loaded) before the page's answer counts
    :param token: the access token of the labelling page; default: a fresh random one
    :param clock: monotonic clock (tests inject one)
    """

    asynchronous = True
    answers_at_weight = False  # a person answers at their own preferences (the anchor), whatever weight is asked

    def __init__(
        self,
        name: str,
        anchor: np.ndarray | list[float] | None = None,
        *,
        labeller: str | None = None,
        lease_timeout_s: float = 300.0,
        min_view_s: float = 1.0,
        token: str | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not isinstance(name, str) or not name:
            raise ValueError(f"a teacher needs a non-empty string name, got {name!r}")
        if not lease_timeout_s > 0:
            raise ValueError(f"lease_timeout_s must be > 0, got {lease_timeout_s!r}")
        self.name = name
        self.anchor: np.ndarray | None = None if anchor is None else check_weight(anchor, None, name=f"anchor of {name!r}")
        self.labeller = labeller or name
        self.lease_timeout_s = float(lease_timeout_s)
        if not min_view_s >= 0:
            raise ValueError(f"min_view_s must be >= 0 seconds, got {min_view_s!r}")
        self.min_view_s = float(min_view_s)
        self.token = token or secrets.token_urlsafe(24)
        self.clock = clock
        self.budget: int | None = None
        self.current_step = 0
        self.fitted = False
        self.lock = threading.RLock()
        self._answered = threading.Condition(self.lock)
        self._queries: dict[int, Query] = {}
        self._queue: list[int] = []  # unanswered ids, in serving order
        self._history: list[int] = []  # answered ids, in answer order (what undo takes back)
        self._next_id = 0
        self._answer_seconds: list[float] = []  # how long each answer of this process took, from the clips loading
        self.dataset: PreferenceDataset | None = None
        self.log: FeedbackLog | None = None
        self.listeners: list[Callable[[HumanTeacher, list[Query]], None]] = []

    # ------------------------------------------------------------------ storage
    def attach(self, dataset: PreferenceDataset) -> None:
        """Store answers in ``dataset`` and the feedback log next to it; reload queries and answers already recorded
        (a resumed run serves the unanswered queries again and keeps every answered one).

        :param dataset: this teacher's preference dataset
        """
        with self.lock:
            self.dataset = dataset
            self.log = FeedbackLog(dataset.directory)
            labelled = set(dataset.query_ids.tolist())
            self._queries.clear()
            for record in self.log.queries():
                query = Query(
                    int(record["query_id"]),
                    {
                        side: {f: record[f + side] for f in (*SEGMENT_FIELDS, "padding_mask") if f + side in record}
                        for side in "01"
                    },
                    int(record["step"]),
                    record["weight"] if record["weight"].size else None,
                )
                self._queries[query.query_id] = query
            history: list[int] = []
            for event in self.log.events():
                logged = self._queries.get(int(event["query_id"]))
                if logged is None:
                    continue
                if event["event"] == "skip":
                    logged.state = "skipped"
                    logged.answered_by = event.get("tab")
                    history.append(logged.query_id)
                elif event["event"] == "label" and logged.query_id in labelled:
                    logged.answered_by = event.get("tab")
                    history.append(logged.query_id)
                elif event["event"] == "undo":
                    logged.state = "queued"
                    logged.answered_by = None
                    if logged.query_id in history:
                        history.remove(logged.query_id)
            for query_id in labelled:
                if query_id in self._queries:
                    self._queries[query_id].state = "labelled"
            self._history = [q for q in history if self._queries[q].state != "queued"]
            self._queue = [q.query_id for q in self._queries.values() if q.state == "queued"]
            self._next_id = max([*self._queries, *labelled, dataset.next_query_id - 1], default=-1) + 1
            pending = [self._queries[q] for q in self._queue]
        self._notify(pending)

    def _notify(self, queries: list[Query]) -> None:
        if queries:
            for listener in list(self.listeners):
                listener(self, queries)

    # ------------------------------------------------------------------ the learner's side
    def enqueue(self, first: SegmentBatch, second: SegmentBatch, step: int, weight: np.ndarray | None = None) -> list[int]:
        """Ask B queries without waiting: they are recorded durably and served to the labeller in order.

        :param first: the B first segments
        :param second: the B second segments
        :param step: env step at which they are asked
        :param weight: (d,) or (B, d) weight(s) they are asked at, or None
        :return: the new query ids
        """
        n = len(first)
        weights = None
        if weight is not None:
            weight_array = np.asarray(weight, np.float32)
            weights = np.broadcast_to(weight_array, (n, weight_array.shape[-1])) if weight_array.ndim == 1 else weight_array
        masks = {"0": padding_mask(first), "1": padding_mask(second)}
        with self.lock:
            new, payloads = [], []
            for i in range(n):
                segments = {
                    side: {f: np.asarray(getattr(batch, f)[i], np.float32) for f in SEGMENT_FIELDS}
                    for side, batch in (("0", first), ("1", second))
                }
                for side, mask in masks.items():
                    if mask is not None:
                        segments[side]["padding_mask"] = mask[i]
                query = Query(self._next_id, segments, int(step), None if weights is None else np.array(weights[i]))
                self._next_id += 1
                arrays = {f + side: v for side, fields in segments.items() for f, v in fields.items()}
                payloads.append(encode_query(query.query_id, query.step, query.weight, arrays))
                new.append(query)
            if self.log is not None:
                self.log.add_queries(payloads)
            for query in new:
                self._queries[query.query_id] = query
                self._queue.append(query.query_id)
        self._notify(new)
        return [q.query_id for q in new]

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int, weight: np.ndarray | None = None) -> np.ndarray:
        """The blocking :class:`~sb3_lemur.preferences.Teacher` call: enqueue the pairs and wait for every answer.

        Only for code that stores labels itself with an unattached teacher; the LEMUR learner uses :meth:`enqueue`.

        :return: (B,) labels: 0, 0.5, 1, or nan for a skip
        """
        if self.dataset is not None:
            raise RuntimeError(
                f"human teacher {self.name!r} stores its answers in its dataset: ask it with enqueue(), not label()"
            )
        ids = self.enqueue(first, second, step, weight)
        with self._answered:
            self._answered.wait_for(lambda: all(self._queries[i].state != "queued" for i in ids))
            return np.asarray([self._queries[i].extra["label"] for i in ids], dtype=np.float32)

    def outstanding(self) -> int:
        """Queries asked and not answered yet."""
        with self.lock:
            return len(self._queue)

    def unanswered(self) -> list[Query]:
        """The unanswered queries, in serving order."""
        with self.lock:
            return [self._queries[i] for i in self._queue]

    def set_predictions(self, predictions: dict[int, float]) -> None:
        """The fitted model's P[second preferred] per unanswered query id (shown to the labeller).

        :param predictions: query id -> probability
        """
        with self.lock:
            for query_id, probability in predictions.items():
                if query_id in self._queries:
                    self._queries[query_id].prediction = float(probability)

    # ------------------------------------------------------------------ the labeller's side
    def query(self, query_id: int) -> Query:
        """One of this teacher's queries.

        :raises UnknownQuery: when it is not one of this teacher's
        """
        with self.lock:
            if query_id not in self._queries:
                raise UnknownQuery(f"query {query_id} is not one of teacher {self.name!r}'s")
            return self._queries[query_id]

    def next_query(self, tab: str | None = None) -> Query | None:
        """Lease the next query to show (none leased to another tab, or whose lease ran out), or None.

        A tab that already holds the lease of an unanswered query gets that query back (a reloaded page).

        :param tab: the page asking (its lease, clips and answers are its own)
        """
        with self.lock:
            now = self.clock()
            for query_id in self._queue:
                query = self._queries[query_id]
                if tab is not None and query.lease_tab == tab and query.leased_until > now:
                    return self._lease(query, tab, now)
            for query_id in self._queue:
                query = self._queries[query_id]
                if query.leased_until <= now:
                    return self._lease(query, tab, now)
            return None

    def _lease(self, query: Query, tab: str | None, now: float) -> Query:
        query.leased_until = now + self.lease_timeout_s
        query.served_at = now
        query.lease_tab = tab
        query.clips_sent = set()
        query.shown_at = None
        return query

    def renew(self, query_id: int, tab: str) -> bool:
        """Extend the lease of the query a tab is showing (the page is still open on it).

        :return: whether the tab still holds that query's lease
        """
        with self.lock:
            query = self._queries.get(query_id)
            if query is None or query.state != "queued" or query.lease_tab != tab:
                return False
            query.leased_until = max(query.leased_until, self.clock() + self.lease_timeout_s)
            return True

    def release(self, query_id: int, tab: str | None = None) -> None:
        """End the lease of a shown query (the page moved on without answering it): it is served again at once.

        :param tab: the page releasing it; a query leased to another tab keeps its lease
        :raises UnknownQuery: for another teacher's or a made-up id
        """
        with self.lock:
            query = self.query(query_id)
            if tab is None or query.lease_tab in (None, tab):
                query.leased_until = 0.0
                query.lease_tab = None

    def clip_sent(self, query_id: int, side: str, tab: str | None) -> None:
        """Record that the clip of one side was delivered to the tab holding the query's lease.

        :param query_id: the query
        :param side: ``"0"`` or ``"1"``
        :param tab: the page it was delivered to
        """
        with self.lock:
            query = self.query(query_id)
            if query.state == "queued" and query.lease_tab == tab:
                query.clips_sent.add(side)

    def mark_shown(self, query_id: int, tab: str | None) -> float:
        """The page reports both clips of its query loaded: the viewing time starts now.

        :return: the minimum viewing time, in seconds, before an answer counts
        :raises NotShown: when the tab does not hold the query's lease or was not sent both clips
        """
        with self.lock:
            query = self._leased(query_id, tab)
            if query.clips_sent != {"0", "1"}:
                raise NotShown(
                    f"query {query_id}: its clips were not delivered to this page, so it cannot have been shown",
                    "not_shown",
                )
            if query.shown_at is None:
                query.shown_at = self.clock()
            return self.min_view_s

    def _leased(self, query_id: int, tab: str | None) -> Query:
        query = self.query(query_id)
        if query.state != "queued":
            raise AlreadyAnswered(f"query {query_id} was already answered ({query.state})")
        if query.lease_tab != tab:
            raise NotShown(
                f"query {query_id} is shown on another page now (this page's lease ran out): here is the next one",
                "stale",
            )
        return query

    def answer(
        self, query_id: int, label: float | str, client_time_to_answer_s: float | None = None, *,
        tab: str | None = None, require_shown: bool = False,
    ) -> dict[str, Any]:  # fmt: skip
        """Store the labeller's answer durably before returning: a label goes to the dataset, a skip to the log only.

        :param query_id: the query
        :param label: 0 (left better), 1 (right better), 0.5 (equally good) or ``"skip"``
        :param client_time_to_answer_s: what the page measured, recorded as given
        :param tab: the page answering (recorded; undo acts on a tab's own answers)
        :param require_shown: the labelling server's check: a label counts only from the tab holding the lease, once
            it reported both clips loaded, ``min_view_s`` after that (a skip needs the lease only: a clip that cannot
            be drawn can still be skipped)
        :return: the recorded event
        :raises UnknownQuery: for another teacher's or a made-up id
        :raises AlreadyAnswered: for a query answered before (a replayed answer)
        :raises NotShown: when ``require_shown`` and the query was not shown to this tab long enough
        :raises QueryError: for a label outside {0, 0.5, 1, skip}
        """
        skip = label == SKIP
        if not skip and (isinstance(label, bool) or not isinstance(label, int | float) or float(label) not in ANSWERS):
            raise QueryError(f"label must be 0, 0.5, 1 or 'skip', got {label!r}")
        with self._answered:
            query = self.query(query_id)
            if query.state != "queued":
                raise AlreadyAnswered(f"query {query_id} was already answered ({query.state})")
            now = self.clock()
            if require_shown:
                self._leased(query_id, tab)
                if not skip and query.shown_at is None:
                    raise NotShown(
                        f"query {query_id} was not shown on this page (its clips did not load): only a skip is accepted",
                        "not_shown",
                    )
                if not skip and now - query.shown_at < self.min_view_s:  # type: ignore[operator]  # shown_at is set once the page showed the query, before any answer is accepted
                    raise NotShown(
                        f"query {query_id} was answered {now - query.shown_at:.2f} s after its clips loaded: watch them "  # type: ignore[operator]  # shown_at is set once the page showed the query
                        f"for at least {self.min_view_s:g} s",
                        "too_soon",
                    )
            event = {
                "event": SKIP if skip else "label",
                "query_id": query_id,
                "teacher": self.name,
                "labeller": self.labeller,
                "tab": tab,
                "label": None if skip else float(label),
                "time": time.time(),
                "time_to_answer_s": None if query.served_at is None else round(now - query.served_at, 3),
                "client_time_to_answer_s": None if client_time_to_answer_s is None else float(client_time_to_answer_s),
                "step_asked": query.step,
                "step_answered": int(self.current_step),
                "weight_asked": None if query.weight is None else [float(w) for w in query.weight],
                "weight_used": None if self.anchor is None else [float(w) for w in self.anchor],
            }
            if not skip and self.dataset is not None:
                used = None
                if self.dataset.weight_dim:  # a person answers at their anchor: that is the weight the label records
                    used = np.asarray(self.anchor, dtype=np.float32).reshape(1, -1)
                self.dataset.append(
                    query.batch("0"),
                    query.batch("1"),
                    np.array([float(label)]),
                    int(self.current_step),
                    np.array([query_id]),
                    weights=used,
                )
            if self.log is not None:
                self.log.add_event(event)
            query.state = "skipped" if skip else "labelled"
            query.extra["label"] = SKIPPED if skip else float(label)
            query.answered_by = tab
            query.lease_tab = None
            start = query.shown_at if query.shown_at is not None else query.served_at
            if start is not None:
                self._answer_seconds.append(now - start)
            self._queue.remove(query_id)
            self._history.append(query_id)
            self._answered.notify_all()
            return event

    def undo(self, tab: str | None = None, only_own: bool = False) -> int:
        """Take back the last answer: its label leaves the dataset (a skip, the log), the query is served next.

        :param tab: the page asking (recorded)
        :param only_own: take back this tab's last answer only (the labelling server's undo), refused when another tab
            answered since (answers leave the dataset last-in first-out); False: the teacher's last answer
        :return: the query id
        :raises NothingToUndo: when nothing (from this tab) was answered, or another tab answered after it
        """
        with self.lock:
            if only_own:
                own = [q for q in self._history if self._queries[q].answered_by == tab]
                if not own:
                    raise NothingToUndo(f"this page gave no answer to teacher {self.name!r} that it could undo")
                if own[-1] != self._history[-1]:
                    raise NothingToUndo(
                        f"another page answered after this page's last answer (query {own[-1]}): undo there first"
                    )
            if not self._history:
                raise NothingToUndo(f"teacher {self.name!r} has no answer to undo")
            query_id = self._history[-1]
            query = self._queries[query_id]
            if query.state == "labelled" and self.dataset is not None:
                self.dataset.remove_last(query_id)
            if self.log is not None:
                self.log.add_event(
                    {
                        "event": "undo",
                        "query_id": query_id,
                        "teacher": self.name,
                        "labeller": self.labeller,
                        "tab": tab,
                        "time": time.time(),
                    }
                )
            self._history.pop()
            query.state = "queued"
            query.leased_until = 0.0
            query.lease_tab = None
            query.answered_by = None
            query.extra.pop("label", None)
            self._queue.insert(0, query_id)
            return query_id

    def progress(self) -> dict[str, Any]:
        """What the page shows: labels given, skips, queries waiting, labels left in the budget, the median seconds per
        answer, whether the model is fitted and whether every query of the budget is answered."""
        with self.lock:
            states = [q.state for q in self._queries.values()]
            labelled = len(self.dataset) if self.dataset is not None else states.count("labelled")
            left = None if self.budget is None else max(0, self.budget - labelled)
            seconds = self._answer_seconds[-20:]
            return {
                "teacher": self.name,
                "labeller": self.labeller,
                "labelled": labelled,
                "skipped": states.count("skipped"),
                "waiting": len(self._queue),
                "budget": self.budget,
                "left": left,
                "seconds_per_answer": None if not seconds else round(float(np.median(seconds)), 1),
                "fitted": self.fitted,
                "finished": left == 0 and not self._queue,
            }

    def __repr__(self) -> str:
        return f"HumanTeacher({self.name!r}, anchor={None if self.anchor is None else self.anchor.tolist()})"
