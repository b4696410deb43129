"""Scalarisation weights on the simplex and the functions that turn a vector reward into a scalar one."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th

SIMPLEX_TOLERANCE = 1e-4


def check_weight(value: Sequence[float] | np.ndarray, expected_dim: int | None = None, name: str = "weight") -> np.ndarray:
    """Validate a weight vector: finite, non-negative, summing to one, of the expected length.

    :param value: the weight
    :param expected_dim: the required length, or None to accept any
    :param name: how the error message calls it
    :return: the weight as a float32 array
    :raises ValueError: naming what to change
    """
    weight = np.asarray(value, dtype=np.float64).reshape(-1)
    if expected_dim is not None and len(weight) != expected_dim:
        raise ValueError(
            f"{name} {weight.tolist()} has length {len(weight)}, expected {expected_dim} (one entry per objective)"
        )
    if not np.all(np.isfinite(weight)) or np.any(weight < -SIMPLEX_TOLERANCE):
        raise ValueError(f"{name} {weight.tolist()} must be finite and non-negative")
    if abs(weight.sum() - 1.0) > SIMPLEX_TOLERANCE:
        raise ValueError(f"{name} {weight.tolist()} sums to {weight.sum():.6g}: weights must lie on the simplex (sum to 1)")
    return np.clip(weight, 0.0, None).astype(np.float32)


def scalarize(vector_rewards: th.Tensor, weight: th.Tensor, method: str = "ws", ideal: th.Tensor | None = None) -> th.Tensor:
    """Scalarise (B, m) vector rewards with an m-dim weight.

    :param vector_rewards: (B, m)
    :param weight: (m,) or (B, m)
    :param method: ``"ws"`` (weighted sum, the paper's choice) or ``"tchebycheff"``
        (``-max_i w_i |z_i - r_i|`` against an ideal point z)
    :param ideal: z for Tchebycheff; defaults to the batch's per-objective maximum
    :return: (B,) scalar rewards
    """
    if method == "ws":
        return (vector_rewards * weight).sum(dim=-1)
    if method == "tchebycheff":
        z = vector_rewards.max(dim=0).values if ideal is None else ideal
        return -(weight * (z - vector_rewards).abs()).max(dim=-1).values
    raise ValueError(f"unknown scalarization {method!r}: use 'ws' or 'tchebycheff'")
