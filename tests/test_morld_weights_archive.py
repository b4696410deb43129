"""PSA weight adaptation, neighbourhoods, initial weights and the Pareto archive."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.weights import initial_weights, neighborhoods, psa_weight


def test_initial_weights_are_spread_on_the_simplex() -> None:
    weights = initial_weights(2, 6)
    np.testing.assert_allclose(weights[:, 0], np.linspace(0, 1, 6), atol=1e-6)
    np.testing.assert_allclose(weights.sum(1), 1.0, atol=1e-6)


def test_neighborhoods_are_the_closest_weights() -> None:
    weights = initial_weights(2, 5)  # w0 = 0, .25, .5, .75, 1
    groups = neighborhoods(weights, 2)
    assert set(groups[0]) == {1, 2}
    assert set(groups[2]) == {1, 3}
    assert all(i not in group for i, group in enumerate(groups))


def test_psa_moves_away_from_the_nearest_archive_point_and_stays_on_the_simplex() -> None:
    weight = np.array([0.5, 0.5])
    member = np.array([3.0, 1.0])
    archive = np.array([[3.0, 1.0], [1.0, 3.0], [2.5, 2.0], [10.0, -5.0]])
    # Nearest other point: (2.5, 2.0) at squared distance 0.25 + 1 = 1.25. The member is better on objective 0, worse
    # on 1: w0 * 1.1 = 0.55, w1 / 1.1 = 0.4545..., normalised: 0.55 / 1.004545 = 0.5475
    new = psa_weight(weight, member, archive, delta=0.1)
    assert new.sum() == pytest.approx(1.0, abs=1e-6) and np.all(new >= 0)
    assert new[0] == pytest.approx(0.55 / (0.55 + 0.5 / 1.1), abs=1e-6)
    assert new[0] > weight[0]
    # Repeated steps keep it on the simplex, never below zero.
    for _ in range(200):
        new = psa_weight(new, member, archive, delta=0.3)
    assert new.sum() == pytest.approx(1.0, abs=1e-5) and np.all(new >= 0) and new[0] > 0.99


def test_psa_without_other_points_keeps_the_weight() -> None:
    np.testing.assert_allclose(psa_weight(np.array([0.3, 0.7]), np.array([1.0, 1.0]), np.array([[1.0, 1.0]]), 0.1), [0.3, 0.7])


def test_archive_keeps_non_dominated_policy_parameters_only() -> None:
    archive = ParetoArchive()
    policy = th.nn.Linear(2, 2)
    assert archive.add(np.array([1.0, 1.0]), policy, np.array([0.5, 0.5]), 0, 10)
    assert archive.add(np.array([2.0, 0.0]), policy, np.array([1.0, 0.0]), 1, 10)
    assert not archive.add(np.array([0.5, 0.5]), policy, np.array([0.5, 0.5]), 2, 10)  # dominated by (1, 1)
    assert archive.add(np.array([1.5, 1.5]), policy, np.array([0.5, 0.5]), 3, 20)  # evicts (1, 1)
    assert sorted(map(tuple, archive.evaluations)) == [(1.5, 1.5), (2.0, 0.0)]
    entry = archive.entries[0]
    assert set(entry.policy_state) == {"weight", "bias"}
    # A copy, not a reference: later training does not change the archived parameters.
    with th.no_grad():
        policy.weight.add_(1.0)
    assert not th.equal(entry.policy_state["weight"], policy.weight)
