"""MO-MetaWorld Drawer-Close: the two-objective reward, the horizon, seeding, registration and the checkers."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Iterator

import gymnasium as gym
import metaworld
import mo_gymnasium as mo_gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from metaworld.policies import SawyerDrawerCloseV3Policy

import sb3_lemur.envs
from sb3_lemur.envs import MO_METAWORLD_DRAWER_CLOSE_ID
from wrappers import MOMetaWorld, TeacherUtilities, make_mo_metaworld

HORIZON = 500
VECTOR_REWARD_WARNING = r"ignore:.*reward returned by `step\(\)` must be a float"
# The scripted policy's gains overshoot the action box on purpose: that exercises the clipping.
pytestmark = pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high")


@pytest.fixture(scope="module")
def env() -> Iterator[MOMetaWorld]:
    """One shared env (building one costs most of a second); every test that uses it resets it with a seed first."""
    shared = make_mo_metaworld(seed=0)
    yield shared
    shared.close()


@pytest.fixture
def strict_checker_warnings() -> Iterator[None]:
    """Checker warnings become errors, except the vector reward's and those about Meta-World's own spaces."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=r".*reward returned by `step\(\)` must be a float")
        warnings.filterwarnings("ignore", message=r".*is different from the unwrapped version")
        # Meta-World bounds the object coordinates of its observations at +-inf.
        warnings.filterwarnings("ignore", message=r".*Box observation space (minimum|maximum) value is -?infinity")
        yield


def control_cost(action: np.ndarray, weight: float = 0.1) -> float:
    applied = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return -weight * float(np.sum(applied**2))


# --- building and registration ---------------------------------------------------------------------------------------


@pytest.mark.filterwarnings(VECTOR_REWARD_WARNING)
def test_registered_for_gymnasium_and_mo_gymnasium_make_with_a_500_step_horizon() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(sb3_lemur.envs)  # a re-import must neither raise nor warn about re-registration
    for make in (gym.make, mo_gym.make):
        made = make(MO_METAWORLD_DRAWER_CLOSE_ID)
        assert made.spec is not None and made.spec.max_episode_steps == HORIZON
        assert made.unwrapped.max_path_length == HORIZON  # Meta-World's own truncation agrees with the TimeLimit
        assert made.get_wrapper_attr("reward_space").shape == (2,)
        assert made.observation_space.shape == (39,) and made.observation_space.dtype == np.float32
        obs, _ = made.reset(seed=0)
        assert obs.dtype == np.float32 and made.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = made.step(made.action_space.sample())
        assert reward.dtype == np.float32 and reward.shape == (2,)
        assert made.observation_space.contains(obs) and "success" in info
        made.close()


def test_declared_spaces(env: MOMetaWorld) -> None:
    assert env.reward_dim == 2
    np.testing.assert_array_equal(env.reward_space.low, np.array([0.0, -0.4], dtype=np.float32))
    np.testing.assert_array_equal(env.reward_space.high, np.array([10.0, 0.0], dtype=np.float32))
    assert env.observation_space.dtype == np.float32
    # The goal is observed (MT1 tasks are fully observable): its bounds are the goal space's, not Meta-World's zeros.
    np.testing.assert_array_equal(env.observation_space.high[36:], np.array([0.5, 1.0, 0.5], dtype=np.float32))


def test_passes_check_env(strict_checker_warnings: None, env: MOMetaWorld) -> None:
    check_env(env, skip_render_check=True)  # rendering needs an OpenGL context: not asked for here


# --- the reward ------------------------------------------------------------------------------------------------------


def test_reward_is_metaworlds_task_reward_and_the_control_cost_of_the_clipped_action() -> None:
    # The constructor's seed draws the 50 task variations: the same seed gives both envs the same ones.
    env = make_mo_metaworld(seed=3)
    raw = gym.make("Meta-World/MT1", env_name="drawer-close-v3", seed=3, disable_env_checker=True)
    obs, _ = env.reset(seed=3)
    raw_obs, _ = raw.reset()  # Meta-World's reset ignores its seed: the constructor's seeding drew the same task
    np.testing.assert_array_equal(obs, raw_obs.astype(np.float32))
    policy = SawyerDrawerCloseV3Policy()
    rng = np.random.default_rng(0)
    successes, clipped = 0, 0
    for t in range(150):
        # The scripted policy closes the drawer; random actions of +-1.5 afterwards keep clipping both parts.
        action = policy.get_action(obs) if t < 100 else rng.uniform(-1.5, 1.5, size=4).astype(np.float32)
        applied = np.clip(action, -1.0, 1.0).astype(np.float32)
        clipped += int(np.any(applied != action))
        obs, reward, terminated, truncated, info = env.step(action)
        raw_obs, raw_reward, raw_terminated, raw_truncated, raw_info = raw.step(applied)
        assert reward.dtype == np.float32 and reward.shape == (2,) and env.reward_space.contains(reward)
        assert reward[0] == np.float32(raw_reward)
        assert reward[1] == pytest.approx(control_cost(action), rel=1e-6, abs=1e-7)
        np.testing.assert_array_equal(obs, raw_obs.astype(np.float32))
        assert (terminated, truncated) == (raw_terminated, raw_truncated) == (False, False)
        assert info["success"] == raw_info["success"]
        successes += int(info["success"] == 1.0)
        if info["success"] == 1.0:
            assert reward[0] == 10.0
    assert successes > 0 and clipped > 0
    env.close()
    raw.close()


def test_control_cost_weight_is_a_constructor_argument() -> None:
    heavy = make_mo_metaworld(control_cost_weight=0.5, max_episode_steps=5, seed=0)
    heavy.reset(seed=0)
    action = np.array([2.0, -0.5, 0.25, -3.0], dtype=np.float32)
    _, reward, _, _, _ = heavy.step(action)
    assert reward[1] == pytest.approx(control_cost(action, weight=0.5), rel=1e-6)
    np.testing.assert_array_equal(heavy.reward_space.low, np.array([0.0, -2.0], dtype=np.float32))
    heavy.close()


# --- horizon and seeding ---------------------------------------------------------------------------------------------


def test_episodes_truncate_at_exactly_500_steps_and_a_step_past_the_end_is_refused() -> None:
    made = mo_gym.make(MO_METAWORLD_DRAWER_CLOSE_ID, seed=0)
    made.reset(seed=0)
    for t in range(1, HORIZON + 1):
        _, _, terminated, truncated, info = made.step(made.action_space.sample())
        assert not terminated and truncated == (t == HORIZON) and "success" in info
    with pytest.raises(ValueError, match="reset"):  # Meta-World's own guard: a truncated episode must be reset
        made.step(made.action_space.sample())
    made.reset()
    _, _, _, truncated, _ = made.step(made.action_space.sample())
    assert not truncated
    made.close()


def test_a_longer_horizon_moves_metaworlds_own_limit_too() -> None:
    horizon = 600
    env = make_mo_metaworld(max_episode_steps=horizon, seed=0)
    env.reset(seed=0)
    zero = np.zeros(4, dtype=np.float32)
    for t in range(1, horizon + 1):  # 600 > Meta-World's default 500: it must neither truncate early nor raise
        _, _, terminated, truncated, _ = env.step(zero)
        assert not terminated and truncated == (t == horizon)
    env.close()


def test_seeded_resets_reproduce_the_task_and_tasks_vary(env: MOMetaWorld) -> None:
    first, _ = env.reset(seed=11)
    again, _ = env.reset(seed=11)
    np.testing.assert_array_equal(first, again)
    goals = {tuple(env.reset(seed=seed)[0][36:].tolist()) for seed in range(6)}
    assert len(goals) > 1  # the drawer (and so the goal) moves between tasks
    unseeded = {tuple(env.reset()[0][36:].tolist()) for _ in range(6)}
    assert len(unseeded) > 1


# --- composition and errors ------------------------------------------------------------------------------------------


def test_teacher_utilities_wraps_it(strict_checker_warnings: None, env: MOMetaWorld) -> None:
    weights = np.array([[0.6, 0.4], [0.4, 0.6]], dtype=np.float32)
    teachers = TeacherUtilities(env, weights)
    np.testing.assert_allclose(teachers.reward_space.low, [-0.16, -0.24], rtol=1e-6)
    np.testing.assert_allclose(teachers.reward_space.high, [6.0, 4.0], rtol=1e-6)
    teachers.reset(seed=0)
    for _ in range(5):
        _, utilities, _, _, info = teachers.step(teachers.action_space.sample())
        assert utilities.shape == (2,) and utilities.dtype == np.float32
        np.testing.assert_allclose(utilities, weights @ info["vector_reward"], rtol=1e-6)
        assert teachers.reward_space.contains(utilities) and "success" in info
    check_env(teachers, skip_render_check=True)


def test_rejects_what_it_cannot_use(env: MOMetaWorld) -> None:
    with pytest.raises(ValueError, match="not a Meta-World v3 task"):
        make_mo_metaworld(task="drawer-shut-v3")
    with pytest.raises(ValueError, match="positive integer"):
        make_mo_metaworld(max_episode_steps=0)
    with pytest.raises(ValueError, match="control_cost_weight"):
        MOMetaWorld(env.env, control_cost_weight=-0.1)
    with pytest.raises(ValueError, match="not a Meta-World env"):
        MOMetaWorld(gym.make("Pendulum-v1"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="expected \\(4,\\)"):
        env.step(np.zeros(3, dtype=np.float32))
    assert metaworld.ALL_V3_ENVIRONMENTS["drawer-close-v3"] is type(env.unwrapped)
