"""Envelope Q-learning (PbMORL's optimiser on discrete actions) as an SB3 algorithm, and the population LEMUR drives.

Envelope Q-learning is from R. Yang, X. Sun and K. Narasimhan, "A Generalized Algorithm for Multi-Objective
Reinforcement Learning and Policy Adaptation", NeurIPS 2019 (https://arxiv.org/abs/1908.08342). One network
Q(s, w) -> R^{|A| x d}, conditioned on a preference weight w on the d-simplex, learns the vector values of every
linear trade-off at once. Each gradient step samples N_w weights and pairs every transition of the batch with every
weight; the target of a pair (transition i, weight w) is the *envelope*

    y = r + gamma (1 - done) Q_target(s', a*, w*),
    (a*, w*) = argmax over a' and over the sampled w' of w . Q_target(s', a', w'),

and the loss moves along a homotopy from the vector loss L_A = mean ||y - Q(s, a, w)||^2 to the scalar loss
L_B = mean |w . y - w . Q(s, a, w)|: loss = (1 - lam) L_A + lam L_B.

Rewards come only from the learned vector reward, through ``RelabelingReplayBuffer.vector_rewards`` (never the
native rewards, never the env's scalar reward), so the invariant of the project holds here too.

Choices where the paper is silent (each one ours):

- Network: an MLP over the concatenation of the observation features and w, with ``|A| * d`` outputs.
- Weights: Dirichlet(1) (uniform on the simplex), drawn per batch for training and per episode for collection;
  the envelope's candidate set is the batch's own N_w weights (as in the paper's algorithm).
- lam = min(1, k / homotopy_steps) at the k-th gradient step (counting from 0 over the whole run); 0 steps is L_B.
- Targets: hard copies every ``target_update_interval`` env steps (DQN's convention); gradients are clipped to
  norm ``max_grad_norm`` = 10 (SB3 DQN's default).
- Exploration: epsilon-greedy with SB3's linear schedule; epsilon is drawn per env, and each env column acts with its
  own collection weight, redrawn when its episode starts. The schedule spans ``exploration_timesteps`` env steps
  when given (LEMUR's MORL budget): SB3's own progress restarts with every chunked ``learn`` call.
- ``learning_starts`` counts transitions in the (shared) buffer, which may come from LEMUR's pre-training explorer.
- A reward conditioned on the sampling weight (``depends_on_weight``) is evaluated per (transition, weight) pair.
"""

from __future__ import annotations

import json
import os
from dataclasses import fields
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_lemur.atomic_io import torch_save_atomically, write_atomically
from sb3_lemur.baselines.settings import EnvelopeConfig
from sb3_lemur.buffers import MemberBufferView, RelabelingReplayBuffer
from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.evaluation import MemberEvaluation
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.morld.weights import initial_weights
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import check_weight

DISCRETE_ONLY_MESSAGE = (
    "Envelope Q-learning takes an argmax over actions and needs a Discrete action space; {env} has {space}: "
    "use a MORL/D population (MORLDPopulation) for continuous actions"
)


def _describe_env(env: Any) -> str:
    """A short name of an env for messages: its id where known."""
    if isinstance(env, spaces.Space):
        return "the env"
    spec = env.get_attr("spec", [0])[0] if isinstance(env, VecEnv) else getattr(env, "spec", None)
    return spec.id if spec is not None else type(env).__name__


def check_discrete(env: Any) -> None:
    """A one-line ``ValueError`` unless ``env`` (Gymnasium env, VecEnv or space) has a Discrete action space.

    :param env: the env or its action space
    """
    space = env if isinstance(env, spaces.Space) else getattr(env, "action_space", None)
    if not isinstance(space, spaces.Discrete):
        raise ValueError(DISCRETE_ONLY_MESSAGE.format(env=_describe_env(env), space=space))


def dirichlet_weights(n: int, dim: int) -> np.ndarray:
    """``n`` weights drawn from Dirichlet(1) on the ``dim``-simplex, (n, dim) float32.

    Drawn from numpy's global generator, which SB3's ``set_random_seed`` seeds and LEMUR's checkpoints restore.

    :param n: how many
    :param dim: d
    """
    return np.random.dirichlet(np.ones(dim), size=n).astype(np.float32)  # noqa: NPY002


def homotopy_lambda(n_updates: int, homotopy_steps: int) -> float:
    """The homotopy coefficient lam of the ``n_updates``-th gradient step: rises linearly from 0 to 1.

    :param n_updates: gradient steps taken before this one
    :param homotopy_steps: gradient steps to reach 1 (0: 1 from the start)
    """
    if homotopy_steps <= 0:
        return 1.0
    return min(1.0, n_updates / homotopy_steps)


def envelope_target(rewards: th.Tensor, next_q: th.Tensor, dones: th.Tensor, weights: th.Tensor, gamma: float) -> th.Tensor:
    """Envelope targets of every (transition, weight) pair.

    For transition i and pair weight w_j, the next vector value is the ``Q_target(s'_i, a', w'_k)`` with the largest
    ``w_j . Q`` over all actions a' and all candidate weights w'_k.

    :param rewards: (B, J, d) vector rewards of each pair
    :param next_q: (B, K, A, d) target-network values ``Q_target(s'_i, a', w'_k)`` of the K candidate weights
    :param dones: (B, 1) or (B,) termination flags (timeouts already removed)
    :param weights: (J, d) the pair weights
    :param gamma: discount
    :return: (B, J, d) targets
    """
    batch, n_candidates, n_actions, dim = next_q.shape
    scores = th.einsum("bkad,jd->bjka", next_q, weights).reshape(batch, weights.shape[0], n_candidates * n_actions)
    best = scores.argmax(dim=-1)  # (B, J) index over (candidate weight, action)
    candidates = next_q.reshape(batch, n_candidates * n_actions, dim)
    envelope = th.gather(candidates, 1, best.unsqueeze(-1).expand(-1, -1, dim))  # (B, J, d)
    not_done = 1.0 - dones.reshape(batch, 1, 1).to(rewards.dtype)
    return rewards + gamma * not_done * envelope


class EnvelopeQNetwork(BaseModel):
    """Q(s, w): features of the observation concatenated with the weight, through an MLP to ``|A| x d`` values.

    :param observation_space: Observation space
    :param action_space: Action space (``Discrete``)
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param reward_dim: d, the length of the vector reward and of the weight
    :param net_arch: Hidden layer sizes
    :param activation_fn: Activation function
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    """

    action_space: spaces.Discrete

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        reward_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.features_dim = features_dim
        self.reward_dim = reward_dim
        self.n_actions = int(action_space.n)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.q_net = nn.Sequential(
            *create_mlp(features_dim + reward_dim, self.n_actions * reward_dim, net_arch, activation_fn)
        )

    def forward(self, obs: PyTorchObs, weights: th.Tensor) -> th.Tensor:
        """Vector values of every action.

        :param obs: a batch of B observations
        :param weights: (B, d), or (d,) for the same weight everywhere
        :return: (B, A, d)
        """
        features = self.extract_features(obs, self.features_extractor)
        weights = weights.to(features.device, features.dtype)
        if weights.dim() == 1:
            weights = weights.expand(features.shape[0], -1)
        values = self.q_net(th.cat([features, weights], dim=1))
        return values.reshape(-1, self.n_actions, self.reward_dim)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            features_extractor=self.features_extractor, features_dim=self.features_dim, reward_dim=self.reward_dim,
            net_arch=self.net_arch, activation_fn=self.activation_fn,
        )  # fmt: skip
        return data


def greedy_under(q_values: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """argmax_a w . Q(s, a, w) for each row.

    :param q_values: (B, A, d)
    :param weights: (B, d) or (d,)
    :return: (B,) action indices
    """
    weights = weights.to(q_values.device, q_values.dtype)
    if weights.dim() == 1:
        weights = weights.expand(q_values.shape[0], -1)
    return (q_values * weights.unsqueeze(1)).sum(dim=-1).argmax(dim=1)


class EnvelopeQPolicy(BasePolicy):
    """Policy of :class:`EnvelopeQ`: the weight-conditioned Q-network, its target copy, and a current weight.

    ``_predict`` acts greedily under the current weight (``policy.weight``): argmax_a w . Q(s, a, w), so SB3's
    ``predict`` and the project's ``greedy_action`` / ``run_episodes`` work on it. The weight is a registered buffer,
    saved with the parameters. :meth:`with_weight` gives a view that acts with a fixed weight and shares the networks.

    :param observation_space: Observation space
    :param action_space: Action space (``Discrete``)
    :param lr_schedule: Learning rate schedule (could be constant)
    :param reward_dim: d, the number of objectives of the vector reward
    :param net_arch: Hidden layer sizes of the Q-network (default [256, 256])
    :param activation_fn: Activation function
    :param features_extractor_class: Features extractor to use
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate, to pass to the optimizer
    """

    action_space: spaces.Discrete
    q_net: EnvelopeQNetwork
    q_net_target: EnvelopeQNetwork
    current_weight: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        reward_dim: int,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        check_discrete(action_space)
        if int(reward_dim) < 1:
            raise ValueError(f"reward_dim must be >= 1 (the number of objectives), got {reward_dim}")
        super().__init__(
            observation_space, action_space, features_extractor_class, features_extractor_kwargs,
            optimizer_class=optimizer_class, optimizer_kwargs=optimizer_kwargs, normalize_images=normalize_images,
        )  # fmt: skip
        self.reward_dim = int(reward_dim)
        self.net_arch = [256, 256] if net_arch is None else list(net_arch)
        self.activation_fn = activation_fn
        self.register_buffer("current_weight", th.full((self.reward_dim,), 1.0 / self.reward_dim))
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.q_net = self.make_q_net()
        self.q_net_target = self.make_q_net()
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.q_net_target.set_training_mode(False)
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.q_net.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def make_q_net(self) -> EnvelopeQNetwork:
        """A fresh Q-network with its own features extractor."""
        kwargs = self._update_features_extractor(
            dict(
                observation_space=self.observation_space, action_space=self.action_space, reward_dim=self.reward_dim,
                net_arch=self.net_arch, activation_fn=self.activation_fn, normalize_images=self.normalize_images,
            )
        )  # fmt: skip
        return EnvelopeQNetwork(**kwargs).to(self.device)

    @property
    def weight(self) -> np.ndarray:
        """The weight ``_predict`` acts under, (d,) on the simplex."""
        return self.current_weight.detach().cpu().numpy().copy()

    @weight.setter
    def weight(self, value: Any) -> None:
        weight = check_weight(value, self.reward_dim, name="policy weight")
        with th.no_grad():
            self.current_weight.copy_(th.as_tensor(weight))

    def greedy_actions(self, obs: PyTorchObs, weights: th.Tensor) -> th.Tensor:
        """argmax_a w . Q(s, a, w) with the online network.

        :param obs: a batch of observations (tensor)
        :param weights: (B, d) one weight per observation, or (d,)
        :return: (B,) action indices
        """
        return greedy_under(self.q_net(obs, weights), weights)

    def forward(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self.greedy_actions(observation, self.current_weight)

    def with_weight(self, weight: Any) -> WeightedEnvelopePolicy:
        """A policy acting greedily under a fixed ``weight``, sharing this policy's networks (no parameter copied).

        :param weight: (d,) on the simplex
        """
        return WeightedEnvelopePolicy(self, weight)

    def set_training_mode(self, mode: bool) -> None:
        """Training (True) or evaluation mode of the online network; the target stays in evaluation mode.

        :param mode: the mode
        """
        self.q_net.set_training_mode(mode)
        self.training = mode

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            reward_dim=self.reward_dim, net_arch=self.net_arch, activation_fn=self.activation_fn,
            lr_schedule=self._dummy_schedule,  # not needed to load the policy alone
            optimizer_class=self.optimizer_class, optimizer_kwargs=self.optimizer_kwargs,
            features_extractor_class=self.features_extractor_class, features_extractor_kwargs=self.features_extractor_kwargs,
        )  # fmt: skip
        return data


class WeightedEnvelopePolicy(BasePolicy):
    """An :class:`EnvelopeQPolicy` acting with a fixed weight: one point of the front, for evaluation and ``predict``.

    It owns no parameter: the Envelope policy is a submodule, so training the Envelope network changes this policy too.

    :param envelope_policy: the shared policy
    :param weight: (d,) on the simplex
    """

    action_space: spaces.Discrete
    fixed_weight: th.Tensor

    def __init__(self, envelope_policy: EnvelopeQPolicy, weight: Any):
        super().__init__(
            envelope_policy.observation_space, envelope_policy.action_space, normalize_images=envelope_policy.normalize_images
        )
        self.envelope_policy = envelope_policy
        fixed = check_weight(weight, envelope_policy.reward_dim, name="member weight")
        self.register_buffer("fixed_weight", th.as_tensor(fixed, device=envelope_policy.device))

    @property
    def weight(self) -> np.ndarray:
        """The fixed weight, (d,)."""
        return self.fixed_weight.detach().cpu().numpy().copy()

    @weight.setter
    def weight(self, value: Any) -> None:
        weight = check_weight(value, self.envelope_policy.reward_dim, name="member weight")
        with th.no_grad():
            self.fixed_weight.copy_(th.as_tensor(weight))

    def forward(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self.envelope_policy.greedy_actions(observation, self.fixed_weight)

    def set_training_mode(self, mode: bool) -> None:
        self.envelope_policy.set_training_mode(mode)
        self.training = mode


MlpPolicy = EnvelopeQPolicy


class TransitionBatch(NamedTuple):
    """Sampled transitions with their buffer positions (to read the learned rewards)."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    batch_inds: np.ndarray
    env_inds: np.ndarray


class EnvelopeQ(OffPolicyAlgorithm):
    """Envelope Q-learning (Yang et al., 2019) for discrete actions, on a relabelling buffer's learned vector reward.

    An SB3 off-policy algorithm (``learn``, ``save`` / ``load``, logger, callbacks), with DQN's exploration and
    target-network conventions. Its ``replay_buffer`` must be a :class:`RelabelingReplayBuffer` (or a member view of
    one) whose reward function gives the d-dim vector reward; ``train()`` reads rewards only through
    ``vector_rewards(batch_inds, env_inds)``. See the module docstring for the update and the choices it makes.

    :param policy: ``"MlpPolicy"`` or an :class:`EnvelopeQPolicy` subclass
    :param env: The environment to learn from (Discrete actions)
    :param reward_dim: d; default: ``replay_buffer_kwargs["reward_function"].reward_dim``
    :param learning_rate: Adam learning rate (or a schedule of the progress remaining)
    :param buffer_size: capacity of the buffer the algorithm builds (1 when a shared buffer is assigned afterwards)
    :param learning_starts: transitions in the replay buffer (from anyone) before gradient steps start
    :param batch_size: transitions per gradient step (each paired with every sampled weight)
    :param gamma: discount
    :param train_freq: Update the model every ``train_freq`` steps, or a tuple like ``(5, "step")``
    :param gradient_steps: gradient steps per update (-1: as many as env steps collected)
    :param target_update_interval: env steps between hard target-network updates
    :param n_weight_samples: N_w, weights sampled per batch (the pairs and the envelope's candidates)
    :param exploration_fraction: fraction of the exploration horizon over which epsilon decays (in (0, 1])
    :param exploration_initial_eps: initial epsilon
    :param exploration_final_eps: final epsilon
    :param exploration_timesteps: env steps of the exploration horizon (e.g. the MORL budget); None uses SB3's progress
        of the current ``learn`` call
    :param homotopy_steps: gradient steps over which the loss moves from L_A to L_B (0: L_B only)
    :param max_grad_norm: gradient clipping norm
    :param replay_buffer_class: a :class:`RelabelingReplayBuffer` subclass (default: that class)
    :param replay_buffer_kwargs: its keyword arguments (``reward_function=...``)
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: policy arguments (``net_arch``, ...); ``reward_dim`` is added
    :param verbose: Verbosity level
    :param seed: Seed for the pseudo random generators
    :param device: torch device
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    exploration_schedule: Schedule
    q_net: EnvelopeQNetwork
    q_net_target: EnvelopeQNetwork
    policy: EnvelopeQPolicy

    def __init__(
        self,
        policy: str | type[EnvelopeQPolicy],
        env: GymEnv | str,
        reward_dim: int | None = None,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 256,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        target_update_interval: int = 500,
        n_weight_samples: int = 16,
        exploration_fraction: float = 0.2,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        exploration_timesteps: int | None = None,
        homotopy_steps: int = 50_000,
        max_grad_norm: float = 10.0,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        if env is not None and not isinstance(env, str):
            check_discrete(env)
        replay_buffer_class = RelabelingReplayBuffer if replay_buffer_class is None else replay_buffer_class
        if not issubclass(replay_buffer_class, RelabelingReplayBuffer):
            raise ValueError(
                f"EnvelopeQ reads learned vector rewards: replay_buffer_class must be RelabelingReplayBuffer "
                f"(or a subclass), got {replay_buffer_class.__name__}"
            )
        reward_function = (replay_buffer_kwargs or {}).get("reward_function")
        if reward_dim is None and reward_function is not None:
            reward_dim = reward_function.reward_dim
        if reward_dim is None and _init_setup_model:
            raise ValueError(
                "EnvelopeQ needs reward_dim (the number of objectives), or replay_buffer_kwargs['reward_function']"
            )
        lower_bounds = {
            "n_weight_samples": (n_weight_samples, 1), "target_update_interval": (target_update_interval, 1),
            "homotopy_steps": (homotopy_steps, 0), "learning_starts": (learning_starts, 0),
        }  # fmt: skip
        for name, (value, low) in lower_bounds.items():
            if int(value) < low:
                raise ValueError(f"{name} must be >= {low}, got {value}")
        if not 0.0 < exploration_fraction <= 1.0:
            raise ValueError(f"exploration_fraction must lie in (0, 1], got {exploration_fraction}")
        if not (0.0 <= exploration_initial_eps <= 1.0 and 0.0 <= exploration_final_eps <= 1.0):
            raise ValueError(
                f"exploration_initial_eps and exploration_final_eps must lie in [0, 1], got {exploration_initial_eps} "
                f"and {exploration_final_eps}"
            )
        if exploration_timesteps is not None and exploration_timesteps < 1:
            raise ValueError(f"exploration_timesteps must be >= 1 or None, got {exploration_timesteps}")
        policy_kwargs = dict(policy_kwargs or {})
        if reward_dim is not None:
            policy_kwargs["reward_dim"] = int(reward_dim)
        super().__init__(
            policy, env, learning_rate, buffer_size=buffer_size, learning_starts=learning_starts, batch_size=batch_size,
            tau=1.0, gamma=gamma, train_freq=train_freq, gradient_steps=gradient_steps, action_noise=None,
            replay_buffer_class=replay_buffer_class, replay_buffer_kwargs=replay_buffer_kwargs, optimize_memory_usage=False,
            policy_kwargs=policy_kwargs, stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
            verbose=verbose, device=device, seed=seed, sde_support=False, supported_action_spaces=(spaces.Discrete,),
            support_multi_env=True,
        )  # fmt: skip
        self.reward_dim = None if reward_dim is None else int(reward_dim)
        # SB3's learning_starts counts the algorithm's own steps; this one counts the buffer's transitions.
        self.buffer_learning_starts = int(learning_starts)
        self.target_update_interval = int(target_update_interval)
        self.n_weight_samples = int(n_weight_samples)
        self.exploration_fraction = exploration_fraction
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_timesteps = exploration_timesteps
        self.homotopy_steps = int(homotopy_steps)
        self.max_grad_norm = max_grad_norm
        self.exploration_rate = 0.0
        self._n_calls = 0
        self._collection_weights: np.ndarray | None = None  # (n_envs, d), one per env column's current episode
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self.q_net = self.policy.q_net
        self.q_net_target = self.policy.q_net_target
        self.exploration_schedule = LinearSchedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )

    # ------------------------------------------------------------------ collection
    def _exploration_progress_remaining(self) -> float:
        if self.exploration_timesteps is None:
            return self._current_progress_remaining
        return max(0.0, 1.0 - self.num_timesteps / self.exploration_timesteps)

    def _draw_collection_weights(self, env_indices: np.ndarray | None = None) -> None:
        if self._collection_weights is None or len(self._collection_weights) != self.n_envs or env_indices is None:
            self._collection_weights = dirichlet_weights(self.n_envs, self.policy.reward_dim)
        elif len(env_indices):
            self._collection_weights[env_indices] = dirichlet_weights(len(env_indices), self.policy.reward_dim)

    @property
    def collection_weights(self) -> np.ndarray | None:
        """(n_envs, d) the weight each env column collects with during its current episode."""
        return self._collection_weights

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        env_resets = reset_num_timesteps or self._last_obs is None
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if env_resets or self._collection_weights is None:
            self._draw_collection_weights()
        stored = 0 if self.replay_buffer is None else self.replay_buffer.size() * self.replay_buffer.n_envs
        self.learning_starts = self.num_timesteps + max(0, self.buffer_learning_starts - stored)
        return result

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:
            actions = np.array([self.action_space.sample() for _ in range(n_envs)])
            return actions, actions
        assert self._last_obs is not None and self._collection_weights is not None
        obs_tensor, _ = self.policy.obs_to_tensor(self._last_obs)
        weights = th.as_tensor(self._collection_weights, device=self.device)
        with th.no_grad():
            actions = self.policy.greedy_actions(obs_tensor, weights).cpu().numpy().reshape(n_envs)
        explore = np.random.rand(n_envs) < self.exploration_rate  # noqa: NPY002
        for index in np.flatnonzero(explore):
            actions[index] = self.action_space.sample()
        return actions, actions

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        self._draw_collection_weights(np.flatnonzero(dones))  # the next episode of these columns gets a new weight

    def _on_step(self) -> None:
        self._n_calls += 1
        if self._n_calls % max(self.target_update_interval // self.n_envs, 1) == 0:
            self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.exploration_rate = self.exploration_schedule(self._exploration_progress_remaining())
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy action under ``policy.weight``; epsilon-greedy unless ``deterministic`` (as SB3's DQN)."""
        if not deterministic and np.random.rand() < self.exploration_rate:  # noqa: NPY002
            if self.policy.is_vectorized_observation(observation):
                n_batch = np.asarray(observation).shape[0]
                return np.array([self.action_space.sample() for _ in range(n_batch)]), state
            return np.array(self.action_space.sample()), state
        return self.policy.predict(observation, state, episode_start, deterministic)

    # ------------------------------------------------------------------ training
    def _relabeling_buffer(self) -> RelabelingReplayBuffer | MemberBufferView:
        buffer = self.replay_buffer
        if not isinstance(buffer, RelabelingReplayBuffer | MemberBufferView):
            raise ValueError(
                f"EnvelopeQ reads learned vector rewards: its replay_buffer must be a RelabelingReplayBuffer, got "
                f"{type(buffer).__name__}; assign one (model.replay_buffer = storage) or pass replay_buffer_class"
            )
        reward_function = buffer.reward_function
        if reward_function is not None and reward_function.reward_dim != self.policy.reward_dim:
            raise ValueError(
                f"the buffer's reward has {reward_function.reward_dim} components but the Q-network was built for "
                f"reward_dim={self.policy.reward_dim}: give EnvelopeQ the reward's dimension"
            )
        return buffer

    def _sample_transitions(self, buffer: RelabelingReplayBuffer | MemberBufferView, batch_size: int) -> TransitionBatch:
        upper = buffer.buffer_size if buffer.full else buffer.pos
        # SB3 buffers draw from the global numpy generator, which set_random_seed seeds.
        batch_inds = np.random.randint(0, upper, size=batch_size)  # noqa: NPY002
        env_inds = np.random.randint(0, high=buffer.n_envs, size=(batch_size,))  # noqa: NPY002
        env = self._vec_normalize_env
        dones = buffer.dones[batch_inds, env_inds] * (1 - buffer.timeouts[batch_inds, env_inds])
        device = self.device  # the shared storage may live elsewhere than the network

        def tensor(array: np.ndarray) -> th.Tensor:
            return buffer.to_torch(array).to(device)

        return TransitionBatch(
            observations=tensor(buffer._normalize_obs(buffer.observations[batch_inds, env_inds, :], env)),
            actions=tensor(buffer.actions[batch_inds, env_inds, :]).long().reshape(-1),
            next_observations=tensor(buffer._normalize_obs(buffer.next_observations[batch_inds, env_inds, :], env)),
            dones=tensor(dones.reshape(-1, 1)),
            batch_inds=batch_inds,
            env_inds=env_inds,
        )

    def _pair_rewards(
        self, buffer: RelabelingReplayBuffer | MemberBufferView, batch: TransitionBatch, weights: np.ndarray
    ) -> th.Tensor:
        """(B, K, d) learned vector rewards of every (transition, weight) pair, from the buffer's reward function."""
        n_pairs = len(weights)
        reward_function = buffer.reward_function
        if reward_function is not None and reward_function.depends_on_weight:
            vector = buffer.vector_rewards(
                np.repeat(batch.batch_inds, n_pairs),
                np.repeat(batch.env_inds, n_pairs),
                np.tile(weights, (len(batch.batch_inds), 1)),
            )
            return vector.reshape(len(batch.batch_inds), n_pairs, -1).float()
        vector = buffer.vector_rewards(batch.batch_inds, batch.env_inds)
        return vector.float().unsqueeze(1).expand(-1, n_pairs, -1)

    def envelope_targets(
        self, rewards: th.Tensor, next_observations: th.Tensor, dones: th.Tensor, weights: th.Tensor
    ) -> th.Tensor:
        """Envelope targets of every (transition, weight) pair with the target network.

        :param rewards: (B, K, d) pair rewards
        :param next_observations: (B, obs_dim)
        :param dones: (B, 1) termination flags without timeouts
        :param weights: (K, d) the batch's sampled weights (pair weights and envelope candidates)
        :return: (B, K, d)
        """
        batch, n_weights = next_observations.shape[0], weights.shape[0]
        with th.no_grad():
            next_q = self.q_net_target(next_observations.repeat_interleave(n_weights, dim=0), weights.repeat(batch, 1))
            next_q = next_q.reshape(batch, n_weights, next_q.shape[1], next_q.shape[2])
            return envelope_target(rewards, next_q, dones, weights, self.gamma)

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        buffer = self._relabeling_buffer()
        losses, vector_losses, scalar_losses, lambdas = [], [], [], []
        for _ in range(gradient_steps):
            batch = self._sample_transitions(buffer, batch_size)
            weights_np = dirichlet_weights(self.n_weight_samples, self.policy.reward_dim)
            weights = th.as_tensor(weights_np, device=self.device)
            rewards = self._pair_rewards(buffer, batch, weights_np).to(self.device)
            targets = self.envelope_targets(rewards, batch.next_observations, batch.dones, weights)

            n_weights = len(weights_np)
            pair_q = self.q_net(batch.observations.repeat_interleave(n_weights, dim=0), weights.repeat(batch_size, 1))
            taken = batch.actions.repeat_interleave(n_weights)
            current = pair_q[th.arange(len(taken), device=pair_q.device), taken].reshape(batch_size, n_weights, -1)

            error = targets - current
            vector_loss = error.pow(2).sum(dim=-1).mean()  # L_A
            scalar_loss = (error * weights.unsqueeze(0)).sum(dim=-1).abs().mean()  # L_B
            lam = homotopy_lambda(self._n_updates, self.homotopy_steps)
            loss = (1.0 - lam) * vector_loss + lam * scalar_loss

            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.q_net.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            self._n_updates += 1
            losses.append(loss.item())
            vector_losses.append(vector_loss.item())
            scalar_losses.append(scalar_loss.item())
            lambdas.append(lam)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if losses:
            self.logger.record("train/loss", float(np.mean(losses)))
            self.logger.record("train/vector_loss", float(np.mean(vector_losses)))
            self.logger.record("train/scalar_loss", float(np.mean(scalar_losses)))
            self.logger.record("train/homotopy_lambda", float(lambdas[-1]))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "q_net", "q_net_target"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []


class EnvelopeMember:
    """One evaluation point of an Envelope population: the shared network acting with a fixed weight.

    It offers what evaluation and LEMUR use of a member: ``policy`` (for ``evaluate_member`` / ``greedy_action``) and
    ``predict``.

    :param model: the Envelope algorithm
    :param weight: (d,) the evaluation weight
    """

    def __init__(self, model: EnvelopeQ, weight: np.ndarray):
        self.model = model
        self.policy = model.policy.with_weight(weight)

    @property
    def weight(self) -> np.ndarray:
        """The evaluation weight."""
        return self.policy.weight

    @property
    def num_timesteps(self) -> int:
        """Env steps of the shared algorithm."""
        return self.model.num_timesteps

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The greedy action under the member's weight (the policy is deterministic: ``deterministic`` is ignored)."""
        return self.policy.predict(observation, state, episode_start, deterministic=True)


class EnvelopePopulation(MORLDPopulation):
    """PbMORL's MORL stage on discrete actions: one :class:`EnvelopeQ` stands in for a MORL/D population.

    LEMUR's loop drives it like a :class:`MORLDPopulation`: ``train_turn`` lets the Envelope algorithm collect and train
    ``steps`` env steps on the shared buffer, then evaluates every *member* (the network acting with one of the
    ``pop_size`` fixed, evenly spread weights) and logs; ``report``, ``log``, ``evaluate`` and ``learn`` are
    MORL/D's. There is no PSA and no transfer: the weights never move, and one weight-conditioned network learns them
    all.

    :param env: training VecEnv (Discrete actions) of an MO env wrapped in ``LinearReward``
    :param reward_function: the d-dim vector reward (learned, or the Oracle's)
    :param eval_env: a separate, non-vectorised MO env for evaluation
    :param pop_size: number of evaluation weights (front points)
    :param storage: the shared buffer (e.g. the pre-training explorer's); created if None
    :param exchange_every: env steps per turn
    :param eval_episodes: deterministic episodes per member evaluation
    :param gamma: discount of the algorithm and of the discounted figures
    :param teacher_weights: (n_teachers, d) ground-truth teacher weights, for reporting only
    :param teacher_names: names of the teachers, for log keys
    :param ref_point: hypervolume reference point of the ground-truth teacher returns (one entry per teacher)
    :param objective_names: names of the d reward components
    :param envelope_kwargs: :class:`EnvelopeConfig` fields as a dict (``dataclasses.asdict(config.envelope)``)
    :param seed: run seed
    :param log_dir: folder of the SB3 loggers (population, and ``envelope/`` for the algorithm's own keys)
    :param log_formats: SB3 logger formats
    :param verbose: 0 or 1
    :param buffer_size: capacity of the buffer created when ``storage`` is None
    :param total_timesteps: the MORL budget, over which the exploration schedule runs (None: SB3's progress of each
        turn's ``learn`` call)
    :param device: torch device of the Envelope network
    """

    def __init__(
        self,
        env: VecEnv,
        reward_function: TransitionReward,
        eval_env: gym.Env,
        pop_size: int = 6,
        storage: RelabelingReplayBuffer | None = None,
        exchange_every: int = 10_000,
        eval_episodes: int = 1,
        gamma: float = 0.99,
        teacher_weights: np.ndarray | None = None,
        teacher_names: list[str] | None = None,
        ref_point: np.ndarray | None = None,
        objective_names: list[str] | None = None,
        envelope_kwargs: dict[str, Any] | None = None,
        seed: int = 0,
        log_dir: str | os.PathLike | None = None,
        log_formats: list[str] | None = None,
        verbose: int = 0,
        buffer_size: int = 1_000_000,
        total_timesteps: int | None = None,
        device: th.device | str = "auto",
    ):
        check_discrete(env)
        if pop_size < 1:
            raise ValueError(f"pop_size must be >= 1, got {pop_size}")
        if exchange_every < 1:
            raise ValueError(f"exchange_every must be >= 1, got {exchange_every}")
        kwargs = dict(envelope_kwargs or {})
        valid = {f.name for f in fields(EnvelopeConfig)}
        unknown = sorted(set(kwargs) - valid)
        if unknown:
            raise ValueError(f"unknown envelope setting {unknown[0]!r}: valid keys are {', '.join(sorted(valid))}")
        # MORLDPopulation.__init__ would build pop_size SAC members; set the attributes its methods read instead.
        self.env = env
        self.eval_env = eval_env
        self.reward_function = reward_function
        self.m = reward_function.reward_dim
        self.pop_size = pop_size
        self.exchange_every = exchange_every
        # MORL/D's adaptation machinery, switched off: one network, fixed evaluation weights.
        self.update_passes = 0
        self.neighborhood_size = 0
        self.weight_adaptation = None
        self.delta = 0.0
        self.transfer = False
        self.shared_buffer = True
        self.weight_init = "spread"
        self.eval_episodes = eval_episodes
        self.gamma = gamma
        self._set_reporting(teacher_weights, teacher_names, ref_point, objective_names)
        self.seed = seed
        self.verbose = verbose
        self.num_timesteps = 0
        self.current_member = 0
        self.iteration = 0
        self.archive = ParetoArchive()
        self.on_log = None
        self.evaluations: list[MemberEvaluation] = []
        self.timings = {"train_seconds": 0.0, "eval_seconds": 0.0}
        self.weights = initial_weights(self.m, pop_size, seed=seed)
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.log_formats = log_formats or (["stdout"] if verbose else [])
        self.logger = self._make_logger(None)

        if storage is None:
            storage = RelabelingReplayBuffer(buffer_size, env.observation_space, env.action_space, "cpu", env.num_envs)
        storage.set_reward_function(reward_function)
        self.storages = [storage]
        self.learning_starts = int(kwargs.get("learning_starts", 0))
        net_arch = kwargs.pop("net_arch", None)
        self.model = EnvelopeQ(
            "MlpPolicy", env, reward_dim=self.m, buffer_size=1, gamma=gamma, exploration_timesteps=total_timesteps,
            policy_kwargs={} if net_arch is None else dict(net_arch=list(net_arch)), seed=seed, device=device,
            verbose=0, **kwargs,
        )  # fmt: skip
        self.model.replay_buffer = storage
        self.model.set_logger(self._make_logger("envelope"))
        self.members: list[EnvelopeMember] = []  # type: ignore[assignment]
        self._build_members()

    def _build_members(self) -> None:
        self.members = [EnvelopeMember(self.model, weight) for weight in self.weights]  # type: ignore[misc]

    # ------------------------------------------------------------------ structure
    def set_weight(self, index: int, weight: np.ndarray) -> None:
        """Move evaluation point ``index`` to a new weight (nothing is retrained: the network is weight-conditioned).

        :param index: member
        :param weight: (d,) on the simplex
        """
        weight = check_weight(weight, self.m, name=f"weight of member {index}")
        self.weights[index] = weight
        self.members[index].policy.weight = weight

    def set_reward_function(self, reward_function: TransitionReward, weights: np.ndarray | None = None) -> None:
        """Switch the vector reward (same dimension: the Q-network's outputs are sized for it).

        :param reward_function: the new d-dim vector reward
        :param weights: (pop_size, d) new evaluation weights; default: keep them
        """
        if reward_function.reward_dim != self.model.policy.reward_dim:
            raise ValueError(
                f"the Envelope network is built for {self.model.policy.reward_dim} objectives, the new reward has "
                f"{reward_function.reward_dim}: keep the reward's dimension (PbMORL's has one component per native objective)"
            )
        self.reward_function = reward_function
        for storage in self.storages:
            storage.set_reward_function(reward_function)
        if weights is not None:
            for index, weight in enumerate(np.asarray(weights)):
                self.set_weight(index, weight)
        self.archive = ParetoArchive()

    # ------------------------------------------------------------------ training
    def train_turn(self, steps: int, callback: BaseCallback | None = None) -> bool:
        """The Envelope algorithm collects and trains for ``steps`` env steps, then every member is evaluated and logged.

        :param steps: env steps
        :param callback: SB3 callback for the algorithm's ``learn``
        :return: False if a callback asked to stop
        """
        if self.model._last_obs is None:
            # The env is about to be reset: close the stored episodes so that no segment spans the reset.
            self.storage.start_new_episodes()
        return self._single_learner_turn(self.model, steps, callback)

    # ------------------------------------------------------------------ persistence
    def save(self, directory: str | os.PathLike) -> None:
        """Write the algorithm as an SB3 zip (``envelope.zip``, no buffer), ``population.json`` and ``archive.pt``.

        :param directory: target folder
        """
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        self.model.save(path / "envelope.zip")
        state = {
            "num_timesteps": self.num_timesteps,
            "iteration": self.iteration,
            "weights": self.weights.tolist(),
            "envelope_timesteps": int(self.model.num_timesteps),
        }
        write_atomically(path / "population.json", json.dumps(state, indent=2))
        torch_save_atomically(self.archive.entries, path / "archive.pt")

    def load_members(self, directory: str | os.PathLike) -> None:
        """Restore what :meth:`save` wrote into this (identically configured) population.

        :param directory: the folder
        """
        path = Path(directory)
        state = json.loads((path / "population.json").read_text())
        logger: Logger = self.model.logger
        loaded = EnvelopeQ.load(path / "envelope.zip", env=self.env, device=self.model.device)
        loaded.replay_buffer = self.storage
        loaded.set_logger(logger)
        loaded._last_obs = None  # type: ignore[assignment]  # the env restarts: the next turn resets it
        self.model = loaded
        self.num_timesteps = state["num_timesteps"]
        self.iteration = state["iteration"]
        self.weights = np.asarray(state["weights"], dtype=np.float32)
        self._build_members()
        if (path / "archive.pt").exists():
            self.archive.entries = th.load(path / "archive.pt", weights_only=False)


__all__ = [
    "EnvelopeMember",
    "EnvelopePopulation",
    "EnvelopeQ",
    "EnvelopeQNetwork",
    "EnvelopeQPolicy",
    "MlpPolicy",
    "WeightedEnvelopePolicy",
    "dirichlet_weights",
    "envelope_target",
    "greedy_under",
    "homotopy_lambda",
]
