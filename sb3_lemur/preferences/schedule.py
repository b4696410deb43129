"""The query schedule of a LEMUR run (the paper's Algorithm 1): when feedback sessions happen and what each one costs.

LEMUR asks each teacher M = ``queries_per_session`` queries in a session: the first right after pre-training, then one
every ``feedback_interval`` (K) MORL steps, checked at member-turn boundaries (every ``population.exchange_every``
steps), until the per-teacher budget ``total_queries`` is spent. This module computes that schedule from a config
without running anything, so a budget can be checked against the MORL stage's length before a run starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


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
    boundary at least K steps after the previous one while steps remain (no session at the very end of the run).

    :param config: the run's configuration
    :return: the sessions in order
    """
    turn = int(config.population.exchange_every)
    interval = int(config.feedback_interval)
    per_session = int(config.queries_per_session)
    budget = int(config.total_queries)
    end = int(config.n_timesteps)
    sessions: list[FeedbackSession] = []
    spent, last = 0, None
    first_step = 0 if config.explorer_steps >= config.segment_length else min(turn, end)
    step = first_step
    while step < end and spent < budget:
        if last is None or step - last >= interval:
            queries = min(per_session, budget - spent)
            sessions.append(FeedbackSession(step, queries))
            spent += queries
            last = step
        step += turn
    return sessions


def labels_spent(config: Any) -> int:
    """Labels per teacher a run of ``config`` asks for (the sum over :func:`feedback_schedule`).

    :param config: the run's configuration
    """
    return sum(session.queries for session in feedback_schedule(config))
