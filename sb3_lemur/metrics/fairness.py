"""Fairness figures over teacher returns: the Generalized Gini welfare function (GGF) of FPbRL (Siddique et al., 2023),
its weights, and the fairness metrics every report shows.

For K objectives with utilities u, ``GGF(u) = sum_i omega_i u_(i)`` where ``u_(1) <= ... <= u_(K)`` are the utilities
sorted ascending and ``omega_1 > ... > omega_K > 0`` sum to one: the worst-off objective gets the largest weight.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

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
