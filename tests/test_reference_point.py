"""The reference-point rule: random-policy teacher returns minus two standard deviations, rounded down to tens."""

import numpy as np

from sb3_lemur.metrics.reference import main, random_policy_returns, reference_point


def test_rule_is_mean_minus_two_std_rounded_down_to_tens() -> None:
    returns = np.array([[10.0, -100.0], [30.0, -120.0]])  # mean 20 / -110, std 10 / 10
    assert reference_point(returns) == [0.0, -130.0]
    assert reference_point(np.array([[5.0], [5.0]])) == [0.0]  # no spread: the mean, rounded down
    assert reference_point(np.array([[-1.0], [-1.0]])) == [-10.0]


def test_random_returns_are_seeded_and_below_the_cli_point() -> None:
    weights = np.array([[0.8, 0.2], [0.2, 0.8]])  # the zoo's teachers for this env
    first = random_policy_returns("mo-two-goal-point-v0", weights, episodes=3, seed=1)
    assert first.shape == (3, 2)
    np.testing.assert_allclose(first, random_policy_returns("mo-two-goal-point-v0", weights, episodes=3, seed=1))
    out = main(["--env", "mo-two-goal-point-v0", "--episodes", "3", "--seed", "1"])
    assert out["ref_point"] == reference_point(first)
    np.testing.assert_allclose(out["random_mean"], first.mean(axis=0).round(2))
