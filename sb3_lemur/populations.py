"""The population part of a recipe (Algorithm 1's MORL/D box): the protocol LEMUR's loop trains through, and the core
factories that build one from a run: MORL/D over the m learned utilities, or a single policy at the simplex centre.

The baselines bring their own factories (Envelope Q-learning, FPbRL's PPO, MORAL's posterior-weighted SAC); all of
them report their front through one :class:`~sb3_lemur.morld.reporting.FrontReporter`.
"""

from __future__ import annotations

import os
from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import make_vec_env
from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.batched import BatchedMORLDPopulation
from sb3_lemur.morld.evaluation import MemberEvaluation
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.run_context import RunContext


class Population(Protocol):
    """What LEMUR's loop asks of a population: one MORL turn at a time, its evaluated front, its checkpoint."""

    num_timesteps: int
    exchange_every: int
    weights: np.ndarray
    members: list[Any]
    evaluations: list[MemberEvaluation]
    teacher_names: list[str]
    objective_names: list[str]
    teacher_weights: np.ndarray | None
    ref_point: np.ndarray | None
    archive: ParetoArchive
    on_log: Any

    @property
    def m(self) -> int:
        """Dimension of the reward the members optimise."""

    @property
    def storage(self) -> RelabelingReplayBuffer:
        """The buffer the members sample from (the shared one)."""

    def train_turn(self, steps: int, callback: BaseCallback | None = None) -> bool:
        """One MORL turn of ``steps`` env steps, then evaluation and logging; False if a callback asked to stop."""

    def evaluate(self) -> list[MemberEvaluation]:
        """Evaluate every member now."""

    def report(self) -> dict[str, Any]:
        """The last evaluation as plain numbers (front, hypervolume, ...)."""

    def set_weight(self, index: int, weight: np.ndarray) -> None:
        """Give member ``index`` a new weight."""

    def set_reward_function(self, reward_function: TransitionReward, weights: np.ndarray | None = None) -> None:
        """Switch the vector reward (a teacher joined)."""

    def rewards_updated(self, relabel_all: bool) -> None:
        """The reward models were refitted: rescore what depends on them; relabel every stored transition now if asked."""

    def save(self, directory: str | os.PathLike) -> None:
        """Write the population into a checkpoint folder."""

    def load_members(self, directory: str | os.PathLike) -> None:
        """Restore what :meth:`save` wrote."""


class PopulationFactory(Protocol):
    """Builds a run's population once pre-training is over (and again on resume, before its members are loaded)."""

    def __call__(self, lemur: RunContext) -> Population:
        """
        :param lemur: the run (env, reward, buffer, config, teachers)
        """


def member_kwargs(config: Any, action_space: Any) -> dict[str, Any]:
    """SB3 keyword arguments of every SAC member, from the config's ``member`` section.

    :param config: the run's configuration
    :param action_space: the env's action space (MO-SAC's options apply to continuous actions only)
    """
    member = config.member
    kwargs: dict[str, Any] = dict(
        learning_rate=member.learning_rate, batch_size=member.batch_size, tau=member.tau,
        learning_starts=member.learning_starts,
        train_freq=member.train_freq, gradient_steps=member.gradient_steps, policy_kwargs=dict(net_arch=member.net_arch),
        device=config.device,
    )  # fmt: skip
    if not hasattr(action_space, "n"):
        if member.critic_learning_rate is not None:
            kwargs["critic_learning_rate"] = member.critic_learning_rate
        kwargs.update(
            ent_coef_learning_rate=member.ent_coef_learning_rate, actor_update_freq=member.actor_update_freq,
            vector_critic=member.vector_critic, network_init=member.network_init,
        )  # fmt: skip
    if member.target_entropy_scale is not None:
        kwargs["target_entropy_scale"] = member.target_entropy_scale
        kwargs["target_entropy_convention"] = member.target_entropy_convention
    return kwargs


def build_morld(lemur: RunContext, single: bool, kwargs: dict[str, Any] | None = None) -> MORLDPopulation:
    """A MORL/D population on the run's buffer and reward (the batched engine when the config asks for it).

    :param lemur: the run
    :param single: one member at the simplex centre, no PSA, no transfer (a single policy on the mean utility)
    :param kwargs: the members' SB3 keyword arguments (default: :func:`member_kwargs`)
    """
    config, pop = lemur.config, lemur.config.population
    population_class: type[MORLDPopulation] = MORLDPopulation
    env = lemur.env
    if pop.engine == "batched":
        # One env per member, seeded from the run seed (member i's env: seed + 1000 + i).
        population_class = BatchedMORLDPopulation
        env = make_vec_env(lemur.env_id, 1 if single else pop.pop_size, seed=lemur.seed + 1000, env_kwargs=config.env_kwargs)
    return population_class(
        env, lemur.reward, lemur.eval_env, pop_size=1 if single else pop.pop_size, storage=lemur.buffer,
        exchange_every=pop.exchange_every, update_passes=pop.update_passes, neighborhood_size=pop.neighborhood_size,
        weight_adaptation=None if single else pop.weight_adaptation, delta=pop.delta,
        transfer=pop.transfer and not single, transfer_rule=pop.transfer_rule, shared_buffer=pop.shared_buffer,
        weight_init="mean" if single else "spread", objective_names=lemur.objective_names(),
        relabel=pop.relabel, scalarization=pop.scalarization, eval_episodes=config.eval_episodes, gamma=config.member.gamma,
        teacher_weights=lemur.ground_truth_weights(0), teacher_names=list(lemur.active), ref_point=lemur.active_ref_point(),
        member_kwargs=member_kwargs(config, lemur.env.action_space) if kwargs is None else kwargs, seed=lemur.seed,
        log_dir=lemur.run_dir, log_formats=lemur.log_formats, verbose=lemur.verbose,
    )  # fmt: skip


def morld_population(lemur: RunContext) -> MORLDPopulation:
    """LEMUR's population: MORL/D over the m learned utilities (PSA, transfer, ``population.pop_size`` members).

    :param lemur: the run
    """
    return build_morld(lemur, single=False)


def single_policy_population(lemur: RunContext) -> MORLDPopulation:
    """One SAC on the arithmetic mean of the learned utilities (the Utilitarian and Naive baselines' optimiser).

    :param lemur: the run
    """
    return build_morld(lemur, single=True)


def front_table(population: Population) -> list[dict[str, Any]]:
    """The members at the population's last evaluation: weight, learned and ground-truth returns, whether
    non-dominated (empty before any evaluation).

    :param population: the population
    """
    if not population.evaluations:
        return []
    report = population.report()
    return [
        {
            "member": i,
            "weight": population.weights[i].tolist(),
            "learned_return": evaluation.learned_return.tolist(),
            "teacher_return": None if evaluation.teacher_return is None else evaluation.teacher_return.tolist(),
            "non_dominated": report.get("non_dominated", [None] * (i + 1))[i],
        }
        for i, evaluation in enumerate(population.evaluations)
    ]


def closest_member(population: Population, weight: np.ndarray | None = None) -> Any:
    """The member whose weight is closest to ``weight`` (a trade-off between the teachers).

    :param population: the population
    :param weight: (m,) desired trade-off; default: the middle of the simplex
    :raises ValueError: for a weight of another length than the reward's
    """
    m = population.m
    target = np.full(m, 1.0 / m) if weight is None else np.asarray(weight, dtype=np.float32)
    if target.shape != (m,):
        raise ValueError(f"weight has shape {target.shape}, expected ({m},): one entry per teacher")
    return population.members[int(np.argmin(np.linalg.norm(population.weights - target, axis=1)))]


__all__ = [
    "Population", "PopulationFactory", "build_morld", "closest_member", "front_table", "member_kwargs", "morld_population",
    "single_policy_population",
]  # fmt: skip
