"""StackedSAC: the actors, critics, target critics, entropy coefficients and Adam states of N SB3 SAC members as
stacked tensors, so that all members act in one forward pass and learn in one fused update."""

from __future__ import annotations

import inspect
import math
from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import TrainFreq
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN
from torch import nn

from sb3_lemur.morld.member_sac import MemberSAC, TwoRateSAC

CONTINUOUS_ONLY_MESSAGE = (
    "population.engine: batched supports continuous actions only (SAC members); {space} needs population.engine: sequential"
)
# Element-wise activations a stacked MLP can apply as they are (SB3's policy_kwargs.activation_fn).
ELEMENTWISE = (nn.ReLU, nn.Tanh, nn.ELU, nn.LeakyReLU, nn.SiLU, nn.GELU, nn.Sigmoid, nn.Softplus, nn.Identity)
# Options of a member subclass's constructor that the fused update reproduces (beyond SAC's own).
# MemberSAC: its learning-rate options and its initialisation; its delayed actor and vector critic are not fused.
SUPPORTED_SUBCLASS_OPTIONS = {
    TwoRateSAC: {"critic_learning_rate"},
    MemberSAC: {"critic_learning_rate", "ent_coef_learning_rate", "network_init", "reward_dim"},
}
SQUASH_EPSILON = 1e-6  # SB3's SquashedDiagGaussianDistribution
LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


class StackedBatch(NamedTuple):
    """One minibatch per member, stacked on the first axis.

    :param observations: (N, B, obs_dim), or (1, B, obs_dim) when all members share one index set
    :param actions: (N or 1, B, action_dim) buffer actions (in [-1, 1])
    :param next_observations: (N or 1, B, obs_dim)
    :param rewards: (N, B) each member's scalarised reward
    :param dones: (N or 1, B) termination (not timeout) flags
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    rewards: th.Tensor
    dones: th.Tensor


def _mlp_plan(sequential: nn.Module, where: str) -> list[nn.Module]:
    """The layers of an SB3 MLP (``nn.Sequential`` of ``Linear`` and element-wise activations), checked."""
    layers = list(sequential) if isinstance(sequential, nn.Sequential) else [sequential]
    for layer in layers:
        if not isinstance(layer, (nn.Linear, *ELEMENTWISE)):
            raise ValueError(
                f"population.engine: batched supports MLP members only: {where} has a {type(layer).__name__} layer "
                "(use population.engine: sequential)"
            )
    return layers


def check_member(member: Any) -> None:
    """Raise a one-line ``ValueError`` naming the option if the fused update cannot reproduce ``member.train`` exactly.

    :param member: a population member
    """
    if isinstance(member.action_space, spaces.Discrete) or not isinstance(member, SAC):
        raise ValueError(CONTINUOUS_ONLY_MESSAGE.format(space=member.action_space))
    if type(member) not in (SAC, *SUPPORTED_SUBCLASS_OPTIONS):
        raise ValueError(f"population.engine: batched supports SAC and TwoRateSAC members, not {type(member).__name__}")
    sac_options = set(inspect.signature(SAC.__init__).parameters)
    for name, parameter in inspect.signature(type(member).__init__).parameters.items():
        if name in sac_options or name in SUPPORTED_SUBCLASS_OPTIONS.get(type(member), set()) or name in ("args", "kwargs"):
            continue
        if getattr(member, name, parameter.default) != parameter.default:
            raise ValueError(
                f"member.{name} is not supported by population.engine: batched (use population.engine: sequential)"
            )
    if not isinstance(member.observation_space, spaces.Box):
        raise ValueError(f"population.engine: batched needs a Box observation space, got {member.observation_space}")
    if member.use_sde:
        raise ValueError("member.use_sde is not supported by population.engine: batched")
    if member.n_steps != 1:
        raise ValueError("member.n_steps (n-step returns) is not supported by population.engine: batched")
    if member.lr_schedule(1.0) != member.lr_schedule(0.0):
        raise ValueError("member.learning_rate schedules are not supported by population.engine: batched: give a constant")
    if str(cast(TrainFreq, member.train_freq).unit.value) != "step":  # SB3 makes it a TrainFreq at setup
        raise ValueError("member.train_freq must count steps with population.engine: batched, not episodes")
    if member.target_update_interval != 1:
        raise ValueError("member.target_update_interval must be 1 with population.engine: batched")
    if member._vec_normalize_env is not None:
        raise ValueError("VecNormalize is not supported by population.engine: batched")
    for name in ("actor", "critic"):
        network = getattr(member, name)
        if not isinstance(network.features_extractor, FlattenExtractor):
            raise ValueError(
                f"population.engine: batched needs SB3's FlattenExtractor, the {name} has {network.features_extractor}"
            )
        optimizer = network.optimizer
        group = optimizer.param_groups[0]
        if type(optimizer) is not th.optim.Adam or group["weight_decay"] or group["amsgrad"] or group["maximize"]:
            raise ValueError("policy_kwargs.optimizer_class/optimizer_kwargs: population.engine: batched needs plain Adam")
    _mlp_plan(member.actor.latent_pi, "the actor")
    for q_net in member.critic.q_networks:
        _mlp_plan(q_net, "the critic")


class _Stack:
    """Parameters of G same-shaped MLP pieces (G = members x pieces per member) as stacked leaf tensors.

    A Linear's weight is stored transposed, ``(G, in, out)``, so that a layer is one ``baddbmm``; biases are ``(G, out)``.

    :param sources: ``sources[g]`` lists piece g's ``nn.Parameter`` in a fixed order
    :param transposed: which entries of that order are Linear weights
    :param device: where the stacked tensors live
    """

    def __init__(self, sources: list[list[nn.Parameter]], transposed: list[bool], device: th.device):
        self.sources = sources
        self.transposed = transposed
        self.tensors = [
            th.stack([(row[k].detach().T if t else row[k].detach()) for row in sources]).to(device).contiguous()
            for k, t in enumerate(transposed)
        ]
        for tensor in self.tensors:
            tensor.requires_grad_(True)

    def rebind(self, sources: list[list[nn.Parameter]]) -> None:
        """Point at (new) member parameters of the same shapes, e.g. after members were reloaded."""
        self.sources = sources

    def pull(self) -> None:
        """Copy the members' parameters into the stacked tensors."""
        with th.no_grad():
            for k, (tensor, t) in enumerate(zip(self.tensors, self.transposed)):
                tensor.copy_(th.stack([(row[k].T if t else row[k]) for row in self.sources]))

    def push(self) -> None:
        """Copy the stacked tensors back into the members' parameters."""
        with th.no_grad():
            for k, (tensor, t) in enumerate(zip(self.tensors, self.transposed)):
                for g, row in enumerate(self.sources):
                    row[k].copy_(tensor[g].T if t else tensor[g])


class StackedAdam:
    """Adam over stacked tensors whose first axis is ``member x pieces``: Adam is element-wise, so this is each member's
    own Adam, with its own step count and learning rate (the same arithmetic as ``torch.optim.Adam``).

    :param tensors: the stacked parameters (first axis: member x pieces)
    :param n_members: N
    :param betas: Adam's betas (shared by all members)
    :param eps: Adam's eps
    """

    def __init__(self, tensors: list[th.Tensor], n_members: int, betas: tuple[float, float], eps: float):
        self.tensors = tensors
        self.n_members = n_members
        self.pieces = tensors[0].shape[0] // n_members
        self.beta1, self.beta2 = betas
        self.eps = eps
        self.exp_avg = [th.zeros_like(t) for t in tensors]
        self.exp_avg_sq = [th.zeros_like(t) for t in tensors]
        self.steps = th.zeros(n_members, dtype=th.float64)
        self.lr = th.zeros(n_members, dtype=th.float64)

    def zero_grad(self) -> None:
        for tensor in self.tensors:
            tensor.grad = None

    @th.no_grad()
    def step(self) -> None:
        self.steps += 1
        bias_correction1 = 1 - self.beta1**self.steps
        bias_correction2_sqrt = (1 - self.beta2**self.steps).sqrt()
        device = self.tensors[0].device
        # Per piece: -lr / bc1 and sqrt(bc2), broadcast over each tensor's trailing axes.
        step_size = (-self.lr / bias_correction1).repeat_interleave(self.pieces).to(device, th.float32)
        bc2 = bias_correction2_sqrt.repeat_interleave(self.pieces).to(device, th.float32)
        live = [i for i, param in enumerate(self.tensors) if param.grad is not None]
        if not live:
            return
        params = [self.tensors[i] for i in live]
        grads = [param.grad for param in params if param.grad is not None]  # every live one
        exp_avgs = [self.exp_avg[i] for i in live]
        exp_avg_sqs = [self.exp_avg_sq[i] for i in live]
        shapes = [(-1,) + (1,) * (param.dim() - 1) for param in params]
        # One multi-tensor kernel call per Adam line (torch's foreach ops), the arithmetic of torch.optim.Adam.
        th._foreach_lerp_(exp_avgs, grads, 1 - self.beta1)
        th._foreach_mul_(exp_avg_sqs, self.beta2)
        th._foreach_addcmul_(exp_avg_sqs, grads, grads, value=1 - self.beta2)
        denoms = th._foreach_sqrt(exp_avg_sqs)
        th._foreach_div_(denoms, [bc2.view(shape) for shape in shapes])
        th._foreach_add_(denoms, self.eps)
        updates = th._foreach_div(exp_avgs, denoms)
        th._foreach_mul_(updates, [step_size.view(shape) for shape in shapes])
        th._foreach_add_(params, updates)


def _actor_sources(member: SAC) -> tuple[list[th.Tensor], list[bool]]:
    layers: list[Any] = [m for m in _mlp_plan(member.actor.latent_pi, "the actor") if isinstance(m, nn.Linear)]
    layers += [member.actor.mu, member.actor.log_std]
    return [p for layer in layers for p in (layer.weight, layer.bias)], [t for _ in layers for t in (True, False)]


def _critic_sources(critic: Any) -> list[tuple[list[th.Tensor], list[bool]]]:
    out = []
    for q_net in critic.q_networks:
        layers = [m for m in _mlp_plan(q_net, "the critic") if isinstance(m, nn.Linear)]
        out.append(([p for layer in layers for p in (layer.weight, layer.bias)], [t for _ in layers for t in (True, False)]))
    return out


def _log_ent_coef(member: SAC) -> th.Tensor:
    """A member's learned log entropy coefficient (members that learn it: ``ent_coef="auto"``)."""
    assert member.log_ent_coef is not None
    return member.log_ent_coef


def _ent_coef_optimizer(member: SAC) -> th.optim.Optimizer:
    """A member's entropy-coefficient optimizer (members that learn it)."""
    assert member.ent_coef_optimizer is not None
    return member.ent_coef_optimizer


class StackedSAC:
    """N SB3 ``SAC`` members' learner state as stacked tensors; one call acts or updates all of them.

    The members stay the source of truth between turns: :meth:`pull` copies their networks, entropy coefficients,
    Adam states and hyperparameters in, :meth:`push` writes the trained state back (parameters, ``log_ent_coef``,
    optimizer states, ``_n_updates``), so SB3's ``predict``, ``save`` / ``load`` and weight transfer see it unchanged.
    A fused gradient step is, member by member, ``SAC.train(gradient_steps=1)`` on that member's batch: the same
    losses in the same order (entropy coefficient, critic, actor, Polyak update), the same Adam arithmetic.

    :param members: SB3 ``SAC`` / ``TwoRateSAC`` members of identical architecture (checked)
    """

    def __init__(self, members: list[SAC]):
        if not members:
            raise ValueError("StackedSAC needs at least one member")
        for member in members:
            check_member(member)
        self.n = len(members)
        self.device = members[0].device
        first = members[0]
        self.n_critics = len(first.critic.q_networks)
        self.actor_plan = _mlp_plan(first.actor.latent_pi, "the actor")
        self.critic_plan = _mlp_plan(first.critic.q_networks[0], "the critic")
        self.action_dim = int(np.prod(cast(tuple[int, ...], first.action_space.shape)))  # a Box (check_member)
        self.learn_ent_coef = first.ent_coef_optimizer is not None
        self.members = members
        self._check_same_architecture()
        actor_rows, critic_rows, target_rows = self._sources()
        self.actor = _Stack([r for r, _ in actor_rows], actor_rows[0][1], self.device)
        self.critic = _Stack([r for r, _ in critic_rows], critic_rows[0][1], self.device)
        self.critic_target = _Stack([r for r, _ in target_rows], target_rows[0][1], self.device)
        for tensor in self.critic_target.tensors:
            tensor.requires_grad_(False)
        actor_group = first.actor.optimizer.param_groups[0]
        critic_group = first.critic.optimizer.param_groups[0]
        self.actor_optimizer = StackedAdam(self.actor.tensors, self.n, actor_group["betas"], actor_group["eps"])
        self.critic_optimizer = StackedAdam(self.critic.tensors, self.n, critic_group["betas"], critic_group["eps"])
        self.log_ent_coef = th.zeros(self.n, device=self.device, requires_grad=True)
        ent_optimizer = first.ent_coef_optimizer
        ent_group = ent_optimizer.param_groups[0] if ent_optimizer is not None else actor_group
        self.ent_coef_optimizer = StackedAdam([self.log_ent_coef], self.n, ent_group["betas"], ent_group["eps"])
        self.pull()

    # ------------------------------------------------------------------ members <-> stacked tensors
    def _check_same_architecture(self) -> None:
        first = self.members[0]
        shapes = [tuple(p.shape) for p in first.policy.parameters()]
        for index, member in enumerate(self.members[1:], start=1):
            if [tuple(p.shape) for p in member.policy.parameters()] != shapes:
                raise ValueError(f"population.engine: batched needs identical member networks; member {index} differs")
            if (member.ent_coef_optimizer is not None) != self.learn_ent_coef:
                raise ValueError("population.engine: batched needs every member to learn ent_coef ('auto') or none")

    def _sources(self) -> tuple[list, list, list]:
        actor_rows = [_actor_sources(m) for m in self.members]
        critic_rows = [row for m in self.members for row in _critic_sources(m.critic)]
        target_rows = [row for m in self.members for row in _critic_sources(m.critic_target)]
        return actor_rows, critic_rows, target_rows

    def pull(self) -> None:
        """Copy every member's learner state and hyperparameters into the stacked tensors (after a transfer, a load)."""
        for member in self.members:
            # What SAC.train does first: the member's own learning rates (TwoRateSAC's critic rate included).
            optimizers: list[th.optim.Optimizer] = [member.actor.optimizer, member.critic.optimizer]
            if member.ent_coef_optimizer is not None:  # learn_ent_coef (the same for every member, checked)
                optimizers.append(member.ent_coef_optimizer)
            member._update_learning_rate(optimizers)
        actor_rows, critic_rows, target_rows = self._sources()
        self.actor.rebind([r for r, _ in actor_rows])
        self.critic.rebind([r for r, _ in critic_rows])
        self.critic_target.rebind([r for r, _ in target_rows])
        for stack in (self.actor, self.critic, self.critic_target):
            stack.pull()
        self._pull_optimizer(self.actor, self.actor_optimizer, [m.actor.optimizer for m in self.members])
        self._pull_optimizer(self.critic, self.critic_optimizer, [m.critic.optimizer for m in self.members])
        self._pull_ent_coef()
        device, dtype = self.device, th.float32
        self.gamma = th.tensor([m.gamma for m in self.members], device=device, dtype=dtype)
        self.taus = [float(m.tau) for m in self.members]
        self.target_entropy = th.tensor([float(m.target_entropy) for m in self.members], device=device, dtype=dtype)

    def _slots(self, stack: _Stack, index: int) -> list[tuple[int, int, nn.Parameter]]:
        """Member ``index``'s parameters behind a stack, as (stacked row g, tensor k, parameter)."""
        pieces = len(stack.sources) // self.n
        return [(g, k, param) for g in range(index * pieces, (index + 1) * pieces) for k, param in enumerate(stack.sources[g])]

    def _pull_optimizer(self, stack: _Stack, optimizer: StackedAdam, sources: list[th.optim.Optimizer]) -> None:
        with th.no_grad():
            for index, source in enumerate(sources):
                optimizer.lr[index] = float(source.param_groups[0]["lr"])
                slots = self._slots(stack, index)
                first = source.state.get(slots[0][2], {})
                optimizer.steps[index] = float(first["step"]) if "step" in first else 0.0
                for g, k, param in slots:
                    state = source.state.get(param, {})
                    for key, target in (("exp_avg", optimizer.exp_avg[k]), ("exp_avg_sq", optimizer.exp_avg_sq[k])):
                        value = state.get(key)
                        if value is None:
                            target[g].zero_()
                        else:
                            target[g].copy_(value.T if stack.transposed[k] else value)

    def _push_optimizer(self, stack: _Stack, optimizer: StackedAdam, targets: list[th.optim.Optimizer]) -> None:
        for index, target in enumerate(targets):
            step = th.tensor(float(optimizer.steps[index]), dtype=th.float32)
            for g, k, param in self._slots(stack, index):
                exp_avg, exp_avg_sq = optimizer.exp_avg[k][g], optimizer.exp_avg_sq[k][g]
                if stack.transposed[k]:
                    exp_avg, exp_avg_sq = exp_avg.T, exp_avg_sq.T
                target.state[param] = {
                    "step": step.clone(),
                    "exp_avg": exp_avg.detach().clone().contiguous(),
                    "exp_avg_sq": exp_avg_sq.detach().clone().contiguous(),
                }

    def _pull_ent_coef(self) -> None:
        with th.no_grad():
            if not self.learn_ent_coef:
                self.fixed_ent_coef = th.cat([m.ent_coef_tensor.detach().reshape(1) for m in self.members]).to(self.device)
                return
            self.log_ent_coef.copy_(th.cat([_log_ent_coef(m).detach().reshape(1) for m in self.members]))
            optimizer = self.ent_coef_optimizer
            for index, member in enumerate(self.members):
                source = _ent_coef_optimizer(member)
                optimizer.lr[index] = float(source.param_groups[0]["lr"])
                state = source.state.get(_log_ent_coef(member), {})
                optimizer.steps[index] = float(state["step"]) if "step" in state else 0.0
                for key, target in (("exp_avg", optimizer.exp_avg[0]), ("exp_avg_sq", optimizer.exp_avg_sq[0])):
                    target[index] = state[key].reshape(()) if key in state else 0.0

    def _push_ent_coef(self) -> None:
        if not self.learn_ent_coef:
            return
        optimizer = self.ent_coef_optimizer
        with th.no_grad():
            for index, member in enumerate(self.members):
                log_ent_coef = _log_ent_coef(member)
                log_ent_coef.copy_(self.log_ent_coef[index].reshape(log_ent_coef.shape))
                _ent_coef_optimizer(member).state[log_ent_coef] = {
                    "step": th.tensor(float(optimizer.steps[index]), dtype=th.float32),
                    "exp_avg": optimizer.exp_avg[0][index].reshape(log_ent_coef.shape).clone(),
                    "exp_avg_sq": optimizer.exp_avg_sq[0][index].reshape(log_ent_coef.shape).clone(),
                }

    def push(self) -> None:
        """Write the stacked learner state back into the members (networks, entropy coefficient, Adam states)."""
        for stack in (self.actor, self.critic, self.critic_target):
            stack.push()
        self._push_optimizer(self.actor, self.actor_optimizer, [m.actor.optimizer for m in self.members])
        self._push_optimizer(self.critic, self.critic_optimizer, [m.critic.optimizer for m in self.members])
        self._push_ent_coef()

    # ------------------------------------------------------------------ networks
    @staticmethod
    def _mlp(plan: list[nn.Module], tensors: list[th.Tensor], x: th.Tensor) -> th.Tensor:
        k = 0
        for layer in plan:
            if isinstance(layer, nn.Linear):
                x = th.baddbmm(tensors[k + 1].unsqueeze(1), x, tensors[k])
                k += 2
            else:
                x = layer(x)
        return x

    def actor_forward(self, observations: th.Tensor, noise: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Squashed-Gaussian actions and log-probabilities of all members (SB3's ``actor.action_log_prob``).

        :param observations: (N, B, obs_dim) or (1, B, obs_dim)
        :param noise: (N, B, action_dim) standard normal draws (what ``Normal.rsample`` would draw)
        :return: actions (N, B, action_dim) in [-1, 1], log-probabilities (N, B)
        """
        tensors = self.actor.tensors
        observations = observations.expand(self.n, -1, -1)
        latent = self._mlp(self.actor_plan, tensors[:-4], observations)
        mean = th.baddbmm(tensors[-3].unsqueeze(1), latent, tensors[-4])
        log_std = th.baddbmm(tensors[-1].unsqueeze(1), latent, tensors[-2]).clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = th.ones_like(mean) * log_std.exp()
        gaussian = mean + noise * std
        actions = th.tanh(gaussian)
        log_prob = (-((gaussian - mean) ** 2) / (2 * std**2) - std.log() - LOG_SQRT_2PI).sum(dim=-1)
        log_prob = log_prob - th.log(1 - actions**2 + SQUASH_EPSILON).sum(dim=-1)
        return actions, log_prob

    def critic_forward(self, stack: _Stack, observations: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Q-values of every member's critics (or target critics).

        :return: (N, n_critics, B)
        """
        inputs = th.cat([observations.expand(self.n, -1, -1), actions.expand(self.n, -1, -1)], dim=-1)
        batch = inputs.shape[1]
        inputs = inputs.unsqueeze(1).expand(-1, self.n_critics, -1, -1).reshape(self.n * self.n_critics, batch, -1)
        return self._mlp(self.critic_plan, stack.tensors, inputs).view(self.n, self.n_critics, batch)

    @th.no_grad()
    def act(self, observations: np.ndarray) -> np.ndarray:
        """One stochastic action per member (``predict(deterministic=False)`` before unscaling), in [-1, 1].

        :param observations: (N, obs_dim), member i's observation in row i
        :return: (N, action_dim)
        """
        obs = th.as_tensor(observations, dtype=th.float32, device=self.device).reshape(self.n, 1, -1)
        noise = th.randn((self.n, 1, self.action_dim), device=self.device)
        actions, _ = self.actor_forward(obs, noise)
        return actions.squeeze(1).cpu().numpy()

    # ------------------------------------------------------------------ the fused update
    def train_step(self, batch: StackedBatch, noise: th.Tensor | None = None) -> dict[str, th.Tensor]:
        """One gradient step of every member on its own batch: ``SAC.train(gradient_steps=1)`` for all at once.

        :param batch: the members' minibatches
        :param noise: (N, 2, B, action_dim) standard normal draws for the actions at s and s' (default: drawn from
            torch's global generator, member by member in SB3's order)
        :return: per-member losses and entropy coefficients, (N,) tensors
        """
        batch_size = batch.rewards.shape[1]
        if noise is None:
            noise = th.randn((self.n, 2, batch_size, self.action_dim), device=self.device)
        actions_pi, log_prob = self.actor_forward(batch.observations, noise[:, 0])
        out: dict[str, th.Tensor] = {}
        if self.learn_ent_coef:
            ent_coef = th.exp(self.log_ent_coef.detach())
            ent_coef_loss = -(self.log_ent_coef[:, None] * (log_prob + self.target_entropy[:, None]).detach()).mean(dim=1)
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.sum().backward()
            self.ent_coef_optimizer.step()
            out["ent_coef_loss"] = ent_coef_loss.detach()
        else:
            ent_coef = self.fixed_ent_coef
        with th.no_grad():
            next_actions, next_log_prob = self.actor_forward(batch.next_observations, noise[:, 1])
            next_q = self.critic_forward(self.critic_target, batch.next_observations, next_actions).min(dim=1).values
            next_q = next_q - ent_coef[:, None] * next_log_prob
            target_q = batch.rewards + (1 - batch.dones) * self.gamma[:, None] * next_q
        current_q = self.critic_forward(self.critic, batch.observations, batch.actions)
        critic_loss = 0.5 * ((current_q - target_q[:, None]) ** 2).mean(dim=2).sum(dim=1)
        self.critic_optimizer.zero_grad()
        critic_loss.sum().backward()
        self.critic_optimizer.step()
        min_q_pi = self.critic_forward(self.critic, batch.observations, actions_pi).min(dim=1).values
        actor_loss = (ent_coef[:, None] * log_prob - min_q_pi).mean(dim=1)
        self.actor_optimizer.zero_grad()
        # Only the actor's gradients: SB3's backward() also fills the critic's, which its next zero_grad() discards.
        grads = th.autograd.grad(actor_loss.sum(), self.actor.tensors)
        for tensor, grad in zip(self.actor.tensors, grads):
            tensor.grad = grad
        self.actor_optimizer.step()
        self._polyak()
        out.update(critic_loss=critic_loss.detach(), actor_loss=actor_loss.detach(), ent_coef=ent_coef)
        return out

    @th.no_grad()
    def _polyak(self) -> None:
        if len(set(self.taus)) == 1:  # SB3's polyak_update: target <- (1 - tau) target + tau param
            targets = self.critic_target.tensors
            th._foreach_mul_(targets, 1 - self.taus[0])
            th._foreach_add_(targets, self.critic.tensors, alpha=self.taus[0])
            return
        taus = th.tensor(self.taus, device=self.device).repeat_interleave(self.n_critics)
        for param, target in zip(self.critic.tensors, self.critic_target.tensors):
            shape = (-1,) + (1,) * (param.dim() - 1)
            target.mul_(1 - taus.view(shape)).add_(param * taus.view(shape))
