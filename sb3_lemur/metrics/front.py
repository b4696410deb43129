"""Quality measures of a Pareto front of members' returns (maximisation): hypervolume, sparsity, expected utility."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from pymoo.indicators.hv import HV
from pymoo.util.nds.non_dominated_sorting import find_non_dominated
from pymoo.util.ref_dirs import get_reference_directions


def _check_points(points: np.ndarray) -> np.ndarray:
    """Validate a set of m-dim points: a finite (n_points, n_objectives) array.

    :param points: the points, one row per member
    :return: the points as a float64 array
    :raises ValueError: naming what to change
    """
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2:
        raise ValueError(
            f"points has shape {array.shape}: pass an (n_points, n_objectives) array (for a single point use point[None])"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError("points contains nan or inf: evaluate every member to a finite return before measuring the front")
    return array


def discounted_return(rewards: np.ndarray, gamma: float) -> float | np.ndarray:
    """Discounted return ``sum_t gamma^t r_t`` of one trajectory.

    :param rewards: (T,) scalar rewards or (T, m) vector rewards
    :param gamma: discount factor in [0, 1]
    :return: a float for (T,) rewards, an (m,) array for (T, m) rewards
    :raises ValueError: on a gamma outside [0, 1] or rewards that are not (T,) or (T, m)
    """
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma={gamma} must lie in [0, 1]")
    array = np.asarray(rewards, dtype=np.float64)
    if array.ndim not in (1, 2):
        raise ValueError(f"rewards has shape {array.shape}: pass a (T,) or (T, m) array for one trajectory")
    discounted = gamma ** np.arange(len(array)) @ array
    return float(discounted) if array.ndim == 1 else discounted


def non_dominated_mask(points: np.ndarray) -> np.ndarray:
    """Which points no other point Pareto-dominates (maximisation); duplicated points are all kept.

    :param points: (n_points, n_objectives)
    :return: (n_points,) boolean mask
    """
    array = _check_points(points)
    mask = np.zeros(len(array), dtype=bool)
    if len(array) > 0:
        # pymoo minimises
        mask[find_non_dominated(-array)] = True
    return mask


def pareto_front(points: np.ndarray) -> np.ndarray:
    """The non-dominated points (maximisation), each distinct point once.

    :param points: (n_points, n_objectives)
    :return: (n_front, n_objectives), rows in lexicographic order
    """
    array = _check_points(points)
    return np.unique(array[non_dominated_mask(array)], axis=0)


def cardinality(points: np.ndarray) -> int:
    """Number of distinct points on the Pareto front of the given points.

    :param points: (n_points, n_objectives)
    :return: the size of the front
    """
    return len(pareto_front(points))


def hypervolume(points: np.ndarray, ref_point: np.ndarray) -> float:
    """Volume of the objective space dominated by the points and bounded below by the reference point (maximisation).

    Points that do not dominate the reference point contribute nothing; an empty set has hypervolume 0.

    :param points: (n_points, n_objectives)
    :param ref_point: (n_objectives,), worse than every point of interest in every objective
    :return: the hypervolume
    :raises ValueError: when the reference point's length differs from the points' dimension
    """
    array = _check_points(points)
    ref = np.asarray(ref_point, dtype=np.float64).reshape(-1)
    if len(ref) != array.shape[1]:
        raise ValueError(
            f"ref_point has length {len(ref)} but the points have {array.shape[1]} objectives: pass one reference value "
            "per objective"
        )
    # pymoo minimises, so both the points and the reference point are negated
    return float(HV(ref_point=-ref)(-array))


def sparsity(points: np.ndarray) -> float:
    """Sparsity of the Pareto front of the points (lower is denser).

    ``SPS = 1 / (|P| - 1) * sum_i sum_k (P_i(k) - P_i(k + 1))^2``, where P is the Pareto front of the given points (as in
    morl-baselines; dominated points are dropped first) and ``P_i(k)`` its k-th value of objective i after sorting on i.

    :param points: (n_points, n_objectives)
    :return: the sparsity, or nan when the front has fewer than two points (it is undefined there; the paper prints '-')
    """
    front = pareto_front(points)
    if len(front) < 2:
        return float("nan")
    gaps = np.diff(np.sort(front, axis=0), axis=0)
    return float(np.sum(gaps**2) / (len(front) - 1))


@lru_cache(maxsize=16)
def _energy_weights(n_objectives: int, n_weights: int, seed: int) -> np.ndarray:
    """Riesz s-energy directions, cached: pymoo takes about a second per call and evaluation asks for the same ones."""
    weights = get_reference_directions("energy", n_objectives, n_weights, seed=seed)
    weights.setflags(write=False)
    return weights


def evenly_spread_weights(n_objectives: int, n_weights: int, seed: int = 0) -> np.ndarray:
    """Weights spread evenly over the simplex, extremes included.

    Two objectives: ``[w, 1 - w]`` with w on ``linspace(0, 1, n_weights)``. More: pymoo's Riesz s-energy directions
    (computed once per argument triple and cached).

    :param n_objectives: m
    :param n_weights: how many weights
    :param seed: seed of the s-energy optimisation (unused for m <= 2)
    :return: (n_weights, n_objectives), each row non-negative and summing to one
    :raises ValueError: when n_objectives < 1 or n_weights < n_objectives
    """
    if n_objectives < 1:
        raise ValueError(f"n_objectives={n_objectives} must be at least 1")
    if n_weights < n_objectives:
        raise ValueError(
            f"n_weights={n_weights} is below n_objectives={n_objectives}: ask for at least one weight per objective so the "
            "extremes of the simplex are covered"
        )
    if n_objectives == 1:
        return np.ones((n_weights, 1))
    if n_objectives == 2:
        w = np.linspace(0.0, 1.0, n_weights)
        return np.stack([w, 1.0 - w], axis=1)
    return _energy_weights(n_objectives, n_weights, seed).copy()


def expected_utility(points: np.ndarray, weights: np.ndarray | None = None, n_weights: int = 100) -> float:
    """Expected utility metric (EUM): mean over weights w of the best linear utility ``max_p w . p`` among the points.

    :param points: (n_points, n_objectives)
    :param weights: (n_weights, n_objectives) weights; defaults to ``evenly_spread_weights(n_objectives, n_weights)``
    :param n_weights: how many default weights, ignored when ``weights`` is given
    :return: the expected utility
    :raises ValueError: on an empty point set or weights of the wrong dimension
    """
    array = _check_points(points)
    if len(array) == 0:
        raise ValueError("points is empty: the expected utility needs at least one point")
    if weights is None:
        weights = evenly_spread_weights(array.shape[1], n_weights)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 2 or weights.shape[1] != array.shape[1]:
        raise ValueError(
            f"weights has shape {weights.shape} but the points have {array.shape[1]} objectives: pass an "
            f"(n_weights, {array.shape[1]}) array"
        )
    return float(np.mean(np.max(weights @ array.T, axis=1)))
