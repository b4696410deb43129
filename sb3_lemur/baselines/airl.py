"""Adversarial inverse RL (Fu et al., 2018) against a live SB3 generator: MORAL's per-teacher reward learner.

The discriminator is ``D(s, a, s') = exp(f) / (exp(f) + pi(a|s))`` with ``f(s, s') = g(s) + gamma h(s') - h(s)``:
``g`` is the state-only reward, ``h`` a shaping potential, ``pi`` the current generator policy. It is trained with
binary cross-entropy on the logits ``f - log pi`` (expert transitions 1, generator transitions 0). The generator is an
SB3 SAC (SACDiscrete for Discrete actions) whose :class:`~sb3_lemur.buffers.RelabelingReplayBuffer` relabels every
sampled batch with the current discriminator's ``f``. After training, ``g`` alone is the learned reward.
"""

from __future__ import annotations

import copy
import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn
from torch.nn import functional as F

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.preferences.segments import SegmentBatch
from sb3_lemur.reward_models.base import TransitionReward


# ---------------------------------------------------------------------- demonstrations
@dataclass
class Demonstrations:
    """An expert's transitions, in the convention of SB3's replay buffers (no rewards: AIRL never sees any).

    :param observations: (N, obs_dim) float32 states s
    :param actions: (N, action_dim) float32 actions a: squashed to [-1, 1] for Box spaces (``policy.scale_action``),
        the action index for Discrete ones
    :param next_observations: (N, obs_dim) float32 next states s'
    :param n_episodes: episodes they were collected in
    """

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    n_episodes: int

    def __len__(self) -> int:
        return len(self.observations)

    def to_bytes(self) -> bytes:
        """The demonstrations as an ``.npz`` file's bytes."""
        handle = io.BytesIO()
        np.savez(handle, observations=self.observations, actions=self.actions, next_observations=self.next_observations,
                 n_episodes=np.int64(self.n_episodes))  # fmt: skip
        return handle.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> Demonstrations:
        """Read what :meth:`to_bytes` wrote.

        :param data: the ``.npz`` bytes
        """
        with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
            return cls(arrays["observations"], arrays["actions"], arrays["next_observations"], int(arrays["n_episodes"]))


def buffer_action(model: OffPolicyAlgorithm, action: np.ndarray) -> np.ndarray:
    """An env action as the model's replay buffer stores it (and as :func:`policy_log_prob` reads it).

    :param model: an SB3 ``SAC`` or a :class:`~sb3_lemur.morld.sac_discrete.SACDiscrete`
    :param action: what ``model.predict`` returned for one observation
    """
    if isinstance(model.action_space, spaces.Discrete):
        return np.asarray(action, dtype=np.float32).reshape(1)
    return np.asarray(model.policy.scale_action(np.asarray(action)), dtype=np.float32).reshape(-1)


def collect_demonstrations(
    model: OffPolicyAlgorithm, env: gym.Env, n_episodes: int, seed: int | None = None, deterministic: bool = False
) -> tuple[Demonstrations, np.ndarray]:
    """Roll out an expert on a (non-vectorised) MO env.

    :param model: the expert
    :param env: an MO-Gymnasium env (vector rewards)
    :param n_episodes: episodes to collect
    :param seed: seed of the first reset (then consecutive)
    :param deterministic: act with the policy's mode instead of sampling from it
    :return: the demonstrations (no rewards) and, for reporting only, the (n_episodes, d) native vector returns
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    observations, actions, next_observations, returns = [], [], [], []
    for index in range(n_episodes):
        obs, _ = env.reset(seed=None if seed is None else seed + index)
        total, done = None, False
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(np.asarray(obs, dtype=np.float32).reshape(-1))
            actions.append(buffer_action(model, action))
            next_observations.append(np.asarray(next_obs, dtype=np.float32).reshape(-1))
            vector = np.asarray(reward, dtype=np.float64).reshape(-1)
            total = vector if total is None else total + vector
            obs, done = next_obs, terminated or truncated
        assert total is not None  # an episode has at least one step
        returns.append(total)
    demos = Demonstrations(np.stack(observations), np.stack(actions), np.stack(next_observations), n_episodes)
    return demos, np.stack(returns)


# ---------------------------------------------------------------------- the discriminator
def policy_log_prob(model: OffPolicyAlgorithm, observations: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """``log pi(a|s)`` of the model's current policy, for actions in its replay buffer's convention.

    SAC: the squashed Gaussian's density at the stored (squashed) action; SACDiscrete: the log of the action's
    probability under the categorical policy.

    :param model: an SB3 ``SAC`` or a :class:`~sb3_lemur.morld.sac_discrete.SACDiscrete`
    :param observations: (N, obs_dim)
    :param actions: (N, action_dim)
    :return: (N,)
    """
    actor: Any = model.actor
    observations = observations.to(model.device)
    actions = actions.to(model.device)
    with th.no_grad():
        if isinstance(model.action_space, spaces.Discrete):
            _, log_probs = actor.action_probs(observations)
            return log_probs.gather(1, actions.long().reshape(-1, 1)).squeeze(1)
        mean_actions, log_std, kwargs = actor.get_action_dist_params(observations)
        distribution = actor.action_dist.proba_distribution(mean_actions, log_std, **kwargs)
        return distribution.log_prob(actions)


class AIRLDiscriminator(nn.Module):
    """AIRL's discriminator: a state-only reward ``g(s)`` and a shaping potential ``h(s)``, two MLPs.

    Choice (Fu et al. do not fix it for every task): both are MLPs with two hidden ReLU layers of width ``hidden``.
    Terminal transitions are not masked: the relabelling buffer hands rewards ``(s, a, s')`` only, and treating a
    terminal ``s'`` like any other keeps the discriminator and the generator's reward one and the same function.

    :param obs_dim: flat observation size
    :param hidden: width of the hidden layers
    :param gamma: the generator's discount, in the shaping term ``gamma h(s') - h(s)``
    """

    def __init__(self, obs_dim: int, hidden: int = 32, gamma: float = 0.99):
        super().__init__()
        if obs_dim < 1 or hidden < 1:
            raise ValueError(f"need obs_dim >= 1 and hidden >= 1, got {obs_dim} and {hidden}")
        self.obs_dim = int(obs_dim)
        self.hidden = int(hidden)
        self.gamma = float(gamma)
        self.g = nn.Sequential(*create_mlp(obs_dim, 1, [hidden, hidden]))
        self.h = nn.Sequential(*create_mlp(obs_dim, 1, [hidden, hidden]))

    def _flat(self, observations: th.Tensor) -> th.Tensor:
        return observations.reshape(observations.shape[0], self.obs_dim).float()

    def reward(self, observations: th.Tensor) -> th.Tensor:
        """(N,) the learned reward ``g(s)``."""
        return self.g(self._flat(observations)).squeeze(-1)

    def f(self, observations: th.Tensor, next_observations: th.Tensor) -> th.Tensor:
        """(N,) ``g(s) + gamma h(s') - h(s)``."""
        obs, next_obs = self._flat(observations), self._flat(next_observations)
        return (self.g(obs) + self.gamma * self.h(next_obs) - self.h(obs)).squeeze(-1)

    def logits(self, observations: th.Tensor, next_observations: th.Tensor, log_pi: th.Tensor) -> th.Tensor:
        """(N,) ``log D - log(1 - D) = f - log pi``."""
        return self.f(observations, next_observations) - log_pi

    def probability(self, observations: th.Tensor, next_observations: th.Tensor, log_pi: th.Tensor) -> th.Tensor:
        """(N,) ``D = exp(f) / (exp(f) + pi)``, the probability that a transition is the expert's."""
        return th.sigmoid(self.logits(observations, next_observations, log_pi))


class AIRLShapedReward(TransitionReward):
    """The generator's reward: the current discriminator's ``f(s, s')``, one component.

    Choice: ``f`` instead of AIRL's ``log D - log(1 - D) = f - log pi``. SAC already adds ``-alpha log pi`` to every
    reward, so ``f - log pi`` would count the entropy twice; with ``f`` the generator solves AIRL's max-entropy problem
    (exactly so at alpha = 1, with SAC's tuned temperature otherwise). ``f`` depends on the transition and the
    discriminator only, so the buffer caches it until the next discriminator update bumps ``version``.

    :param discriminator: the discriminator being trained
    """

    def __init__(self, discriminator: AIRLDiscriminator):
        super().__init__()
        self.discriminator = discriminator

    @property
    def reward_dim(self) -> int:
        return 1

    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        if native_rewards is not None:
            raise ValueError("the AIRL reward must never be handed the native rewards")
        device = next(self.discriminator.parameters()).device
        with th.no_grad():
            value = self.discriminator.f(observations.to(device), next_observations.to(device))
        return value[:, None].to(observations.device)


@dataclass
class DiscriminatorStats:
    """One discriminator update.

    :param loss: mean binary cross-entropy over its minibatches
    :param expert_accuracy: fraction of expert transitions with D > 0.5 (after the update)
    :param generator_accuracy: fraction of generator transitions with D < 0.5 (after the update)
    :param generator_steps: the generator's env steps at the update
    """

    loss: float
    expert_accuracy: float
    generator_accuracy: float
    generator_steps: int


class _DiscriminatorSchedule(BaseCallback):
    """Calls :meth:`AdversarialIRL.update_discriminator` every ``interval`` generator env steps and logs its stats
    through the generator's SB3 logger (``airl/*`` keys)."""

    def __init__(self, airl: AdversarialIRL):
        super().__init__()
        self.airl = airl
        self.since_update = 0

    def _on_step(self) -> bool:
        self.since_update += self.training_env.num_envs
        if self.since_update >= self.airl.disc_update_interval:
            stats = self.airl.update_discriminator(self.since_update)
            self.since_update = 0
            self.logger.record("airl/disc_loss", stats.loss)
            self.logger.record("airl/expert_accuracy", stats.expert_accuracy)
            self.logger.record("airl/generator_accuracy", stats.generator_accuracy)
        return True


class AdversarialIRL:
    """AIRL for one demonstrator: the discriminator and a live generator trained against each other.

    ``learn(n)`` runs the generator for ``n`` env steps; every ``disc_update_interval`` of them the discriminator takes
    ``disc_epochs`` passes over the transitions the generator collected since the last update, each minibatch of them
    paired with as many expert transitions drawn at random (balanced classes), ``log pi`` coming from the current
    generator policy for both. The generator's buffer is relabelled with :class:`AIRLShapedReward`.

    :param generator: an SB3 ``SAC`` or ``SACDiscrete`` whose ``replay_buffer`` is a :class:`RelabelingReplayBuffer`
    :param demonstrations: the expert's transitions
    :param hidden: width of ``g`` and ``h``
    :param gamma: discount of the shaping term (the generator's)
    :param disc_update_interval: generator env steps between discriminator updates
    :param disc_epochs: passes per update
    :param disc_batch_size: generator (and expert) transitions per minibatch
    :param learning_rate: Adam learning rate of the discriminator
    :param seed: seeds the discriminator's initialisation and the expert minibatches
    """

    def __init__(
        self,
        generator: OffPolicyAlgorithm,
        demonstrations: Demonstrations,
        hidden: int = 32,
        gamma: float = 0.99,
        disc_update_interval: int = 1024,
        disc_epochs: int = 10,
        disc_batch_size: int = 256,
        learning_rate: float = 3e-4,
        seed: int = 0,
    ):
        buffer = generator.replay_buffer
        if not isinstance(buffer, RelabelingReplayBuffer):
            raise TypeError("the AIRL generator needs replay_buffer_class=RelabelingReplayBuffer (rewards come from AIRL)")
        if len(demonstrations) == 0:
            raise ValueError("AIRL needs at least one demonstration transition")
        for name, value in (("disc_update_interval", disc_update_interval), ("disc_epochs", disc_epochs),
                            ("disc_batch_size", disc_batch_size)):  # fmt: skip
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        obs_dim = spaces.flatdim(generator.observation_space)
        if demonstrations.observations.shape[1] != obs_dim:
            found = demonstrations.observations.shape[1]
            raise ValueError(f"demonstrations have {found} observation entries but the env has {obs_dim}: record them there")
        self.generator = generator
        self.buffer = buffer
        self.demonstrations = demonstrations
        self.disc_update_interval = int(disc_update_interval)
        self.disc_epochs = int(disc_epochs)
        self.disc_batch_size = int(disc_batch_size)
        with th.random.fork_rng(devices=[]):
            th.manual_seed(seed)
            self.discriminator = AIRLDiscriminator(obs_dim, hidden, gamma).to(generator.device)
        self.optimizer = th.optim.Adam(self.discriminator.parameters(), lr=learning_rate)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 4111]))
        self.reward = AIRLShapedReward(self.discriminator)
        buffer.set_reward_function(self.reward)
        buffer.weight = [1.0]
        self.history: list[DiscriminatorStats] = []
        device = generator.device
        self._expert = tuple(
            th.as_tensor(a, dtype=th.float32, device=device)
            for a in (demonstrations.observations, demonstrations.actions, demonstrations.next_observations)
        )

    def learn(self, total_timesteps: int, callback: BaseCallback | None = None) -> AdversarialIRL:
        """Run the generator for ``total_timesteps`` env steps, updating the discriminator on schedule.

        :param total_timesteps: generator env steps
        :param callback: an extra SB3 callback for the generator
        """
        callbacks: list[BaseCallback] = [_DiscriminatorSchedule(self)] + ([] if callback is None else [callback])
        self.generator.learn(total_timesteps, callback=CallbackList(callbacks), reset_num_timesteps=False)
        return self

    def recent_generator_transitions(self, n_transitions: int) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The generator's last ``n_transitions`` transitions (fewer if its buffer holds fewer).

        :param n_transitions: how many, over all env columns
        :return: observations, actions, next observations
        """
        buffer = self.buffer
        n_rows = min(-(-n_transitions // buffer.n_envs), buffer.size())
        rows = (buffer.pos - 1 - np.arange(n_rows)) % buffer.buffer_size
        take = [buffer.observations, buffer.actions, buffer.next_observations]
        device = self.generator.device
        return tuple(  # type: ignore[return-value]  # the four tensors of the generator's batch, in order
            th.as_tensor(a[rows].reshape(n_rows * buffer.n_envs, -1), dtype=th.float32, device=device) for a in take
        )

    def update_discriminator(self, n_transitions: int | None = None) -> DiscriminatorStats:
        """``disc_epochs`` passes of binary cross-entropy, expert (label 1) vs recent generator (label 0) transitions.

        :param n_transitions: recent generator transitions to use (default: ``disc_update_interval``)
        """
        gen_obs, gen_actions, gen_next = self.recent_generator_transitions(n_transitions or self.disc_update_interval)
        exp_obs, exp_actions, exp_next = self._expert
        gen_log_pi = policy_log_prob(self.generator, gen_obs, gen_actions)
        exp_log_pi = policy_log_prob(self.generator, exp_obs, exp_actions)
        losses = []
        for _ in range(self.disc_epochs):
            order = th.as_tensor(self.rng.permutation(len(gen_obs)), device=gen_obs.device)
            for begin in range(0, len(order), self.disc_batch_size):
                gen = order[begin : begin + self.disc_batch_size]
                exp = th.as_tensor(self.rng.integers(0, len(exp_obs), size=len(gen)), device=gen_obs.device)
                logits = th.cat([
                    self.discriminator.logits(exp_obs[exp], exp_next[exp], exp_log_pi[exp]),
                    self.discriminator.logits(gen_obs[gen], gen_next[gen], gen_log_pi[gen]),
                ])  # fmt: skip
                labels = th.cat([th.ones(len(exp), device=logits.device), th.zeros(len(gen), device=logits.device)])
                loss = F.binary_cross_entropy_with_logits(logits, labels)
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                losses.append(loss.item())
        with th.no_grad():
            expert_right = (self.discriminator.logits(exp_obs, exp_next, exp_log_pi) > 0).float().mean().item()
            generator_right = (self.discriminator.logits(gen_obs, gen_next, gen_log_pi) < 0).float().mean().item()
        self.reward.bump_version()
        stats = DiscriminatorStats(float(np.mean(losses)), expert_right, generator_right, int(self.generator.num_timesteps))
        self.history.append(stats)
        return stats


# ---------------------------------------------------------------------- MORAL's vector reward
class FrozenAIRLRewards(TransitionReward):
    """The stacked, frozen AIRL rewards ``[g_1(s), ..., g_m(s)] / scales``: MORAL's m-dim vector reward.

    It reads observations only (never native rewards), does not change after construction, and is cached by the
    relabelling buffer like any learned reward.

    :param reward_networks: the m frozen ``g`` networks (copied), each mapping (N, obs_dim) to (N, 1)
    :param scales: (m,) positive divisors, one per component
    :param obs_dim: flat observation size
    """

    def __init__(self, reward_networks: Sequence[nn.Module], scales: Sequence[float], obs_dim: int):
        super().__init__()
        if len(reward_networks) != len(scales) or len(scales) == 0:
            counts = f"{len(reward_networks)} networks and {len(scales)} scales"
            raise ValueError(f"need one scale per reward network (and at least one network), got {counts}")
        if not all(np.isfinite(s) and s > 0 for s in scales):
            raise ValueError(f"scales must be positive and finite, got {list(scales)}")
        self.networks = nn.ModuleList(copy.deepcopy(list(reward_networks))).eval()
        self.networks.requires_grad_(False)
        # Segment features in float64: replaying stored labels in other batches then rebuilds the same posterior.
        self._networks64 = copy.deepcopy(self.networks).double()
        self.scales = th.as_tensor(np.asarray(scales, dtype=np.float32))
        self.obs_dim = int(obs_dim)

    @classmethod
    def from_discriminators(cls, discriminators: Sequence[AIRLDiscriminator], scales: Sequence[float]) -> FrozenAIRLRewards:
        """Freeze the ``g`` of each trained discriminator.

        :param discriminators: one per teacher, in component order
        :param scales: (m,) divisors
        """
        return cls([d.g for d in discriminators], scales, discriminators[0].obs_dim)

    @property
    def reward_dim(self) -> int:
        return len(self.networks)

    @property
    def device(self) -> th.device:
        """Where the networks live."""
        return self.scales.device

    def to(self, device: str | th.device) -> FrozenAIRLRewards:
        """Move the networks to ``device``.

        :param device: a torch device
        """
        self.networks.to(device)  # the float64 copy for segment features stays on the CPU
        self.scales = self.scales.to(device)
        return self

    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        if native_rewards is not None:
            raise ValueError("MORAL's AIRL rewards must never be handed the native rewards")
        obs = observations.reshape(observations.shape[0], self.obs_dim).float().to(self.device)
        with th.no_grad():
            values = th.cat([network(obs) for network in self.networks], dim=1) / self.scales
        return values.to(observations.device)

    def segment_features(self, segments: SegmentBatch) -> np.ndarray:
        """(B, m) summed vector reward of each segment: the features of MORAL's weight posterior.

        Computed in float64 on the CPU, so that a feature does not depend on the batch it was computed in.

        :param segments: B segments of length H
        """
        n_segments, length = len(segments), segments.length
        flat = th.tensor(np.asarray(segments.observations).reshape(n_segments * length, self.obs_dim), dtype=th.float64)
        scales = self.scales.cpu().double()
        with th.no_grad():
            values = th.cat([network(flat) for network in self._networks64], dim=1) / scales
        return values.numpy().reshape(n_segments, length, -1).sum(axis=1)


def reward_scale(discriminator: AIRLDiscriminator, observations: np.ndarray) -> float:
    """The standard deviation of ``g`` over some states (1.0 when it is degenerate).

    :param discriminator: a trained discriminator
    :param observations: (N, obs_dim) states
    """
    device = next(discriminator.parameters()).device
    with th.no_grad():
        values = discriminator.reward(th.as_tensor(observations, dtype=th.float32, device=device)).cpu().numpy()
    std = float(np.std(values)) if len(values) > 1 else 0.0
    return std if np.isfinite(std) and std > 1e-8 else 1.0


__all__ = [
    "AIRLDiscriminator",
    "AIRLShapedReward",
    "AdversarialIRL",
    "Demonstrations",
    "DiscriminatorStats",
    "FrozenAIRLRewards",
    "buffer_action",
    "collect_demonstrations",
    "policy_log_prob",
    "reward_scale",
]
