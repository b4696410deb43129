"""Front-quality and reward-alignment metrics against values computed by hand."""

import json
import math

import numpy as np
import pytest

from sb3_lemur.metrics import (
    cardinality,
    discounted_return,
    evenly_spread_weights,
    expected_utility,
    hypervolume,
    kendall_tau,
    non_dominated_mask,
    pareto_front,
    per_state_correlations,
    reward_alignment,
    sparsity,
    trajectory_alignment_coefficient,
    trajectory_voc,
)

STAIRCASE = np.array([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0]])

# Discounting with gamma = 0.5 reverses the first two episodes' order under the true reward only:
#   undiscounted  predicted 10, 6, 2    true 10, 6, 2     -> same order, tau = 1
#   discounted    predicted 10, 3, 1.5  true 5, 6, 1.5    -> pair (1, 2) discordant, the two others concordant
#                                                            tau = (2 - 1) / 3 = 1/3
SWAPPED_PREDICTED = [np.array([10.0, 0.0]), np.array([0.0, 6.0]), np.array([1.0, 1.0])]
SWAPPED_TRUE = [np.array([0.0, 10.0]), np.array([6.0, 0.0]), np.array([1.0, 1.0])]
FIGURES = ("spearman", "pearson", "voc_traj", "kendall_tau", "tac")


def test_discounted_return():
    # 1 + 0.5 + 0.25
    assert discounted_return(np.array([1.0, 1.0, 1.0]), 0.5) == pytest.approx(1.75)
    # column-wise: (1 + 0.5 * 3, 2 + 0.5 * 4)
    np.testing.assert_allclose(discounted_return(np.array([[1.0, 2.0], [3.0, 4.0]]), 0.5), [2.5, 4.0])
    with pytest.raises(ValueError, match="gamma"):
        discounted_return(np.ones(3), 1.5)


def test_pareto_front_drops_dominated_and_duplicates():
    points = np.array([[1.0, 3.0], [2.0, 2.0], [2.0, 2.0], [1.0, 1.0], [3.0, 1.0], [0.5, 2.5]])
    # (1, 1) is dominated by (2, 2) and (0.5, 2.5) by (1, 3); the duplicate (2, 2) is kept by the mask, once in the front
    np.testing.assert_array_equal(non_dominated_mask(points), [True, True, True, False, True, False])
    np.testing.assert_array_equal(pareto_front(points), STAIRCASE)
    assert cardinality(points) == 3


def test_hypervolume_2d_staircase():
    # boxes from (0, 0): width 1 each, heights 3, 2, 1 -> 3 + 2 + 1 = 6
    assert hypervolume(STAIRCASE, np.zeros(2)) == pytest.approx(6.0)
    # from (1, 1) only (2, 2) encloses area: 1 x 1; (1, 3) and (3, 1) have zero width or height
    assert hypervolume(STAIRCASE, np.ones(2)) == pytest.approx(1.0)


def test_hypervolume_3d():
    # three boxes of volume 2 that pairwise (and all together) share the unit cube:
    # inclusion-exclusion 2 + 2 + 2 - 1 - 1 - 1 + 1 = 4
    points = np.array([[2.0, 1.0, 1.0], [1.0, 2.0, 1.0], [1.0, 1.0, 2.0]])
    assert hypervolume(points, np.zeros(3)) == pytest.approx(4.0)


def test_hypervolume_ignores_dominated_and_outside_points():
    # (1, 1) and (0.5, 2.5) lie inside the staircase; (-1, 10) does not dominate the reference point
    points = np.vstack([STAIRCASE, [[1.0, 1.0], [0.5, 2.5], [-1.0, 10.0]]])
    assert hypervolume(points, np.zeros(2)) == pytest.approx(6.0)
    assert hypervolume(np.array([[-1.0, 10.0]]), np.zeros(2)) == 0.0


def test_hypervolume_rejects_wrong_ref_dimension():
    with pytest.raises(ValueError, match="length 3 but the points have 2 objectives"):
        hypervolume(STAIRCASE, np.zeros(3))


def test_sparsity_by_hand():
    points = np.array([[0.0, 4.0], [1.0, 2.0], [3.0, 1.0], [0.5, 1.0]])
    # (0.5, 1) is dominated by (1, 2) and dropped; objective 0 sorted 0, 1, 3 -> gaps 1, 2 -> 1 + 4 = 5;
    # objective 1 sorted 1, 2, 4 -> gaps 1, 2 -> 5; (5 + 5) / (3 - 1) = 5
    assert sparsity(points) == pytest.approx(5.0)


def test_sparsity_undefined_for_one_point_front():
    assert math.isnan(sparsity(np.array([[1.0, 1.0], [1.0, 1.0], [0.0, 0.0]])))


def test_evenly_spread_weights_two_objectives():
    np.testing.assert_allclose(evenly_spread_weights(2, 3), [[0.0, 1.0], [0.5, 0.5], [1.0, 0.0]])
    with pytest.raises(ValueError, match="n_weights"):
        evenly_spread_weights(3, 2)


@pytest.mark.slow  # pymoo's s-energy optimisation takes 0.3 to 2.5 s
def test_evenly_spread_weights_energy():
    weights = evenly_spread_weights(3, 6, seed=0)
    assert weights.shape == (6, 3)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    assert np.all(weights >= 0.0)
    # the three corners of the simplex are among them
    for corner in np.eye(3):
        assert np.any(np.all(np.isclose(weights, corner, atol=1e-6), axis=1))


def test_expected_utility_by_hand():
    # w = (1, 0): best of 1, 3, 2 is 3; w = (0.5, 0.5): all three give 2 -> (3 + 2) / 2 = 2.5
    weights = np.array([[1.0, 0.0], [0.5, 0.5]])
    assert expected_utility(STAIRCASE, weights) == pytest.approx(2.5)
    # default weights (0, 1), (0.5, 0.5), (1, 0): 3, 2, 3 -> 8 / 3
    assert expected_utility(STAIRCASE, n_weights=3) == pytest.approx(8.0 / 3.0)
    with pytest.raises(ValueError, match="objectives"):
        expected_utility(STAIRCASE, np.ones((2, 3)) / 3)


def test_kendall_tau_one_discordant_pair():
    # pairs (1, 2) and (1, 3) concordant, (2, 3) discordant: (2 - 1) / 3
    assert kendall_tau(np.array([1.0, 2.0, 3.0]), np.array([1.0, 3.0, 2.0])) == pytest.approx(1.0 / 3.0)
    assert math.isnan(kendall_tau(np.array([1.0]), np.array([2.0])))
    with pytest.raises(ValueError, match="3 values but true has 2"):
        kendall_tau(np.ones(3), np.ones(2))


def test_spearman_is_one_for_monotone_transform():
    predicted = np.array([0.1, 0.5, 2.0, 3.0])
    correlations = per_state_correlations(predicted, np.exp(predicted))
    assert correlations["spearman"] == pytest.approx(1.0)
    # the transform is not linear, so the Pearson correlation falls short of one
    assert correlations["pearson"] < 0.99


def test_tac_differs_from_kendall_when_discounting_reorders():
    undiscounted = kendall_tau(np.array([x.sum() for x in SWAPPED_PREDICTED]), np.array([y.sum() for y in SWAPPED_TRUE]))
    assert undiscounted == pytest.approx(1.0)
    assert trajectory_alignment_coefficient(SWAPPED_PREDICTED, SWAPPED_TRUE, gamma=0.5) == pytest.approx(1.0 / 3.0)


def test_trajectory_voc_by_hand():
    predicted = [np.array([1.0, 2.0, 3.0])] * 4
    true = [np.array([2.0, 4.0, 6.0]), np.array([3.0, 2.0, 1.0]), np.array([0.0, 0.0, 3.0]), np.array([5.0, 5.0, 5.0])]
    # r = 1, r = -1; third: deviations (-1, 0, 1) and (-1, -1, 2) -> 3 / sqrt(2 * 6) = sqrt(3) / 2;
    # the constant fourth is skipped -> (1 - 1 + sqrt(3) / 2) / 3 = sqrt(3) / 6
    assert trajectory_voc(predicted, true) == pytest.approx(math.sqrt(3.0) / 6.0)
    assert math.isnan(trajectory_voc(predicted[:1], true[3:]))
    with pytest.raises(ValueError, match="1 predicted episodes but 2"):
        trajectory_voc(predicted[:1], true[:2])


def test_reward_alignment_averages_over_teachers():
    result = reward_alignment({"a": SWAPPED_TRUE, "b": SWAPPED_PREDICTED}, {"a": SWAPPED_TRUE, "b": SWAPPED_TRUE}, gamma=0.5)
    assert result["per_teacher"]["a"] == pytest.approx(dict.fromkeys(FIGURES, 1.0))
    b = result["per_teacher"]["b"]
    # flattened b: predicted (10, 0, 0, 6, 1, 1), true (0, 10, 6, 0, 1, 1), both of mean 3
    # Pearson: deviations (7, -3, -3, 3, -2, -2) and (-3, 7, 3, -3, -2, -2): -52 / sqrt(84 * 84) = -13/21
    # Spearman: ranks (6, 1.5, 1.5, 5, 3.5, 3.5) and (1.5, 6, 5, 1.5, 3.5, 3.5): -16 / 16.5 = -32/33
    # trajectory VOC: -1, -1 and the constant third skipped -> -1; Kendall 1 and TAC 1/3 as in SWAPPED_*
    expected_b = {"spearman": -32 / 33, "pearson": -13 / 21, "voc_traj": -1.0, "kendall_tau": 1.0, "tac": 1 / 3}
    assert b == pytest.approx(expected_b)
    for key, value in expected_b.items():
        assert result[key] == pytest.approx((1.0 + value) / 2)
    json.dumps(result)


def test_reward_alignment_skips_undefined_teachers_in_the_mean():
    constant = [np.array([1.0, 1.0]), np.array([1.0, 1.0])]
    result = reward_alignment({"a": SWAPPED_TRUE[:2], "c": constant}, {"a": SWAPPED_TRUE[:2], "c": constant})
    assert math.isnan(result["per_teacher"]["c"]["pearson"])
    assert result["pearson"] == pytest.approx(1.0)


def test_reward_alignment_ranks_policies_with_policy_ids():
    # policies p, q, r with two one-step episodes each (interleaved):
    #   true returns p (1, 5) q (2, 2) r (0, 2) -> means 3, 2, 1; predicted p (3, 3) q (1, 3) r (1, 1) -> means 3, 2, 1
    ids = ["p", "q", "r", "p", "q", "r"]
    true = [np.array([v]) for v in (1.0, 2.0, 0.0, 5.0, 2.0, 2.0)]
    predicted = [np.array([v]) for v in (3.0, 1.0, 1.0, 3.0, 3.0, 1.0)]
    by_policy = reward_alignment({"a": predicted}, {"a": true}, policy_ids=ids)
    assert by_policy["kendall_tau"] == pytest.approx(1.0)
    # TAC still ranks the six episodes, whose orders disagree
    assert by_policy["tac"] < 0.9
    by_episode = reward_alignment({"a": predicted}, {"a": true})
    assert by_episode["kendall_tau"] == pytest.approx(by_episode["tac"])
    with pytest.raises(ValueError, match="5 policy ids for 6 episodes"):
        reward_alignment({"a": predicted}, {"a": true}, policy_ids=ids[:5])


def test_reward_alignment_rejects_mismatched_inputs():
    with pytest.raises(ValueError, match=r"only predicted has \['b'\], only true has \['c'\]"):
        reward_alignment({"a": SWAPPED_TRUE, "b": SWAPPED_TRUE}, {"a": SWAPPED_TRUE, "c": SWAPPED_TRUE})
    with pytest.raises(ValueError, match=r"teacher 'a'\[1\]: predicted has 3 values but true has 2"):
        reward_alignment({"a": [np.ones(2), np.ones(3)]}, {"a": [np.ones(2), np.ones(2)]})
