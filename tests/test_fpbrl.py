"""FPbRL: GGF weights and welfare, the welfare teacher and reward model, the PPO wrapper and callback, end to end runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from sb3_lemur.algorithms import load_run
from sb3_lemur.baselines.fpbrl import FPbRL, WelfareRewardSource
from sb3_lemur.baselines.ggf import RunningReturnEstimate, fairness_metrics, ggf, ggf_weights, worst_off_weights
from sb3_lemur.baselines.settings import PPOConfig
from sb3_lemur.baselines.welfare_learner import WELFARE, WelfareRewardLearner, WelfareTeacher
from sb3_lemur.baselines.welfare_model import WelfareRewardModel, WelfareTrainer
from sb3_lemur.baselines.welfare_ppo import LEARNED_REWARD_KEY, WelfarePPOPopulation, WelfareRewardVecEnv
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import ConfigError, load_zoo_config
from sb3_lemur.env_util import collect_random, make_mo_env, make_vec_env
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.query_sampling import EntropyQuerySampler
from sb3_lemur.preferences.segments import SegmentBatch
from sb3_lemur.preferences.teachers import ScriptedTeacher, TeacherPanel
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.training import PreferenceData

ENV_ID = "mo-two-goal-point-v0"
DISCRETE_ENV_ID = "mo-two-goal-point-discrete-v0"
SMALL_MODEL = RewardModelConfig(hidden_sizes=[32, 32], learning_rate=1e-3, epochs_first=20, epochs_update=5)
# A few hundred MORL steps on the shipped env's block, with small networks.
SMALL_RUN = [
    "n_timesteps:600", "explorer_steps:300", "explorer.learning_starts:100", "explorer.net_arch:[32, 32]",
    "population.exchange_every:300", "checkpoint_freq:0", "buffer_size:5000", "feedback_interval:300",
    "queries_per_session:20", "total_queries:40", "reward_model.hidden_sizes:[32, 32]", "reward_model.epochs_first:5",
    "reward_model.epochs_update:3", "ppo.n_steps:128", "ppo.n_minibatches:4", "ppo.net_arch:[32, 32]",
    "member.net_arch:[32, 32]", "member.batch_size:64",
]  # fmt: skip


def segments(native: list[list[list[float]]]) -> SegmentBatch:
    """Segments whose only meaningful content is their (B, H, d) native rewards."""
    rewards = np.asarray(native, dtype=np.float32)
    b, h, _ = rewards.shape
    zeros = np.zeros((b, h, 2), dtype=np.float32)
    return SegmentBatch(zeros, zeros, zeros, rewards)


def two_teachers() -> list[ScriptedTeacher]:
    return [ScriptedTeacher("A", [1.0, 0.0]), ScriptedTeacher("B", [0.0, 1.0])]


# ---------------------------------------------------------------------------------------------------- GGF
def test_ggf_weights_are_decreasing_and_on_the_simplex() -> None:
    np.testing.assert_allclose(ggf_weights(3), [4 / 7, 2 / 7, 1 / 7])
    np.testing.assert_allclose(ggf_weights(1), [1.0])
    for k in range(2, 7):
        omega = ggf_weights(k)
        assert np.all(omega > 0) and np.all(np.diff(omega) < 0)
        assert omega.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(ggf_weights(2, [2.0, 1.0]), [2 / 3, 1 / 3])  # any scale: normalised


def test_ggf_and_worst_off_weights_on_hand_cases() -> None:
    omega = [2 / 3, 1 / 3]
    # GGF sorts ascending: the worst-off utility gets the largest weight.
    assert ggf(np.array([3.0, 1.0]), omega) == pytest.approx(2 / 3 * 1 + 1 / 3 * 3)
    np.testing.assert_allclose(ggf(np.array([[3.0, 1.0], [0.0, 6.0], [2.0, 2.0]]), omega), [5 / 3, 2.0, 2.0])
    values = th.tensor([[3.0, 1.0], [0.0, 6.0]], requires_grad=True)
    welfare = ggf(values, omega)
    np.testing.assert_allclose(welfare.detach().numpy(), [5 / 3, 2.0], rtol=1e-6)
    welfare.sum().backward()
    # The gradient is the worst-off-first weight: what worst_off_weights returns.
    np.testing.assert_allclose(values.grad.numpy(), [[1 / 3, 2 / 3], [2 / 3, 1 / 3]], rtol=1e-6)
    np.testing.assert_allclose(worst_off_weights([3.0, 1.0], omega), [1 / 3, 2 / 3], rtol=1e-6)
    np.testing.assert_allclose(worst_off_weights([1.0, 3.0], omega), [2 / 3, 1 / 3], rtol=1e-6)
    np.testing.assert_allclose(worst_off_weights([-5.0, 2.0, 0.0], ggf_weights(3)), [4 / 7, 1 / 7, 2 / 7], rtol=1e-6)


def test_ties_share_the_weights_of_their_ranks() -> None:
    np.testing.assert_allclose(worst_off_weights([1.0, 1.0], [2 / 3, 1 / 3]), [0.5, 0.5], rtol=1e-6)
    np.testing.assert_allclose(worst_off_weights([0.0, 0.0, 0.0], ggf_weights(3)), [1 / 3] * 3, rtol=1e-6)
    # Objectives 1 and 2 tie for worst: they share 4/7 and 2/7; objective 0 keeps 1/7.
    np.testing.assert_allclose(worst_off_weights([2.0, 1.0, 1.0], ggf_weights(3)), [1 / 7, 3 / 7, 3 / 7], rtol=1e-6)
    assert ggf(np.array([2.0, 2.0]), [2 / 3, 1 / 3]) == pytest.approx(2.0)


def test_bad_ggf_input_gives_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="strictly decreasing"):
        ggf_weights(2, [1.0, 2.0])
    with pytest.raises(ValueError, match="strictly decreasing"):
        ggf_weights(2, [0.5, 0.5])
    with pytest.raises(ValueError, match="length 3, expected 2"):
        ggf_weights(2, [3.0, 2.0, 1.0])
    with pytest.raises(ValueError, match="positive"):
        ggf_weights(2, [1.0, -1.0])
    with pytest.raises(ValueError, match="at least one objective"):
        ggf_weights(0)
    with pytest.raises(ValueError, match="3 objectives"):
        ggf(np.zeros((4, 3)), [2 / 3, 1 / 3])
    with pytest.raises(ValueError, match="3 objectives but omega has 2"):
        worst_off_weights([1.0, 2.0, 3.0], [2 / 3, 1 / 3])
    with pytest.raises(ConfigError, match="strictly decreasing"):
        load_zoo_config("lemur", ENV_ID, overrides=["fpbrl.ggf_weights:[0.2, 0.8]"])
    with pytest.raises(ConfigError, match=r"return_decay must lie in \[0, 1\)"):
        load_zoo_config("lemur", ENV_ID, overrides=["fpbrl.return_decay:1.0"])
    config = load_zoo_config("lemur", ENV_ID, overrides=[*SMALL_RUN, "fpbrl.ggf_weights:[0.5, 0.3, 0.2]"])
    with pytest.raises(ConfigError, match="one weight per teacher"):
        FPbRL(ENV_ID, config, tmp_path / "run", verbose=0)


def test_running_return_estimate_and_fairness_metrics() -> None:
    estimate = RunningReturnEstimate(2, decay=0.5)
    np.testing.assert_allclose(estimate.update([4.0, -2.0]), [4.0, -2.0])  # the first episode sets J
    np.testing.assert_allclose(estimate.update([0.0, 2.0]), [2.0, 0.0])
    restored = RunningReturnEstimate(2, decay=0.5)
    restored.load_state_dict(json.loads(json.dumps(estimate.state_dict())))
    np.testing.assert_allclose(restored.value, [2.0, 0.0])
    assert restored.count == 2
    with pytest.raises(ValueError, match="3 objectives"):
        estimate.update([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="return_decay"):
        RunningReturnEstimate(2, decay=1.0)
    figures = fairness_metrics([-30.0, -10.0], [2 / 3, 1 / 3])
    assert figures["welfare"] == pytest.approx(2 / 3 * -30 + 1 / 3 * -10)
    assert figures["coefficient_of_variation"] == pytest.approx(10.0 / 20.0)
    assert figures["min_objective"] == -30.0


# ---------------------------------------------------------------------------------------------------- welfare reward
def test_welfare_teacher_compares_the_ggf_of_the_teachers_utilities() -> None:
    teacher = WelfareTeacher(two_teachers(), [2 / 3, 1 / 3])
    assert teacher.name == WELFARE
    np.testing.assert_allclose(teacher.anchor, [0.5, 0.5])
    lopsided = [[1.0, 0.0], [1.0, 0.0]]  # utilities (A, B) = (2, 0): welfare 2/3 * 0 + 1/3 * 2 = 2/3
    even = [[0.5, 0.5], [0.5, 0.5]]  # (1, 1): welfare 1, the same utilitarian sum as lopsided
    poor = [[0.2, 0.2], [0.2, 0.2]]  # (0.4, 0.4): welfare 0.4
    first = segments([lopsided, lopsided, even, poor])
    second = segments([even, poor, even, lopsided])
    np.testing.assert_allclose(teacher.segment_utilities(first, 0), [[2, 0], [2, 0], [1, 1], [0.4, 0.4]], rtol=1e-6)
    np.testing.assert_array_equal(teacher.label(first, second, 0), [1.0, 0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="length 3, expected 2"):
        WelfareTeacher(two_teachers(), [0.5, 0.3, 0.2])


def test_welfare_model_recovers_the_welfare_ordering(one_torch_thread: None) -> None:
    """Welfare labels from a known 2-dim reward r(s) = (s_0, s_1 ** 2): the fitted model ranks held-out pairs."""
    rng = np.random.default_rng(0)
    omega = ggf_weights(2)

    def pairs(n: int) -> PreferenceData:
        centres = rng.uniform(-1, 1, size=(2 * n, 1, 2))
        obs = (centres + 0.1 * rng.standard_normal((2 * n, 10, 2))).astype(np.float32)
        actions = rng.uniform(-1, 1, size=(2 * n, 10, 1)).astype(np.float32)
        returns = np.stack([obs[..., 0], obs[..., 1] ** 2], axis=-1).sum(axis=1)
        welfare = ggf(returns, omega)
        labels = (welfare[n:] > welfare[:n]).astype(np.float32)
        return PreferenceData(obs[:n], actions[:n], obs[:n], obs[n:], actions[n:], obs[n:], labels)

    model = WelfareRewardModel(2, 1, 2, omega, SMALL_MODEL)
    result = WelfareTrainer(model, np.random.default_rng(0)).fit(pairs(400), epochs=40)
    assert result.accuracy > 0.85
    held_out = pairs(400)
    tensors = [th.as_tensor(getattr(held_out, f)) for f in list(PreferenceData.__dataclass_fields__)[:6]]
    with th.no_grad():
        predicted = model.welfare(model.segment_returns(*tensors[3:])) > model.welfare(model.segment_returns(*tensors[:3]))
    accuracy = float((predicted.numpy() == (held_out.labels > 0.5)).mean())
    assert accuracy > 0.8, accuracy


def make_filled_buffer(env_id: str = ENV_ID, n_steps: int = 300, n_envs: int = 1) -> RelabelingReplayBuffer:
    env = make_vec_env(env_id, n_envs, seed=0)
    buffer = RelabelingReplayBuffer(2000, env.observation_space, env.action_space, "cpu", n_envs)
    collect_random(buffer, env, n_steps, seed=0)
    return buffer


def test_welfare_learner_collects_durably_fits_saves_and_grows(tmp_path: Path, one_torch_thread: None) -> None:
    env = make_mo_env(ENV_ID)
    buffer = make_filled_buffer()
    learner = WelfareRewardLearner(
        TeacherPanel(two_teachers()), env.observation_space, env.action_space, tmp_path / "prefs", SMALL_MODEL, 20, seed=0
    )
    assert learner.reward_dim == 2 and learner.vector_reward.reward_dim == 2
    assert learner.fitted_model("A") is None
    report = learner.collect(buffer, 30, step=0)
    assert report[WELFARE].answered == 30
    assert len(PreferenceDataset.open(tmp_path / "prefs" / WELFARE)) == 30  # on disk as the labels arrive
    assert learner.queries_used() == {"A": 30, "B": 30}
    version = learner.vector_reward.version
    fits = learner.update()
    assert set(fits) == {WELFARE} and fits[WELFARE].n_queries == 30
    assert learner.vector_reward.version > version and learner.fitted_model("B") is learner.welfare_model
    learner.query_sampler = EntropyQuerySampler(pool_multiplier=3)  # scores pairs with the fitted welfare model
    assert learner.collect(buffer, 5, step=1)[WELFARE].answered == 5
    assert learner.queries_used() == {"A": 35, "B": 35}
    # The learned reward never reads the native rewards: perturbing them changes no relabelled value.
    buffer.set_reward_function(learner.vector_reward)
    rows, columns = np.arange(100), np.zeros(100, dtype=np.int64)
    before = buffer.vector_rewards(rows, columns).numpy().copy()
    buffer.native_rewards[:] = 1e3 * np.random.default_rng(0).standard_normal(buffer.native_rewards.shape)
    learner.vector_reward.bump_version()
    np.testing.assert_allclose(buffer.vector_rewards(rows, columns).numpy(), before)

    learner.save_models(tmp_path / "models")
    reopened = WelfareRewardLearner(
        TeacherPanel(two_teachers()), env.observation_space, env.action_space, tmp_path / "prefs", SMALL_MODEL, 20, seed=1
    )
    assert reopened.queries_used() == {"A": 35, "B": 35}  # the labels come back from disk
    reopened.load_models(tmp_path / "models")
    transition = [th.tensor([[0.1, 0.2]]), th.tensor([[0.3, -0.4]]), th.tensor([[0.1, 0.3]])]
    np.testing.assert_allclose(reopened.vector_reward(*transition), learner.vector_reward(*transition))

    reward = learner.vector_reward
    learner.add_teacher(ScriptedTeacher("C", [0.5, 0.5]))
    assert learner.vector_reward is reward and reward.reward_dim == 3 and learner.welfare_model.n_objectives == 3
    np.testing.assert_allclose(learner.omega, ggf_weights(3))
    learner.collect(buffer, 10, step=5)
    assert learner.queries_used() == {"A": 45, "B": 45, "C": 10}
    assert learner.update()[WELFARE].n_queries == 45  # the earlier labels are refitted with K = 3
    with pytest.raises(ValueError, match="welfare teacher"):
        learner.add_teacher(ScriptedTeacher(WELFARE, [0.5, 0.5]))

    class NoUtilities:
        name, anchor = "human", np.array([0.5, 0.5], dtype=np.float32)

        def label(self, first, second, step):
            return np.zeros(len(first), dtype=np.float32)

    with pytest.raises(ValueError, match="use scripted teachers"):
        learner.add_teacher(NoUtilities())  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------------- PPO side
class PerturbNative(VecEnvWrapper):
    """Scrambles the env's scalar reward and the native vector in the infos (what only teachers may read)."""

    def __init__(self, venv, seed: int):
        super().__init__(venv)
        self.rng = np.random.default_rng(seed)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            info["vector_reward"] = (info["vector_reward"] + 100 * self.rng.standard_normal(2)).astype(np.float32)
        return obs, rewards + 100 * self.rng.standard_normal(rewards.shape), dones, infos


class RecordWeights(BaseCallback):
    def __init__(self, population: WelfarePPOPopulation):
        super().__init__()
        self.population = population
        self.weights: list[np.ndarray] = []

    def _on_step(self) -> bool:
        self.weights.append(self.population.wrapper.weight.copy())
        return True


def make_ppo_population(counting_reward, perturb: bool, weights: list[list[float]]):
    env = make_vec_env(ENV_ID, 1, seed=0)
    if perturb:
        env = PerturbNative(env, seed=1)
    storage = RelabelingReplayBuffer(1000, env.observation_space, env.action_space, "cpu", 1)
    sequence = iter(np.asarray(weights, dtype=np.float32))
    population = WelfarePPOPopulation(
        env, counting_reward(), make_mo_env(ENV_ID), storage, PPOConfig(n_steps=32, n_minibatches=2, n_epochs=1),
        RunningReturnEstimate(2, 0.9), lambda: next(sequence), exchange_every=64, seed=0, device="cpu",
    )  # fmt: skip
    return population, storage


def test_ppo_sees_the_learned_reward_only_and_lambda_refreshes_at_rollout_end(counting_reward, one_torch_thread) -> None:
    rewards = []
    for perturb in (False, True):
        population, storage = make_ppo_population(counting_reward, perturb, [[1, 0], [0.25, 0.75], [0.5, 0.5]])
        recorder = RecordWeights(population)
        assert population.train_turn(64, recorder)
        ppo = population.members[0]
        # Two rollouts of 32 steps: lambda from construction for the first, from the first rollout end for the second.
        np.testing.assert_allclose(recorder.weights[:32], [[1, 0]] * 32)
        np.testing.assert_allclose(recorder.weights[32:], [[0.25, 0.75]] * 32)
        np.testing.assert_allclose(population.weights, [[0.5, 0.5]])
        # PPO's last rollout holds 0.25 r_0 + 0.75 r_1 of the transitions stored in the shared buffer.
        reward = population.reward_function
        expected = reward.expected(storage.observations[32:64, 0], storage.actions[32:64, 0]) @ np.array([0.25, 0.75])
        np.testing.assert_allclose(ppo.rollout_buffer.rewards[:, 0], expected, rtol=1e-5)
        np.testing.assert_allclose(ppo.rollout_buffer.observations.reshape(32, 2), storage.observations[32:64, 0])  # flattened
        assert storage.size() == 64 and population.num_timesteps == 64 and len(population.evaluations) == 1
        rewards.append(ppo.rollout_buffer.rewards.copy())
    np.testing.assert_array_equal(rewards[0], rewards[1])  # scrambled native rewards change nothing PPO sees


def test_wrapper_writes_transitions_with_episode_boundaries(counting_reward) -> None:
    env = make_vec_env(ENV_ID, 2, seed=0)
    storage = RelabelingReplayBuffer(1000, env.observation_space, env.action_space, "cpu", 2)
    collect_random(storage, env, 30, seed=0)  # pre-training data, stopped mid-episode
    estimate = RunningReturnEstimate(2, 0.5)
    wrapper = WelfareRewardVecEnv(env, storage, counting_reward(), np.array([0.5, 0.5]), estimate)
    with pytest.raises(RuntimeError, match="reset"):
        wrapper.step(np.zeros((2, 2), dtype=np.float32))
    obs = wrapper.reset()
    rng = np.random.default_rng(0)
    learned = []
    for t in range(150):
        actions = rng.uniform(-1, 1, size=(2, 2)).astype(np.float32)
        next_obs, rewards, dones, infos = wrapper.step(actions)
        learned.append(np.stack([info[LEARNED_REWARD_KEY] for info in infos]))
        np.testing.assert_allclose(rewards, learned[-1] @ [0.5, 0.5], rtol=1e-6)
        np.testing.assert_allclose(storage.observations[30 + t], obs)
        assert dones.tolist() == [t == 99] * 2
        if t == 99:  # the stored next observation is the terminal one, not the reset one
            np.testing.assert_allclose(storage.next_observations[30 + t], [i["terminal_observation"] for i in infos])
            assert not np.allclose(storage.next_observations[30 + t], next_obs)
        else:
            np.testing.assert_allclose(storage.next_observations[30 + t], next_obs)
        obs = next_obs
    ids = storage.episode_ids[:180]
    for column in range(2):
        changes = np.flatnonzero(np.diff(ids[:, column])) + 1
        assert changes.tolist() == [30, 130]  # the reset cut the explorer's episode; the 100-step episode ended
    # Both columns finished one episode at t = 99: J = the first one's learned return, then the decayed mean.
    first, second = np.sum(learned[:100], axis=0)
    np.testing.assert_allclose(estimate.value, 0.5 * first + 0.5 * second, rtol=1e-5)
    assert estimate.count == 2


# ---------------------------------------------------------------------------------------------------- end to end
@pytest.mark.parametrize("env_id", [ENV_ID, DISCRETE_ENV_ID])
def test_fpbrl_end_to_end_results_and_resume(tmp_path: Path, env_id: str, one_torch_thread: None) -> None:
    config = load_zoo_config("lemur", env_id, overrides=SMALL_RUN)
    run_dir = tmp_path / "run"
    fpbrl = FPbRL(env_id, config, run_dir, seed=0, verbose=0)
    fpbrl.learn()
    results = fpbrl.results()
    saved = json.loads(json.dumps(results, allow_nan=False))  # strict JSON
    assert saved["algo"] == "fpbrl" and saved["queries_per_teacher"] == {"A": 40, "B": 40}
    assert len(PreferenceDataset.open(run_dir / "preferences" / WELFARE)) == 40
    assert 600 <= saved["env_steps"] < 600 + config.ppo.n_steps  # PPO stops on a rollout boundary
    fairness = saved["fairness"]
    front = np.asarray(saved["final_members"]["front"][0])  # the PPO policy at the end
    assert fairness["welfare"] == pytest.approx(ggf(front, ggf_weights(2)), rel=1e-5)
    assert fairness["min_objective"] == pytest.approx(front.min())
    assert fairness["coefficient_of_variation"] == pytest.approx(front.std() / abs(front.mean()), rel=1e-5)
    assert fairness["welfare_queries"] == 40 and fairness["ggf_weights"] == pytest.approx([2 / 3, 1 / 3])
    lam = worst_off_weights(fpbrl.return_estimate.value, ggf_weights(2))
    np.testing.assert_allclose(fairness["lambda"], lam, rtol=1e-6)
    np.testing.assert_allclose(saved["final_members"]["weights"], [lam], rtol=1e-6)  # the policy at the end
    assert fpbrl.return_estimate.count > 0
    assert saved["reward_alignment"] is not None
    # Every method's alignment reads component j as teacher j's; the ground-truth-matched one is reported apart.
    assert fpbrl.alignment()["component_of_teacher"] == {"A": 0, "B": 1}
    matched = saved["reward_alignment_best_permutation"]
    assert matched["spearman"] >= saved["reward_alignment"]["spearman"] - 1e-9
    assert sorted(matched["component_of_teacher"].values()) == [0, 1]
    member = type(fpbrl.population.members[0]).__name__
    assert member == ("SACDiscrete" if env_id == DISCRETE_ENV_ID else "PPO")

    resumed = load_run(run_dir, verbose=0)
    assert isinstance(resumed, FPbRL)
    np.testing.assert_allclose(resumed.return_estimate.value, fpbrl.return_estimate.value)
    assert resumed.return_estimate.count == fpbrl.return_estimate.count
    np.testing.assert_allclose(resumed.population.weights, fpbrl.population.weights)
    assert resumed.num_timesteps == fpbrl.num_timesteps and resumed.queries_used() == {"A": 40, "B": 40}
    for name, value in fpbrl.population.members[0].policy.state_dict().items():
        th.testing.assert_close(resumed.population.members[0].policy.state_dict()[name], value)
    resumed.learn(resumed.num_timesteps + 100)  # continues on the restored estimate and models
    assert resumed.num_timesteps >= fpbrl.num_timesteps + 100
    assert json.dumps(resumed.results(), allow_nan=False)


def test_fpbrl_adds_a_teacher_mid_run(tmp_path: Path, one_torch_thread: None) -> None:
    config = load_zoo_config(
        "lemur", ENV_ID,
        overrides=[*SMALL_RUN, "n_timesteps:600", "total_queries:60",
                   "teachers:[{name: A, weights: [0.8, 0.2]}, {name: B, weights: [0.2, 0.8]},"
                   " {name: C, weights: [0.5, 0.5], start_step: 300}]", "ref_point:[-200, -200, -200]"],
    )  # fmt: skip
    fpbrl = FPbRL(ENV_ID, config, tmp_path / "run", seed=0, verbose=0)
    fpbrl.learn()
    assert fpbrl.active == ["A", "B", "C"] and fpbrl.reward.reward_dim == 3
    assert fpbrl.population.weights.shape == (1, 3) and fpbrl.return_estimate.k == 3
    used = fpbrl.queries_used()
    assert used["A"] == used["B"] == fpbrl.welfare_learner.welfare_queries_used() and 0 < used["C"] < used["A"]
    assert len(fpbrl.results()["fairness"]["ggf_weights"]) == 3
    resumed = load_run(tmp_path / "run", verbose=0)
    assert resumed.queries_used() == used and resumed.reward.reward_dim == 3


def test_fpbrl_rejects_the_oracle_flag(tmp_path: Path) -> None:
    config = load_zoo_config("lemur", ENV_ID, overrides=SMALL_RUN)
    with pytest.raises(ConfigError, match="no oracle variant"):
        FPbRL(ENV_ID, config, tmp_path / "run", oracle=True, verbose=0)


def test_a_welfare_session_interrupted_by_a_crash_is_finished_not_asked_again(tmp_path: Path) -> None:
    env = make_mo_env(ENV_ID)
    buffer = make_filled_buffer()

    def learner(seed: int = 0) -> WelfareRewardLearner:
        return WelfareRewardLearner(
            TeacherPanel(two_teachers()), env.observation_space, env.action_space, tmp_path / "prefs", SMALL_MODEL, 20,
            seed=seed, max_queries_per_call=2,
        )  # fmt: skip

    source = WelfareRewardSource(learner(), queries_per_session=6, total_queries=18, refit_labels=1)
    source.feedback(["A", "B"], 100, buffer)
    # The next session dies after 2 of its 6 welfare queries (the process is killed mid-session).
    dying = learner()
    calls = [0]
    label = dying.welfare_teacher.label

    def killed_after_one_call(*args, **kwargs):
        calls[0] += 1
        if calls[0] > 1:
            raise KeyboardInterrupt
        return label(*args, **kwargs)

    dying.welfare_teacher.label = killed_after_one_call
    with pytest.raises(KeyboardInterrupt):
        dying.collect(buffer, 6, step=200)
    assert list(PreferenceDataset.open(tmp_path / "prefs" / WELFARE).steps).count(200) == 2
    # The resumed run finishes that session: 4 more queries at step 200 (not 6 more).
    resumed = WelfareRewardSource(learner(), queries_per_session=6, total_queries=18, refit_labels=1)
    resumed.feedback(["A", "B"], 200, buffer)
    steps = PreferenceDataset.open(tmp_path / "prefs" / WELFARE).steps.tolist()
    assert steps == [100] * 6 + [200] * 6
