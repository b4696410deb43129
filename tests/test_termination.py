"""Episodes that end early: segments padded with the absorbing state after a termination (never after a truncation),
teachers scoring padded steps as zero, the learned absorbing reward and the shifted vector reward, and a policy that
learns to stay alive from learned rewards."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_vec_env
from sb3_lemur.envs import BALANCE_ID
from sb3_lemur.preferences import ScriptedTeacher, TeacherPanel
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.query_sampling import UniformQuerySampler
from sb3_lemur.preferences.segments import SegmentBatch, chronological_positions, sample_segments, valid_segment_starts
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel
from sb3_lemur.reward_models.vector_reward import VectorRewardModel


def brute_force_padded_starts(buffer, segment_length: int) -> dict[tuple[int, int], int]:
    """{(chronological start, column): real steps} of every valid segment, read from the uids written in the obs; every
    episode end in these buffers is a termination."""
    positions = chronological_positions(buffer)
    starts = {}
    for env in range(buffer.n_envs):
        uids = buffer.observations[positions, env, 0]
        dones = buffer.dones[positions, env]
        for start in range(len(positions)):
            real = 0
            while start + real < len(positions) and uids[start + real] == uids[start] and real < segment_length:
                real += 1
            ended = dones[start + real - 1] > 0
            if real == segment_length or ended:
                starts[(start, env)] = real
    return starts


@pytest.mark.parametrize(
    "buffer_size, n_envs, lengths, n_steps",
    [
        (200, 1, [3, 8, 2, 5, 12, 4], None),  # not full, episodes shorter than H mixed in
        (10, 1, [6, 5, 3], None),  # wrapped: the first episode's head was overwritten
        (24, 2, [[5, 3, 9], [7, 2, 11]], 37),  # two columns, wrapped, the last episodes still running
    ],
)
def test_segments_ending_in_termination_are_padded_and_never_cross_episodes(
    make_buffer, fill, buffer_size, n_envs, lengths, n_steps
):
    segment_length = 4
    buffer = make_buffer(buffer_size, n_envs=n_envs)
    fill(buffer, lengths, n_steps, truncated=False)
    expected = brute_force_padded_starts(buffer, segment_length)
    starts, env_indices = valid_segment_starts(buffer, segment_length)
    assert set(zip(starts.tolist(), env_indices.tolist())) == set(expected)
    batch = sample_segments(buffer, 600, segment_length, np.random.default_rng(0))
    assert batch.absorbing is not None and batch.absorbing.any() and not batch.absorbing.all(axis=1).any()
    for i in range(len(batch)):
        real = expected[(int(batch.starts[i]), int(batch.env_indices[i]))]
        mask = batch.absorbing[i]
        np.testing.assert_array_equal(mask, np.arange(segment_length) >= real)  # a suffix: the steps after the fall
        uids, steps = batch.observations[i, :real, 0], batch.observations[i, :real, 1]
        assert np.all(uids == uids[0]) and np.all(np.diff(steps) == 1)  # one episode, consecutive steps
        np.testing.assert_array_equal(batch.native_rewards[i, :real], batch.observations[i, :real])
        for array in (batch.observations, batch.actions, batch.next_observations, batch.native_rewards):
            assert np.all(array[i, real:] == 0)  # the absorbing state: zeros, never the next episode's steps
    # An episode shorter than H that terminated yields segments: the 2-step episode of the first case.
    if lengths == [3, 8, 2, 5, 12, 4]:
        assert {2.0} <= set(batch.observations[:, 0, 0].tolist())


def test_truncated_and_running_episodes_are_never_padded(make_buffer, fill):
    buffer = make_buffer(200)
    fill(buffer, [3, 8, 2, 5], truncated=True)  # time limits: not terminations
    fill(buffer, [6], n_steps=3, first_episode=4, truncated=False)  # an episode still running at the end of the buffer
    starts, _ = valid_segment_starts(buffer, 4)
    assert len(starts) == (8 - 4 + 1) + (5 - 4 + 1)  # exactly today's full segments
    batch = sample_segments(buffer, 300, 4, np.random.default_rng(1))
    assert not batch.absorbing.any()
    assert set(np.unique(batch.observations[:, 0, 0]).tolist()) == {1.0, 3.0}
    # A member switch closes an episode without a done: not a termination either.
    buffer = make_buffer(100)
    fill(buffer, [50], n_steps=3, truncated=False)
    buffer.start_new_episodes()
    fill(buffer, [50], n_steps=6, first_episode=1, truncated=False)
    starts, _ = valid_segment_starts(buffer, 4)
    assert sorted(starts.tolist()) == [3, 4, 5]


def test_pad_terminations_false_keeps_only_full_segments(make_buffer, fill):
    buffer = make_buffer(200)
    fill(buffer, [3, 8, 2, 5], truncated=False)
    assert len(valid_segment_starts(buffer, 4)[0]) == 3 + 8 + 2 + 5
    assert len(valid_segment_starts(buffer, 4, pad_terminations=False)[0]) == 5 + 2
    first, second = UniformQuerySampler(pad_terminations=False).sample_pairs(buffer, 100, 4, np.random.default_rng(0))
    assert not first.absorbing.any() and not second.absorbing.any()


def test_max_padded_share_caps_the_padded_segments_and_only_when_above_it(make_buffer, fill):
    buffer = make_buffer(400)
    fill(buffer, [3, 2, 6, 3, 2, 12, 3, 2, 9, 3] * 3, truncated=False)  # mostly falls shorter than H = 4
    starts, env_indices = valid_segment_starts(buffer, 4)
    natural = float(np.mean([buffer.episode_ids[s, e] != buffer.episode_ids[s + 3, e] for s, e in zip(starts, env_indices)]))
    assert natural > 0.5
    batch = sample_segments(buffer, 4000, 4, np.random.default_rng(0), max_padded_share=0.2)
    assert abs(batch.absorbing.any(axis=1).mean() - 0.2) < 0.03
    # Below the cap the draw is the uniform one, segment for segment.
    capped = sample_segments(buffer, 500, 4, np.random.default_rng(1), max_padded_share=0.9)
    uniform = sample_segments(buffer, 500, 4, np.random.default_rng(1))
    np.testing.assert_array_equal(capped.starts, uniform.starts)
    # Full segments are never short of a kind: a share of 0 queries full segments only; the samplers pass it on.
    first, second = UniformQuerySampler(max_padded_share=0.0).sample_pairs(buffer, 200, 4, np.random.default_rng(2))
    assert not first.absorbing.any() and not second.absorbing.any()
    with pytest.raises(ValueError, match="max_padded_share is a share in"):
        UniformQuerySampler(max_padded_share=1.5)


def _segments(utilities: np.ndarray, absorbing: np.ndarray) -> SegmentBatch:
    """Segments of (B, H) per-step native rewards [u, u] (obs are step counters)."""
    n, horizon = utilities.shape
    obs = np.broadcast_to(np.arange(horizon, dtype=np.float32)[None, :, None], (n, horizon, 2)).copy()
    native = np.repeat(utilities[..., None], 2, axis=-1).astype(np.float32)
    return SegmentBatch(obs, np.zeros((n, horizon, 2), np.float32), obs + 1, native, absorbing=absorbing)


def test_teachers_score_absorbing_steps_as_zero_and_datasets_keep_the_mask(tmp_path):
    kept_going = _segments(np.ones((1, 5)), np.zeros((1, 5), dtype=bool))
    # The padded steps' arrays hold 2.0 here: the mask, not the arrays, makes them worth zero.
    fell = _segments(np.full((1, 5), 2.0), np.array([[False, False, True, True, True]]))
    teacher = ScriptedTeacher("A", [0.5, 0.5])
    np.testing.assert_array_equal(teacher.utilities(fell, 0), [[2.0, 2.0, 0.0, 0.0, 0.0]])
    assert teacher.label(kept_going, fell, 0)[0] == 0.0  # 5 steps alive (5) beat 2 better steps and a fall (4)
    assert teacher.label(fell, kept_going, 0)[0] == 1.0
    dataset = PreferenceDataset.create(tmp_path / "A", "A", 2, 2, 5)
    dataset.append(kept_going, fell, np.array([0.0]), step=0)
    reopened = PreferenceDataset.open(tmp_path / "A")
    np.testing.assert_array_equal(reopened.absorbing0, [[False] * 5])
    np.testing.assert_array_equal(reopened.absorbing1, fell.absorbing)


@pytest.mark.parametrize("kind", ["weight_conditioned", "ensemble"])
@pytest.mark.parametrize("absorbing_reward", ["embedding", "constant"])
def test_absorbing_reward_and_shifted_vector_reward(absorbing_reward, kind):
    th.manual_seed(0)
    config = RewardModelConfig(hidden_sizes=[8], absorbing_reward=absorbing_reward, kind=kind)
    model = TeacherRewardModel(2, 2, [0.5, 0.5], config)
    with th.no_grad():  # a non-zero absorbing reward, so that the shift is visible
        for name, parameter in model.named_parameters():
            if "absorbing" in name:
                parameter.copy_(th.linspace(-2.0, 1.0, parameter.numel()))
    obs, act = th.randn(2, 3, 2), th.randn(2, 3, 2)
    mask = th.tensor([[False, True, True], [False, False, False]])
    # Padded steps are worth absorbing_utility(), whatever their arrays hold; real steps are unchanged.
    per_step = model.member_utilities(obs, act, obs, absorbing=mask).mean(0)
    assert model.absorbing_utility().abs() > 0.1
    assert th.allclose(per_step[0, 1:], model.absorbing_utility().expand(2))
    assert th.allclose(per_step[1], model(obs[1], act[1], obs[1]))
    garbage = obs.clone()
    garbage[mask] = 1e3
    assert th.allclose(model.member_utilities(garbage, act, garbage, absorbing=mask).mean(0), per_step)
    # Segment returns (what Bradley-Terry compares) sum the same per-step values.
    assert th.allclose(model.segment_returns(obs, act, obs, absorbing=mask).mean(0), per_step.sum(-1), atol=1e-6)
    # The vector reward is shifted so that the absorbing state is worth zero.
    vector = VectorRewardModel([model])
    flat_obs, flat_act = obs.reshape(-1, 2), act.reshape(-1, 2)
    assert th.allclose(
        vector(flat_obs, flat_act, flat_obs)[:, 0], model(flat_obs, flat_act, flat_obs) - model.absorbing_utility()
    )
    # Without the absorbing reward (the earlier behaviour): padded steps count zero and nothing is shifted.
    plain = TeacherRewardModel(2, 2, [0.5, 0.5], RewardModelConfig(hidden_sizes=[8], absorbing=False))
    assert not any("absorbing" in name for name, _ in plain.named_parameters())
    assert th.all(plain.member_utilities(obs, act, obs, absorbing=mask)[0][mask] == 0)
    assert th.allclose(VectorRewardModel([plain])(flat_obs, flat_act, flat_obs)[:, 0], plain(flat_obs, flat_act, flat_obs))


def test_constant_absorbing_reward_is_its_own_parameter_and_survives_save_and_load(tmp_path):
    from sb3_lemur.reward_models.vector_reward import load_teacher_model, save_teacher_model

    model = TeacherRewardModel(2, 2, [0.3, 0.7], RewardModelConfig(hidden_sizes=[8], absorbing_reward="constant"))
    names = [name for name, _ in model.named_parameters() if "absorbing" in name]
    assert names == ["absorbing_output"] and model.absorbing_output.shape == (2,)  # one per native objective
    with th.no_grad():
        model.absorbing_output.copy_(th.tensor([1.0, -2.0]))
    assert th.isclose(model.absorbing_utility(), th.tensor(0.3 - 1.4))  # anchor . output
    save_teacher_model(model, tmp_path / "m.pt")
    loaded = load_teacher_model(tmp_path / "m.pt")
    assert loaded.config.absorbing_reward == "constant"
    assert th.equal(loaded.absorbing_output, model.absorbing_output)
    with pytest.raises(ValueError, match="absorbing_reward 'flag' is unknown"):
        RewardModelConfig(absorbing_reward="flag")


def test_the_absorbing_reward_learns_at_its_own_rate_in_its_own_adam_group():
    from sb3_lemur.reward_models.training import PreferenceTrainer

    config = RewardModelConfig(hidden_sizes=[8], learning_rate=1e-3, absorbing_learning_rate_scale=50.0)
    model = TeacherRewardModel(2, 2, [0.5, 0.5], config)
    groups = PreferenceTrainer(model, np.random.default_rng(0)).optimizer.param_groups
    assert [g["lr"] for g in groups] == [1e-3, 5e-2]
    assert len(groups[1]["params"]) == 1 and groups[1]["params"][0] is model.absorbing_output
    assert sum(len(g["params"]) for g in groups) == len(list(model.parameters()))
    # At scale 1 there is one group, as optimiser states saved before the option expect.
    plain = TeacherRewardModel(2, 2, [0.5, 0.5], RewardModelConfig(hidden_sizes=[8], absorbing_learning_rate_scale=1.0))
    assert len(PreferenceTrainer(plain, np.random.default_rng(0)).optimizer.param_groups) == 1
    with pytest.raises(ValueError, match="absorbing_learning_rate_scale must be > 0"):
        RewardModelConfig(absorbing_learning_rate_scale=0.0)


@pytest.mark.parametrize("absorbing_reward", ["embedding", "constant"])
def test_relabelling_cache_carries_the_shift_of_each_model_version(
    make_buffer, fill, tmp_path, one_torch_thread, absorbing_reward
):
    buffer = make_buffer(300)
    fill(buffer, [7, 12, 3, 9], n_steps=300, truncated=False)
    teachers = TeacherPanel([ScriptedTeacher("A", [0.5, 0.5], seed=0)])
    learner = PreferenceRewardLearner(
        teachers,
        buffer.observation_space,
        buffer.action_space,
        tmp_path,
        RewardModelConfig(hidden_sizes=[16], absorbing_reward=absorbing_reward),
        5,
    )
    buffer.set_reward_function(learner.vector_reward)
    buffer.weight = [1.0]
    learner.collect(buffer, 30, step=0)
    assert learner.datasets["A"].absorbing0.any()  # padded segments were asked and stored
    model = learner.model("A")
    for _ in range(2):
        learner.update(epochs=3)
        np.random.seed(0)
        sampled = buffer.sample(64)
        np.random.seed(0)
        rows = np.random.randint(0, buffer.size(), size=64)
        with th.no_grad():
            inputs = [th.as_tensor(a[rows, 0]) for a in (buffer.observations, buffer.actions, buffer.next_observations)]
            expected = model(*inputs) - model.absorbing_utility()
        assert model.absorbing_utility().abs() > 0
        assert th.allclose(sampled.rewards[:, 0], expected, atol=1e-6)


def _episode_length(env, policy, episodes: int) -> float:
    lengths = []
    obs, length = env.reset(), 0
    while len(lengths) < episodes:
        obs, _, dones, _ = env.step(policy(obs))
        length += 1
        if dones[0]:
            lengths.append(length)
            length = 0
    return float(np.mean(lengths))


def test_policy_on_learned_rewards_survives_longer_than_random(tmp_path, one_torch_thread):
    """On mo-balance-v0 only staying alive pays: SAC on the learned (shifted) rewards must not learn to fall."""
    env = make_vec_env(BALANCE_ID, 1, seed=0)
    buffer = RelabelingReplayBuffer(20_000, env.observation_space, env.action_space, device="cpu")
    collect_random(buffer, env, 2000, seed=0)  # random episodes: about 17 steps, every one a fall
    teachers = TeacherPanel([ScriptedTeacher("A", [0.7, 0.3], seed=0), ScriptedTeacher("B", [0.3, 0.7], seed=1)])
    config = RewardModelConfig(hidden_sizes=[32, 32], learning_rate=1e-3)
    learner = PreferenceRewardLearner(teachers, env.observation_space, env.action_space, tmp_path, config, 10, seed=0)
    learner.collect(buffer, 200, step=0)
    learner.update(epochs=30)
    with th.no_grad():
        n = buffer.size()
        learned = learner.vector_reward(
            *(th.as_tensor(a[:n, 0]) for a in (buffer.observations, buffer.actions, buffer.next_observations))
        )
    alive = buffer.native_rewards[:n, 0, 0] > 0  # every step but the falls themselves (which earn nothing)
    assert (learned[alive] > 0).float().mean() > 0.9  # a step alive is worth more than the absorbing state
    buffer.set_reward_function(learner.vector_reward)
    agent = SAC(
        "MlpPolicy",
        env,
        learning_starts=0,
        batch_size=128,
        gamma=0.95,
        policy_kwargs=dict(net_arch=[32, 32]),
        replay_buffer_class=RelabelingReplayBuffer,
        replay_buffer_kwargs=dict(reward_function=learner.vector_reward, weight=[0.5, 0.5]),
        seed=0,
    )
    agent.replay_buffer = buffer.view([0.5, 0.5])
    agent.learn(2500)
    eval_env = make_vec_env(BALANCE_ID, 1, seed=123)
    eval_env.action_space.seed(0)
    random_length = _episode_length(eval_env, lambda obs: np.stack([eval_env.action_space.sample()]), 20)
    trained_length = _episode_length(eval_env, lambda obs: agent.predict(obs, deterministic=True)[0], 5)
    assert trained_length > 3 * random_length, (trained_length, random_length)
