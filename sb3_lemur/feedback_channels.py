"""How a preference learner reaches one teacher: a scripted teacher answers while the session waits
(:class:`FeedbackChannel`); a person answers later, through the labelling page (:class:`AsynchronousChannel`, over the
:class:`AsynchronousTeacher` protocol that :class:`~sb3_lemur.human.teacher.HumanTeacher` implements).

The learner (:class:`~sb3_lemur.reward_learner.PreferenceRewardLearner`) asks, fits and restores through a teacher's
channel and never asks which kind of teacher it has: the scripted path carries no branch for people.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any, Protocol, cast

import numpy as np

from sb3_lemur.preferences.datasets import SEGMENT_FIELDS, PreferenceDataset
from sb3_lemur.preferences.segments import SegmentBatch
from sb3_lemur.preferences.teachers import Teacher, ask_teacher
from sb3_lemur.reward_models.training import PreferenceData

#: The fitted model's P[second preferred] for B pairs (None before its first fit).
Predict = Callable[[SegmentBatch, SegmentBatch], "np.ndarray | None"]
#: Mutes (True) or unmutes (False) a teacher's component of the learner's vector reward.
Mute = Callable[[str, bool], None]


def preference_data(dataset: PreferenceDataset, up_to_step: int | None = None) -> PreferenceData:
    """A dataset's labels as training arrays, only those given at steps up to ``up_to_step`` if it is given.

    :param dataset: the teacher's dataset
    :param up_to_step: the last env step whose labels are used (a restarted run replaying its past)
    """
    data = PreferenceData.from_dataset(dataset)
    if up_to_step is None or not np.any(dataset.steps > up_to_step):
        return data
    keep = dataset.steps <= up_to_step
    values: dict[str, Any] = {key: getattr(data, key) for key in data.__dataclass_fields__}
    kept: dict[str, Any] = {key: None if value is None else value[keep] for key, value in values.items()}
    return type(data)(**kept)


@dataclass
class FeedbackReport:
    """What one feedback session did for one teacher.

    :param asked: queries asked
    :param answered: labels stored (skipped queries are not)
    :param total: labels in the teacher's dataset after the session
    """

    asked: int
    answered: int
    total: int


@dataclass
class SessionQueries:
    """A feedback session's queries for one teacher.

    :param first: the first segments of its pairs
    :param second: their second segments
    :param step: the env step
    :param weights: (n, d) the weight each query is asked at, or None (at the teacher's anchor)
    :param reused: queries an earlier process already had answered at this step (a resumed session)
    """

    first: SegmentBatch
    second: SegmentBatch
    step: int
    weights: np.ndarray | None
    reused: int


class AsynchronousTeacher(Protocol):
    """A teacher who answers later (a person at the labelling page): it is given the queries, stores its own answers
    in the dataset it is attached to, from another thread, and shows the model's predictions once there is a model.

    ``asynchronous`` is True; ``fitted`` tells the page whether the teacher's model has been fitted; ``lock`` guards
    the dataset against the thread that appends the answers.
    """

    name: str
    asynchronous: bool
    fitted: bool
    lock: AbstractContextManager[Any]

    def attach(self, dataset: PreferenceDataset) -> None:
        """Store the answers in ``dataset`` from now on."""

    def enqueue(self, first: SegmentBatch, second: SegmentBatch, step: int, weight: np.ndarray | None = None) -> list[int]:
        """Record queries to be answered later; return their ids."""

    def outstanding(self) -> int:
        """Queries asked and not answered yet."""

    def unanswered(self) -> list[Any]:
        """The queries still waiting (each with ``query_id``, ``segments`` and ``batch(side)``)."""

    def set_predictions(self, predictions: dict[int, float]) -> None:
        """The model's P[second preferred] per query id, for the page."""


class FeedbackChannel:
    """A scripted teacher: asked during the session, its answers stored as they come, in chunks.

    :param teacher: the teacher
    :param dataset: its preference dataset
    """

    asynchronous = False

    def __init__(self, teacher: Teacher, dataset: PreferenceDataset):
        self.teacher = teacher
        self.dataset = dataset

    def outstanding(self) -> int:
        """Queries asked and not answered yet (none: a scripted teacher answers at once)."""
        return 0

    def ask(self, queries: SessionQueries, chunk: int | None, predict: Predict) -> FeedbackReport:
        """Ask the pairs past the first ``queries.reused`` (answered by an earlier process at this step), ``chunk`` at
        a time, each answer batch on disk before the next is asked.

        :param queries: the session's queries for this teacher
        :param chunk: queries per ``label`` call (None: all at once)
        :param predict: the fitted model's predictions (unused: a scripted teacher is not shown them)
        """
        first, second, step, weights = queries.first, queries.second, queries.step, queries.weights
        n_queries = len(first)
        dataset = self.dataset
        answered = 0
        for begin in range(queries.reused, n_queries, chunk or n_queries):
            part = np.arange(begin, min(begin + (chunk or n_queries), n_queries))
            asked = None if weights is None else weights[part]
            labels, used = ask_teacher(self.teacher, first[part], second[part], step, asked)
            answered += dataset.append(first[part], second[part], labels, step, weights=used if dataset.weight_dim else None)
        return FeedbackReport(asked=n_queries - queries.reused, answered=answered, total=len(dataset))

    def training_data(self, up_to_step: int | None) -> PreferenceData:
        """The labels to fit on: those given at steps up to ``up_to_step`` (a replayed run fits as the original did).

        :param up_to_step: the last env step whose labels count, or None for all
        """
        return preference_data(self.dataset, up_to_step)

    def model_fitted(self, predict: Predict) -> None:
        """The teacher's model was just fitted.

        :param predict: the fitted model's predictions
        """

    def model_restored(self) -> None:
        """The teacher's fitted model was restored from a checkpoint."""


class AsynchronousChannel(FeedbackChannel):
    """A teacher who answers later (a person): the queries are recorded with the weight each is asked at and the session
    goes on; its reward component counts from its model's first fit on; it is shown the model's predictions.

    :param teacher: the teacher
    :param dataset: its preference dataset (the teacher stores its answers there)
    :param mute: mutes or unmutes its component of the learner's vector reward
    """

    asynchronous = True

    def __init__(self, teacher: AsynchronousTeacher, dataset: PreferenceDataset, mute: Mute):
        super().__init__(cast(Teacher, teacher), dataset)
        self.person = teacher
        self.mute = mute
        teacher.attach(dataset)
        mute(teacher.name, True)  # no reward component before the first fit

    def outstanding(self) -> int:
        return self.person.outstanding()

    def ask(self, queries: SessionQueries, chunk: int | None, predict: Predict) -> FeedbackReport:
        ids = self.person.enqueue(queries.first, queries.second, queries.step, weight=queries.weights)
        predictions = predict(queries.first, queries.second)
        if predictions is not None:
            self.person.set_predictions(dict(zip(ids, predictions.tolist())))
        return FeedbackReport(asked=len(queries.first), answered=0, total=len(self.dataset))

    def training_data(self, up_to_step: int | None) -> PreferenceData:
        # Every answer counts, whenever it came; copied under the lock (the labelling server appends from its thread).
        with self.person.lock:
            fields: dict[str, Any] = {f: getattr(self.dataset, f, None) for f in PreferenceData.__dataclass_fields__}
            copies: dict[str, Any] = {f: None if x is None else np.array(x) for f, x in fields.items()}
        return PreferenceData(**copies)

    def model_fitted(self, predict: Predict) -> None:
        person = self.person
        person.fitted = True
        self.mute(person.name, False)
        pending = person.unanswered()
        if pending:
            first, second = (
                SegmentBatch(
                    **{f: np.stack([q.segments[side][f] for q in pending]) for f in SEGMENT_FIELDS},
                    absorbing=np.stack([q.batch(side).absorbing_mask[0] for q in pending]),
                )
                for side in "01"
            )
            predictions = predict(first, second)
            if predictions is not None:
                person.set_predictions({q.query_id: p for q, p in zip(pending, predictions.tolist())})

    def model_restored(self) -> None:
        self.person.fitted = True
        self.mute(self.person.name, False)


def is_asynchronous(teacher: Teacher) -> bool:
    """True for a teacher that answers later (a :class:`~sb3_lemur.human.HumanTeacher`): it is asked with
    ``enqueue`` and stores its own answers, so a feedback session never waits for it."""
    return bool(getattr(teacher, "asynchronous", False))


def channel_for(teacher: Teacher, dataset: PreferenceDataset, mute: Mute) -> FeedbackChannel:
    """The channel to a teacher: :class:`AsynchronousChannel` for one that answers later, else :class:`FeedbackChannel`.

    :param teacher: the teacher
    :param dataset: its preference dataset
    :param mute: mutes or unmutes a component of the learner's vector reward
    """
    if is_asynchronous(teacher):
        return AsynchronousChannel(cast(AsynchronousTeacher, teacher), dataset, mute)
    return FeedbackChannel(teacher, dataset)


__all__ = [
    "AsynchronousChannel",
    "AsynchronousTeacher",
    "FeedbackChannel",
    "FeedbackReport",
    "SessionQueries",
    "channel_for",
    "is_asynchronous",
    "preference_data",
]
