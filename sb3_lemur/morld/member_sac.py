"""MemberSAC: SB3 ``SAC`` with the options in which MO-SAC (MORL/D's member) differs from it.

Each option defaults to SB3's behaviour; together they reproduce morl-baselines' MO-SAC update:

- ``critic_learning_rate``: the critics' own learning rate (MO-SAC: ``q_lr = 1e-3``; as :class:`TwoRateSAC`);
- ``ent_coef_learning_rate``: the entropy coefficient's own learning rate (MO-SAC tunes it with ``q_lr``);
- ``actor_update_freq``: TD3-style delayed actor: every k-th gradient step the actor and the entropy coefficient take
  k steps, so they get as many updates as the critic (MO-SAC: ``policy_freq = 2``);
- ``vector_critic``: critics with one output per learned objective, scalarised by the member's current weight before
  any loss, as MO-SAC's ``MOSoftQNetwork`` (the loss is on the scalarised value, so with a fixed weight this is a
  re-parametrisation of a scalar critic; when PSA moves the weight, the critic's value moves with it);
- ``network_init``: ``"sb3"`` (PyTorch's default layer init, as SB3's SAC) or ``"mo_sac"``: MO-SAC's (CleanRL's)
  orthogonal weights with gain 1 and zero biases in every layer of the actor and the critics, and the actor's log-std
  output starting at -1.5 (the middle of MO-SAC's tanh-squashed [-5, 2] range; SB3's starts near 0, so its first
  policies are about 4.5 times noisier).
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import SACPolicy
from torch import nn
from torch.nn import functional as F

NETWORK_INITS = ("sb3", "mo_sac")
MO_SAC_INITIAL_LOG_STD = -1.5


def mo_sac_init(module: nn.Module) -> None:
    """Orthogonal weights (gain 1) and zero biases in every linear layer of ``module``, as MO-SAC's ``layer_init``."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight, gain=1.0)
            nn.init.zeros_(layer.bias)


class TwoRateSAC(SAC):
    """SB3 ``SAC`` with a separate critic (Q) learning rate, as the paper's tables give one for the policy and one for Q.

    ``learning_rate`` drives the actor and the entropy coefficient, ``critic_learning_rate`` the critics; without it,
    this is plain SAC.

    :param critic_learning_rate: constant Q learning rate, or None to use ``learning_rate``
    """

    def __init__(self, *args: Any, critic_learning_rate: float | None = None, **kwargs: Any):
        self.critic_learning_rate = critic_learning_rate
        super().__init__(*args, **kwargs)

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)
        if self.critic_learning_rate is not None:
            for group in self.critic.optimizer.param_groups:
                group["lr"] = self.critic_learning_rate


class VectorContinuousCritic(ContinuousCritic):
    """SB3's twin critic with ``reward_dim`` outputs per Q-network, returned scalarised by ``scalarization_weight``.

    :param reward_dim: number of learned objectives m
    :param args: as :class:`ContinuousCritic`
    :param kwargs: as :class:`ContinuousCritic`
    """

    scalarization_weight: th.Tensor  # (m,) a registered buffer

    def __init__(self, *args: Any, reward_dim: int = 1, **kwargs: Any):
        super().__init__(*args, **kwargs)
        net_arch, activation_fn = kwargs["net_arch"], kwargs.get("activation_fn", nn.ReLU)
        in_dim = kwargs["features_dim"] + get_action_dim(self.action_space)
        self.reward_dim = reward_dim
        self.q_networks = []
        for idx in range(self.n_critics):
            q_net = nn.Sequential(*create_mlp(in_dim, reward_dim, net_arch, activation_fn))
            self.add_module(f"qf{idx}", q_net)
            self.q_networks.append(q_net)
        self.register_buffer("scalarization_weight", th.full((reward_dim,), 1.0 / reward_dim))

    def vector_forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """(B, m) Q-vectors of every Q-network."""
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        qvalue_input = th.cat([features, actions], dim=1)
        return tuple(q_net(qvalue_input) for q_net in self.q_networks)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        weight = self.scalarization_weight
        return tuple((q @ weight).unsqueeze(1) for q in self.vector_forward(obs, actions))

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        with th.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        return (self.q_networks[0](th.cat([features, actions], dim=1)) @ self.scalarization_weight).unsqueeze(1)


class VectorCriticSACPolicy(SACPolicy):
    """SB3's ``SACPolicy`` with a :class:`VectorContinuousCritic` (saved and loaded like any SB3 policy).

    :param reward_dim: number of learned objectives m
    """

    def __init__(self, *args: Any, reward_dim: int = 1, **kwargs: Any):
        self.reward_dim = reward_dim
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return VectorContinuousCritic(reward_dim=self.reward_dim, **critic_kwargs).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["reward_dim"] = self.reward_dim
        return data


class MemberSAC(TwoRateSAC):
    """SB3 ``SAC`` with MO-SAC's options (see the module docstring); with none set, it trains exactly as ``SAC``.

    :param ent_coef_learning_rate: constant learning rate of the entropy coefficient, or None to use ``learning_rate``
    :param actor_update_freq: k >= 1; the actor (and entropy coefficient) take k steps every k-th gradient step
    :param vector_critic: critics with one output per objective, scalarised by the member's weight (needs
        ``reward_dim`` and a weighted-sum buffer view)
    :param reward_dim: m, for the vector critic
    :param args: as :class:`TwoRateSAC` (``critic_learning_rate``) and ``SAC``
    :param kwargs: as :class:`TwoRateSAC` and ``SAC``
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        *args: Any,
        ent_coef_learning_rate: float | None = None,
        actor_update_freq: int = 1,
        vector_critic: bool = False,
        reward_dim: int | None = None,
        network_init: str = "sb3",
        **kwargs: Any,
    ):
        if network_init not in NETWORK_INITS:
            raise ValueError(f"member.network_init {network_init!r} is unknown: use one of {', '.join(NETWORK_INITS)}")
        self.network_init = network_init
        if int(actor_update_freq) < 1:
            raise ValueError(f"member.actor_update_freq must be >= 1, got {actor_update_freq}")
        self.ent_coef_learning_rate = ent_coef_learning_rate
        self.actor_update_freq = int(actor_update_freq)
        self.vector_critic = bool(vector_critic)
        if self.vector_critic:
            if reward_dim is None or reward_dim < 1:
                raise ValueError("member.vector_critic needs the reward dimension (the population passes reward_dim)")
            if policy not in ("MlpPolicy", VectorCriticSACPolicy):
                raise ValueError(f"member.vector_critic works with policy 'MlpPolicy', got {policy!r}")
            policy = VectorCriticSACPolicy
            kwargs["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}), "reward_dim": int(reward_dim)}
        super().__init__(policy, env, *args, **kwargs)
        if network_init == "mo_sac" and kwargs.get("_init_setup_model", True):  # SB3's load restores the parameters
            self._mo_sac_init()

    def _mo_sac_init(self) -> None:
        """Re-initialise actor and critics as MO-SAC does (see the module docstring); targets copy the critics."""
        mo_sac_init(self.actor)
        mo_sac_init(self.critic)
        with th.no_grad():
            cast(nn.Linear, self.actor.log_std).bias.fill_(MO_SAC_INITIAL_LOG_STD)  # a Linear layer without gSDE
        self.critic_target.load_state_dict(self.critic.state_dict())

    def set_reward_dim(self, reward_dim: int) -> None:
        """Follow a change of the number of learned objectives (a teacher joined): the vector critics get one output
        row per new objective, initialised to zero, so under the old objectives' weights the values are unchanged.

        :param reward_dim: the new m
        """
        policy = cast(VectorCriticSACPolicy, self.policy)  # vector_critic: the policy is a VectorCriticSACPolicy
        if not self.vector_critic or reward_dim == policy.reward_dim:
            return
        critics = cast(list[VectorContinuousCritic], [self.critic, self.critic_target])
        for critic in critics:
            old_m = critic.reward_dim
            for q_net in cast(list[nn.Sequential], critic.q_networks):
                last = cast(nn.Linear, q_net[-1])
                grown = nn.Linear(last.in_features, reward_dim).to(last.weight.device)
                with th.no_grad():
                    grown.weight.zero_()
                    grown.bias.zero_()
                    keep = min(old_m, reward_dim)
                    grown.weight[:keep] = last.weight[:keep]
                    grown.bias[:keep] = last.bias[:keep]
                q_net[-1] = grown
            critic.reward_dim = reward_dim
            critic.scalarization_weight = th.full((reward_dim,), 1.0 / reward_dim, device=self.device)
        policy.reward_dim = reward_dim
        self.policy_kwargs["reward_dim"] = reward_dim
        # The critic's parameters changed: a fresh Adam over them (the actor's and temperature's are kept).
        lr = self.critic_learning_rate if self.critic_learning_rate is not None else self.lr_schedule(1)
        self.critic.optimizer = self.policy.optimizer_class(  # type: ignore[call-arg]  # an Adam-like class taking lr, as SB3's policies call it
            self.critic.parameters(), lr=lr, **self.policy.optimizer_kwargs
        )  # fmt: skip
        self._create_aliases()

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)
        if self.ent_coef_learning_rate is not None and self.ent_coef_optimizer is not None:
            for group in self.ent_coef_optimizer.param_groups:
                group["lr"] = self.ent_coef_learning_rate

    def _sync_weight(self) -> None:
        """Copy the member's current weight (its buffer view's) into the vector critics."""
        weight = getattr(self.replay_buffer, "weight", None)
        if weight is None:
            raise ValueError("a vector-critic member needs a weighted buffer view (the population gives it one)")
        if getattr(self.replay_buffer, "scalarization", "ws") != "ws":
            raise ValueError("member.vector_critic supports population.scalarization 'ws' only")
        tensor = th.as_tensor(np.asarray(weight, dtype=np.float32), device=self.device)
        for critic in (self.critic, self.critic_target):
            cast(VectorContinuousCritic, critic).scalarization_weight.copy_(tensor)  # vector_critic's critics

    def _entropy_step(self, log_prob: th.Tensor) -> th.Tensor:
        """One entropy-coefficient step (if it is learned); returns the coefficient to use."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor
        ent_coef = th.exp(self.log_ent_coef.detach())
        ent_coef_loss = -(self.log_ent_coef * (log_prob + float(self.target_entropy)).detach()).mean()
        self._ent_coef_losses.append(ent_coef_loss.item())
        self.ent_coef_optimizer.zero_grad()
        ent_coef_loss.backward()
        self.ent_coef_optimizer.step()
        return ent_coef

    def _actor_step(self, observations: th.Tensor) -> None:
        """One entropy-coefficient step, then one actor step, on a fresh policy sample (MO-SAC's delayed update)."""
        actions_pi, log_prob = self.actor.action_log_prob(observations)
        log_prob = log_prob.reshape(-1, 1)
        ent_coef = self._entropy_step(log_prob)
        q_values_pi = th.cat(self.critic(observations, actions_pi), dim=1)
        min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
        actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
        self._actor_losses.append(actor_loss.item())
        self.actor.optimizer.zero_grad()
        actor_loss.backward()
        self.actor.optimizer.step()

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self.vector_critic:
            self._sync_weight()
        if self.actor_update_freq == 1:
            # SB3's own update (a vector critic scalarises inside its forward; the LR options act through
            # _update_learning_rate).
            return super().train(gradient_steps, batch_size)
        # Delayed actor: the critic steps every gradient step, the actor and the entropy coefficient k times every k-th.
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        self._ent_coef_losses: list[float] = []
        self._actor_losses: list[float] = []
        ent_coefs, critic_losses = [], []
        k = self.actor_update_freq
        for gradient_step in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]  # SB3 sets the replay buffer before train() is called
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            ent_coef = th.exp(self.log_ent_coef.detach()) if self.log_ent_coef is not None else self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())
            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(replay_data.next_observations)
                next_q_values = th.cat(self.critic_target(replay_data.next_observations, next_actions), dim=1)
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
                target_q_values = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values
            current_q_values = self.critic(replay_data.observations, replay_data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            if (self._n_updates + gradient_step) % k == 0:
                for _ in range(k):  # compensate the delay, as TD3 / MO-SAC
                    self._actor_step(replay_data.observations)
            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        if self._actor_losses:
            self.logger.record("train/actor_loss", np.mean(self._actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if self._ent_coef_losses:
            self.logger.record("train/ent_coef_loss", np.mean(self._ent_coef_losses))


MEMBER_SAC_OPTIONS = ("ent_coef_learning_rate", "actor_update_freq", "vector_critic", "network_init")


def uses_member_sac(kwargs: dict[str, Any]) -> bool:
    """Whether SAC keyword arguments ask for a :class:`MemberSAC` option (set to a non-default value)."""
    defaults = {"ent_coef_learning_rate": None, "actor_update_freq": 1, "vector_critic": False, "network_init": "sb3"}
    return any(key in kwargs and kwargs[key] != defaults[key] for key in MEMBER_SAC_OPTIONS)
