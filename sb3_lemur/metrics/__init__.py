"""Evaluation metrics: reward alignment of learned teacher utilities and quality of the learned Pareto front."""

from sb3_lemur.metrics.alignment import (
    kendall_tau,
    per_state_correlations,
    reward_alignment,
    trajectory_alignment_coefficient,
    trajectory_voc,
)
from sb3_lemur.metrics.front import (
    cardinality,
    discounted_return,
    evenly_spread_weights,
    expected_utility,
    hypervolume,
    non_dominated_mask,
    pareto_front,
    sparsity,
)

__all__ = [
    "cardinality",
    "discounted_return",
    "evenly_spread_weights",
    "expected_utility",
    "hypervolume",
    "kendall_tau",
    "non_dominated_mask",
    "pareto_front",
    "per_state_correlations",
    "reward_alignment",
    "sparsity",
    "trajectory_alignment_coefficient",
    "trajectory_voc",
]
