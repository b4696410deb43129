"""Scalarisation weights of a population: even initialisation, neighbourhoods, and Pareto simulated annealing (PSA)."""

from __future__ import annotations

import numpy as np

from sb3_lemur.metrics.front import evenly_spread_weights
from sb3_lemur.scalarization import check_weight


def initial_weights(n_objectives: int, pop_size: int, seed: int = 0) -> np.ndarray:
    """Evenly spread weights on the m-simplex, one row per member (linspace for m = 2, Riesz s-energy for m > 2).

    :param n_objectives: m
    :param pop_size: N
    :param seed: seed of pymoo's energy method
    """
    return evenly_spread_weights(n_objectives, pop_size, seed=seed).astype(np.float32)


def neighborhoods(weights: np.ndarray, size: int) -> list[np.ndarray]:
    """For each member, the indices of the ``size`` members with the closest weights (itself excluded).

    :param weights: (N, m)
    :param size: neighbourhood size
    """
    distances = np.linalg.norm(weights[:, None, :] - weights[None, :, :], axis=-1)
    np.fill_diagonal(distances, np.inf)
    size = min(size, len(weights) - 1)
    return [np.argsort(row, kind="stable")[:size] for row in distances]


def psa_weight(weight: np.ndarray, evaluation: np.ndarray, archive_evaluations: np.ndarray, delta: float) -> np.ndarray:
    """PSA (Czyzak and Jaszkiewicz, 1998) as used by MORL/D: move a member's weight away from its nearest neighbour.

    With p the closest other point of the Pareto archive (squared Euclidean distance > 0), the weight of every objective
    on which the member is at least as good as p is multiplied by (1 + delta), the others divided by it; the result is
    re-normalised onto the simplex. Without another archive point the weight is unchanged.

    :param weight: (m,) the member's current weight
    :param evaluation: (m,) the member's evaluated return vector
    :param archive_evaluations: (K, m) the archive's points
    :param delta: the step
    :return: the new weight on the simplex
    """
    weight = np.asarray(weight, dtype=np.float64)
    evaluation = np.asarray(evaluation, dtype=np.float64)
    points = np.asarray(archive_evaluations, dtype=np.float64).reshape(-1, len(evaluation))
    distances = np.square(points - evaluation).sum(axis=1)
    others = distances > 0
    if not others.any():
        return check_weight(weight)
    closest = points[others][np.argmin(distances[others])]
    moved = np.where(evaluation >= closest, weight * (1.0 + delta), weight / (1.0 + delta))
    return check_weight(moved / moved.sum())
