"""How well learned teacher utilities agree with the ground-truth ones: rank and linear correlations (paper appendix,
"Reward Model Evaluation Metrics")."""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
from scipy import stats

from sb3_lemur.metrics.front import discounted_return

NAN = float("nan")


def _check_pair(predicted: np.ndarray, true: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate two 1-D arrays of equal length.

    :param predicted: learned values
    :param true: ground-truth values
    :param what: how the error message calls them
    :return: both as float64 arrays
    :raises ValueError: naming what differs
    """
    x = np.asarray(predicted, dtype=np.float64)
    y = np.asarray(true, dtype=np.float64)
    if x.ndim != 1 or y.ndim != 1:
        raise ValueError(f"{what}: predicted has shape {x.shape} and true {y.shape}, both must be 1-D")
    if len(x) != len(y):
        raise ValueError(f"{what}: predicted has {len(x)} values but true has {len(y)}, pass one predicted value per true one")
    return x, y


def _correlation_defined(x: np.ndarray, y: np.ndarray) -> bool:
    """A correlation needs two values or more, and neither side constant (scipy would return nan with a warning)."""
    return len(x) >= 2 and np.ptp(x) > 0 and np.ptp(y) > 0


def _check_episodes(
    predicted_episodes: Sequence[np.ndarray], true_episodes: Sequence[np.ndarray], what: str = "episodes"
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Validate two lists of per-step reward sequences, paired episode by episode.

    :param predicted_episodes: learned rewards, one 1-D array per episode
    :param true_episodes: ground-truth rewards of the same episodes
    :param what: how the error message calls them
    :return: the (predicted, true) pairs
    :raises ValueError: naming what differs
    """
    if len(predicted_episodes) != len(true_episodes):
        raise ValueError(
            f"{what}: {len(predicted_episodes)} predicted episodes but {len(true_episodes)} true ones, pass the same episodes"
        )
    return [_check_pair(x, y, f"{what}[{i}]") for i, (x, y) in enumerate(zip(predicted_episodes, true_episodes))]


def _nan_mean(values: Sequence[float]) -> float:
    """Mean of the values that are not nan, nan when there are none."""
    array = np.asarray(values, dtype=np.float64)
    array = array[~np.isnan(array)]
    return float(array.mean()) if len(array) else NAN


def per_state_correlations(predicted: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Spearman and Pearson (the paper's VOC) correlations between learned and true per-transition rewards.

    :param predicted: (N,) learned rewards
    :param true: (N,) ground-truth rewards of the same transitions
    :return: ``{"spearman", "pearson"}``, each nan when undefined (fewer than two values, or one side constant)
    :raises ValueError: when the arrays are not 1-D or differ in length
    """
    x, y = _check_pair(predicted, true, "per_state_correlations")
    if not _correlation_defined(x, y):
        return {"spearman": NAN, "pearson": NAN}
    return {"spearman": float(stats.spearmanr(x, y).statistic), "pearson": float(stats.pearsonr(x, y).statistic)}


def trajectory_voc(predicted_episodes: Sequence[np.ndarray], true_episodes: Sequence[np.ndarray]) -> float:
    """Trajectory-level VOC: the mean over episodes of the Pearson correlation of learned and true per-step rewards.

    Episodes where the correlation is undefined (shorter than two steps, or either sequence constant) are skipped.

    :param predicted_episodes: learned rewards, one 1-D array per episode
    :param true_episodes: ground-truth rewards of the same episodes
    :return: the mean correlation, nan when no episode has a defined one
    :raises ValueError: when the episode counts or lengths differ
    """
    pairs = _check_episodes(predicted_episodes, true_episodes, "trajectory_voc")
    correlations = [stats.pearsonr(x, y).statistic for x, y in pairs if _correlation_defined(x, y)]
    return _nan_mean(correlations)


def kendall_tau(predicted_returns: np.ndarray, true_returns: np.ndarray) -> float:
    """Kendall tau-b between the rankings that learned and true returns induce (over policies or trajectories).

    :param predicted_returns: (n,) returns under the learned reward
    :param true_returns: (n,) returns under the true reward
    :return: tau-b in [-1, 1], nan when undefined (fewer than two items, or one side constant)
    :raises ValueError: when the arrays are not 1-D or differ in length
    """
    x, y = _check_pair(predicted_returns, true_returns, "kendall_tau")
    if not _correlation_defined(x, y):
        return NAN
    return float(stats.kendalltau(x, y, variant="b").statistic)


def trajectory_alignment_coefficient(
    predicted_episodes: Sequence[np.ndarray], true_episodes: Sequence[np.ndarray], gamma: float
) -> float:
    """Trajectory alignment coefficient (TAC): Kendall tau-b between discounted learned and true returns of trajectories.

    :param predicted_episodes: learned rewards, one 1-D array per episode
    :param true_episodes: ground-truth rewards of the same episodes
    :param gamma: discount factor in [0, 1]
    :return: tau-b in [-1, 1], nan when undefined (fewer than two episodes, or one side's returns all equal)
    :raises ValueError: when the episode counts or lengths differ
    """
    pairs = _check_episodes(predicted_episodes, true_episodes, "trajectory_alignment_coefficient")
    predicted_returns = [discounted_return(x, gamma) for x, _ in pairs]
    true_returns = [discounted_return(y, gamma) for _, y in pairs]
    return kendall_tau(np.asarray(predicted_returns), np.asarray(true_returns))


def reward_alignment(
    predicted: dict[str, Sequence[np.ndarray]],
    true: dict[str, Sequence[np.ndarray]],
    gamma: float = 0.99,
    policy_ids: Sequence[Hashable] | None = None,
) -> dict:
    """All alignment figures for each teacher, and their mean over teachers.

    Per teacher: Spearman and Pearson over all transitions of all episodes, trajectory VOC, Kendall tau-b over the
    undiscounted returns, and TAC over the episodes' discounted returns. With ``policy_ids``, Kendall tau ranks policies:
    each policy's episode returns are averaged first; without it, it ranks episodes. TAC always ranks episodes.

    :param predicted: teacher name -> learned utility of that teacher, one 1-D reward array per episode
    :param true: teacher name -> ground-truth utility on the same episodes
    :param gamma: discount factor of TAC
    :param policy_ids: the policy (e.g. front member) that ran each episode, one id per episode
    :return: ``{"spearman", "pearson", "voc_traj", "kendall_tau", "tac", "per_teacher": {name: {same five}}}`` of plain
        floats; a figure is nan where it is undefined, and the top-level mean skips teachers where it is nan
    :raises ValueError: when teachers, episode counts, episode lengths or the number of policy ids differ
    """
    if set(predicted) != set(true):
        raise ValueError(
            f"teacher names differ: only predicted has {sorted(set(predicted) - set(true))}, only true has "
            f"{sorted(set(true) - set(predicted))}; pass both utilities for the same teachers"
        )
    if not predicted:
        raise ValueError("no teachers given: pass at least one teacher's learned and true rewards")
    per_teacher: dict[str, dict[str, float]] = {}
    for name in predicted:
        pairs = _check_episodes(predicted[name], true[name], f"teacher {name!r}")
        if policy_ids is not None and len(policy_ids) != len(pairs):
            raise ValueError(
                f"{len(policy_ids)} policy ids for {len(pairs)} episodes of teacher {name!r}: pass one id per episode"
            )
        if not pairs:
            raise ValueError(f"teacher {name!r} has no episodes: pass at least one")
        predicted_returns = np.array([x.sum() for x, _ in pairs])
        true_returns = np.array([y.sum() for _, y in pairs])
        if policy_ids is not None:
            _, policy = np.unique(np.asarray(policy_ids), return_inverse=True)
            counts = np.bincount(policy)
            predicted_returns = np.bincount(policy, weights=predicted_returns) / counts
            true_returns = np.bincount(policy, weights=true_returns) / counts
        figures = per_state_correlations(np.concatenate([x for x, _ in pairs]), np.concatenate([y for _, y in pairs]))
        figures["voc_traj"] = trajectory_voc(predicted[name], true[name])
        figures["kendall_tau"] = kendall_tau(predicted_returns, true_returns)
        figures["tac"] = trajectory_alignment_coefficient(predicted[name], true[name], gamma)
        per_teacher[name] = figures
    keys = ("spearman", "pearson", "voc_traj", "kendall_tau", "tac")
    summary: dict = {key: _nan_mean([figures[key] for figures in per_teacher.values()]) for key in keys}
    summary["per_teacher"] = per_teacher
    return summary
