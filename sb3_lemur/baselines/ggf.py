"""The Generalized Gini welfare function (GGF) of FPbRL (Siddique et al., 2023) and its worst-off-first weights.

For K objectives with utilities u, ``GGF(u) = sum_i omega_i u_(i)`` where ``u_(1) <= ... <= u_(K)`` are the utilities
sorted ascending and ``omega_1 > ... > omega_K > 0`` sum to one: the worst-off objective gets the largest weight.
GGF is concave, and ``worst_off_weights`` is its supergradient at a return estimate: the scalarisation weight that
FPbRL's fair policy gradient applies to the K-dim reward.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_lemur.metrics.fairness import Values, fairness_metrics, ggf, ggf_weights

__all__ = ["RunningReturnEstimate", "Values", "fairness_metrics", "ggf", "ggf_weights", "worst_off_weights"]


def worst_off_weights(returns_estimate: Sequence[float] | np.ndarray, omega: Sequence[float] | np.ndarray) -> np.ndarray:
    """The scalarisation weight lambda of FPbRL: ``lambda[argsort(J)[i]] = omega_i``, the largest weight on the
    objective whose estimated return is lowest.

    Objectives with equal estimates share the weights of their ranks equally (our choice: the symmetric
    supergradient of GGF at a tie, so no objective is favoured by its index; an estimate of zeros gives the uniform
    weight).

    :param returns_estimate: (K,) running per-objective return estimate J
    :param omega: (K,) GGF weights, decreasing
    :return: (K,) float32 lambda on the simplex
    """
    estimate = np.asarray(returns_estimate, dtype=np.float64).reshape(-1)
    weights = np.asarray(omega, dtype=np.float64).reshape(-1)
    if len(estimate) != len(weights):
        raise ValueError(f"the return estimate has {len(estimate)} objectives but omega has {len(weights)} weights")
    if not np.all(np.isfinite(estimate)):
        raise ValueError(f"the return estimate {estimate.tolist()} must be finite")
    lam = np.empty_like(weights)
    lam[np.argsort(estimate, kind="stable")] = weights
    for value in np.unique(estimate):
        tied = estimate == value
        lam[tied] = lam[tied].mean()
    return (lam / lam.sum()).astype(np.float32)


class RunningReturnEstimate:
    """J, the running per-objective estimate of episode returns that orders the objectives for the GGF weights.

    ``J <- decay * J + (1 - decay) * G`` for each new episode return G; the first episode sets J = G (our choice: an
    initial zero would bias the ordering towards whichever objective is positive).

    :param k: number of objectives
    :param decay: in [0, 1); 0 keeps the last episode only
    """

    def __init__(self, k: int, decay: float = 0.9):
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"return_decay must lie in [0, 1), got {decay}")
        self.decay = float(decay)
        self.value = np.zeros(k, dtype=np.float64)
        self.count = 0
        self.reset(k)

    @property
    def k(self) -> int:
        """Number of objectives."""
        return len(self.value)

    def reset(self, k: int | None = None) -> None:
        """Forget every episode (e.g. the objectives changed when a teacher joined).

        :param k: the new number of objectives (default: unchanged)
        """
        self.value = np.zeros(self.k if k is None else int(k), dtype=np.float64)
        self.count = 0

    def update(self, episode_return: Sequence[float] | np.ndarray) -> np.ndarray:
        """Fold in one episode's (K,) return.

        :param episode_return: the episode's per-objective return
        :return: the new estimate
        """
        value = np.asarray(episode_return, dtype=np.float64).reshape(-1)
        if len(value) != self.k:
            raise ValueError(f"episode return has {len(value)} objectives, the estimate {self.k}")
        self.value = value.copy() if self.count == 0 else self.decay * self.value + (1.0 - self.decay) * value
        self.count += 1
        return self.value

    def state_dict(self) -> dict[str, Any]:
        """JSON-able state (for checkpoints)."""
        return {"value": self.value.tolist(), "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output.

        :param state: the saved state
        """
        self.value = np.asarray(state["value"], dtype=np.float64).reshape(-1)
        self.count = int(state["count"])


__all__ = ["RunningReturnEstimate", "fairness_metrics", "ggf", "ggf_weights", "worst_off_weights"]
