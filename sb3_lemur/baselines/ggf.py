"""The Generalized Gini welfare function (GGF) of FPbRL (Siddique et al., 2023) and its worst-off-first weights.

For K objectives with utilities u, ``GGF(u) = sum_i omega_i u_(i)`` where ``u_(1) <= ... <= u_(K)`` are the utilities
sorted ascending and ``omega_1 > ... > omega_K > 0`` sum to one: the worst-off objective gets the largest weight.
GGF is concave, and ``worst_off_weights`` is its supergradient at a return estimate: the scalarisation weight that
FPbRL's fair policy gradient applies to the K-dim reward.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
import torch as th

Values = TypeVar("Values", np.ndarray, th.Tensor)


def ggf_weights(k: int, weights: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """The GGF weights omega for k objectives, worst-off first, normalised to sum to one.

    :param k: number of objectives (K, the number of teachers)
    :param weights: k positive, strictly decreasing weights (any scale: they are normalised); None gives omega_i
        proportional to 1 / 2^i (our choice, the paper only asks for weights decreasing on the sorted utilities)
    :return: (k,) float64 omega
    :raises ValueError: for a wrong length or weights that are not positive and strictly decreasing
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ValueError(f"GGF needs at least one objective, got k={k!r}")
    if weights is None:
        omega = 0.5 ** np.arange(k, dtype=np.float64)
        return omega / omega.sum()
    omega = np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(omega) != k:
        raise ValueError(f"GGF weights {omega.tolist()} have length {len(omega)}, expected {k}: give one weight per teacher")
    if not np.all(np.isfinite(omega)) or np.any(omega <= 0):
        raise ValueError(f"GGF weights {omega.tolist()} must be finite and positive")
    if np.any(np.diff(omega) >= 0):
        raise ValueError(
            f"GGF weights {omega.tolist()} must be strictly decreasing (the largest weight goes to the worst-off "
            "objective): sort them in decreasing order"
        )
    return omega / omega.sum()


def _check_last_axis(length: int, omega_length: int) -> None:
    if length != omega_length:
        raise ValueError(f"values have {length} objectives on their last axis but omega has {omega_length} weights")


def ggf(values: Values, omega: Sequence[float] | np.ndarray | th.Tensor) -> Values:
    """GGF of utility vectors along the last axis: the ascending sort dotted with omega (differentiable in torch).

    :param values: (..., K) numpy array or torch tensor
    :param omega: (K,) GGF weights (from :func:`ggf_weights`)
    :return: (...) welfare, of the same kind as ``values``
    """
    if isinstance(values, th.Tensor):
        weights = th.as_tensor(omega, dtype=values.dtype, device=values.device)
        _check_last_axis(values.shape[-1], weights.shape[-1])
        return (th.sort(values, dim=-1).values * weights).sum(dim=-1)
    array = np.asarray(values, dtype=np.float64)
    weights_array = np.asarray(omega, dtype=np.float64).reshape(-1)
    _check_last_axis(array.shape[-1], len(weights_array))
    return np.sort(array, axis=-1) @ weights_array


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


def fairness_metrics(returns: Sequence[float] | np.ndarray, omega: Sequence[float] | np.ndarray) -> dict[str, float]:
    """FPbRL's fairness figures of one return vector (the evaluated policy's ground-truth teacher returns).

    :param returns: (K,) per-objective returns
    :param omega: (K,) GGF weights
    :return: ``{"welfare": GGF, "coefficient_of_variation": std / |mean| (inf for a zero mean),
        "min_objective": the lowest return}``
    """
    values = np.asarray(returns, dtype=np.float64).reshape(-1)
    mean = float(values.mean())
    return {
        "welfare": float(ggf(values, omega)),
        "coefficient_of_variation": float(values.std() / abs(mean)) if mean != 0 else float("inf"),
        "min_objective": float(values.min()),
    }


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
