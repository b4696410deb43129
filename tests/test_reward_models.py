"""Reward models: recovery of a known reward from scripted preferences, persistence, variants, query sampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy.stats import spearmanr

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_vec_env
from sb3_lemur.preferences import ScriptedTeacher, SegmentBatch, TeacherPanel
from sb3_lemur.preferences.query_sampling import EntropyQuerySampler, UniformQuerySampler, binary_entropy, make_query_sampler
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models import (
    PreferenceData,
    PreferenceTrainer,
    RewardModelConfig,
    TeacherRewardModel,
    VectorRewardModel,
    bradley_terry_loss,
)
from sb3_lemur.reward_models.vector_reward import load_teacher_model, save_teacher_model

ENV_ID = "mo-two-goal-point-v0"
SMALL = dict(hidden_sizes=[64, 64], learning_rate=1e-3)


@pytest.fixture(scope="module")
def point_buffer() -> RelabelingReplayBuffer:
    env = make_vec_env(ENV_ID, 1, seed=0)
    buffer = RelabelingReplayBuffer(6000, env.observation_space, env.action_space, device="cpu")
    collect_random(buffer, env, 6000, seed=0)
    return buffer


def heldout_spearman(learner: PreferenceRewardLearner, buffer: RelabelingReplayBuffer, anchors: np.ndarray) -> list[float]:
    n = buffer.size()
    obs, act, nxt = (th.as_tensor(a[:n, 0]) for a in (buffer.observations, buffer.actions, buffer.next_observations))
    predicted = learner.vector_reward(obs, act, nxt).numpy()
    true = buffer.native_rewards[:n, 0] @ anchors.T
    return [spearmanr(predicted[:, j], true[:, j]).statistic for j in range(len(anchors))]


def test_bradley_terry_loss_matches_eq1() -> None:
    r0, r1 = th.tensor([1.0, 0.0, 2.0]), th.tensor([0.0, 1.0, 2.0])
    y = th.tensor([0.0, 1.0, 0.5])
    p1 = th.sigmoid(r1 - r0)
    expected = -((1 - y) * th.log(1 - p1) + y * th.log(p1)).mean()
    assert th.allclose(bradley_terry_loss(r0, r1, y), expected)


@pytest.mark.parametrize("kind", ["weight_conditioned", "ensemble"])
def test_reward_model_recovers_known_linear_reward(point_buffer: RelabelingReplayBuffer, tmp_path, kind: str) -> None:
    anchors = np.array([[0.8, 0.2], [0.2, 0.8]], dtype=np.float32)
    panel = TeacherPanel([ScriptedTeacher("A", anchors[0], seed=1), ScriptedTeacher("B", anchors[1], seed=2)])
    th.manual_seed(0)
    learner = PreferenceRewardLearner(
        panel,
        point_buffer.observation_space,
        point_buffer.action_space,
        tmp_path,
        RewardModelConfig(kind=kind, **SMALL),
        segment_length=20,
        seed=0,
    )
    learner.collect(point_buffer, 150, step=0)
    fits = learner.update(epochs=30)
    assert all(fit.accuracy > 0.9 for fit in fits.values())
    # Chance is 0; an untrained model scores near it. The learned utilities must rank states like the ground truth.
    assert min(heldout_spearman(learner, point_buffer, anchors)) > 0.8


def test_untrained_model_does_not_pass_the_recovery_bar(point_buffer: RelabelingReplayBuffer, tmp_path) -> None:
    anchors = np.array([[0.8, 0.2], [0.2, 0.8]], dtype=np.float32)
    panel = TeacherPanel([ScriptedTeacher("A", anchors[0]), ScriptedTeacher("B", anchors[1])])
    th.manual_seed(0)
    learner = PreferenceRewardLearner(
        panel, point_buffer.observation_space, point_buffer.action_space, tmp_path, RewardModelConfig(**SMALL), 20
    )
    assert min(heldout_spearman(learner, point_buffer, anchors)) < 0.8


def test_update_bumps_version_and_changes_rewards(point_buffer: RelabelingReplayBuffer, tmp_path) -> None:
    panel = TeacherPanel([ScriptedTeacher("A", [0.8, 0.2])])
    learner = PreferenceRewardLearner(
        panel, point_buffer.observation_space, point_buffer.action_space, tmp_path, RewardModelConfig(**SMALL), 20
    )
    point_buffer.set_reward_function(learner.vector_reward)
    point_buffer.weight = [1.0]
    np.random.seed(0)
    before = point_buffer.sample(64).rewards.clone()
    version = learner.vector_reward.version
    learner.collect(point_buffer, 40, step=0)
    learner.update(epochs=5)
    assert learner.vector_reward.version > version
    np.random.seed(0)
    after = point_buffer.sample(64).rewards
    assert not th.allclose(before, after)


def test_weight_conditioning_modes() -> None:
    th.manual_seed(0)
    model = TeacherRewardModel(3, 2, [0.7, 0.3], RewardModelConfig(hidden_sizes=[16]))
    obs, act = th.randn(5, 3), th.randn(5, 2)
    # Default conditioning is the anchor itself.
    assert th.allclose(model(obs, act, obs), model(obs, act, obs, model.anchor))
    assert not th.allclose(model(obs, act, obs), model(obs, act, obs, th.tensor([0.1, 0.9])))
    draws = model.sample_conditionings(2000, np.random.default_rng(0))
    assert th.allclose(draws.sum(1), th.ones(2000), atol=1e-5)
    assert th.allclose(draws.mean(0), model.anchor, atol=0.02)  # Dirichlet(kappa * anchor) has mean = anchor

    anchor_model = TeacherRewardModel(
        3, 2, [1.0, 0.0], RewardModelConfig(hidden_sizes=[16], conditioning="member_weight"), teacher_name="A"
    )
    second = TeacherRewardModel(
        3, 2, [0.0, 1.0], RewardModelConfig(hidden_sizes=[16], conditioning="member_weight"), teacher_name="B"
    )
    vector = VectorRewardModel([anchor_model, second])
    assert vector.depends_on_weight and not vector.cacheable
    w = th.tensor([0.25, 0.75])
    out = vector(obs, act, obs, member_weights=w)
    # The member's weight over teachers maps to the native objectives as sum_j w_j a_j; the vector reward is shifted by
    # the absorbing state's utility under the same conditioning.
    assert th.allclose(out[:, 0], anchor_model(obs, act, obs, w) - anchor_model.absorbing_utility(w))


def test_discrete_actions_are_one_hot() -> None:
    model = TeacherRewardModel.from_spaces(
        spaces.Box(-1, 1, (4,)), spaces.Discrete(3), [0.5, 0.5], RewardModelConfig(hidden_sizes=[8])
    )
    features = model.features(th.zeros(2, 4), th.tensor([[0.0], [2.0]]), th.zeros(2, 4))
    assert features.shape == (2, 4 + 4 + 3)
    assert th.equal(features[:, -3:], th.tensor([[1.0, 0, 0], [0, 0, 1.0]]))


def test_normalizer_statistics_are_saved_and_shapes_checked(tmp_path) -> None:
    model = TeacherRewardModel(3, 2, [0.6, 0.4], RewardModelConfig(hidden_sizes=[8]), teacher_name="A")
    rng = np.random.default_rng(0)
    model.fit_normalizer(rng.normal(5.0, 3.0, (200, 3)), rng.normal(0, 1, (200, 2)))
    assert th.allclose(model.obs_mean, th.full((3,), 5.0), atol=0.6)
    save_teacher_model(model, tmp_path / "A.pt")
    loaded = load_teacher_model(tmp_path / "A.pt", obs_dim=3, action_dim=2)
    assert th.equal(loaded.obs_mean, model.obs_mean) and th.equal(loaded.obs_std, model.obs_std)
    obs, act = th.randn(4, 3), th.randn(4, 2)
    assert th.allclose(loaded(obs, act, obs), model(obs, act, obs))
    assert loaded.config == model.config and loaded.teacher_name == "A"
    with pytest.raises(ValueError, match="observation size 3, but the env has 11"):
        load_teacher_model(tmp_path / "A.pt", obs_dim=11, action_dim=2)


def test_vector_reward_save_load_and_growth(tmp_path) -> None:
    models = [
        TeacherRewardModel(3, 2, a, RewardModelConfig(hidden_sizes=[8]), teacher_name=n)
        for n, a in (("A", [1, 0]), ("B", [0, 1]))
    ]
    vector = VectorRewardModel(models)
    obs, act = th.randn(7, 3), th.randn(7, 2)
    out = vector(obs, act, obs)
    assert out.shape == (7, 2)
    vector.save(tmp_path / "rm")
    loaded = VectorRewardModel.load(tmp_path / "rm", obs_dim=3, action_dim=2)
    assert loaded.teacher_names == ["A", "B"] and th.allclose(loaded(obs, act, obs), out)
    version = vector.version
    vector.add_teacher(TeacherRewardModel(3, 2, [0.5, 0.5], RewardModelConfig(hidden_sizes=[8]), teacher_name="C"))
    assert vector.reward_dim == 3 and vector.version > version and vector(obs, act, obs).shape == (7, 3)
    with pytest.raises(ValueError, match="already has a reward model"):
        vector.add_teacher(TeacherRewardModel(3, 2, [0.5, 0.5], teacher_name="C"))
    with pytest.raises(ValueError, match="differ from the others"):
        vector.add_teacher(TeacherRewardModel(4, 2, [0.5, 0.5], teacher_name="D"))


def test_config_rejects_unknown_keys() -> None:
    with pytest.raises(ValueError, match="unknown reward model option"):
        RewardModelConfig.from_dict({"hiden_sizes": [8]})
    with pytest.raises(ValueError, match="kind 'mlp' is unknown"):
        RewardModelConfig(kind="mlp")


def test_learner_reopens_its_labels_and_grows(point_buffer: RelabelingReplayBuffer, tmp_path) -> None:
    def make(panel: TeacherPanel) -> PreferenceRewardLearner:
        return PreferenceRewardLearner(
            panel, point_buffer.observation_space, point_buffer.action_space, tmp_path, RewardModelConfig(**SMALL), 20
        )

    learner = make(TeacherPanel([ScriptedTeacher("A", [0.8, 0.2])]))
    learner.collect(point_buffer, 30, step=10)
    learner.update(epochs=2)
    learner.save_models(tmp_path / "models")
    reopened = make(TeacherPanel([ScriptedTeacher("A", [0.8, 0.2])]))
    assert reopened.queries_used() == {"A": 30}
    np.testing.assert_array_equal(reopened.datasets["A"].labels, learner.datasets["A"].labels)
    reopened.load_models(tmp_path / "models")
    obs = th.as_tensor(point_buffer.observations[:50, 0])
    act = th.as_tensor(point_buffer.actions[:50, 0])
    assert th.allclose(reopened.vector_reward(obs, act, obs), learner.vector_reward(obs, act, obs))
    assert reopened.fitted["A"]
    reopened.add_teacher(ScriptedTeacher("B", [0.2, 0.8]))
    assert reopened.reward_dim == 2 and reopened.queries_used() == {"A": 30, "B": 0}
    reopened.collect(point_buffer, 10, step=20, teachers=["B"])
    assert reopened.queries_used() == {"A": 30, "B": 10}


def test_fit_without_labels_is_a_clear_error() -> None:
    model = TeacherRewardModel(2, 2, [0.5, 0.5], RewardModelConfig(hidden_sizes=[8]), teacher_name="A")
    empty = PreferenceData(*(np.zeros((0, 5, 2), np.float32) for _ in range(6)), labels=np.zeros(0, np.float32))
    with pytest.raises(ValueError, match="no labelled pairs"):
        PreferenceTrainer(model, np.random.default_rng(0)).fit(empty, 1)


def test_entropy_sampler_prefers_uncertain_pairs(point_buffer: RelabelingReplayBuffer) -> None:
    th.manual_seed(0)
    model = TeacherRewardModel.from_spaces(
        point_buffer.observation_space, point_buffer.action_space, [0.8, 0.2], RewardModelConfig(**SMALL)
    )
    rng = np.random.default_rng(0)
    sampler = EntropyQuerySampler(pool_multiplier=10)
    first, second = sampler.sample_pairs(point_buffer, 20, 20, rng, model)
    u_first, u_second = UniformQuerySampler().sample_pairs(point_buffer, 200, 20, rng)
    chosen = sampler.scores(model, first, second, rng)
    uniform = sampler.scores(model, u_first, u_second, rng)
    assert len(first) == 20 and isinstance(first, SegmentBatch)
    assert chosen.mean() > np.quantile(uniform, 0.8)  # the top tenth of a 10x pool beats a typical uniform pair
    assert isinstance(make_query_sampler("uniform"), UniformQuerySampler)
    with pytest.raises(ValueError, match="unknown query sampler"):
        make_query_sampler("random")
    assert th.isclose(binary_entropy(th.tensor(0.5)), th.log(th.tensor(2.0)))
