"""Envelope Q-learning's network and policies: Q(s, w) -> ``R^{|A| x d}``, the greedy policy under a weight, and a policy
fixed at one weight (an evaluation point of the population)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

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
        features = self.extract_features(obs, self.features_extractor)  # type: ignore[arg-type]  # built in __init__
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
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]  # an Adam-like class taking lr, as SB3's policies call it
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
