"""The runner of every algorithm (the LEMUR paper's Algorithm 1): explore, then alternate feedback sessions and MORL/D
turns on the rewards of a recipe's reward source.

:class:`Runner` is the loop; LEMUR (:class:`sb3_lemur.lemur.LEMUR`) is one recipe of it among the others (the
baselines' runners name theirs). The parts it is assembled from live one call away, each in its own module:

- the reward source (:mod:`sb3_lemur.reward_source`): per-teacher preference learner, pooled learner or ground truth;
- the feedback schedule (:class:`~sb3_lemur.preferences.schedule.FeedbackSchedule`): K, teachers joining, their
  weights changing (M and the budget are the reward source's);
- the population (:mod:`sb3_lemur.populations`): MORL/D or a single policy, reporting through one front reporter;
- the run store (:mod:`sb3_lemur.run_store`): checkpoints, resume, ``results.json`` figures and alignment;
- the recipe's run parts (:class:`~sb3_lemur.recipes.RunPart`): a baseline's own outer loop (MORAL's experts, AIRL and
  active queries; FPbRL's GGF weights), called at fixed points of :meth:`Runner.learn`.

Which parts a run uses is its recipe (:mod:`sb3_lemur.recipes`); the baselines' recipes and restoring a run of any
algorithm are in :mod:`sb3_lemur.algorithms`, above this module.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.utils import set_random_seed

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import ConfigError, LemurConfig, parse_config, saved_run_config
from sb3_lemur.delegation import Delegated
from sb3_lemur.env_util import make_mo_env, make_vec_env, reward_space_of
from sb3_lemur.exploration import KNNStateEntropyReward, entropy_kwargs, explorer_of_config, pretrain
from sb3_lemur.human.labelling import serve_labelling
from sb3_lemur.human.teacher import HumanTeacher
from sb3_lemur.morld.batched import check_batched_engine
from sb3_lemur.policy_set import policy_model, write_policy_set
from sb3_lemur.populations import Population, closest_member, front_table, morl_progress
from sb3_lemur.preferences.schedule import FeedbackSchedule
from sb3_lemur.preferences.segments import valid_segment_starts
from sb3_lemur.preferences.teachers import Teacher, TeacherPanel
from sb3_lemur.recipes import Recipe, RunPart, morld_population
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_source import GroundTruthRewardSource, RewardSource, fit_summary, log_feedback
from sb3_lemur.run_store import (
    ALIGNMENT_KEYS,
    BUFFER_FILE,
    CHECKPOINT,
    CHECKPOINTS,
    STATE_FILE,
    RunStore,
    drop_lost_progress,
    evaluation_protocol,
    load_rng,
    run_results,
    save_rng,
)
from sb3_lemur.scalarization import check_weight
from sb3_lemur.stopping import RunStopped, StopAtSafePoint, stop_requested
from sb3_lemur.teacher_setup import build_teacher, check_episode_length, check_teachers, run_teachers
from sb3_lemur.write_errors import clean_stale, space_shortfall

P = TypeVar("P", bound=RunPart)
__all__ = [
    "ALIGNMENT_KEYS", "CHECKPOINT", "CHECKPOINTS", "STATE_FILE", "Runner", "build_teacher",
    "check_episode_length", "drop_lost_progress", "evaluation_protocol", "fit_summary",
]  # fmt: skip


class Runner:
    """The loop every algorithm runs on Stable-Baselines3 (Algorithm 1), assembled from the parts of a recipe: k-NN
    pre-training, feedback sessions through the reward source, MORL turns of the population, checkpoints.

    A run lives in its run directory: preference datasets (``preferences/<teacher>/``, written as labels arrive),
    SB3 logs (``progress.csv``, TensorBoard), and the last checkpoint (``checkpoint/``: explorer or population members
    as SB3 zips, reward models with optimiser state, the shared buffer, counters and RNG states).
    ``load(run_dir)`` (on the class that runs its algorithm, or :func:`sb3_lemur.algorithms.load_run`) restores it and
    ``learn`` continues where it stopped.

    With ``oracle=True`` the same pipeline runs on the teachers' ground-truth utilities (no queries): the paper's upper
    bound. Scripted teachers read ground truth to answer; nothing else does, except evaluation reports.

    :param env_id: an MO env id (``mo-halfcheetah-v5``, ``mo-two-goal-point-v0``, ...)
    :param config: the run's configuration
    :param run_dir: where everything is written
    :param seed: run seed (env, torch, numpy, teachers, queries)
    :param oracle: train on ground-truth teacher utilities instead of learned ones (same as ``algo="oracle"``)
    :param teachers: override the scripted teachers with any :class:`Teacher` implementations (e.g. a human), in the
        order of ``config.teachers``; their ``start_step`` still comes from the config
    :param log_formats: SB3 logger formats
    :param verbose: 0 or 1
    :param algo: a recipe of this class (default: its first), e.g. for :class:`~sb3_lemur.lemur.LEMUR` one of its
        pipeline's (:data:`~sb3_lemur.recipes.CORE_RECIPES`)
    :param recipe: the parts to assemble instead of ``algo``'s (a baseline's recipe, see :mod:`sb3_lemur.algorithms`)
    """

    #: the recipes this class runs, by ``--algo`` name (each runner subclass brings its own)
    RECIPES: dict[str, Recipe] = {}

    def __init__(
        self,
        env_id: str,
        config: LemurConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        oracle: bool = False,
        teachers: list[Teacher] | None = None,
        log_formats: list[str] | None = None,
        verbose: int = 1,
        algo: str | None = None,
        recipe: Recipe | None = None,
    ):
        recipes = type(self).RECIPES
        if recipe is None and not recipes:
            raise ConfigError(
                f"{type(self).__name__} runs no recipe of its own: give recipe=, or use a runner of the registry"
            )
        if oracle and "oracle" not in recipes:
            name = type(self).__name__
            raise ConfigError(f"{name} has no oracle variant: run --algo oracle for the ground-truth upper bound")
        algo = "oracle" if oracle else algo or next(iter(recipes))  # by default the class's first recipe
        if recipe is None:
            if algo not in recipes:
                raise ConfigError(f"unknown algo {algo!r} for {type(self).__name__}: use one of {', '.join(recipes)}")
            recipe = recipes[algo]
        self.recipe = recipe
        self.algo = recipe.name
        late = [t.name for t in config.teachers if t.start_step != 0]
        if recipe.fixed_teachers is not None and late:
            raise ConfigError(f"{recipe.fixed_teachers}: teachers {late} must have start_step 0")
        self.env_id = env_id
        self.config = config
        self.run_dir = Path(run_dir).absolute()  # the labelling server serves files from it whatever the cwd
        self.store = RunStore(self.run_dir)
        self.seed = seed
        self.verbose = verbose
        self.log_formats = log_formats or (["stdout", "csv", "tensorboard"] if verbose else ["csv"])
        set_random_seed(seed)
        self.env = make_vec_env(env_id, config.n_envs, seed=seed, env_kwargs=config.env_kwargs)
        self.eval_env = make_mo_env(env_id, **config.env_kwargs)
        native_dim = reward_space_of(self.eval_env).shape[0]
        check_teachers(config, env_id, native_dim, self.algo, recipe.accepts_humans, teachers)
        if config.native_ref_point is not None and len(config.native_ref_point) != native_dim:
            raise ConfigError(
                f"native_ref_point has {len(config.native_ref_point)} entries but {env_id} has {native_dim} native "
                "objectives: give one reference value per objective, or null"
            )
        check_episode_length(self.eval_env, config.segment_length, env_id)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        clean_stale(self.run_dir)  # a checkpoint folder or file half-written when the last process died
        self.schedule = FeedbackSchedule(
            run_teachers(config, seed, native_dim, teachers),
            {t.name: t.start_step for t in config.teachers},
            recipe.feedback_interval(config),
            config.feedback_steps,
        )
        self.labelling: Any = None  # the labelling server, once started
        self._policies: dict[int, tuple[Any, Any]] = {}  # archive entry -> the model policy_for built for it
        self.explorer_timesteps = 0
        self.last_checkpoint_step = 0
        self.unfinished_turn = 0  # env steps left of a MORL turn a stop (or a callback) cut short
        self.wall_time_s = 0.0  # of the learn calls that ended; a running one adds its own (see elapsed_wall_time)
        self._learn_started: float | None = None
        self.last_alignment: dict[str, Any] | None = None
        self.explorer: Any
        self.explorer, self.buffer = explorer_of_config(self.env, config, seed)
        self.source: RewardSource = self._make_reward_source(TeacherPanel([self.teacher(n) for n in self.active]))
        if recipe.population is morld_population:
            n_objectives = len(self.source.objective_names([t.name for t in self.all_teachers]))
            if config.population.pop_size < n_objectives:
                raise ConfigError(
                    f"population.pop_size {config.population.pop_size} is below the {n_objectives} objectives of the "
                    f"population ({n_objectives} teachers): MORL/D spreads one member per simplex corner at least; "
                    f"set population.pop_size:{n_objectives} or more"
                )
        self.population: Any = None  # a Population once pre-training is over
        if config.population.engine == "batched":
            try:
                check_batched_engine(self.env.action_space, self.member_kwargs())
            except ValueError as error:
                raise ConfigError(f"{env_id}: {error}") from None
        self.parts = [make_part(self) for make_part in recipe.parts]  # the recipe's own outer-loop parts

    # ------------------------------------------------------------------ Algorithm 1
    def learn(
        self, total_timesteps: int | None = None, callback: BaseCallback | None = None, progress_bar: bool = False
    ) -> Runner:
        """Run (or continue) the run until the MORL stage has ``total_timesteps`` env steps (default: the config's).

        Algorithm 1: k-NN pre-training for ``explorer_steps`` -> first feedback session (M queries per teacher, first
        fit) -> MORL/D turns, with a feedback session every ``feedback_interval`` steps while the query budget lasts,
        and a checkpoint every ``checkpoint_freq`` steps.

        A stop requested by a signal (:mod:`sb3_lemur.stopping`) is honoured at the next safe point: after the current
        env step of the explorer or a member (the turn is finished by the resumed run, with the same member), or once
        a feedback session's labels are stored and fitted; the run writes a checkpoint and raises
        :class:`~sb3_lemur.stopping.RunStopped`.

        :param total_timesteps: MORL-stage env steps in total (not added: a resumed run stops at the same budget)
        :param callback: SB3 callback passed to the explorer's and every member's ``learn``
        :param progress_bar: progress bars (explorer, then the MORL stage)
        """
        self._learn_started = time.perf_counter()
        target = self.config.n_timesteps if total_timesteps is None else int(total_timesteps)
        self.start_labelling()
        try:
            self.explore(callback, progress_bar)  # unsupervised pre-training, in checkpointed chunks
            if self.population is None:
                self.start_morl()  # the population takes over the explorer's buffer
            if self.learner is not None and self.last_feedback_step is None and self.segments_available():
                self._feedback(list(self.active), self.num_timesteps)  # the first session
                self.save()
            callbacks = [c for part in self.parts for c in part.turn_callbacks(self)] + [StopAtSafePoint()]
            callbacks += [] if callback is None else [callback]
            with morl_progress(progress_bar, self.num_timesteps, target) as bar:
                while self.num_timesteps < target:
                    self._stop_if_requested()
                    if self.unfinished_turn:  # the rest of a turn cut short: its events took place already
                        steps = min(self.unfinished_turn, target - self.num_timesteps)
                    else:
                        self._due_events()  # teachers joining or changing; feedback when the schedule says so
                        steps = min(self.population.exchange_every, target - self.num_timesteps)
                        self.unfinished_turn = steps
                        self._stop_if_requested()  # e.g. a signal during the session: it is stored and fitted
                    before = self.num_timesteps
                    finished = self.population.train_turn(steps, CallbackList(callbacks + bar))  # one MORL/D turn
                    self.unfinished_turn = 0 if finished else max(0, steps - (self.num_timesteps - before))
                    if not finished:
                        self._stop_if_requested()
                        break  # a callback asked to stop: the turn is finished by the next learn
                    for part in self.parts:
                        part.after_turn(self)
                    if self._checkpoint_due():
                        self.save(periodic=True)
            self.save()
            self.write_policy_set()  # the run's product: its archive, re-played, as SB3 zips
        finally:
            self.wall_time_s = self.elapsed_wall_time()
            self._learn_started = None
        return self

    def elapsed_wall_time(self) -> float:
        """Seconds spent in ``learn`` so far, over every process of the run: what the checkpoints store, so that a run
        killed between checkpoints resumes with the time up to its last checkpoint."""
        running = 0.0 if self._learn_started is None else time.perf_counter() - self._learn_started
        return self.wall_time_s + running

    def explore(self, callback: BaseCallback | None = None, progress_bar: bool = False) -> None:
        """Pre-train the explorer on the k-NN state-entropy reward until ``explorer_steps``, checkpointing each chunk.

        :param callback: SB3 callback for the explorer's ``learn``
        :param progress_bar: show SB3's progress bar
        """
        config = self.config
        while self.explorer_timesteps < config.explorer_steps:
            chunk = config.explorer_steps - self.explorer_timesteps
            if config.checkpoint_freq > 0:
                chunk = min(chunk, config.checkpoint_freq)
            callbacks = CallbackList([StopAtSafePoint()] + ([] if callback is None else [callback]))
            pretrain(self.explorer, chunk, callback=callbacks, progress_bar=progress_bar)
            self.explorer_timesteps = int(self.explorer.num_timesteps)
            self._stop_if_requested()
            self.save(periodic=True)

    def start_morl(self) -> None:
        """End pre-training: run the recipe's pre-MORL work, then build the population on the explorer's buffer."""
        for part in self.parts:
            part.pre_morl(self)
        self.explorer = None  # its buffer lives on in the population
        if self.buffer.relabel != self.config.population.relabel:
            # relabel: false (the ablation) freezes the MORL stage's learned rewards at insertion; the pre-training
            # transitions get theirs frozen at first use (their k-NN values are dropped).
            self.buffer.relabel = self.config.population.relabel
            self.buffer.cache_versions.fill(-1)
        self.population = self.make_population()

    def _due_events(self) -> None:
        """Between two MORL turns: teachers join, ground-truth weights follow their schedules, people's models are
        refitted, and a feedback session takes place when the schedule says so and budget is left."""
        step = self.num_timesteps
        for name in self.schedule.joining(step):
            self.add_teacher(name)
        truth = self.ground_truth_weights(step)
        if truth is not None:
            self.population.teacher_weights = truth
            self.source.follow_teachers(truth)
        for teacher in self.human_teachers():
            teacher.current_step = step
        if self.source.refit_asynchronous(step, self.active) and self.config.relabel_all:
            self.buffer.relabel_all()
        if self.learner is not None and self.budget_left() and self.schedule.session_due(step):
            # Without pre-training the first session waits until the buffer holds one segment per query.
            if self.last_feedback_step is not None or self.segments_available():
                self._feedback(list(self.active), step)
        for part in self.parts:
            part.between_turns(self)

    def _feedback(self, names: list[str], step: int) -> None:
        """One feedback session at ``step`` (the reward source asks and refits), then what depends on the rewards.

        :param names: the teachers asked
        :param step: the MORL step
        """
        fits = self.source.feedback(names, step, self.query_store())
        if fits:
            self._rewards_updated()
        self.schedule.record_session(step)

    def _rewards_updated(self) -> None:
        if self.population is not None:
            self.population.rewards_updated(self.config.relabel_all)
        elif self.config.relabel_all:
            self.buffer.relabel_all()

    def _stop_if_requested(self) -> None:
        """At a safe point: when a stop signal arrived, write a checkpoint and raise :class:`RunStopped`."""
        if stop_requested():
            self.save()
            checkpoint = self.store.run_dir / CHECKPOINT
            raise RunStopped(self.run_dir, self.num_timesteps, self.explorer_timesteps, self.queries_used(), checkpoint)

    def _checkpoint_due(self) -> bool:
        freq = self.config.checkpoint_freq
        return freq > 0 and self.num_timesteps - self.last_checkpoint_step >= freq

    # ------------------------------------------------------------------ the recipe's parts and their extension points
    def _make_reward_source(self, panel: TeacherPanel) -> RewardSource:
        """The recipe's reward source.

        :param panel: the teachers active at step 0
        """
        return self.recipe.reward_source(self, panel)

    def make_population(self) -> Population:
        """The recipe's population, wired to this run's logs and buffer."""
        population = self.recipe.population(self)
        population.on_log = self._log_extras
        if getattr(population, "shared_buffer", True):
            # The batched engine regroups it into one column per member (after a sequential warm-up, in place).
            self.buffer = population.storage
        self.buffer.weight = None  # the explorer's 1-dim weight; members sample through their own views
        population.archive.max_size = self.config.population.archive_size
        population.archive.prune()
        return population

    def member_kwargs(self) -> dict[str, Any]:
        """SB3 keyword arguments of every SAC member, as the recipe makes them from the config."""
        return self.recipe.member_kwargs(self.config, self.env.action_space)

    def budget_left(self) -> bool:
        """Whether any teacher has queries left now (the reward source's budget at the current MORL step)."""
        return self.source.budget_left(self.num_timesteps)

    def part(self, kind: type[P]) -> P:
        """The recipe's part of type ``kind``.

        :param kind: a :class:`~sb3_lemur.recipes.RunPart` subclass
        :raises LookupError: when the recipe has none
        """
        for part in self.parts:
            if isinstance(part, kind):
                return part
        raise LookupError(f"--algo {self.algo} has no {kind.__name__}")

    # ------------------------------------------------------------------ the parts' state, as attributes
    @property
    def oracle(self) -> bool:
        """Whether the run trains on the teachers' ground-truth utilities (the Oracle's reward source)."""
        return isinstance(self.source, GroundTruthRewardSource)

    # Read through the run, kept by the part that owns them (the reward source, the feedback schedule).
    learner = Delegated[PreferenceRewardLearner | None]("source", "The reward source's preference learner (None: none).")
    reward = Delegated[Any]("source", "The vector reward the population optimises.", writable=True)  # MORAL's: later
    last_fit = Delegated[dict[str, dict[str, Any]]]("source", "Summaries of the latest reward-model fits, per model.")
    active = Delegated[list[str]]("schedule", "The active teachers, in reward-component order.")
    all_teachers = Delegated[list[Teacher]]("schedule", "Every configured teacher (active or not).", "teachers")
    start_steps = Delegated[dict[str, int]]("schedule", "Teacher name -> the MORL step at which it joins.")
    last_feedback_step = Delegated[int | None](
        "schedule", "The MORL step of the last feedback session (None before the first).", writable=True
    )
    sessions = Delegated[int]("schedule", "Feedback sessions so far.", writable=True)

    @property
    def num_timesteps(self) -> int:
        """Environment steps of the MORL stage so far."""
        return 0 if self.population is None else self.population.num_timesteps

    def queries_used(self) -> dict[str, int]:
        """Labels stored per active teacher."""
        return self.source.queries_used()

    def pad_terminations(self) -> bool:
        """Whether query segments may end in termination (padded with the absorbing state)."""
        return self.config.pad_terminations and self.recipe.pads_terminations

    def query_store(self) -> Any:
        """Where queries are cut from: the shared buffer, or what the members collected when they do not share one."""
        population = self.population
        if population is not None and getattr(population, "shared_buffer", True) is False:
            return population.collected_store()
        return self.buffer

    def segments_available(self) -> bool:
        """Whether the query store holds one valid segment at least (the first session waits for it)."""
        return len(valid_segment_starts(self.query_store(), self.config.segment_length, self.pad_terminations())[0]) > 0

    def active_ref_point(self) -> np.ndarray | None:
        """The configured reference point restricted to the active teachers, in their order."""
        if self.config.ref_point is None:
            return None
        names = [t.name for t in self.config.teachers]
        return np.asarray([self.config.ref_point[names.index(n)] for n in self.active], dtype=np.float64)

    def objective_names(self) -> list[str]:
        """Names of the reward's components (log keys)."""
        return self.source.objective_names(list(self.active))

    # ------------------------------------------------------------------ teachers
    def teacher(self, name: str) -> Teacher:
        """A configured teacher by name."""
        return self.schedule.teacher(name)

    def ground_truth_weights(self, step: int) -> np.ndarray | None:
        """(m, d) current ground-truth weights of the active scripted teachers (reporting and the Oracle), or None."""
        return self.schedule.ground_truth_weights(step)

    def add_teacher(self, teacher: Teacher | str) -> None:
        """Bring a teacher in now (mid-run included): a fresh reward model, one more reward component, re-spread member
        weights; the members keep their networks.

        :param teacher: a new teacher, or the name of a configured one whose ``start_step`` is later
        """
        if self.recipe.fixed_teachers is not None:
            raise ConfigError(f"{self.recipe.fixed_teachers}: a teacher cannot join mid-run")
        if isinstance(teacher, str):
            teacher = self.teacher(teacher)
        elif teacher.name not in [t.name for t in self.all_teachers]:
            self.all_teachers.append(teacher)
        if teacher.name in self.active:
            raise ValueError(f"teacher {teacher.name!r} is already active")
        self.active.append(teacher.name)
        step = self.num_timesteps
        self.source.add_teacher(teacher, self.ground_truth_weights(step))
        if self.learner is not None and self.query_store().size() >= self.config.segment_length:
            self._feedback([teacher.name], step)
        if self.population is not None:
            self.population.teacher_names = list(self.active)
            self.population.objective_names = self.objective_names()
            self.population.ref_point = self.active_ref_point()
            self.population.teacher_weights = self.ground_truth_weights(step)
            self.population.set_reward_function(self.reward)
        for part in self.parts:
            part.teacher_joined(self, teacher.name)

    # ------------------------------------------------------------------ human teachers
    def human_teachers(self) -> list[HumanTeacher]:
        """The run's human teachers (active or not)."""
        humans: list[HumanTeacher] = [t for t in self.all_teachers if isinstance(t, HumanTeacher)]  # type: ignore[misc]  # Teacher is a Protocol: mypy cannot narrow a list of it by isinstance
        return humans

    def start_labelling(self, host: str | None = None, port: int | None = None, quiet: bool = False) -> dict[str, str]:
        """Serve the labelling page of the human teachers (idempotent; :meth:`learn` calls it) and print their URLs.

        :param host: interface to bind (default: the config's ``human.host``, 127.0.0.1)
        :param port: TCP port (default: the config's ``human.port``; 0 reuses the run's port, kept with the tokens in
            ``labelling.json`` so that the URLs survive a resume, or picks a free one)
        :param quiet: do not print the URLs
        :return: teacher name -> URL of their page (empty without human teachers)
        """
        humans = self.human_teachers()
        if humans and self.labelling is None:
            self.labelling = serve_labelling(humans, self.env_id, self.config, host, port, quiet, self.run_dir)
        return {} if not humans else self.labelling.urls

    def close(self) -> None:
        """Stop the labelling server (unanswered queries stay on disk: a resumed run serves them again)."""
        if self.labelling is not None:
            self.labelling.stop()
            self.labelling = None

    # ------------------------------------------------------------------ logging and results
    def _log_extras(self, logger: Any) -> None:
        log_feedback(logger, self.source, self.num_timesteps, self.sessions)
        self.last_alignment = self.alignment()
        if self.last_alignment is not None:
            for key in ALIGNMENT_KEYS:
                logger.record(f"alignment/{key}", self.last_alignment[key])
        for part in self.parts:
            part.log(self, logger)

    def alignment(self) -> dict[str, Any] | None:
        """Reward-alignment metrics of the learned models on the last evaluation episodes, as the recipe scores them
        (None for the Oracle)."""
        return self.recipe.alignment(self)

    def results(self) -> dict[str, Any]:
        """The run's figures, as ``results.json`` holds them (the schema is in the user guide, "Runs, logs, results,
        resume"; undefined figures are None, never NaN, so the file is strict JSON)."""
        extra = {key: value for part in self.parts for key, value in part.results(self).items()}
        return run_results(self, self.alignment(), extra)

    # ------------------------------------------------------------------ use
    def pareto_front(self) -> list[dict[str, Any]]:
        """The members at the last evaluation: weight, learned and ground-truth returns, whether non-dominated."""
        return [] if self.population is None else front_table(self.population)

    def replay_archive(self) -> dict[str, Any]:
        """Every archived policy re-played on fresh episodes (``population.archive_episodes`` each): their learned
        returns, their true teacher returns with scripted teachers, the front's metrics (cached until the archive or the
        reward changes; see :meth:`FrontReporter.evaluate_archive <sb3_lemur.morld.reporting.FrontReporter.evaluate_archive>`).
        """
        if self.population is None:
            return {}
        return self.population.evaluate_archive(self.config.population.archive_episodes)

    def write_policy_set(self) -> Path | None:
        """Write the run's policy set, ``RUN_DIR/policy_set/`` (the archive as SB3 zips and ``policy_set.json``, see
        :mod:`sb3_lemur.policy_set`); :meth:`learn` does it when it ends. None while there is no population.
        """
        if self.population is None or not self.population.members:
            return None
        info = {
            "env_id": self.env_id, "algo": self.algo, "seed": self.seed, "env_steps": self.num_timesteps,
            "objective_names": self.objective_names(), "teacher_names": list(self.active),
        }  # fmt: skip
        entries = list(self.population.archive.entries)
        return write_policy_set(self.run_dir, self.population.members[0], entries, self.replay_archive(), info)

    def policy_for(self, weight: np.ndarray | None = None) -> Any:
        """The archived policy whose learned returns score best under ``weight`` (a weighted sum of the archive's
        discounted learned returns), as a model with SB3's ``predict`` (an SB3 ``SAC`` for continuous actions).

        Before the archive holds a policy (no evaluation yet), the member whose weight is closest to ``weight``.

        :param weight: (m,) desired trade-off between the teachers; default: the middle of the simplex
        :raises ValueError: for a weight of another length than the reward's, or off the simplex
        """
        if self.population is None:
            raise RuntimeError(f"{type(self).__name__} has no population yet: call learn() first")
        m = self.population.m
        target = check_weight(np.full(m, 1.0 / m) if weight is None else weight, expected_dim=m, name="weight")
        archive = self.population.archive
        if len(archive) == 0:
            return closest_member(self.population, target)
        entry = archive.best_for(target)
        cached = self._policies.get(id(entry))
        if cached is None or cached[0] is not entry:
            live = {id(e) for e in archive.entries}
            self._policies = {key: value for key, value in self._policies.items() if key in live}
            cached = self._policies[id(entry)] = (entry, policy_model(self.population.members[0], entry))
        return cached[1]

    def predict(
        self, observation: np.ndarray, weight: np.ndarray | None = None, deterministic: bool = True
    ) -> tuple[Any, Any]:
        """Act with the archived policy chosen for ``weight`` (see :meth:`policy_for`).

        :param observation: as SB3's ``predict``
        :param weight: (m,) desired trade-off; default: the middle of the simplex
        :param deterministic: as SB3's ``predict``
        """
        return self.policy_for(weight).predict(observation, deterministic=deterministic)

    # ------------------------------------------------------------------ checkpoints
    def save(self, path: str | os.PathLike | None = None, periodic: bool = False) -> None:
        """Write a checkpoint atomically (a new folder, then swapped in; the one it replaces is kept as
        ``checkpoint.prev``); labels are already on disk.

        :param path: the run directory (default: this run's)
        :param periodic: a checkpoint of the schedule: skipped with a warning when the free space is below the last
            checkpoint's size (the last one stays the resume point; training goes on)
        :raises CheckpointWriteError: when the filesystem refuses the write (the previous checkpoint is kept)
        """
        store = self.store if path is None else RunStore(path)
        if periodic and (shortfall := space_shortfall(store.run_dir, next(iter(store.checkpoint_dirs()), None))):
            print(f"warning: {shortfall}", file=sys.stderr, flush=True)
            return
        store.write(self._write_checkpoint)
        self.last_checkpoint_step = self.num_timesteps

    @staticmethod
    def checkpoint_dirs(run_dir: str | os.PathLike) -> list[Path]:
        """The run's checkpoint folders that hold a state file, newest first: ``checkpoint``, then ``checkpoint.prev``
        (and ``checkpoint.old``, the name of older versions)."""
        return RunStore(run_dir).checkpoint_dirs()

    @staticmethod
    def checkpoint_dir(run_dir: str | os.PathLike) -> Path:
        """The newest checkpoint folder of a run whose files match their manifest."""
        return RunStore(run_dir).newest_intact()

    @classmethod
    def load(cls, run_dir: str | os.PathLike, log_formats: list[str] | None = None, verbose: int = 1) -> Runner:
        """Restore a run of this class's algorithms from its newest intact checkpoint: counters, RNG states, buffer,
        reward models, explorer or population (a run of any algorithm: :func:`sb3_lemur.algorithms.load_run`).

        A damaged checkpoint is reported, renamed ``<name>.corrupt-<time>`` and the previous one is tried (see
        :meth:`RunStore.restore <sb3_lemur.run_store.RunStore.restore>`). Labels written after the checkpoint are kept
        (they are on disk) and count towards the budget.

        :param run_dir: the run directory
        :param log_formats: SB3 logger formats
        :param verbose: 0 or 1
        :raises ConfigError: when the run has no checkpoint, none is intact, or it is a run of another algorithm
        """
        run_dir = Path(run_dir)
        return RunStore(run_dir).restore(
            lambda checkpoint, state: cls._from_checkpoint(checkpoint, state, run_dir, log_formats, verbose)
        )

    def state(self) -> dict[str, Any]:
        """The checkpoint's state file (``lemur.json``): the run's identity, configuration and own counters, the feedback
        schedule's, and the reward source's and the recipe's parts' under ``extra``."""
        return {
            "env_id": self.env_id, "seed": self.seed, "oracle": self.oracle, "algo": self.algo,
            "config": self.config.to_dict(),
            "explorer_timesteps": self.explorer_timesteps, "num_timesteps": self.num_timesteps,
            **self.schedule.state(), "wall_time_s": self.elapsed_wall_time(),
            "has_population": self.population is not None, "unfinished_turn": self.unfinished_turn,
            "extra": {**self.source.state(), **{key: value for part in self.parts for key, value in part.state().items()}},
        }  # fmt: skip

    def _write_checkpoint(self, folder: Path) -> dict[str, Any]:
        """Write the checkpoint's files into ``folder`` (being built; :class:`RunStore` swaps it in): each part writes its
        own (explorer or population, the recipe's parts, the reward source), then the buffer and every RNG state.

        :param folder: the new checkpoint folder
        :return: the state file's contents (:meth:`state`)
        """
        if self.population is None and self.explorer is not None:
            self.explorer.save(folder / "explorer.zip")
        elif self.population is not None:
            self.population.save(folder / "population")
        for part in self.parts:
            part.save(folder)
        self.source.save(folder)
        save_to_pkl(folder / BUFFER_FILE, self.buffer)
        save_rng(folder, {**self.source.rng_state(), "teachers": self.schedule.rng_state()})
        return self.state()

    @classmethod
    def _from_checkpoint(
        cls, checkpoint: Path, state: dict[str, Any], run_dir: Path, log_formats: list[str] | None, verbose: int
    ) -> Runner:
        """Build a run of this class from one checkpoint folder: a fresh run from the saved config, then each part
        restores its own state (schedule, reward source, recipe parts, buffer, explorer or population, RNG states).

        :param checkpoint: the folder
        :param state: its state file's contents
        :param run_dir: the run directory
        :param log_formats: SB3 logger formats
        :param verbose: 0 or 1
        :raises ConfigError: when this class does not run the checkpoint's algorithm
        """
        algo = state.get("algo", "lemur")
        if algo not in cls.RECIPES:
            raise ConfigError(
                f"{run_dir} is a run of --algo {algo}, not of {cls.__name__}: restore it with "
                "sb3_lemur.algorithms.load_run(run_dir) (or python -m sb3_lemur.train --resume)"
            )
        drop_lost_progress(run_dir, checkpoint, state)
        config = parse_config(saved_run_config(state["config"]), where=f"{checkpoint / STATE_FILE}")
        run = cls(
            state["env_id"], config, run_dir, state["seed"], state["oracle"], log_formats=log_formats, verbose=verbose,
            algo=algo,
        )  # fmt: skip
        for name in state["active"]:
            if name not in run.active:
                run.active.append(name)
                run.source.add_teacher(run.teacher(name), run.ground_truth_weights(state["num_timesteps"]))
        run.source.follow_teachers(run.ground_truth_weights(state["num_timesteps"]))
        buffer: RelabelingReplayBuffer = load_from_pkl(checkpoint / BUFFER_FILE)
        buffer.device = run.buffer.device
        run.buffer = buffer
        run.explorer_timesteps = state["explorer_timesteps"]
        run.schedule.load_state(state)
        run.wall_time_s = state["wall_time_s"]
        run.unfinished_turn = state.get("unfinished_turn", 0)
        run.source.load_state(state.get("extra", {}))
        for part in run.parts:
            part.restore(run, state.get("extra", {}), checkpoint)
        run.source.load(checkpoint)
        if state["has_population"]:
            run.explorer = None
            run.population = run.make_population()
            run.population.load_members(checkpoint / "population")
        elif (checkpoint / "explorer.zip").exists():
            explorer = type(run.explorer).load(checkpoint / "explorer.zip", env=run.env, device=config.device)
            buffer.set_reward_function(KNNStateEntropyReward(buffer, seed=run.seed, **entropy_kwargs(config)))
            buffer.weight = [1.0]
            explorer.replay_buffer = buffer
            run.explorer = explorer
        buffer.start_new_episodes()  # the env restarts: no segment may join the pieces before and after the crash
        rng = load_rng(checkpoint)
        run.source.set_rng_state(rng)
        run.schedule.set_rng_state(rng["teachers"])
        run.last_checkpoint_step = run.num_timesteps
        return run
