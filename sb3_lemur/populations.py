"""The population part of a recipe (Algorithm 1's MORL/D box): the protocol LEMUR's loop trains through, the base every
population shares (:class:`PopulationBase`: counters, weights, storages and one
:class:`~sb3_lemur.morld.reporting.FrontReporter`), the MORL stage's progress bar, and what a run reads of a population
(its front table, the member closest to a weight).

The factories that build a population from a run are recipe parts (:mod:`sb3_lemur.recipes` for LEMUR's own: MORL/D
or a single policy; the baselines bring theirs: Envelope Q-learning, FPbRL's PPO, MORAL's posterior-weighted SAC).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, Protocol

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecEnv

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.delegation import Delegated
from sb3_lemur.reward_models.base import TransitionReward

if TYPE_CHECKING:  # the population modules import this one: these are annotations only
    from sb3_lemur.morld.archive import ParetoArchive
    from sb3_lemur.morld.evaluation import MemberEvaluation
    from sb3_lemur.morld.reporting import FrontReporter
    from sb3_lemur.run_context import RunContext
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


class PopulationBase:
    """What every population has: the env, the reward, N weights, counters, the storage list, and one
    :class:`FrontReporter` (whose reporting attributes it shows as its own, :class:`~sb3_lemur.delegation.Delegated`).

    :param env: the training VecEnv
    :param reward_function: the m-dim reward the members optimise
    :param front: the front reporter
    :param pop_size: N (members, or evaluation points of one weight-conditioned learner)
    :param exchange_every: env steps per turn
    :param seed: run seed
    :param verbose: 0 or 1
    """

    teacher_weights = Delegated[np.ndarray | None](
        "front", "(n_teachers, d) ground-truth teacher weights, for reporting only.", writable=True
    )
    teacher_names = Delegated[list[str]]("front", "Names of the teachers, for log keys.", writable=True)
    objective_names = Delegated[list[str]]("front", "Names of the m reward components, for log keys.", writable=True)
    ref_point = Delegated[np.ndarray | None](
        "front", "Hypervolume reference point of the ground-truth teacher returns.", writable=True
    )
    evaluations = Delegated["list[MemberEvaluation]"]("front", "The members' last evaluations.", writable=True)
    archive = Delegated["ParetoArchive"]("front", "The Pareto archive of evaluated policies.", writable=True)
    on_log = Delegated[Callable[[Logger], None] | None](
        "front", "A function adding keys to each evaluation's log record.", writable=True
    )
    logger = Delegated[Logger]("front", "The population's SB3 logger.", writable=True)
    eval_env = Delegated[gym.Env]("front", "The evaluation env.", writable=True)
    eval_episodes = Delegated[int]("front", "Deterministic episodes per member evaluation.", writable=True)
    gamma = Delegated[float]("front", "Discount of the members and of the discounted figures.", writable=True)

    def __init__(
        self, env: VecEnv, reward_function: TransitionReward, front: FrontReporter, pop_size: int, exchange_every: int,
        seed: int = 0, verbose: int = 0,
    ):  # fmt: skip
        if pop_size < 1:
            raise ValueError(f"pop_size must be >= 1, got {pop_size}")
        if exchange_every < 1:
            raise ValueError(f"exchange_every must be >= 1, got {exchange_every}")
        self.env = env
        self.reward_function = reward_function
        self.m = reward_function.reward_dim
        self.front = front
        self.pop_size = pop_size
        self.exchange_every = exchange_every
        self.seed = seed
        self.verbose = verbose
        self.num_timesteps = 0
        self.current_member = 0
        self.iteration = 0
        self.train_seconds = 0.0
        self.members: list[Any] = []
        self.storages: list[RelabelingReplayBuffer] = []
        self.weights = np.zeros((pop_size, self.m), dtype=np.float32)

    @property
    def timings(self) -> dict[str, float]:
        """Seconds spent training and evaluating."""
        return {"train_seconds": self.train_seconds, "eval_seconds": self.front.eval_seconds}

    @property
    def storage(self) -> RelabelingReplayBuffer:
        """The shared storage (the first one without sharing)."""
        return self.storages[0]

    def _make_logger(self, name: str | None) -> Logger:
        return self.front.make_logger(name)

    def relabel_all(self) -> None:
        """Recompute every storage's stale reward cache now."""
        for storage in self.storages:
            storage.relabel_all()

    def rewards_updated(self, relabel_all: bool) -> None:
        """The reward models were refitted; relabel every stored transition now if ``relabel_all``.

        :param relabel_all: recompute every stale cached reward now instead of at sample time
        """
        if relabel_all:
            self.relabel_all()

    def evaluate(self) -> list[MemberEvaluation]:
        """Evaluate every member; offer each to the Pareto archive (on discounted learned returns, as MORL/D)."""
        return self.front.evaluate(self.members, self.weights, self.reward_function, self.num_timesteps, self.iteration)

    def learned_front(self) -> np.ndarray:
        """(N, m) members' discounted learned returns at the last evaluation."""
        return self.front.learned_front()

    def evaluate_archive(self, episodes: int | None = None) -> dict[str, Any]:
        """Ground-truth teacher returns of every archived policy, with their front metrics (see
        :meth:`FrontReporter.evaluate_archive`).

        :param episodes: deterministic episodes per archived policy (default: ``eval_episodes``)
        """
        if not self.members:
            return {}
        return self.front.evaluate_archive(self.members[0], self.reward_function, episodes)

    def report(self) -> dict[str, Any]:
        """The last evaluation as plain numbers: ground-truth front and its metrics (when teacher weights are known)."""
        return self.front.report(self.weights, self.num_timesteps)

    def log(self) -> None:
        """Record the last evaluation through the SB3 logger and dump it."""
        member_steps = [(int(m.num_timesteps), int(getattr(m, "_n_updates", 0))) for m in self.members]
        self.front.log(self.weights, self.num_timesteps, self.iteration, member_steps, self.timings)

    def learn(self, total_timesteps: int, callback: BaseCallback | None = None, progress_bar: bool = False) -> PopulationBase:
        """Train for ``total_timesteps`` more environment steps (over all members).

        :param total_timesteps: environment steps to add
        :param callback: SB3 callback passed to every member's ``learn``
        :param progress_bar: show one progress bar for the population (tqdm / rich)
        """
        target = self.num_timesteps + int(total_timesteps)
        bar = None
        callbacks: list[BaseCallback] = [] if callback is None else [callback]
        if progress_bar:
            from tqdm.rich import tqdm

            bar = tqdm(total=int(total_timesteps), desc="MORL/D")
            callbacks.append(PopulationProgress(bar))
        try:
            while self.num_timesteps < target:
                if not self.train_turn(min(self.exchange_every, target - self.num_timesteps), CallbackList(callbacks)):
                    break
        finally:
            if bar is not None:
                bar.close()
        return self

    def train_turn(self, steps: int, callback: BaseCallback | None = None) -> bool:
        """One turn of ``steps`` env steps, then evaluation and logging; False if a callback asked to stop."""
        raise NotImplementedError

    def _single_learner_turn(self, learner: BaseAlgorithm, steps: int, callback: BaseCallback | None = None) -> bool:
        """A turn of a population that is one learner (Envelope's network, FPbRL's PPO): it collects and trains for
        ``steps`` env steps, then the members are evaluated and the record logged.

        :param learner: the SB3 algorithm
        :param steps: env steps
        :param callback: SB3 callback for its ``learn``
        :return: False if a callback asked to stop
        """
        start = time.perf_counter()
        before = learner.num_timesteps
        learner.learn(steps, callback=callback, reset_num_timesteps=False, progress_bar=False)
        collected = learner.num_timesteps - before
        self.num_timesteps += collected
        self.train_seconds += time.perf_counter() - start
        if collected < steps:  # a callback stopped the turn: the next call finishes it
            return False
        self.evaluate()
        self.iteration += 1
        self.log()
        return collected >= steps


class PopulationProgress(BaseCallback):
    """Advances one progress bar over the whole population's environment steps."""

    def __init__(self, bar: Any) -> None:
        super().__init__()
        self.bar = bar

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True


@contextmanager
def morl_progress(show: bool, done: int, target: int) -> Iterator[list[BaseCallback]]:
    """A progress bar over a run's MORL stage, as the callbacks to add to every turn's (none when not shown or when
    nothing is left to do); closed on exit.

    :param show: whether to show it
    :param done: MORL-stage env steps done
    :param target: MORL-stage env steps in total
    """
    if not show or done >= target:
        yield []
        return
    from tqdm.rich import tqdm

    bar = tqdm(total=target, initial=done, desc="LEMUR MORL/D")
    try:
        yield [PopulationProgress(bar)]
    finally:
        bar.close()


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
    "Population", "PopulationBase", "PopulationFactory", "PopulationProgress", "closest_member", "front_table",
    "morl_progress",
]  # fmt: skip
