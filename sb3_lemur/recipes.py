"""Recipes: an algorithm as an assembly of parts (a reward source, a population, the run parts of its own outer loop, its
config section), the core parts' factories (per-teacher, pooled and ground-truth reward sources; MORL/D and
single-policy populations, their SAC members' keyword arguments), and the recipes of LEMUR's own pipeline (LEMUR, the
Oracle, Utilitarian, Naive), which are made of core parts only.

The registry of every algorithm, the baselines' recipes included, is :mod:`sb3_lemur.algorithms`, above the core.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_lemur.env_util import make_vec_env
from sb3_lemur.morld.batched import BatchedMORLDPopulation
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.pooled_learner import PooledRewardLearner
from sb3_lemur.populations import PopulationFactory
from sb3_lemur.preferences.teachers import TeacherPanel
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_source import GroundTruthRewardSource, RewardSource, preference_source
from sb3_lemur.run_context import RunContext
from sb3_lemur.run_store import front_alignment

RewardSourceFactory = Callable[[RunContext, TeacherPanel], RewardSource]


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
    engine_kwargs: dict[str, Any] = {}
    if pop.engine == "batched":
        # One env per member, seeded from the run seed (member i's env: seed + 1000 + i).
        population_class = BatchedMORLDPopulation
        env = make_vec_env(lemur.env_id, 1 if single else pop.pop_size, seed=lemur.seed + 1000, env_kwargs=config.env_kwargs)
        engine_kwargs["warmup_turns"] = 0 if single else pop.warmup_turns
        engine_kwargs["warmup_engine"] = pop.warmup_engine
        engine_kwargs["solo_env"] = lemur.env  # a sequential warm-up's turns run on the run's own env
    return population_class(
        env, lemur.reward, lemur.eval_env, pop_size=1 if single else pop.pop_size, storage=lemur.buffer,
        exchange_every=pop.exchange_every, update_passes=pop.update_passes, neighborhood_size=pop.neighborhood_size,
        weight_adaptation=None if single else pop.weight_adaptation, delta=pop.delta,
        transfer=pop.transfer and not single, transfer_rule=pop.transfer_rule, shared_buffer=pop.shared_buffer,
        weight_init="mean" if single else "spread", objective_names=lemur.objective_names(),
        relabel=pop.relabel, scalarization=pop.scalarization, eval_episodes=config.eval_episodes, gamma=config.member.gamma,
        teacher_weights=lemur.ground_truth_weights(0), teacher_names=list(lemur.active), ref_point=lemur.active_ref_point(),
        member_kwargs=member_kwargs(config, lemur.env.action_space) if kwargs is None else kwargs, seed=lemur.seed,
        log_dir=lemur.run_dir, log_formats=lemur.log_formats, verbose=lemur.verbose, **engine_kwargs,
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


class RunPart:
    """A part of a recipe beyond its reward source and population: a stage before the MORL stage (MORAL's experts and
    AIRL rewards), feedback of its own (MORAL's active queries), a weighting of the members (FPbRL's GGF weights).

    LEMUR's loop calls every part of its recipe at fixed points; each method here does nothing, a part overrides the
    ones it needs. A part is built at the end of the run's construction (``part_class(run)``) and may refuse the run's
    configuration there with a :class:`~sb3_lemur.config.ConfigError`.
    """

    def pre_morl(self, run: RunContext) -> None:
        """Work between pre-training and the MORL stage; resumable: called again after a restart until the population
        exists (a checkpoint after each piece keeps what is done).

        :param run: the run
        """

    def turn_callbacks(self, run: RunContext) -> list[BaseCallback]:
        """SB3 callbacks of every MORL turn (before the caller's), e.g. to ask a query in the middle of a turn.

        :param run: the run
        """
        return []

    def between_turns(self, run: RunContext) -> None:
        """After the run's own events between two MORL turns (teachers joining, feedback).

        :param run: the run
        """

    def after_turn(self, run: RunContext) -> None:
        """After every MORL turn (its evaluation included).

        :param run: the run
        """

    def teacher_joined(self, run: RunContext, name: str) -> None:
        """A teacher joined (the reward source and the population know already).

        :param run: the run
        :param name: the teacher's name
        """

    def state(self) -> dict[str, Any]:
        """JSON-able counters, saved in the checkpoint's state file (its ``extra`` entry, beside the source's)."""
        return {}

    def save(self, directory: Path) -> None:
        """Write the part's own files into the checkpoint folder being built.

        :param directory: the new checkpoint folder
        """

    def restore(self, run: RunContext, state: dict[str, Any], checkpoint: Path) -> None:
        """Restore what :meth:`state` and :meth:`save` wrote (after the reward source's state, before the population is
        rebuilt; the parts in recipe order).

        :param run: the run
        :param state: the saved state file's ``extra`` entry
        :param checkpoint: the checkpoint folder
        """

    def log(self, run: RunContext, logger: Any) -> None:
        """Record the part's figures at each population log (after the run's own).

        :param run: the run
        :param logger: the SB3 logger
        """

    def results(self, run: RunContext) -> dict[str, Any]:
        """The part's ``results.json`` entries.

        :param run: the run
        """
        return {}


RunPartFactory = Callable[[RunContext], RunPart]


def default_feedback_interval(config: Any) -> int:
    """K, LEMUR's MORL steps between feedback sessions (``feedback_interval``).

    :param config: the run's configuration
    """
    return int(config.feedback_interval)


def front_alignment_of(run: RunContext) -> dict[str, Any] | None:
    """Reward-alignment metrics of a run's learned reward on its population's last evaluation episodes, component j
    read as teacher j's utility by the reward source (None for the Oracle, or before any evaluation).

    :param run: the run
    """
    if run.oracle:
        return None
    anchors = [np.asarray(run.teacher(n).anchor, dtype=np.float32) for n in run.active]
    return front_alignment(
        run.reward, run.population, run.active, run.ground_truth_weights(run.num_timesteps),
        lambda learned, j: run.source.learned_utility(learned, j, anchors[j]), run.config.member.gamma,
    )  # fmt: skip


@dataclass(frozen=True)
class Recipe:
    """One algorithm as parts.

    :param name: its ``--algo`` name
    :param reward_source: builds the reward source from the run and the teachers active at step 0
    :param population: builds the population once pre-training is over
    :param section: the config section that belongs to the algorithm (None: LEMUR's keys only)
    :param pads_terminations: whether its reward models handle segments padded after a termination
    :param accepts_humans: whether a person may be one of its teachers (methods that read every teacher's ground truth
        or pool their labels cannot have one)
    :param parts: the run parts of its own outer loop (:class:`RunPart`), built in this order
    :param member_kwargs: SB3 keyword arguments of its SAC members, from the config and the action space
    :param feedback_interval: K, MORL steps between feedback sessions, from the config
    :param alignment: its reward-alignment metrics for the logs and ``results.json``
    :param fixed_teachers: why its teachers cannot join after step 0 (None: they may)
    """

    name: str
    reward_source: RewardSourceFactory
    population: PopulationFactory
    section: str | None = None
    pads_terminations: bool = True
    accepts_humans: bool = False
    parts: tuple[RunPartFactory, ...] = ()
    member_kwargs: Callable[[Any, Any], dict[str, Any]] = member_kwargs
    feedback_interval: Callable[[Any], int] = default_feedback_interval
    alignment: Callable[[Any], dict[str, Any] | None] = front_alignment_of
    fixed_teachers: str | None = None


def per_teacher_source(lemur: RunContext, panel: TeacherPanel) -> RewardSource:
    """One preference-trained reward model per teacher (LEMUR's).

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    return preference_source(PreferenceRewardLearner, lemur, panel)


def pooled_source(lemur: RunContext, panel: TeacherPanel) -> RewardSource:
    """One reward model on the union of every teacher's labels, conditioned on the mean of their anchors (Naive's).

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    anchor = np.mean(np.asarray([t.weights for t in lemur.config.teachers], dtype=np.float64), axis=0)
    return preference_source(PooledRewardLearner, lemur, panel, pooled_anchor=anchor)


def ground_truth_source(lemur: RunContext, panel: TeacherPanel) -> RewardSource:
    """The teachers' ground-truth utilities (the Oracle's upper bound: nothing is asked).

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    return GroundTruthRewardSource(lemur.ground_truth_weights(0))


LEMUR_RECIPE = Recipe("lemur", per_teacher_source, morld_population, accepts_humans=True)
ORACLE_RECIPE = Recipe("oracle", ground_truth_source, morld_population)
UTILITARIAN_RECIPE = Recipe("utilitarian", per_teacher_source, single_policy_population)
NAIVE_RECIPE = Recipe("naive", pooled_source, single_policy_population)
# LEMUR's pipeline and the baselines that differ from it only in how the teachers' signals are aggregated.
CORE_RECIPES: dict[str, Recipe] = {r.name: r for r in (LEMUR_RECIPE, ORACLE_RECIPE, UTILITARIAN_RECIPE, NAIVE_RECIPE)}


__all__ = [
    "CORE_RECIPES",
    "Recipe",
    "RewardSourceFactory",
    "RunPart",
    "RunPartFactory",
    "build_morld",
    "default_feedback_interval",
    "front_alignment_of",
    "ground_truth_source",
    "member_kwargs",
    "morld_population",
    "per_teacher_source",
    "pooled_source",
    "single_policy_population",
]
