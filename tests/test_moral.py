"""MORAL: the Bradley-Terry weight posterior, volume removal, AIRL, and the whole baseline end to end with resume."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from mo_gymnasium.wrappers import LinearReward
from scipy.stats import spearmanr
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from torch import nn

from sb3_lemur.algorithms import load_run
from sb3_lemur.baselines.airl import (
    AdversarialIRL,
    AIRLDiscriminator,
    AIRLShapedReward,
    Demonstrations,
    FrozenAIRLRewards,
    policy_log_prob,
)
from sb3_lemur.baselines.moral import MORAL, MoralStages
from sb3_lemur.baselines.weight_posterior import (
    BradleyTerryWeightPosterior,
    select_volume_removal_query,
    volume_removal_scores,
)
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import ConfigError, load_zoo_config
from sb3_lemur.env_util import make_mo_env, make_vec_env
from sb3_lemur.envs.two_goal_point import GOAL_A, GOAL_B, TwoGoalPointEnv
from sb3_lemur.morld.members import make_member
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.train import main as train_main

ENV_ID = "mo-two-goal-point-v0"
TEACHERS = np.array([[0.8, 0.2], [0.2, 0.8]])
# Tiny budgets: every stage runs, none learns much. 200 explorer steps, 2 x (200 expert + 200 AIRL) steps, 400 MORL.
TINY = [
    "n_timesteps:400", "explorer_steps:200", "population.exchange_every:200", "checkpoint_freq:0",
    "explorer.learning_starts:100", "member.net_arch:[32,32]", "member.batch_size:64",
    "moral.expert_steps:200", "moral.expert_learning_starts:100", "moral.expert_batch_size:64",
    "moral.expert_net_arch:[32,32]", "moral.demo_episodes:2", "moral.airl_generator_steps:200",
    "moral.airl_generator_learning_starts:100", "moral.airl_disc_update_interval:100", "moral.airl_generator_batch:64",
    "moral.airl_disc_batch:64", "moral.airl_generator_net_arch:[32,32]", "moral.query_interval:40",
    "moral.active_queries:8", "moral.candidate_pairs:16", "moral.posterior_particles:200",
]  # fmt: skip
GENERATOR_KWARGS = dict(
    learning_rate=1e-3, batch_size=128, gamma=0.99, policy_kwargs=dict(net_arch=[64, 64]), device="cpu", verbose=0,
    replay_buffer_class=RelabelingReplayBuffer,
)  # fmt: skip


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def scripted_demonstrations(weight: np.ndarray, n_episodes: int) -> Demonstrations:
    """The env's known optimal policy for ``weight`` (heads for ``w_A gA + w_B gB``), as AIRL demonstrations."""
    env = make_mo_env(ENV_ID)
    observations, actions, next_observations = [], [], []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=episode)
        done = False
        while not done:
            action = TwoGoalPointEnv.optimal_action(obs, weight)
            next_obs, _, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            next_observations.append(next_obs)
            obs, done = next_obs, terminated or truncated
    return Demonstrations(*(np.asarray(a, dtype=np.float32) for a in (observations, actions, next_observations)), n_episodes)


# ---------------------------------------------------------------------- the weight posterior
def test_posterior_two_labels_match_the_hand_computed_posterior() -> None:
    posterior = BradleyTerryWeightPosterior(np.array([[1.0, 0.0], [0.0, 1.0]]), beta=2.0)
    np.testing.assert_allclose(posterior.mean(), [0.5, 0.5])
    # Second segment better on objective 0, second preferred: P = sigmoid(2) under (1, 0), sigmoid(0) under (0, 1).
    posterior.update(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([1.0]))
    expected = np.array([sigmoid(2.0), 0.5]) / (sigmoid(2.0) + 0.5)
    np.testing.assert_allclose(posterior.weights, expected, rtol=1e-12)
    np.testing.assert_allclose(posterior.mean(), expected, rtol=1e-12)  # the particles are the simplex corners
    # Second segment better on objective 1, first preferred: P(first) = sigmoid(0) under (1, 0), sigmoid(-2) under (0, 1).
    posterior.update(np.array([[0.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([0.0]))
    unnormalised = np.array([sigmoid(2.0) * 0.5, 0.5 * sigmoid(-2.0)])
    np.testing.assert_allclose(posterior.weights, unnormalised / unnormalised.sum(), rtol=1e-12)
    np.testing.assert_allclose(posterior.mean(), [sigmoid(2.0), sigmoid(-2.0)], rtol=1e-12)  # sigmoid(2)+sigmoid(-2)=1


def test_a_tie_averages_both_log_likelihoods_and_favours_indifferent_weights() -> None:
    particles = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    posterior = BradleyTerryWeightPosterior(particles, beta=1.0)
    posterior.update(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([0.5]))
    z = np.array([1.0, 0.0, 0.5])  # w . (phi1 - phi0) per particle
    unnormalised = np.array([math.sqrt(sigmoid(v) * sigmoid(-v)) for v in z])
    np.testing.assert_allclose(posterior.weights, unnormalised / unnormalised.sum(), rtol=1e-12)
    assert np.argmax(posterior.weights) == 1  # the particle that does not care about objective 0
    np.testing.assert_allclose(posterior.mean(), unnormalised @ particles / unnormalised.sum(), rtol=1e-12)


def test_posterior_concentrates_on_a_scripted_teachers_weight() -> None:
    truth = np.array([0.7, 0.3])
    rng = np.random.default_rng(0)
    posterior = BradleyTerryWeightPosterior.from_dirichlet(2, 2000, beta=5.0, seed=0)
    prior_ess = posterior.effective_sample_size()
    phi0, phi1 = rng.normal(size=(400, 2)), rng.normal(size=(400, 2))
    labels = (rng.random(400) < 1.0 / (1.0 + np.exp(-5.0 * (phi1 - phi0) @ truth))).astype(float)
    for i in range(400):
        posterior.update(phi0[i : i + 1], phi1[i : i + 1], labels[i : i + 1])
    assert np.abs(posterior.mean() - truth).max() < 0.05, posterior.mean()
    assert posterior.effective_sample_size() < prior_ess / 10
    # Replaying the same labels at once, in another order, gives the same posterior (what a resumed run relies on).
    replayed = BradleyTerryWeightPosterior.from_dirichlet(2, 2000, beta=5.0, seed=0)
    order = rng.permutation(400)
    replayed.update(phi0[order], phi1[order], labels[order])
    np.testing.assert_allclose(replayed.weights, posterior.weights, atol=1e-10)


def test_posterior_rejects_bad_input() -> None:
    posterior = BradleyTerryWeightPosterior.from_dirichlet(2, 10)
    with pytest.raises(ValueError, match="labels must be 0, 0.5 or 1"):
        posterior.update(np.zeros((1, 2)), np.ones((1, 2)), np.array([np.nan]))
    with pytest.raises(ValueError, match=r"phi0 must have shape \(B, 2\)"):
        posterior.update(np.zeros((1, 3)), np.ones((1, 3)), np.array([1.0]))
    with pytest.raises(ValueError, match="on the simplex"):
        BradleyTerryWeightPosterior(np.array([[0.6, 0.6]]))


# ---------------------------------------------------------------------- volume removal
def test_volume_removal_picks_the_hand_computed_pair_and_skips_agreed_ones() -> None:
    posterior = BradleyTerryWeightPosterior(np.array([[1.0, 0.0], [0.0, 1.0]]), log_weights=np.log([0.75, 0.25]))
    phi0 = np.zeros((3, 2))
    phi1 = np.array([[3.0, 3.0], [1.0, -1.0], [-1.0, 2.0]])
    expected_preference = np.array([
        sigmoid(3.0),  # both particles prefer the second segment: the posterior already agrees
        0.75 * sigmoid(1.0) + 0.25 * sigmoid(-1.0),
        0.75 * sigmoid(-1.0) + 0.25 * sigmoid(2.0),
    ])  # fmt: skip
    scores = np.minimum(expected_preference, 1 - expected_preference)
    np.testing.assert_allclose(volume_removal_scores(posterior, phi0, phi1), scores, rtol=1e-12)
    assert select_volume_removal_query(posterior, phi0, phi1) == 2 == int(np.argmax(scores))
    # With the agreed pair alone and a split one, the split one is asked.
    assert select_volume_removal_query(posterior, phi0[:2], phi1[:2]) == 1


# ---------------------------------------------------------------------- AIRL
def test_discriminator_formulas_on_a_hand_case() -> None:
    discriminator = AIRLDiscriminator(obs_dim=1, hidden=4, gamma=0.5)
    discriminator.g = nn.Linear(1, 1)  # g(s) = s
    discriminator.h = nn.Linear(1, 1)  # h(s) = 2 s + 1
    with th.no_grad():
        discriminator.g.weight.fill_(1.0)
        discriminator.g.bias.fill_(0.0)
        discriminator.h.weight.fill_(2.0)
        discriminator.h.bias.fill_(1.0)
    s, s_next, log_pi = th.tensor([[1.0]]), th.tensor([[3.0]]), th.log(th.tensor([0.25]))
    f = 1.0 + 0.5 * 7.0 - 3.0  # g(s) + gamma h(s') - h(s)
    assert discriminator.f(s, s_next).item() == pytest.approx(f)
    assert discriminator.reward(s).item() == pytest.approx(1.0)
    assert discriminator.logits(s, s_next, log_pi).item() == pytest.approx(f - math.log(0.25))
    assert discriminator.probability(s, s_next, log_pi).item() == pytest.approx(math.exp(f) / (math.exp(f) + 0.25))
    shaped = AIRLShapedReward(discriminator)(s, th.zeros(1, 2), s_next)
    assert shaped.shape == (1, 1) and shaped.item() == pytest.approx(f)  # the generator's reward: f, SAC adds entropy


@pytest.mark.parametrize("env_id", [ENV_ID, "mo-two-goal-point-discrete-v0"])
def test_policy_log_prob_matches_the_policy(env_id: str, one_torch_thread) -> None:
    model = make_member(make_vec_env(env_id, 1, seed=0), buffer_size=10, seed=0, device="cpu")
    obs = th.as_tensor(np.random.default_rng(0).uniform(-1, 1, size=(16, 2)), dtype=th.float32)
    if "discrete" in env_id:
        actions = th.arange(16).remainder(9).float().reshape(-1, 1)
        expected = model.actor.action_probs(obs)[1].gather(1, actions.long()).squeeze(1)
    else:
        with th.no_grad():
            actions, expected = model.actor.action_log_prob(obs)
    np.testing.assert_allclose(policy_log_prob(model, obs, actions).numpy(), expected.detach().numpy(), rtol=1e-3, atol=1e-3)


class ScrambledNativeReward(gym.Wrapper):
    """Replaces the MO env's native vector reward by an unrelated one (the AIRL path must not notice)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, -7.0 * np.asarray(reward) + 3.0, terminated, truncated, info


def short_airl(scramble: bool) -> AdversarialIRL:
    def make() -> gym.Env:
        env = make_mo_env(ENV_ID)
        return Monitor(LinearReward(ScrambledNativeReward(env) if scramble else env, weight=np.ones(2, dtype=np.float32)))

    venv = DummyVecEnv([make])
    venv.seed(3)
    generator = make_member(venv, buffer_size=300, learning_starts=50, seed=3, **GENERATOR_KWARGS)
    airl = AdversarialIRL(generator, scripted_demonstrations(TEACHERS[0], 1), disc_update_interval=50, disc_batch_size=32,
                          learning_rate=1e-3, seed=3)  # fmt: skip
    return airl.learn(150)


def test_the_airl_reward_path_never_sees_native_rewards(one_torch_thread) -> None:
    plain, scrambled = short_airl(False), short_airl(True)
    assert not np.allclose(plain.buffer.native_rewards[:150], scrambled.buffer.native_rewards[:150])  # they differ...
    for (name, a), b in zip(plain.discriminator.state_dict().items(), scrambled.discriminator.state_dict().values()):
        assert th.equal(a, b), name  # ...and nothing the discriminator or the generator learnt does
    for a, b in zip(plain.generator.policy.parameters(), scrambled.generator.policy.parameters()):
        assert th.equal(a, b)
    assert len(plain.history) == 3 and plain.reward.version == 3  # one update per 50 steps, each bumps the cache version
    with pytest.raises(ValueError, match="never be handed the native rewards"):
        plain.reward(th.zeros(1, 2), th.zeros(1, 2), th.zeros(1, 2), native_rewards=th.zeros(1, 2))
    frozen = FrozenAIRLRewards.from_discriminators([plain.discriminator], [1.0])
    assert frozen.uses_ground_truth is False and frozen.cacheable
    with pytest.raises(ValueError, match="never be handed the native rewards"):
        frozen(th.zeros(1, 2), th.zeros(1, 2), th.zeros(1, 2), native_rewards=th.zeros(1, 2))


def test_adversarial_airl_ranks_states_near_the_experts_goal_higher(one_torch_thread) -> None:
    weight = TEACHERS[1]
    generator = make_member(make_vec_env(ENV_ID, 1, seed=11), buffer_size=1000, learning_starts=200, seed=11,
                            **GENERATOR_KWARGS)  # fmt: skip
    airl = AdversarialIRL(generator, scripted_demonstrations(weight, 5), disc_update_interval=200, disc_epochs=10,
                          disc_batch_size=128, learning_rate=1e-3, seed=1)  # fmt: skip
    airl.learn(1000)
    assert [stats.generator_steps for stats in airl.history] == [200, 400, 600, 800, 1000]
    last = airl.history[-1]
    assert last.expert_accuracy > 0.9 and last.generator_accuracy > 0.5  # it tells the expert from the live generator
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 21), np.linspace(-1, 1, 21)), axis=-1).reshape(-1, 2)
    learned = airl.discriminator.reward(th.as_tensor(grid, dtype=th.float32)).detach().numpy()
    distances = np.stack([((grid - GOAL_A) ** 2).sum(1), ((grid - GOAL_B) ** 2).sum(1)], axis=1)
    own, other = spearmanr(learned, -distances @ weight).statistic, spearmanr(learned, -distances @ TEACHERS[0]).statistic
    assert own > 0.5 and own > other, (own, other)  # g follows this teacher's utility, more than the other teacher's


# ---------------------------------------------------------------------- MORAL end to end
def tiny_config(*extra: str):
    return load_zoo_config("lemur", ENV_ID, overrides=[*TINY, *extra])


@pytest.mark.parametrize("env_id", [ENV_ID, "mo-two-goal-point-discrete-v0"])  # SAC and SACDiscrete everywhere
def test_moral_end_to_end_writes_strict_results(tmp_path: Path, env_id: str, one_torch_thread) -> None:
    conf = Path(__file__).resolve().parents[1] / "zoo_configs" / "lemur.yml"
    results = train_main(["--algo", "moral", "--env", env_id, "-conf", str(conf), "-f", str(tmp_path), "--verbose", "0",
                          "--no-plots", "-params", *TINY])  # fmt: skip
    run_dir = tmp_path / "moral" / f"{env_id}_1"
    saved = json.loads((run_dir / "results.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-strict {c}"))
    assert saved == json.loads(json.dumps(results))
    assert saved["algo"] == "moral" and saved["env_steps"] == 400 and saved["explorer_steps"] == 200
    assert saved["hypervolume"] is not None and saved["hypervolume"] >= 0 and len(saved["final_members"]["front"]) == 1
    # One query per 40 MORL steps from step 40, round robin: 8 labels by step 320, 4 per teacher, then the budget is spent.
    assert saved["queries_per_teacher"] == {"A": 4, "B": 4}
    history = saved["moral_weight_history"]
    assert [step for step, _ in history] == [0, 40, 80, 120, 160, 200, 240, 280, 320]
    assert history[-1][1] == saved["moral_weights"] == pytest.approx(saved["weights"][0], abs=1e-6)
    assert sum(saved["moral_weights"]) == pytest.approx(1.0)
    assert set(saved["moral_expert_utility"]) == {"A", "B"} and set(saved["moral_airl"]) == {"A", "B"}
    files = {p.name for p in (run_dir / "checkpoint" / "moral").iterdir()}
    assert files == {f"{kind}_{t}.{ext}" for t in "AB" for kind, ext in
                     (("expert", "zip"), ("demos", "npz"), ("generator", "zip"), ("discriminator", "pt"))}  # fmt: skip
    assert len(PreferenceDataset.open(run_dir / "preferences" / "A")) == 4


class SimulatedCrash(Exception):
    """Stands for a kill: nothing after it runs, what is on disk stays."""


class CrashAfterLabels(BaseCallback):
    """Raises once ``n_labels`` labels are stored (a crash in the MORL stage, before any MORL checkpoint)."""

    def __init__(self, moral: MORAL, n_labels: int):
        super().__init__()
        self.moral, self.n_labels = moral, n_labels

    def _on_step(self) -> bool:
        if sum(self.moral.queries_used().values()) >= self.n_labels:
            raise SimulatedCrash
        return True


def test_moral_resumes_after_the_pre_morl_stage_without_retraining_or_losing_labels(
    tmp_path: Path, monkeypatch, one_torch_thread
) -> None:
    config = tiny_config("n_timesteps:300", "population.exchange_every:300")
    moral = MORAL(ENV_ID, config, tmp_path, seed=0, verbose=0)
    with pytest.raises(SimulatedCrash):
        moral.learn(callback=CrashAfterLabels(moral, 3))
    assert moral.queries_used() == {"A": 2, "B": 1}  # asked at steps 40, 80, 120: on disk, not in any checkpoint
    posterior_before = moral.posterior.weights.copy()
    state = json.loads((tmp_path / "checkpoint" / "lemur.json").read_text())
    assert not state["has_population"] and len(state["extra"]["artefacts"]) == 8  # the pre-MORL stage's last checkpoint

    def no_retraining(*args, **kwargs):
        raise AssertionError("a resumed MORAL must not retrain its experts or AIRL rewards")

    monkeypatch.setattr(MoralStages, "_train_expert", no_retraining)
    monkeypatch.setattr(MoralStages, "_train_airl", no_retraining)
    resumed = load_run(tmp_path, verbose=0)
    assert isinstance(resumed, MORAL) and resumed.queries_used() == {"A": 2, "B": 1}
    np.testing.assert_allclose(resumed.posterior.weights, posterior_before, rtol=1e-9)  # rebuilt from the stored labels
    assert [step for step, _ in resumed.weight_history] == [0, 40, 80, 120]
    assert resumed.last_feedback_step == 120
    for a, b in zip(moral.reward.networks, resumed.reward.networks):  # the frozen rewards trained before the crash
        assert all(th.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    resumed.learn()
    results = resumed.results()
    # The MORL stage restarts at 0 with the labels it had; queries go on from step 120 + 40, round robin, to step 300.
    assert results["env_steps"] == 300 and results["queries_per_teacher"] == {"A": 4, "B": 3}
    assert [step for step, _ in results["moral_weight_history"]] == [0, 40, 80, 120, 160, 200, 240, 280]
    assert len(PreferenceDataset.open(tmp_path / "preferences" / "A")) == 4
    assert json.dumps(results, allow_nan=False) and results["hypervolume"] is not None
    # The member's rewards are the frozen AIRL ones: scrambling the stored ground truth changes nothing it samples.
    buffer, weight = resumed.buffer, resumed.population.weights[0]
    assert isinstance(buffer.reward_function, FrozenAIRLRewards)
    np.random.seed(0)  # noqa: NPY002  (SB3 buffers sample from the global generator)
    before = buffer.view(weight).sample(64).rewards
    buffer.native_rewards[:] = 1e3
    buffer.cache_versions.fill(-1)
    np.random.seed(0)  # noqa: NPY002
    th.testing.assert_close(buffer.view(weight).sample(64).rewards, before, rtol=1e-5, atol=1e-6)  # float32 re-evaluation


def test_a_crash_inside_the_pre_morl_stage_redoes_only_the_unfinished_piece(tmp_path: Path, monkeypatch, one_torch_thread):
    config = tiny_config("moral.expert_steps:150", "moral.airl_generator_steps:150")
    moral = MORAL(ENV_ID, config, tmp_path, seed=1, verbose=0)
    calls: list[str] = []
    crashed: list[bool] = []
    original = {"expert": MoralStages._train_expert, "airl": MoralStages._train_airl}

    def recorded(kind: str):
        def train(self: MoralStages, run: MORAL, index: int, name: str) -> None:
            calls.append(f"{kind} {name}")
            if kind == "airl" and name == "B" and not crashed:
                crashed.append(True)
                raise SimulatedCrash
            original[kind](self, run, index, name)

        return train

    monkeypatch.setattr(MoralStages, "_train_expert", recorded("expert"))
    monkeypatch.setattr(MoralStages, "_train_airl", recorded("airl"))
    with pytest.raises(SimulatedCrash):
        moral.learn()
    assert calls == ["expert A", "expert B", "airl A", "airl B"]
    state = json.loads((tmp_path / "checkpoint" / "lemur.json").read_text())
    assert state["extra"]["artefacts"] == sorted(
        ["expert_A.zip", "demos_A.npz", "expert_B.zip", "demos_B.npz", "generator_A.zip", "discriminator_A.pt"]
    )
    resumed = load_run(tmp_path, verbose=0)
    assert resumed.reward is None and resumed.population is None
    calls.clear()
    resumed.learn(total_timesteps=0)  # finishes the pre-MORL stage only
    assert calls == ["airl B"] and isinstance(resumed.reward, FrozenAIRLRewards) and resumed.reward.reward_dim == 2


def test_moral_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="must have start_step 0"):
        MORAL(ENV_ID, tiny_config("teachers:[{name: A, weights: [0.8, 0.2]}, {name: B, weights: [0.2, 0.8], "
                                  "start_step: 100}]"), tmp_path, verbose=0)  # fmt: skip
    with pytest.raises(ConfigError, match=r"moral\.bt_beta must be > 0"):
        tiny_config("moral.bt_beta:0")
    with pytest.raises(ConfigError, match=r"moral\.demo_episodes must be >= 1"):
        tiny_config("moral.demo_episodes:0")
    with pytest.raises(ConfigError, match="unknown algo 'lemur' for MORAL"):
        MORAL(ENV_ID, tiny_config(), tmp_path, verbose=0, algo="lemur")


def test_labels_asked_after_the_last_checkpoint_are_replayed_on_resume_not_asked_again(
    tmp_path: Path, one_torch_thread
) -> None:
    # A MORL checkpoint at step 200; the run dies after the labels of steps 240 and 280 were stored.
    config = tiny_config("checkpoint_freq:200")
    moral = MORAL(ENV_ID, config, tmp_path, seed=0, verbose=0)
    with pytest.raises(SimulatedCrash):
        moral.learn(callback=CrashAfterLabels(moral, 7))
    state = json.loads((tmp_path / "checkpoint" / "lemur.json").read_text())
    assert state["has_population"] and state["num_timesteps"] < 280  # the checkpoint holds neither label
    stored = {name: PreferenceDataset.open(tmp_path / "preferences" / name) for name in "AB"}
    before = {name: (data.steps.tolist(), data.observations0.copy()) for name, data in stored.items()}
    assert sorted(before["A"][0] + before["B"][0]) == [40, 80, 120, 160, 200, 240, 280]
    resumed = load_run(tmp_path, verbose=0)
    assert resumed.last_feedback_step == 280 and resumed.queries_used() == {"A": 4, "B": 3}
    resumed.learn()
    results = resumed.results()
    # The resumed run asks only the one label left of its 8, at step 320, as an uninterrupted run does.
    assert results["queries_per_teacher"] == {"A": 4, "B": 4}
    assert [step for step, _ in results["moral_weight_history"]] == [0, 40, 80, 120, 160, 200, 240, 280, 320]
    for name, (steps, observations) in before.items():
        data = PreferenceDataset.open(tmp_path / "preferences" / name)
        assert data.steps.tolist()[: len(steps)] == steps and len(set(data.steps.tolist())) == len(data)
        np.testing.assert_array_equal(data.observations0[: len(steps)], observations)  # the same pairs, kept as asked
