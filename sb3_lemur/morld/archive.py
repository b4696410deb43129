"""ParetoArchive: the non-dominated evaluated policies, stored as SB3 policy parameters (never buffers)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th

from sb3_lemur.metrics.front import non_dominated_mask


@dataclass
class ArchiveEntry:
    """One archived policy.

    :param evaluation: (m,) its evaluated return vector (the learned vector reward, as the learner sees it)
    :param policy_state: CPU copy of ``model.policy.state_dict()``
    :param weight: the member's weight at evaluation time
    :param member: index of the member it came from
    :param step: population step at evaluation time
    :param episodes: the evaluation episodes behind ``evaluation`` (to rescore it under a new reward model), or None
    """

    evaluation: np.ndarray
    policy_state: dict[str, th.Tensor]
    weight: np.ndarray
    member: int
    step: int
    episodes: list[Any] | None = None


class ParetoArchive:
    """Keeps the non-dominated entries among everything added (maximisation)."""

    def __init__(self) -> None:
        self.entries: list[ArchiveEntry] = []

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def evaluations(self) -> np.ndarray:
        """(K, m) evaluations of the archived policies."""
        if not self.entries:
            return np.zeros((0, 0))
        return np.stack([entry.evaluation for entry in self.entries])

    def add(
        self,
        evaluation: np.ndarray,
        policy: th.nn.Module,
        weight: np.ndarray,
        member: int,
        step: int,
        episodes: list[Any] | None = None,
    ) -> bool:
        """Offer a policy; it is kept if no archived point dominates it, and it evicts those it dominates.

        :param evaluation: (m,) return vector
        :param policy: the SB3 policy (its parameters are copied to CPU)
        :param weight: the member's weight
        :param member: member index
        :param step: population step
        :param episodes: the evaluation episodes the return vector was computed on (kept to rescore it)
        :return: whether it entered the archive
        """
        evaluation = np.asarray(evaluation, dtype=np.float64).copy()
        if self.entries and len(self.entries[0].evaluation) != len(evaluation):
            self.entries = []  # the objectives changed (a teacher was added): old evaluations are not comparable
        candidates = np.vstack([self.evaluations, evaluation]) if self.entries else evaluation[None]
        keep = non_dominated_mask(candidates)
        duplicate = any(np.array_equal(entry.evaluation, evaluation) for entry in self.entries)
        if not keep[-1] or duplicate:
            return False
        state = {key: value.detach().cpu().clone() for key, value in policy.state_dict().items()}
        self.entries = [entry for entry, kept in zip(self.entries, keep[:-1]) if kept]
        self.entries.append(ArchiveEntry(evaluation, state, np.asarray(weight).copy(), member, step, episodes))
        return True

    def rescore(self, score: Callable[[ArchiveEntry], np.ndarray]) -> int:
        """Recompute every entry's evaluation (e.g. under an updated learned reward) and keep the non-dominated ones;
        entries without their episodes cannot be rescored and are dropped.

        :param score: the new (m,) return vector of an entry
        :return: the entries kept
        """
        entries = [entry for entry in self.entries if entry.episodes is not None]
        for entry in entries:
            entry.evaluation = np.asarray(score(entry), dtype=np.float64)
        if entries:
            keep = non_dominated_mask(np.stack([entry.evaluation for entry in entries]))
            entries = [entry for entry, kept in zip(entries, keep) if kept]
        self.entries = entries
        return len(entries)
