"""Envelope Q-learning (PbMORL on discrete actions): the envelope target, homotopy, acting, reward path, learning, and
the population LEMUR drives."""

from __future__ import annotations

import copy
import csv
from dataclasses import asdict

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from torch import nn

from sb3_lemur.baselines.envelope import (
    EnvelopePopulation,
    EnvelopeQ,
    envelope_target,
    homotopy_lambda,
)
from sb3_lemur.baselines.settings import EnvelopeConfig
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_mo_env, make_vec_env
from sb3_lemur.morld.evaluation import greedy_action, run_episodes
from sb3_lemur.morld.weights import initial_weights
from sb3_lemur.reward_models import GroundTruthTeacherReward
from sb3_lemur.reward_models.base import TransitionReward

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ENV_ID = "mo-two-goal-point-discrete-v0"
TEACHERS = np.array([[0.8, 0.2], [0.2, 0.8]])
SMALL = dict(
    learning_rate=1e-3, batch_size=32, learning_starts=300, target_update_interval=200, n_weight_samples=4,
    exploration_fraction=0.5, homotopy_steps=1000, net_arch=[64, 64],
)  # fmt: skip

# A hand-built target network: two candidate weights, two actions, two objectives.
W1, W2 = [0.8, 0.2], [0.2, 0.8]
Q_UNDER_W1 = [[1.0, 0.0], [0.0, 1.0]]  # Q_target(s', a, W1) for a = 0, 1
Q_UNDER_W2 = [[2.0, 0.0], [0.0, 0.5]]  # Q_target(s', a, W2)


class TableQ(nn.Module):
    """Q(s, w) read from the table above: the row depends on which of W1 / W2 is given (the state is ignored)."""

    def forward(self, obs: th.Tensor, weights: th.Tensor) -> th.Tensor:
        under_w1 = th.isclose(weights[:, 0], th.tensor(W1[0])).reshape(-1, 1, 1)
        return th.where(under_w1, th.tensor(Q_UNDER_W1), th.tensor(Q_UNDER_W2))


# Q(s, ., w) of three actions and two objectives, the same for every state and weight.
FIXED_Q = th.tensor([[1.0, 0.0], [0.0, 1.0], [0.6, 0.6]])


def make_model(reward=None, env=None, **kwargs) -> EnvelopeQ:
    options = {**SMALL, **kwargs}
    net_arch = options.pop("net_arch")
    env = env if env is not None else make_vec_env(ENV_ID, 1, seed=0)
    reward = reward if reward is not None else GroundTruthTeacherReward(np.eye(2))
    model = EnvelopeQ(
        "MlpPolicy", env, reward_dim=reward.reward_dim, buffer_size=1, gamma=0.9, policy_kwargs=dict(net_arch=net_arch),
        seed=0, device="cpu", **options,
    )  # fmt: skip
    model.replay_buffer = RelabelingReplayBuffer(
        5_000, env.observation_space, env.action_space, "cpu", 1, reward_function=reward
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # train() is also called outside learn()
    return model


def test_envelope_target_is_the_hand_computed_value() -> None:
    weights = th.tensor([W1, W2])
    next_q = th.tensor([Q_UNDER_W1, Q_UNDER_W2]).expand(2, -1, -1, -1)  # (B=2, K=2, A=2, d=2)
    rewards = th.tensor([1.0, -1.0]).expand(2, 2, -1)
    dones = th.tensor([[0.0], [1.0]])
    targets = envelope_target(rewards, next_q, dones, weights, gamma=0.9)
    # Pair W1: the best W1-score over both candidates and actions is 0.8 * 2 = 1.6, from Q_target(s', 0, W2) = [2, 0]
    # (without the envelope over w' it would be [1, 0]); pair W2: 0.8 from Q_target(s', 1, W1) = [0, 1].
    expected_first = [[1.0 + 0.9 * 2.0, -1.0], [1.0, -1.0 + 0.9 * 1.0]]
    np.testing.assert_allclose(targets[0].numpy(), expected_first, atol=1e-6)
    np.testing.assert_allclose(targets[1].numpy(), [[1.0, -1.0], [1.0, -1.0]], atol=1e-6)  # done: no bootstrap

    # The algorithm pairs each transition with each weight and asks its target network in the same way.
    model = make_model()
    model.q_net_target = TableQ()
    next_obs = th.zeros(2, 2)
    via_model = model.envelope_targets(rewards, next_obs, dones, weights)
    np.testing.assert_allclose(via_model.numpy(), targets.numpy(), atol=1e-6)


def test_homotopy_lambda_rises_linearly_and_weighs_the_two_losses() -> None:
    assert [homotopy_lambda(k, 4) for k in (0, 1, 2, 4, 9)] == [0.0, 0.25, 0.5, 1.0, 1.0]
    assert homotopy_lambda(0, 0) == 1.0  # no homotopy: L_B from the start

    model = make_model(homotopy_steps=2)
    collect_random(model.replay_buffer, model.env, 200, seed=0)
    logged = []
    for _ in range(3):
        model.train(gradient_steps=1, batch_size=16)
        values = model.logger.name_to_value
        logged.append(
            (values["train/homotopy_lambda"], values["train/loss"], values["train/vector_loss"], values["train/scalar_loss"])
        )
    assert [round(lam, 6) for lam, *_ in logged] == [0.0, 0.5, 1.0]
    lam0, loss0, vector0, _ = logged[0]
    assert loss0 == pytest.approx(vector0)  # lam = 0: L_A only
    _, loss1, vector1, scalar1 = logged[1]
    assert loss1 == pytest.approx(0.5 * vector1 + 0.5 * scalar1, rel=1e-5)
    _, loss2, _, scalar2 = logged[2]
    assert loss2 == pytest.approx(scalar2)  # lam = 1: L_B only


def test_predict_picks_the_argmax_of_the_weighted_q_values() -> None:
    policy = make_model().policy
    mlp = policy.q_net.q_net
    with th.no_grad():  # a constant network: zero weights, the table above as the output bias (action-major)
        for parameter in mlp.parameters():
            parameter.zero_()
        mlp[-1].bias.copy_(th.cat([FIXED_Q, th.zeros(6, 2)]).flatten())  # the env has 9 actions: the rest score 0
    obs = np.zeros(2, dtype=np.float32)
    policy.set_training_mode(False)
    for weight, best in (([1.0, 0.0], 0), ([0.0, 1.0], 1), ([0.5, 0.5], 2), ([0.7, 0.3], 0)):
        policy.weight = weight
        assert greedy_action(policy, obs) == best
        assert policy.predict(obs, deterministic=True)[0] == best
        view = policy.with_weight(weight)
        assert greedy_action(view, obs) == best
    view = policy.with_weight([0.0, 1.0])
    policy.weight = [1.0, 0.0]
    assert greedy_action(view, obs) == 1  # the view keeps its own weight ...
    assert view.envelope_policy is policy and not list(view.parameters(recurse=False))  # ... and shares the networks
    with pytest.raises(ValueError, match="simplex"):
        policy.weight = [0.7, 0.7]


def test_train_reads_rewards_only_from_the_reward_function(counting_reward) -> None:
    reward = counting_reward(scale=1.0)  # asserts that it is never handed the native rewards
    first = make_model(reward=reward)
    collect_random(first.replay_buffer, first.env, 300, seed=0)
    twin = make_model(reward=reward)
    storage = copy.deepcopy(first.replay_buffer)
    storage.set_reward_function(reward)
    rng = np.random.default_rng(1)
    storage.native_rewards[:] = rng.normal(size=storage.native_rewards.shape) * 100  # ground truth: scrambled
    storage.rewards[:] = rng.normal(size=storage.rewards.shape) * 100  # the env's scalar reward slot: scrambled
    twin.replay_buffer = storage
    changed_reward = counting_reward(scale=3.0)
    changed = make_model(reward=changed_reward)
    changed.replay_buffer = copy.deepcopy(first.replay_buffer)
    changed.replay_buffer.set_reward_function(changed_reward)

    parameters, losses = [], []
    for model in (first, twin, changed):
        np.random.seed(5)  # same batches and weights for all three
        model.train(gradient_steps=5, batch_size=32)
        parameters.append(th.cat([p.detach().flatten() for p in model.q_net.parameters()]))
        losses.append(model.logger.name_to_value["train/loss"])
    assert reward.calls > 0
    th.testing.assert_close(parameters[0], parameters[1], rtol=0, atol=0)
    assert losses[0] == losses[1]
    assert not th.allclose(parameters[0], parameters[2])  # the learned reward does reach the update


def test_collection_weights_exploration_targets_and_learning_starts() -> None:
    env = make_vec_env(ENV_ID, 1, seed=0)
    model = make_model(
        env=env, learning_starts=10_000, target_update_interval=50, exploration_timesteps=1_000,
        exploration_initial_eps=1.0, exploration_final_eps=0.1,
    )  # fmt: skip

    class Record(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.weights: list[np.ndarray] = []

        def _on_step(self) -> bool:
            self.weights.append(self.model.collection_weights[0].copy())
            return True

    with th.no_grad():
        for parameter in model.q_net.parameters():
            parameter.add_(1.0)  # the online network differs from the target until the first hard update
    record = Record()
    model.learn(49, callback=record)
    assert not th.equal(next(model.q_net.parameters()), next(model.q_net_target.parameters()))
    model.learn(201, callback=record, reset_num_timesteps=False)
    assert th.equal(next(model.q_net.parameters()), next(model.q_net_target.parameters()))  # hard copy at step 50
    # One weight per 100-step episode, drawn on the simplex at the episode's start.
    drawn = np.array(record.weights)
    assert len({tuple(w) for w in drawn[:100]}) == 1 and len({tuple(w) for w in drawn[100:200]}) == 1
    assert not np.allclose(drawn[0], drawn[100]) and not np.allclose(drawn[100], drawn[200])
    np.testing.assert_allclose(drawn.sum(axis=1), 1.0, atol=1e-5)
    # Epsilon follows the whole exploration horizon across chunked learn calls: 250 / 1000 steps, half-way to 0.1.
    assert model.exploration_rate == pytest.approx(1.0 + 0.25 * (0.1 - 1.0) / 0.5)
    assert model._n_updates == 0  # 250 transitions < learning_starts

    ready = make_model(learning_starts=200)
    collect_random(ready.replay_buffer, ready.env, 300, seed=0)  # another collector filled the buffer
    ready.learn(10)
    assert ready._n_updates > 0  # learning_starts counts the buffer's transitions, not the model's own steps


class WeightEcho(TransitionReward):
    """A reward conditioned on the sampling weight: it returns the weight itself (never the native rewards)."""

    cacheable = False
    depends_on_weight = True

    @property
    def reward_dim(self) -> int:
        return 2

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        assert native_rewards is None and member_weights is not None
        return member_weights.expand(observations.shape[0], -1).clone()


def test_a_weight_conditioned_reward_is_evaluated_per_pair() -> None:
    model = make_model(reward=WeightEcho())
    collect_random(model.replay_buffer, model.env, 50, seed=0)
    batch = model._sample_transitions(model.replay_buffer, 3)
    weights = np.array([[0.9, 0.1], [0.3, 0.7]], dtype=np.float32)
    rewards = model._pair_rewards(model.replay_buffer, batch, weights)
    assert rewards.shape == (3, 2, 2)
    np.testing.assert_allclose(rewards.numpy(), np.broadcast_to(weights, (3, 2, 2)), atol=1e-6)
    model.train(gradient_steps=2, batch_size=8)
    assert model._n_updates == 2


def test_discrete_actions_and_a_relabelling_buffer_only() -> None:
    discrete_env = make_vec_env(ENV_ID, 1, seed=0)
    with pytest.raises(ValueError, match="RelabelingReplayBuffer"):
        EnvelopeQ("MlpPolicy", discrete_env, reward_dim=2, replay_buffer_class=ReplayBuffer)
    with pytest.raises(ValueError, match="reward_dim"):
        EnvelopeQ("MlpPolicy", discrete_env)
    box_env = make_vec_env("mo-two-goal-point-v0", 1, seed=0)
    with pytest.raises(ValueError, match="Discrete action space"):
        EnvelopeQ("MlpPolicy", box_env, reward_dim=2)
    with pytest.raises(ValueError, match="Discrete action space"):
        EnvelopePopulation(box_env, GroundTruthTeacherReward(np.eye(2)), make_mo_env("mo-two-goal-point-v0"))


def _scalarised_return(model_like, weight: list[float], n_episodes: int = 3) -> tuple[float, float]:
    """Mean w-scalarised native return and mean final x of deterministic episodes."""
    episodes = run_episodes(model_like, make_mo_env(ENV_ID), n_episodes, seed=100)
    returns = [float(episode.native_rewards.sum(0) @ np.asarray(weight)) for episode in episodes]
    return float(np.mean(returns)), float(np.mean([episode.next_observations[-1, 0] for episode in episodes]))


def test_short_run_learns_weight_dependent_behaviour_with_the_oracle() -> None:
    model = make_model()  # Oracle: identity teacher weights, i.e. the native objectives
    model.learn(2_000)
    env = make_mo_env(ENV_ID)
    env.action_space.seed(0)
    random_returns = []
    for index in range(3):
        env.reset(seed=100 + index)
        total, done = np.zeros(2), False
        while not done:
            _, vector, terminated, truncated, _ = env.step(env.action_space.sample())
            total, done = total + vector, terminated or truncated
        random_returns.append(total)
    random_mean = np.mean(random_returns, axis=0)

    class Acting:
        def __init__(self, weight: list[float]) -> None:
            self.policy = model.policy.with_weight(weight)

    towards_a, towards_b = [0.9, 0.1], [0.1, 0.9]
    return_a, final_x_a = _scalarised_return(Acting(towards_a), towards_a)
    return_b, final_x_b = _scalarised_return(Acting(towards_b), towards_b)
    assert return_a > float(random_mean @ towards_a) + 30.0
    assert return_b > float(random_mean @ towards_b) + 30.0
    assert final_x_a < -0.2 and final_x_b > 0.2  # goal A is at x = -0.6, goal B at x = +0.6


def make_population(tmp_path, **kwargs) -> EnvelopePopulation:
    envelope = {**asdict(EnvelopeConfig()), **SMALL, "learning_starts": 100}
    options = dict(
        pop_size=3, exchange_every=500, gamma=0.9, teacher_weights=TEACHERS, teacher_names=["a", "b"],
        ref_point=[-200.0, -200.0], objective_names=["goal_a", "goal_b"], envelope_kwargs=envelope, seed=0,
        log_dir=tmp_path, log_formats=["csv"], buffer_size=5_000, total_timesteps=2_000, device="cpu",
    )  # fmt: skip
    options.update(kwargs)
    return EnvelopePopulation(
        make_vec_env(ENV_ID, 1, seed=0), GroundTruthTeacherReward(np.eye(2)), make_mo_env(ENV_ID), **options
    )


def test_population_turn_report_and_checkpoint_round_trip(tmp_path) -> None:
    population = make_population(tmp_path / "run")
    assert population.m == 2 and population.pop_size == 3
    np.testing.assert_allclose(population.weights, initial_weights(2, 3, seed=0))
    assert population.model.replay_buffer is population.storage
    assert population.train_turn(500) is True
    assert population.num_timesteps == population.model.num_timesteps == 500
    assert population.model._n_updates > 0
    report = population.report()
    for key in ("env_steps", "weights", "learned_front", "front", "front_discounted", "hypervolume", "sparsity", "eum"):
        assert key in report, key
    assert np.asarray(report["front"]).shape == (3, 2)  # ground-truth teacher-utility space
    np.testing.assert_allclose(report["weights"], population.weights)  # fixed: no PSA
    with open(tmp_path / "run" / "progress.csv") as handle:
        assert "validation/hypervolume" in next(csv.reader(handle))
    with open(tmp_path / "run" / "envelope" / "progress.csv") as handle:
        assert "train/loss" in next(csv.reader(handle))

    population.save(tmp_path / "checkpoint")
    restored = make_population(tmp_path / "restored")
    restored.load_members(tmp_path / "checkpoint")
    assert restored.num_timesteps == 500 and restored.model.num_timesteps == 500
    observations = np.random.default_rng(0).uniform(-1, 1, size=(50, 2)).astype(np.float32)
    for before, after in zip(population.members, restored.members):
        np.testing.assert_array_equal(before.predict(observations)[0], after.predict(observations)[0])
    assert restored.members[0].predict(observations[0], deterministic=True)[0].shape == ()
    assert restored.train_turn(100) and restored.num_timesteps == 600


def test_population_keeps_the_reward_dimension() -> None:
    population = make_population(None)
    population.set_reward_function(GroundTruthTeacherReward(np.eye(2)), weights=[[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    np.testing.assert_allclose(population.members[0].weight, [1.0, 0.0])
    with pytest.raises(ValueError, match="keep the reward's dimension"):
        population.set_reward_function(GroundTruthTeacherReward(np.ones((3, 2)) / 2))
    with pytest.raises(ValueError, match="unknown envelope setting 'tau'"):
        make_population(None, envelope_kwargs={"tau": 0.5})
