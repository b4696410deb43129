"""Tests of the shipped TwoGoalPointEnv and of the TeacherUtilities and LearnedVectorReward wrappers."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Iterator

import gymnasium as gym
import mo_gymnasium as mo_gym
import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env
from mo_gymnasium.wrappers import LinearReward

import sb3_lemur.envs
from sb3_lemur.envs import TWO_GOAL_POINT_ID, TwoGoalPointEnv
from sb3_lemur.reward_models.base import TransitionReward
from wrappers import NATIVE_REWARD_KEY, LearnedVectorReward, TeacherUtilities

W = np.array([[1.0, 0.0], [0.25, 0.75], [0.5, 0.5]], dtype=np.float32)


class ObsMinusAction(TransitionReward):
    """m = 2: [sum of the observation, minus the sum of the action]; records what it was given."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[th.Tensor, th.Tensor, th.Tensor]] = []

    @property
    def reward_dim(self) -> int:
        return 2

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        self.calls.append((observations, actions, next_observations))
        return th.stack([observations.sum(dim=1), -actions.sum(dim=1)], dim=1)


class WeightEcho(TransitionReward):
    """m = 3, conditioned on the member's weight: returns the weight itself."""

    depends_on_weight = True
    cacheable = False

    @property
    def reward_dim(self) -> int:
        return 3

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        assert member_weights is not None
        return member_weights.expand(observations.shape[0], -1)


@pytest.fixture
def strict_checker_warnings() -> Iterator[None]:
    """Turn checker warnings into errors, except the one about vector rewards (MO-Gymnasium's convention)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=r".*reward returned by `step\(\)` must be a float")
        warnings.filterwarnings("ignore", message=r".*is different from the unwrapped version")
        yield


def rollout(env: gym.Env, seed: int, actions: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], list[dict]]:
    obs, _ = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], []
    for action in actions:
        obs, reward, _, _, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
    return observations, rewards, infos


def random_actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 2)).astype(np.float32)


# --- the env ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_env_passes_check_env(strict_checker_warnings: None, render_mode: str | None) -> None:
    env = gym.make(TWO_GOAL_POINT_ID, render_mode=render_mode).unwrapped  # with its spec, to check every render mode
    assert isinstance(env, TwoGoalPointEnv)
    check_env(env, skip_render_check=False)
    if render_mode == "rgb_array":
        env.reset(seed=0)
        image = env.render()
        assert image.shape == (64, 64, 3) and image.dtype == np.uint8


def test_env_steps_deterministic_under_seed_and_truncates_at_horizon() -> None:
    actions = random_actions(TwoGoalPointEnv.horizon)
    obs_a, rew_a, _ = rollout(TwoGoalPointEnv(), 7, actions)
    obs_b, rew_b, _ = rollout(TwoGoalPointEnv(), 7, actions)
    np.testing.assert_array_equal(np.array(obs_a), np.array(obs_b))
    np.testing.assert_array_equal(np.array(rew_a), np.array(rew_b))
    assert not np.array_equal(obs_a[0], TwoGoalPointEnv().reset(seed=8)[0])
    assert np.all(np.abs(obs_a[0] - np.array([0.0, -0.6])) <= 0.05 + 1e-6)

    env = TwoGoalPointEnv()
    env.reset(seed=0)
    space = env.reward_space
    for t in range(1, env.horizon + 1):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert reward.dtype == np.float32 and reward.shape == (2,) and space.contains(reward)
        assert not terminated and truncated == (t == env.horizon)
        assert env.observation_space.contains(obs)


def test_env_registered_for_gymnasium_and_mo_gymnasium_make() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(sb3_lemur.envs)  # a re-import must neither raise nor warn about re-registration
    for make in (gym.make, mo_gym.make):
        env = make(TWO_GOAL_POINT_ID)
        assert isinstance(env.unwrapped, TwoGoalPointEnv)
        assert env.get_wrapper_attr("reward_space").shape == (2,)
        assert env.spec is not None and env.spec.max_episode_steps == 100
        env.close()


def test_known_front_is_monotone_and_convex_supported() -> None:
    front = TwoGoalPointEnv.pareto_front(n_points=21)
    assert front.shape == (21, 2)
    # Row i is the optimum for weight (l, 1 - l): more weight on A means more A-return and less B-return.
    assert np.all(np.diff(front[:, 0]) > 0) and np.all(np.diff(front[:, 1]) < 0)
    np.testing.assert_allclose(front[0], front[-1][::-1])  # the goals are mirror images
    lam = np.linspace(0.0, 1.0, 21)
    weights = np.stack([lam, 1.0 - lam], axis=1)
    utilities = weights @ front.T  # [i, k]: weight i's utility of front point k
    assert np.all(utilities.diagonal()[:, None] >= utilities - 1e-9)  # each point is optimal for its own weight
    discounted = TwoGoalPointEnv.pareto_front(n_points=3, gamma=0.9)
    assert np.all(discounted > front[[0, 10, 20]])  # discounting shrinks the (negative) returns


@pytest.mark.parametrize("lam", [0.0, 0.3, 0.5, 1.0])
def test_scripted_optimum_beats_random_policy(lam: float) -> None:
    weight = np.array([lam, 1.0 - lam])
    env = TwoGoalPointEnv()
    obs, _ = env.reset(seed=1)
    scripted_return, truncated = 0.0, False
    while not truncated:
        obs, reward, _, truncated, _ = env.step(TwoGoalPointEnv.optimal_action(obs, weight))
        scripted_return += float(weight @ reward)
    random_returns = [float(weight @ np.sum(rollout(env, s, random_actions(100, s))[1], axis=0)) for s in range(5)]
    assert scripted_return > max(random_returns)
    front_point = TwoGoalPointEnv.pareto_front(n_points=11)[int(round(lam * 10))]
    assert scripted_return == pytest.approx(float(weight @ front_point), abs=1.0)  # only the start noise differs


# --- TeacherUtilities ------------------------------------------------------------------------------------------------


def test_teacher_utilities_are_w_times_native(strict_checker_warnings: None) -> None:
    actions = random_actions(20)
    _, native_rewards, _ = rollout(TwoGoalPointEnv(), 3, actions)
    env = TeacherUtilities(TwoGoalPointEnv(), W)
    assert env.reward_space.shape == (3,) and env.teacher_names == ["teacher_0", "teacher_1", "teacher_2"]
    np.testing.assert_allclose(env.reward_space.low, [-8.0] * 3)
    _, utilities, infos = rollout(env, 3, actions)
    for native, utility, info in zip(native_rewards, utilities, infos):
        np.testing.assert_array_equal(info["vector_reward"], native)
        np.testing.assert_array_equal(info[NATIVE_REWARD_KEY], native)
        np.testing.assert_allclose(utility, W @ native, rtol=1e-6)
        assert utility.dtype == np.float32
    check_env(TeacherUtilities(TwoGoalPointEnv(), W), skip_render_check=True)


def test_teacher_utilities_from_dict_keeps_names_and_order() -> None:
    env = TeacherUtilities(mo_gym.make(TWO_GOAL_POINT_ID), {"b_lover": [0.0, 1.0], "a_lover": [1.0, 0.0]})
    assert env.teacher_names == ["b_lover", "a_lover"]
    env.reset(seed=0)
    _, utility, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    np.testing.assert_array_equal(utility, info["vector_reward"][::-1])


# --- LearnedVectorReward ---------------------------------------------------------------------------------------------


def test_learned_vector_reward_returns_the_model_vector(strict_checker_warnings: None) -> None:
    actions = random_actions(20)
    _, native_rewards, _ = rollout(TwoGoalPointEnv(), 5, actions)
    env = LearnedVectorReward(TwoGoalPointEnv(), ObsMinusAction())
    assert env.reward_space.shape == (2,)
    observations, rewards, infos = rollout(env, 5, actions)
    for obs, action, reward, native, info in zip(observations, actions, rewards, native_rewards, infos):
        assert reward.dtype == np.float32 and reward.shape == (2,)
        np.testing.assert_allclose(reward, [obs.sum(), -action.sum()], rtol=1e-6)
        np.testing.assert_array_equal(info["vector_reward"], native)
    check_env(LearnedVectorReward(TwoGoalPointEnv(), ObsMinusAction()), skip_render_check=True)


@pytest.mark.filterwarnings("ignore:.*precision lowered by casting to float32")  # deep-sea-treasure's own reward_space
def test_learned_vector_reward_passes_discrete_actions_as_float_rows() -> None:
    reward_function = ObsMinusAction()
    env = LearnedVectorReward(mo_gym.make("deep-sea-treasure-v0"), reward_function)
    obs, _ = env.reset(seed=0)
    next_obs, reward, _, _, info = env.step(1)
    observations, actions, next_observations = reward_function.calls[-1]
    assert actions.shape == (1, 1) and actions.dtype == th.float32 and actions.item() == 1.0
    assert observations.shape == next_observations.shape == (1, 2) and observations.dtype == th.float32
    np.testing.assert_allclose(reward, [obs.sum(), -1.0])
    assert info["vector_reward"].shape == (2,)


def test_learned_vector_reward_passes_the_member_weight() -> None:
    with pytest.raises(ValueError, match="depends on the member's weight: pass member_weight"):
        LearnedVectorReward(TwoGoalPointEnv(), WeightEcho())
    with pytest.raises(ValueError, match="has length 2, expected 3"):
        LearnedVectorReward(TwoGoalPointEnv(), WeightEcho(), member_weight=[0.5, 0.5])
    env = LearnedVectorReward(TwoGoalPointEnv(), WeightEcho(), member_weight=[0.2, 0.3, 0.5])
    env.reset(seed=0)
    np.testing.assert_allclose(env.step(np.zeros(2))[1], [0.2, 0.3, 0.5])
    env.set_member_weight([1.0, 0.0, 0.0])
    np.testing.assert_allclose(env.step(np.zeros(2))[1], [1.0, 0.0, 0.0])


# --- errors ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "wrap", [lambda env: TeacherUtilities(env, W), lambda env: LearnedVectorReward(env, ObsMinusAction())]
)
def test_wrappers_refuse_envs_they_cannot_wrap(wrap) -> None:
    with pytest.raises(ValueError, match=r"is not a multi-objective env: it has no reward_space.*use mo_gymnasium\.make"):
        wrap(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="already scalarised by mo_gymnasium LinearReward"):
        wrap(LinearReward(TwoGoalPointEnv(), weight=np.array([0.5, 0.5])))
    with pytest.raises(ValueError, match="already wrapped in TeacherUtilities"):
        wrap(TeacherUtilities(TwoGoalPointEnv(), W))


def test_teacher_weights_of_the_wrong_length_or_off_the_simplex() -> None:
    with pytest.raises(ValueError, match=r"teacher 'teacher_1' has 3 weights, expected d=2: the env has 2 objectives"):
        TeacherUtilities(TwoGoalPointEnv(), [[1.0, 0.0], [0.2, 0.3, 0.5]])
    with pytest.raises(ValueError, match=r"teacher 'x' has 1 weights, expected d=2"):
        TeacherUtilities(TwoGoalPointEnv(), {"x": [1.0]})
    with pytest.raises(ValueError, match="must lie on the simplex"):
        TeacherUtilities(TwoGoalPointEnv(), [[0.6, 0.6]])
    with pytest.raises(ValueError, match=r"is not a matrix: give an \(m, d=2\) matrix"):
        TeacherUtilities(TwoGoalPointEnv(), [0.5, 0.5])
    with pytest.raises(ValueError, match="TwoGoalPointEnv weight .* expected 2"):
        TwoGoalPointEnv.optimal_action(np.zeros(2), [1.0, 0.0, 0.0])
