"""RelabelingReplayBuffer: rewards relabelled at sample time, ground truth kept from learners, shared views, SB3 use."""

from __future__ import annotations

import pickle
import tracemalloc

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecEnvWrapper

from sb3_lemur.buffers import MemberBufferView, RelabelingReplayBuffer
from sb3_lemur.env_util import make_vec_env
from sb3_lemur.envs import TWO_GOAL_POINT_ID
from sb3_lemur.envs.two_goal_point import GOAL_A, GOAL_B
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel
from sb3_lemur.reward_models.vector_reward import VectorRewardModel

WEIGHT = np.array([0.3, 0.7], dtype=np.float32)
DISTINCT_SCALAR = 12345.0


def sample_with_seed(buffer, batch_size: int, seed: int):
    """``buffer.sample`` after seeding numpy's global generator (which SB3 buffers draw indices from)."""
    np.random.seed(seed)  # noqa: NPY002  (the buffer draws from the global generator, as SB3's do)
    return buffer.sample(batch_size)


def expected_rewards(reward, samples, weight) -> np.ndarray:
    """What a CountingReward scalarised with ``weight`` gives on the sampled transitions."""
    vector = reward.expected(samples.observations.numpy(), samples.actions.numpy())
    return vector @ np.asarray(weight, dtype=np.float32)


def sac(env, reward_function, weight=WEIGHT, **kwargs) -> SAC:
    """A tiny deterministic SAC over a relabelling buffer."""
    return SAC(
        "MlpPolicy",
        env,
        learning_starts=50,
        batch_size=32,
        buffer_size=1000,
        policy_kwargs=dict(net_arch=[16, 16]),
        seed=0,
        device="cpu",
        replay_buffer_class=RelabelingReplayBuffer,
        replay_buffer_kwargs=dict(reward_function=reward_function, weight=list(weight)),
        **kwargs,
    )


def parameters(model: SAC) -> dict[str, th.Tensor]:
    state = {f"policy.{k}": v.detach().clone() for k, v in model.policy.state_dict().items()}
    state["log_ent_coef"] = model.log_ent_coef.detach().clone()
    return state


class ScalarRewardPoison(VecEnvWrapper):
    """Replaces the env's scalar reward (which SB3 hands to ``add``) by a huge constant."""

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, np.full_like(rewards, 1e6), dones, infos


# ---------------------------------------------------------------------------------------------------- relabelling
def test_samples_reflect_the_model_after_every_version_bump(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(200, reward_function=reward, weight=WEIGHT)
    fill(buffer, [30, 40, 50])
    samples = sample_with_seed(buffer, 64, 0)
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected_rewards(reward, samples, WEIGHT), rtol=1e-6)
    for scale in (3.0, -2.0):
        reward.scale = scale
        reward.bump_version()
        samples = sample_with_seed(buffer, 64, 0)  # the same rows: every one of them was cached at an older version
        np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected_rewards(reward, samples, WEIGHT), rtol=1e-6)


def test_unbumped_version_serves_the_cache(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(200, reward_function=reward, weight=WEIGHT)
    fill(buffer, [60, 60])
    first = sample_with_seed(buffer, 64, 1)
    rows = reward.rows
    reward.scale = 10.0  # changed, but the version says nothing changed
    second = sample_with_seed(buffer, 64, 1)
    assert reward.rows == rows
    th.testing.assert_close(second.rewards, first.rewards)


def test_only_stale_rows_are_recomputed(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(100, reward_function=reward, weight=WEIGHT)
    fill(buffer, [20, 20])
    zeros = np.zeros(10, dtype=np.int64)
    buffer.vector_rewards(np.arange(10), zeros)
    assert reward.rows == 10
    buffer.vector_rewards(np.arange(5, 15), zeros)  # rows 5..9 are cached
    assert reward.rows == 15
    reward.scale = 4.0
    reward.bump_version()
    values = buffer.vector_rewards(np.arange(3, 8), zeros[:5])
    assert reward.rows == 20
    np.testing.assert_allclose(values.numpy(), reward.expected(buffer.observations[3:8, 0], buffer.actions[3:8, 0]))
    values = buffer.vector_rewards(np.arange(0, 10), zeros)  # 3..7 fresh, the other 5 stale
    assert reward.rows == 25
    np.testing.assert_allclose(values.numpy(), reward.expected(buffer.observations[:10, 0], buffer.actions[:10, 0]))


def test_relabel_all_fills_the_cache(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(50, reward_function=reward, weight=WEIGHT)
    fill(buffer, [25, 25, 20])  # 70 steps in 50 rows: wrapped
    assert buffer.full
    buffer.relabel_all(chunk_size=7)
    assert reward.rows == 50 and reward.calls == 8  # ceil(50 / 7) batches
    assert np.all(buffer.cache_versions == reward.version)
    buffer.sample(256)
    assert reward.rows == 50
    reward.bump_version()
    buffer.relabel_all()
    assert reward.rows == 100 and reward.calls == 9
    buffer.relabel_all()  # nothing stale
    assert reward.rows == 100


def test_replacing_the_reward_function_drops_its_cache(make_buffer, fill, counting_reward):
    old = counting_reward(1.0)
    buffer = make_buffer(50, reward_function=old, weight=WEIGHT)
    fill(buffer, [20])
    buffer.relabel_all()
    new = counting_reward(-3.0)  # same version number, other values
    buffer.set_reward_function(new)
    samples = buffer.sample(32)
    assert new.rows == 32
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected_rewards(new, samples, WEIGHT), rtol=1e-6)
    buffer.relabel_all()  # the rows the sample missed
    computed = new.rows
    buffer.set_reward_function(new)  # the same object again: its cache stays
    buffer.sample(32)
    assert new.rows == computed


def test_reward_function_must_be_a_transition_reward(make_buffer):
    with pytest.raises(TypeError, match="TransitionReward"):
        make_buffer(10, reward_function=lambda *args: None)


def test_sampling_without_a_reward_function_says_how_to_attach_one(make_buffer, fill):
    buffer = make_buffer(10, weight=WEIGHT)
    fill(buffer, [5])
    with pytest.raises(RuntimeError, match="set_reward_function"):
        buffer.sample(4)


def test_optimize_memory_usage_is_refused(make_buffer):
    with pytest.raises(ValueError, match="optimize_memory_usage=False"):
        make_buffer(10, optimize_memory_usage=True)


# ---------------------------------------------------------------------------------------------------- ground truth
def test_native_rewards_never_reach_a_learned_reward(make_buffer, fill, counting_reward, oracle_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(200, reward_function=reward, weight=WEIGHT)
    fill(buffer, [30, 50, 40])
    clean = sample_with_seed(buffer, 128, 2)
    buffer.native_rewards[:] = np.nan
    reward.bump_version()  # force recomputation: the cache must not be what hides the poison
    poisoned = sample_with_seed(buffer, 128, 2)
    assert th.isfinite(poisoned.rewards).all()
    th.testing.assert_close(poisoned.rewards, clean.rewards)
    # The Oracle reads the same storage through the one path that is allowed to: now the poison shows.
    buffer.native_rewards[:] = 1e9
    buffer.set_reward_function(oracle_reward(np.eye(2)))
    oracle = sample_with_seed(buffer, 128, 2)
    np.testing.assert_allclose(oracle.rewards.numpy(), 1e9, rtol=1e-6)


def test_oracle_reads_the_native_rewards(make_buffer, fill, oracle_reward):
    anchors = np.array([[1.0, 0.0], [0.25, 0.75]], dtype=np.float32)
    buffer = make_buffer(100, reward_function=oracle_reward(anchors), weight=WEIGHT)
    fill(buffer, [10, 15])
    samples = sample_with_seed(buffer, 64, 3)
    native = samples.observations.numpy()  # the filler writes native reward == observation
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], native @ anchors.T @ WEIGHT, rtol=1e-5)


def test_the_env_scalar_reward_is_never_stored_nor_sampled(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(100, reward_function=reward, weight=WEIGHT)
    fill(buffer, [20, 30], scalar_reward=DISTINCT_SCALAR)
    assert np.all(buffer.rewards == 0.0)
    samples = buffer.sample(256)
    assert not th.isclose(samples.rewards, th.tensor(DISTINCT_SCALAR)).any()
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected_rewards(reward, samples, WEIGHT), rtol=1e-6)


def test_sac_policy_does_not_depend_on_native_or_scalar_rewards(counting_reward, oracle_reward, one_torch_thread):
    def train(reward_function, poison: float | None) -> SAC:
        env = make_vec_env(TWO_GOAL_POINT_ID, n_envs=1, seed=0)
        if poison is not None:
            env = ScalarRewardPoison(env)
        model = sac(env, reward_function)
        if poison is not None:
            model.replay_buffer._native_from_infos = lambda infos: np.full((len(infos), 2), poison, dtype=np.float32)
        model.learn(120)
        return model

    clean = train(counting_reward(1.0), poison=None)
    poisoned = train(counting_reward(1.0), poison=np.nan)
    assert np.isnan(poisoned.replay_buffer.native_rewards[:120]).all()
    assert np.all(poisoned.replay_buffer.rewards == 0.0)
    assert np.isfinite(clean.replay_buffer.native_rewards[:120]).all()
    np.testing.assert_array_equal(poisoned.replay_buffer.observations, clean.replay_buffer.observations)
    clean_params, poisoned_params = parameters(clean), parameters(poisoned)
    for name, value in clean_params.items():
        assert th.equal(value, poisoned_params[name]), name
    # Control: through the Oracle, the same poison does reach the policy, so the comparison above can fail.
    # (A finite poison: NaN rewards would make SAC's policy distribution raise instead.)
    oracle = train(oracle_reward(np.eye(2)), poison=50.0)
    assert any(not th.equal(value, parameters(oracle)[name]) for name, value in clean_params.items())


# ---------------------------------------------------------------------------------------------------- views
def test_views_share_the_storage(make_buffer, fill, counting_reward):
    buffer = make_buffer(100, reward_function=counting_reward(1.0))
    fill(buffer, [10])
    first, second = buffer.view([0.2, 0.8]), buffer.view([0.9, 0.1])
    assert isinstance(first, ReplayBuffer) and isinstance(first, MemberBufferView)
    for name in ("observations", "next_observations", "actions", "dones", "native_rewards", "episode_ids", "reward_cache"):
        assert getattr(first, name) is getattr(buffer, name), name
        assert np.shares_memory(getattr(second, name), getattr(buffer, name)), name
    fill(first, [5])  # through a view
    assert buffer.pos == 15 and second.pos == 15 and second.size() == 15
    np.testing.assert_array_equal(second.observations[10:15, 0, 1], np.arange(5))


def test_views_scalarise_the_same_vector_with_their_own_weight(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(100, reward_function=reward)
    fill(buffer, [30, 30])
    weights = [np.array([0.2, 0.8], dtype=np.float32), np.array([0.9, 0.1], dtype=np.float32)]
    views = [buffer.view(w) for w in weights]
    samples = [sample_with_seed(view, 64, 4) for view in views]
    th.testing.assert_close(samples[0].observations, samples[1].observations)
    for weight, sample in zip(weights, samples):
        np.testing.assert_allclose(sample.rewards.numpy()[:, 0], expected_rewards(reward, sample, weight), rtol=1e-6)
    assert not th.allclose(samples[0].rewards, samples[1].rewards)
    # Moving a weight (PSA) invalidates nothing: the cache serves the new weight.
    rows = reward.rows
    views[0].weight = [0.5, 0.5]
    moved = sample_with_seed(views[0], 64, 4)
    assert reward.rows == rows
    np.testing.assert_allclose(moved.rewards.numpy()[:, 0], expected_rewards(reward, moved, [0.5, 0.5]), rtol=1e-6)


def test_weight_validation(make_buffer, counting_reward):
    buffer = make_buffer(10, reward_function=counting_reward(1.0))
    with pytest.raises(ValueError, match="length 3, expected 2"):
        buffer.view([0.2, 0.3, 0.5])
    with pytest.raises(ValueError, match="simplex"):
        buffer.view([0.7, 0.7])
    with pytest.raises(ValueError, match="non-negative"):
        buffer.view([-0.5, 1.5])
    with pytest.raises(ValueError, match="finite"):
        buffer.view([np.nan, 1.0])
    with pytest.raises(ValueError, match="length 1, expected 2"):
        make_buffer(10, reward_function=counting_reward(1.0), weight=[1.0])
    view = buffer.view([0.5, 0.5])
    with pytest.raises(ValueError, match="simplex"):
        view.weight = [0.5, 0.6]
    np.testing.assert_array_equal(view.weight, [0.5, 0.5])


def test_multi_component_reward_needs_a_weight(make_buffer, fill, counting_reward):
    buffer = make_buffer(10, reward_function=counting_reward(1.0))
    fill(buffer, [5])
    with pytest.raises(ValueError, match="weight"):
        buffer.sample(4)


def test_views_allocate_no_storage(make_buffer, counting_reward):
    buffer = make_buffer(100_000, reward_function=counting_reward(1.0))
    tracemalloc.start()
    try:
        views = [buffer.view(np.full(2, 0.5)) for _ in range(6)]
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(views) == 6
    assert peak < 100_000, peak  # well under 1 MB
    assert buffer.observations.nbytes >= 800_000  # so a copy of any storage array would have shown


def test_a_view_holds_a_weight_and_reads_the_storage_counters(make_buffer, fill, counting_reward):
    buffer = make_buffer(100_000, n_envs=2, reward_function=counting_reward(1.0))
    view = buffer.view([0.4, 0.6])
    # Rows per column, as SB3 counts them (100_000 transitions over 2 columns).
    assert (
        (view.buffer_size, view.n_envs, view.obs_shape, view.action_dim)
        == (50_000, 2, (2,), 2)
        == (buffer.buffer_size, buffer.n_envs, buffer.obs_shape, buffer.action_dim)
    )
    assert view.observation_space is buffer.observation_space and view.action_space is buffer.action_space
    # Nothing of the storage's size lives in the view: its only array is the weight.
    arrays = {name: value for name, value in vars(view).items() if isinstance(value, np.ndarray)}
    assert list(arrays) == ["_weight"], list(arrays)
    assert "observations" not in vars(view) and view.observations is buffer.observations
    fill(buffer, [[3], [3]], n_steps=7)
    assert (view.pos, view.full, view.size()) == (7, False, 7)
    with pytest.raises(AttributeError, match="shared storage's 'pos'"):
        view.pos = 0
    with pytest.raises(AttributeError, match="shared storage's 'full'"):
        view.full = True
    assert buffer.pos == 7 and not buffer.full
    view.device = "cpu"  # as SB3's load_replay_buffer does: it moves the storage, which makes the tensors
    assert view.device == buffer.device == th.device("cpu")
    assert view.handle_timeout_termination is buffer.handle_timeout_termination and not view.optimize_memory_usage


def test_sac_learns_through_a_view_of_the_shared_storage(tmp_path, counting_reward, one_torch_thread):
    reward = counting_reward(1.0)
    first = sac(make_vec_env(TWO_GOAL_POINT_ID, n_envs=1, seed=0), reward)
    first.learn(80)
    storage = first.replay_buffer
    assert isinstance(storage, RelabelingReplayBuffer) and storage.pos == 80
    weight = np.array([0.9, 0.1], dtype=np.float32)
    second = sac(make_vec_env(TWO_GOAL_POINT_ID, n_envs=1, seed=1), reward, weight=weight)
    second.replay_buffer = view = storage.view(weight)
    before = parameters(second)
    rows = reward.rows
    second.learn(70)  # its own 70 steps: 50 before learning starts, then updates on batches of the shared storage
    assert storage.pos == 150 and view.pos == 150  # the member's transitions went into the shared storage
    assert reward.rows > rows  # its batches were relabelled by the storage's reward
    assert any(not th.equal(value, parameters(second)[name]) for name, value in before.items())
    np.testing.assert_array_equal(storage.observations[:80], first.replay_buffer.observations[:80])
    batch = sample_with_seed(view, 32, 3)
    np.testing.assert_allclose(batch.rewards.numpy()[:, 0], expected_rewards(reward, batch, weight), rtol=1e-6)
    # SB3's save and load of the replay buffer work on a view: the loaded view has the storage (a copy) behind it.
    second.save_replay_buffer(tmp_path / "view.pkl")
    third = sac(make_vec_env(TWO_GOAL_POINT_ID, n_envs=1, seed=2), None)
    third.load_replay_buffer(tmp_path / "view.pkl")
    loaded = third.replay_buffer
    assert isinstance(loaded, MemberBufferView) and loaded.storage is not storage
    assert (loaded.pos, loaded.storage.pos, loaded.device) == (150, 150, th.device("cpu"))
    np.testing.assert_array_equal(loaded.observations, storage.observations)
    np.testing.assert_array_equal(loaded.weight, weight)


# ---------------------------------------------------------------------------------------------------- relabel=False
def test_without_relabelling_rewards_are_fixed_at_insertion(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(100, reward_function=reward, weight=WEIGHT, relabel=False)
    fill(buffer, [10, 10])
    assert reward.rows == 20
    reward.scale = 5.0
    reward.bump_version()
    fill(buffer, [10], first_episode=2)
    old = buffer.vector_rewards(np.arange(20), np.zeros(20, dtype=np.int64)).numpy()
    new = buffer.vector_rewards(np.arange(20, 30), np.zeros(10, dtype=np.int64)).numpy()
    np.testing.assert_allclose(old, counting_reward(1.0).expected(buffer.observations[:20, 0], buffer.actions[:20, 0]))
    np.testing.assert_allclose(new, reward.expected(buffer.observations[20:30, 0], buffer.actions[20:30, 0]))
    rows = reward.rows
    samples = buffer.sample(64)
    assert reward.rows == rows  # sampling computes nothing
    obs = samples.observations.numpy()
    scale = np.where(obs[:, 0] == 2, 5.0, 1.0)[:, None]  # the third episode was added under the new model
    vector = np.stack([scale[:, 0] * obs[:, 0], scale[:, 0] * obs[:, 1] + samples.actions.numpy()[:, 0]], -1)
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], vector @ WEIGHT, rtol=1e-6)
    buffer.relabel_all()
    assert reward.rows == rows


def test_without_relabelling_transitions_added_before_any_model_get_the_first_one(make_buffer, fill, counting_reward):
    buffer = make_buffer(100, weight=WEIGHT, relabel=False)
    fill(buffer, [10])  # no model yet: nothing to fix the reward with at insertion
    reward = counting_reward(2.0)
    buffer.set_reward_function(reward)
    rows, zeros = np.arange(10), np.zeros(10, dtype=np.int64)
    expected = reward.expected(buffer.observations[:10, 0], buffer.actions[:10, 0])
    np.testing.assert_allclose(buffer.vector_rewards(rows, zeros).numpy(), expected)  # not zeros
    computed = reward.rows
    reward.scale = 7.0
    reward.bump_version()
    np.testing.assert_allclose(buffer.vector_rewards(rows, zeros).numpy(), expected)  # then fixed
    samples = buffer.sample(32)
    assert reward.rows == computed
    obs, act = samples.observations.numpy(), samples.actions.numpy()
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], counting_reward(2.0).expected(obs, act) @ WEIGHT, rtol=1e-6)


# ---------------------------------------------------------------------------------------------------- input errors
def test_missing_vector_reward_names_the_wrapper(make_buffer):
    buffer = make_buffer(10)
    zeros = np.zeros((1, 2), dtype=np.float32)
    with pytest.raises(ValueError, match="LinearReward"):
        buffer.add(zeros, zeros, zeros, np.zeros(1), np.zeros(1), [{}])
    assert buffer.pos == 0


def test_vector_reward_of_the_wrong_length(make_buffer, fill):
    buffer = make_buffer(10)
    fill(buffer, [3])
    assert buffer.native_dim == 2
    zeros = np.zeros((1, 2), dtype=np.float32)
    with pytest.raises(ValueError, match="length 3, expected 2"):
        buffer.add(zeros, zeros, zeros, np.zeros(1), np.zeros(1), [{"vector_reward": np.zeros(3)}])
    assert buffer.pos == 3


def test_two_envs_by_hand(make_buffer, fill, counting_reward):
    reward = counting_reward(1.0)
    buffer = make_buffer(60, n_envs=2, reward_function=reward, weight=WEIGHT)
    fill(buffer, [[4, 6], [5]], n_steps=20)
    np.testing.assert_array_equal(buffer.native_rewards[:20], buffer.observations[:20])
    assert len(np.unique(buffer.episode_ids[:20])) == len(np.unique(buffer.observations[:20, :, 0]))
    assert set(buffer.episode_ids[:20, 0]).isdisjoint(buffer.episode_ids[:20, 1])
    samples = buffer.sample(128)
    assert set(np.unique(samples.actions.numpy()[:, 1])) == {0.0, 1.0}  # both columns drawn
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected_rewards(reward, samples, WEIGHT), rtol=1e-6)


def test_sac_with_two_envs(counting_reward, one_torch_thread):
    env = make_vec_env(TWO_GOAL_POINT_ID, n_envs=2, seed=0)
    reward = counting_reward(1.0)
    model = sac(env, reward)
    model.learn(240)  # 120 steps per env: each column finishes one 100-step episode
    buffer = model.replay_buffer
    assert isinstance(buffer, RelabelingReplayBuffer) and buffer.n_envs == 2 and buffer.pos == 120
    assert reward.rows > 0
    # The native reward of each column is that column's own: [-|p' - gA|^2, -|p' - gB|^2] at its next position.
    position = buffer.next_observations[:120].astype(np.float64)
    native = -np.stack([((position - GOAL_A) ** 2).sum(-1), ((position - GOAL_B) ** 2).sum(-1)], axis=-1)
    np.testing.assert_allclose(buffer.native_rewards[:120], native, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(buffer.episode_ids[:120, 0], np.repeat([0, 2], [100, 20]))
    np.testing.assert_array_equal(buffer.episode_ids[:120, 1], np.repeat([1, 3], [100, 20]))
    samples = buffer.sample(64)
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected_rewards(reward, samples, WEIGHT), rtol=1e-5)
    env.close()


# ---------------------------------------------------------------------------------------------------- save / load
def test_save_and_load_replay_buffer(tmp_path, counting_reward, one_torch_thread):
    reward = counting_reward(1.0)
    model = sac(make_vec_env(TWO_GOAL_POINT_ID, n_envs=1, seed=0), reward)
    model.learn(80)
    saved = model.replay_buffer
    saved.relabel_all()
    path = tmp_path / "buffer.pkl"
    model.save_replay_buffer(path)
    assert saved.reward_function is reward and np.all(saved.cache_versions[:80] == reward.version)

    other = sac(make_vec_env(TWO_GOAL_POINT_ID, n_envs=1, seed=1), None)
    other.load_replay_buffer(path)
    loaded = other.replay_buffer
    assert isinstance(loaded, RelabelingReplayBuffer)
    assert (loaded.pos, loaded.full) == (saved.pos, saved.full)
    for name in ("observations", "next_observations", "actions", "dones", "timeouts", "native_rewards", "episode_ids"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(saved, name), err_msg=name)
    np.testing.assert_array_equal(loaded.weight, WEIGHT)
    assert loaded.reward_function is None
    assert np.all(loaded.cache_versions == -1)  # invalidated in the file already
    with pytest.raises(RuntimeError, match="set_reward_function"):
        loaded.sample(8)

    # Same version number as the one that filled the saved cache, different values: nothing stale may be served.
    fresh = counting_reward(3.0)
    assert fresh.version == reward.version
    loaded.set_reward_function(fresh)
    samples = loaded.sample(64)
    assert fresh.rows == 64
    np.testing.assert_allclose(samples.rewards.numpy()[:, 0], expected_rewards(fresh, samples, WEIGHT), rtol=1e-6)
    other.learn(20, reset_num_timesteps=False)  # training goes on over the loaded buffer
    assert loaded.pos == 100


def test_pickled_buffer_without_relabelling_keeps_its_fixed_rewards(make_buffer, fill, counting_reward):
    buffer = make_buffer(50, reward_function=counting_reward(1.0), weight=WEIGHT, relabel=False)
    fill(buffer, [20])
    loaded = pickle.loads(pickle.dumps(buffer))
    assert loaded.reward_function is None and buffer.reward_function is not None
    later = counting_reward(9.0)
    loaded.set_reward_function(later)
    rows, zeros = np.arange(20), np.zeros(20, dtype=np.int64)
    values = loaded.vector_rewards(rows, zeros).numpy()
    assert later.rows == 0
    np.testing.assert_allclose(values, counting_reward(1.0).expected(buffer.observations[:20, 0], buffer.actions[:20, 0]))


# ---------------------------------------------------------------------------------------------------- learned models
def teacher_models(config: RewardModelConfig) -> list[TeacherRewardModel]:
    th.manual_seed(0)
    return [
        TeacherRewardModel(2, 2, [1.0, 0.0], config, teacher_name="left"),
        TeacherRewardModel(2, 2, [0.2, 0.8], config, teacher_name="right"),
    ]


def test_vector_reward_model_as_the_buffer_reward(make_buffer, fill, monkeypatch):
    vector_reward = VectorRewardModel(teacher_models(RewardModelConfig(hidden_sizes=[16, 16])))
    rows = []
    original = VectorRewardModel.__call__

    def counted(self, observations, *args, **kwargs):
        rows.append(observations.shape[0])
        return original(self, observations, *args, **kwargs)

    monkeypatch.setattr(VectorRewardModel, "__call__", counted)
    buffer = make_buffer(100, reward_function=vector_reward, weight=WEIGHT)
    fill(buffer, [20, 20])
    values = buffer.vector_rewards(np.arange(40), np.zeros(40, dtype=np.int64))
    assert values.shape == (40, 2) and values.dtype == th.float32
    samples = buffer.sample(32)
    assert samples.rewards.shape == (32, 1)
    assert sum(rows) == 40  # the 32 sampled rows were cached
    direct = vector_reward(samples.observations, samples.actions, samples.next_observations)
    th.testing.assert_close(samples.rewards[:, 0], direct @ th.as_tensor(WEIGHT))
    with th.no_grad():
        vector_reward.models[1].heads[0][-1].bias.add_(1.0)  # an update...
    vector_reward.bump_version()  # ...announced
    updated = sample_with_seed(buffer, 32, 5)
    direct = vector_reward(updated.observations, updated.actions, updated.next_observations)
    th.testing.assert_close(updated.rewards[:, 0], direct @ th.as_tensor(WEIGHT))


def test_member_weight_conditioning_bypasses_the_cache(make_buffer, fill, monkeypatch):
    vector_reward = VectorRewardModel(teacher_models(RewardModelConfig(hidden_sizes=[16, 16], conditioning="member_weight")))
    assert vector_reward.depends_on_weight
    buffer = make_buffer(100, reward_function=vector_reward)
    fill(buffer, [20, 20])
    weight = np.array([0.6, 0.4], dtype=np.float32)
    view = buffer.view(weight)
    first = sample_with_seed(view, 32, 6)
    second = sample_with_seed(view, 32, 6)
    th.testing.assert_close(first.rewards, second.rewards)
    assert np.all(buffer.cache_versions == -1)
    member = th.as_tensor(weight)
    direct = vector_reward(first.observations, first.actions, first.next_observations, member_weights=member)
    th.testing.assert_close(first.rewards[:, 0], direct @ member)
    other = sample_with_seed(buffer.view([0.1, 0.9]), 32, 6)
    assert not th.allclose(other.rewards, first.rewards)
