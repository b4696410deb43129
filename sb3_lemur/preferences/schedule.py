"""The feedback schedule of a LEMUR run (the paper's Algorithm 1): when feedback sessions happen, what each one costs,
which teachers take part and what their ground-truth weights are at a step.

LEMUR asks each teacher M = ``queries_per_session`` queries in a session: the first right after pre-training, then one
every ``feedback_interval`` (K) MORL steps, checked at member-turn boundaries (every ``population.exchange_every``
steps), until the per-teacher budget ``total_queries`` is spent. :class:`FeedbackSchedule` is the running loop's
part; :func:`feedback_schedule` computes the same schedule from a config without running anything, so a budget can be
checked against the MORL stage's length before a run starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_lemur.preferences.teachers import Teacher


@dataclass(frozen=True)
class FeedbackSession:
    """One scheduled session.

    :param step: the MORL step at which it happens
    :param queries: labels asked of each teacher in it
    """

    step: int
    queries: int


def feedback_schedule(config: Any) -> list[FeedbackSession]:
    """The feedback sessions of a run of ``config`` (a :class:`~sb3_lemur.config.LemurConfig`) with LEMUR's loop, for a
    teacher present from step 0.

    With pre-training the first session is at MORL step 0; without it (``explorer_steps: 0``) the buffer holds no
    segment before the first member turn, so it is at the first turn boundary. Later sessions follow at the first turn
    boundary at least K steps after the previous one while steps remain (no session at the very end of the run). With
    ``feedback_steps``, a session is at the first turn boundary at or after each listed step (several listed steps
    passed within one turn give one session).

    :param config: the run's configuration
    :return: the sessions in order
    """
    turn = int(config.population.exchange_every)
    interval = int(config.feedback_interval)
    steps = getattr(config, "feedback_steps", None)
    per_session = int(config.queries_per_session)
    budget = int(config.total_queries)
    end = int(config.n_timesteps)
    sessions: list[FeedbackSession] = []
    spent, last = 0, None
    first_step = 0 if config.explorer_steps >= config.segment_length else min(turn, end)
    step = first_step
    while step < end and spent < budget:
        if session_due(step, last, interval, steps):
            queries = min(per_session, budget - spent)
            sessions.append(FeedbackSession(step, queries))
            spent += queries
            last = step
        step += turn
    return sessions


def session_due(step: int, last: int | None, interval: int, steps: list[int] | None = None) -> bool:
    """Whether a feedback session is due at MORL step ``step``.

    :param step: the MORL step (a member-turn boundary)
    :param last: the step of the last session (None: none yet, the first one is due)
    :param interval: K, MORL steps between sessions (without ``steps``)
    :param steps: the listed session steps (``feedback_steps``): due when one lies in (last, step]
    """
    if steps is None:
        return last is None or step - last >= interval
    return any((last is None or s > last) and s <= step for s in steps)


def labels_spent(config: Any) -> int:
    """Labels per teacher a run of ``config`` asks for (the sum over :func:`feedback_schedule`).

    :param config: the run's configuration
    """
    return sum(session.queries for session in feedback_schedule(config))


class FeedbackSchedule:
    """When LEMUR asks for feedback, and of whom: the first session once the buffer holds a segment, then one every
    K = ``interval`` MORL steps (checked at member-turn boundaries) while the reward source has budget left; teachers
    join at their ``start_step``; a scripted teacher's ground-truth weights may change along its weight schedule (read
    for reporting and by the Oracle only).

    :param teachers: every configured teacher (active or not)
    :param start_steps: teacher name -> the MORL step at which it joins (0: from the start)
    :param interval: K, MORL steps between sessions
    :param steps: the MORL steps of the sessions in place of one every K (``feedback_steps``; None: every K)
    """

    def __init__(self, teachers: list[Teacher], start_steps: dict[str, int], interval: int, steps: list[int] | None = None):
        self.teachers = list(teachers)
        self.start_steps = dict(start_steps)
        self.interval = int(interval)
        self.steps = None if steps is None else [int(s) for s in steps]
        self.active = [name for name, start in self.start_steps.items() if start == 0]
        self.last_feedback_step: int | None = None
        self.sessions = 0

    def teacher(self, name: str) -> Teacher:
        """A teacher by name.

        :param name: its name
        :raises KeyError: for an unknown name
        """
        for teacher in self.teachers:
            if teacher.name == name:
                return teacher
        raise KeyError(name)

    def joining(self, step: int) -> list[str]:
        """Teachers whose start step has come but who are not active yet.

        :param step: the MORL step
        """
        return [name for name, start in self.start_steps.items() if name not in self.active and start <= step]

    def session_due(self, step: int) -> bool:
        """Whether a session is due at ``step``: the first one (no session yet), or K steps after the last one (with
        listed ``steps``: one of them lies between the last session and ``step``).

        :param step: the MORL step
        """
        return session_due(step, self.last_feedback_step, self.interval, self.steps)

    def record_session(self, step: int) -> None:
        """A session took place at ``step``.

        :param step: the MORL step
        """
        self.sessions += 1
        self.last_feedback_step = step

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict[str, Any]:
        """The schedule's counters, as the checkpoint's state file holds them (``active``, ``last_feedback_step``,
        ``sessions``)."""
        return {"active": list(self.active), "last_feedback_step": self.last_feedback_step, "sessions": self.sessions}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore the session counters of :meth:`state` (the active teachers join through the run: each brings a
        reward component).

        :param state: the checkpoint's state file
        """
        self.last_feedback_step = state["last_feedback_step"]
        self.sessions = state["sessions"]

    def rng_state(self) -> dict[str, Any]:
        """The scripted teachers' generator states by name (for ``rng.pkl``'s ``teachers`` entry)."""
        return {t.name: t.rng.bit_generator.state for t in self.teachers if hasattr(t, "rng")}

    def set_rng_state(self, states: dict[str, Any]) -> None:
        """Restore what :meth:`rng_state` returned.

        :param states: teacher name -> its generator's state
        """
        for teacher in self.teachers:
            if teacher.name in states and hasattr(teacher, "rng"):
                teacher.rng.bit_generator.state = states[teacher.name]

    def ground_truth_weights(self, step: int) -> np.ndarray | None:
        """(m, d) ground-truth weights of the active teachers at ``step``, or None when one has none (a person).

        :param step: the MORL step
        """
        rows = []
        for name in self.active:
            teacher = self.teacher(name)
            if not hasattr(teacher, "weights_at"):
                return None
            rows.append(teacher.weights_at(step))
        return np.asarray(rows, dtype=np.float32)
