"""PbMORL-naive and PbMORL-utilitarian: the d-dim learned reward over native objectives, and both variants end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th
from scipy.stats import spearmanr

from sb3_lemur.algorithms import load_run
from sb3_lemur.baselines.pbmorl import NativeObjectiveReward, PbMORL, PbMORLNaiveLearner, PbMORLUtilitarianLearner
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import load_zoo_config
from sb3_lemur.env_util import make_vec_env
from sb3_lemur.preferences.teachers import ScriptedTeacher, TeacherPanel
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel

ENV_ID = "mo-two-goal-point-v0"
ANCHORS = ([0.8, 0.2], [0.2, 0.8])
SMALL = ["n_timesteps:600", "explorer_steps:400", "population.exchange_every:300", "population.pop_size:2",
         "queries_per_session:30", "total_queries:60", "feedback_interval:300", "checkpoint_freq:0"]  # fmt: skip


def random_buffer(n_steps: int = 2000, seed: int = 0) -> RelabelingReplayBuffer:
    """The small env's transitions under a uniformly random policy."""
    env = make_vec_env(ENV_ID, 1, seed=seed)
    buffer = RelabelingReplayBuffer(n_steps, env.observation_space, env.action_space, "cpu")
    rng = np.random.default_rng(seed)
    obs = env.reset()
    for _ in range(n_steps):
        action = rng.uniform(-1, 1, size=(1, 2)).astype(np.float32)
        next_obs, reward, done, infos = env.step(action)
        real_next = np.array([infos[0]["terminal_observation"]]) if done[0] else next_obs
        buffer.add(obs, real_next, action, reward, done, infos)
        obs = next_obs
    return buffer


def teacher_panel() -> TeacherPanel:
    return TeacherPanel([ScriptedTeacher(name, weights, seed=i) for i, (name, weights) in enumerate(zip("AB", ANCHORS))])


def utility_spearman(reward: NativeObjectiveReward, buffer: RelabelingReplayBuffer) -> list[float]:
    """Per-teacher Spearman of anchor . learned objectives against the teacher's true utility, over the buffer."""
    n = buffer.size()
    tensors = [th.as_tensor(a[:n, 0]) for a in (buffer.observations, buffer.actions, buffer.next_observations)]
    learned = reward(*tensors).numpy()
    native = buffer.native_rewards[:n, 0]
    return [float(spearmanr(learned @ np.asarray(a), native @ np.asarray(a))[0]) for a in ANCHORS]


def test_native_objective_reward_averages_the_models_at_their_anchors(one_torch_thread) -> None:
    config = RewardModelConfig(hidden_sizes=[8])
    th.manual_seed(0)
    models = [TeacherRewardModel(2, 2, anchor, config, teacher_name=name) for name, anchor in zip("AB", ANCHORS)]
    reward = NativeObjectiveReward(models)
    obs, act, nxt = th.randn(5, 2), th.randn(5, 2), th.randn(5, 2)
    expected = (models[0].native_objectives(obs, act, nxt) + models[1].native_objectives(obs, act, nxt)) / 2
    th.testing.assert_close(reward(obs, act, nxt), expected)
    assert reward.reward_dim == 2 and reward.cacheable and not reward.uses_ground_truth
    version = reward.version
    reward.add_teacher(TeacherRewardModel(2, 2, [0.5, 0.5], config, teacher_name="C"))
    assert reward.version > version  # cached values go stale
    with pytest.raises(ValueError, match="weight-conditioned"):
        reward.add_teacher(TeacherRewardModel(2, 2, [0.5, 0.5], RewardModelConfig(kind="ensemble"), teacher_name="D"))


@pytest.mark.parametrize("learner_class", [PbMORLNaiveLearner, PbMORLUtilitarianLearner])
def test_learned_native_objectives_recover_both_teachers_utilities(tmp_path: Path, learner_class, one_torch_thread) -> None:
    buffer = random_buffer()
    config = RewardModelConfig(hidden_sizes=[64, 64], learning_rate=1e-3, epochs_first=60)
    extra = {"pooled_anchor": np.mean(ANCHORS, axis=0)} if learner_class is PbMORLNaiveLearner else {}
    learner = learner_class(
        teacher_panel(), buffer.observation_space, buffer.action_space, tmp_path, config, segment_length=25, seed=0, **extra
    )
    assert learner.vector_reward.reward_dim == 2  # d native objectives, not m teachers
    learner.collect(buffer, 200, step=0)
    fits = learner.update()
    assert fits and all(f.accuracy > 0.8 for f in fits.values())
    buffer.set_reward_function(learner.vector_reward)
    correlations = utility_spearman(learner.vector_reward, buffer)
    assert min(correlations) > 0.6, correlations
    # The learner's reward never depends on the stored ground truth.
    before = buffer.vector_rewards(np.arange(50), np.zeros(50, dtype=int)).clone()
    buffer.native_rewards[:] = 1e6
    buffer.cache_versions.fill(-1)
    th.testing.assert_close(buffer.vector_rewards(np.arange(50), np.zeros(50, dtype=int)), before)


def test_pooled_fit_projects_each_label_on_its_own_teacher(tmp_path: Path, one_torch_thread) -> None:
    """Teachers with opposite anchors: one model under per-label projection fits both; under one shared projection (the
    Naive baseline's) it cannot, since the two teachers' labels contradict each other."""
    buffer = random_buffer()
    config = RewardModelConfig(hidden_sizes=[64, 64], learning_rate=1e-3, epochs_first=60)
    learner = PbMORLNaiveLearner(
        teacher_panel(), buffer.observation_space, buffer.action_space, tmp_path / "pb", config, 25, seed=0,
        pooled_anchor=np.mean(ANCHORS, axis=0),
    )  # fmt: skip
    learner.collect(buffer, 200, step=0)
    per_label = learner.update()["pooled"]
    from sb3_lemur.baselines.naive import PooledRewardLearner

    naive = PooledRewardLearner(
        teacher_panel(), buffer.observation_space, buffer.action_space, tmp_path / "naive", config, 25, seed=0,
        pooled_anchor=np.mean(ANCHORS, axis=0),
    )  # fmt: skip
    naive.collect(buffer, 200, step=0)
    shared = naive.update()["pooled"]
    assert per_label.accuracy > shared.accuracy + 0.05, (per_label, shared)


@pytest.mark.parametrize("algo", ["pbmorl_naive", "pbmorl_utilitarian"])
def test_pbmorl_runs_end_to_end_on_native_objectives_and_resumes(tmp_path: Path, algo: str, one_torch_thread) -> None:
    config = load_zoo_config(algo, ENV_ID, overrides=SMALL)
    # verbose=1: SB3's stdout logger truncates keys, so the objective names must stay short enough to remain distinct.
    run = PbMORL(ENV_ID, config, tmp_path / algo, seed=0, algo=algo, verbose=1, log_formats=["stdout", "csv"])
    run.learn(300)
    population = run.population
    assert population.objective_names == ["obj0", "obj1"] and population.weights.shape == (2, 2)
    assert run.queries_used() == {"A": 30, "B": 30}
    restored = load_run(tmp_path / algo, verbose=0)
    assert type(restored) is PbMORL and restored.algo == algo and restored.num_timesteps == 300
    restored.learn()
    results = restored.results()
    json.dumps(results, allow_nan=False)
    assert results["algo"] == algo and results["env_steps"] == 600 and results["hypervolume"] is not None
    assert len(results["final_members"]["front"]) == 2 and all(len(point) == 2 for point in results["front"])
    assert results["queries_per_teacher"] == {"A": 60, "B": 60}
    assert results["reward_alignment"]["spearman"] is not None


def test_pbmorl_on_discrete_actions_uses_envelope_q_learning_and_resumes(tmp_path: Path, one_torch_thread) -> None:
    from sb3_lemur.baselines.envelope import EnvelopePopulation, EnvelopeQ

    env_id = "mo-two-goal-point-discrete-v0"
    config = load_zoo_config("pbmorl_naive", env_id, overrides=[*SMALL, "envelope.learning_starts:100"])
    run = PbMORL(env_id, config, tmp_path / "run", seed=0, algo="pbmorl_naive", verbose=0)
    run.learn(300)
    population = run.population
    assert isinstance(population, EnvelopePopulation) and isinstance(population.model, EnvelopeQ)
    assert population.m == 2 and population.weights.shape == (2, 2)  # evaluation weights over the native objectives
    obs = run.eval_env.reset(seed=0)[0]
    before = [member.predict(obs)[0] for member in population.members]
    restored = load_run(tmp_path / "run", verbose=0)
    assert isinstance(restored.population, EnvelopePopulation) and restored.num_timesteps == 300
    assert [member.predict(obs)[0] for member in restored.population.members] == before
    restored.learn()
    results = restored.results()
    json.dumps(results, allow_nan=False)
    assert results["env_steps"] == 600 and results["hypervolume"] is not None and len(results["final_members"]["front"]) == 2
