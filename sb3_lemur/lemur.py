"""LEMUR (the paper's Algorithm 1): explore, then alternate feedback sessions and MORL/D training on learned rewards."""

from __future__ import annotations

import json
import os
import pickle
import random
import shutil
import time
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.utils import set_random_seed

from sb3_lemur.atomic_io import CorruptCheckpointError, commit_directory, verify_directory
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import ConfigError, LemurConfig, TeacherConfig, parse_config
from sb3_lemur.csv_logging import drop_rows_after
from sb3_lemur.env_util import make_mo_env, make_vec_env, reward_space_of
from sb3_lemur.exploration import make_explorer, pretrain
from sb3_lemur.human.settings import HumanConfig
from sb3_lemur.human.teacher import HumanTeacher
from sb3_lemur.metrics.alignment import reward_alignment
from sb3_lemur.morld.batched import BatchedMORLDPopulation, check_batched_engine
from sb3_lemur.morld.evaluation import learned_rewards
from sb3_lemur.morld.members import check_sac_action_space
from sb3_lemur.morld.population import MORLDPopulation, PopulationProgress
from sb3_lemur.preferences.query_sampling import make_query_sampler
from sb3_lemur.preferences.segments import valid_segment_starts
from sb3_lemur.preferences.teachers import ScriptedTeacher, Teacher, TeacherPanel, WeightSchedule
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.oracle import GroundTruthTeacherReward
from sb3_lemur.reward_models.training import FitResult
from sb3_lemur.safe_paths import UnsafeNameError, check_name

CHECKPOINT = "checkpoint"
# The folders a run may resume from, newest first (``checkpoint.old``: the previous folder's name in older versions).
CHECKPOINTS = (CHECKPOINT, f"{CHECKPOINT}.prev", f"{CHECKPOINT}.old")
# LEMUR's pipeline and the baselines that differ from it only in how the teachers' signals are aggregated.
VARIANTS = ("lemur", "oracle", "utilitarian", "naive")
STATE_FILE = "lemur.json"
ALIGNMENT_KEYS = ("spearman", "pearson", "voc_traj", "kendall_tau", "tac")


def build_teacher(config: TeacherConfig, seed: int, human: HumanConfig | None = None) -> Teacher:
    """A teacher from its config entry: scripted (preset, mistake rate, weight schedule) or human (a labelling page).

    :param config: the entry
    :param seed: its label-noise seed
    :param human: the run's ``human`` section (lease timeout of a human teacher)
    """
    if config.kind == "human":
        return HumanTeacher(config.name, config.weights, lease_timeout_s=(human or HumanConfig()).lease_timeout_s)
    weights: Any = config.weights
    if config.schedule:
        weights = WeightSchedule([(0, config.weights), *[(int(step), w) for step, w in config.schedule]])
    teacher = ScriptedTeacher.from_preset(config.preset, config.name, weights, scale=config.scale, seed=seed)
    if config.eps is not None:
        teacher.eps = float(config.eps)
    return teacher


def evaluation_protocol(config: LemurConfig) -> dict[str, Any]:
    """How ``results.json``'s returns were measured: episodes per member, and which figures are discounted.

    :param config: the run's configuration
    """
    return {
        "eval_episodes": config.eval_episodes,
        "returns_discounted": {"front": False, "hypervolume": False, "front_discounted": True,
                               "hypervolume_discounted": True},
        "gamma": config.member.gamma,
    }  # fmt: skip


def fit_summary(fit: FitResult) -> dict[str, Any]:
    """What a run keeps of one reward-model fit (logged, checkpointed): training and validation loss and accuracy.

    :param fit: the fit's result
    """
    return {
        "loss": fit.loss, "accuracy": fit.accuracy, "queries": fit.n_queries, "validation_loss": fit.validation_loss,
        "validation_accuracy": fit.validation_accuracy, "validation_queries": fit.n_validation,
        "best_epoch": fit.best_epoch, "epochs": fit.epochs,
    }  # fmt: skip


def _without_nan(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_nan(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_without_nan(v) for v in value]
    if isinstance(value, float | np.floating):
        return None if not np.isfinite(value) else float(value)
    return value


def check_episode_length(env: Any, segment_length: int, env_id: str) -> None:
    """Refuse a ``segment_length`` longer than every episode of the env (known from its spec's ``max_episode_steps``).

    :param env: the env (its ``spec``)
    :param segment_length: H
    :param env_id: for the message
    :raises ConfigError: when no segment could ever be cut
    """
    spec = getattr(env, "spec", None)
    limit = None if spec is None else spec.max_episode_steps
    if limit is not None and segment_length > limit:
        raise ConfigError(
            f"segment_length {segment_length} is longer than {env_id}'s episodes ({limit} steps, max_episode_steps): "
            f"no segment could be cut; set segment_length:{limit} or less"
        )


def drop_lost_progress(run_dir: Path, checkpoint: Path, state: dict[str, Any]) -> None:
    """Remove the ``progress.csv`` rows logged after the checkpoint a run resumes from (work lost, done again), so env
    steps never go backwards and a plot of the resumed run matches an uninterrupted one; the members' own logs too.

    :param run_dir: the run directory
    :param checkpoint: the checkpoint folder resumed from
    :param state: its state file's contents
    """
    drop_rows_after(
        run_dir / "progress.csv", "population/env_steps", state["num_timesteps"] if state["has_population"] else -1
    )
    population_file = checkpoint / "population" / "population.json"
    # Populations of one learner (Envelope, PPO) keep no per-member counters: their members log nothing of their own.
    member_steps = json.loads(population_file.read_text()).get("member_timesteps", []) if population_file.exists() else []
    for member_log in run_dir.glob("member_*/progress.csv"):
        index = int(member_log.parent.name.rsplit("_", 1)[1])
        done = member_steps[index] if index < len(member_steps) else -1
        drop_rows_after(member_log, "time/total_timesteps", done)


class LEMUR:
    """LEMUR on Stable-Baselines3: k-NN pre-training, per-teacher reward models from preferences, a MORL/D population.

    A LEMUR lives in its run directory: preference datasets (``preferences/<teacher>/``, written as labels arrive),
    SB3 logs (``progress.csv``, TensorBoard), and the last checkpoint (``checkpoint/``: explorer or population members
    as SB3 zips, reward models with optimiser state, the shared buffer, counters and RNG states).
    ``LEMUR.load(run_dir)`` restores it and ``learn`` continues where it stopped.

    With ``oracle=True`` the same pipeline runs on the teachers' ground-truth utilities (no queries): the paper's upper
    bound. Scripted teachers read ground truth to answer; nothing else does, except evaluation reports.

    :param env_id: an MO env id (``mo-halfcheetah-v5``, ``mo-two-goal-point-v0``, ...)
    :param config: the run's configuration
    :param run_dir: where everything is written
    :param seed: run seed (env, torch, numpy, teachers, queries)
    :param oracle: train on ground-truth teacher utilities instead of learned ones (same as ``algo="oracle"``)
    :param algo: ``"lemur"``; ``"oracle"``; ``"utilitarian"`` (the m learned rewards, one SAC on their arithmetic mean:
        a population of 1 at the simplex centre, no PSA or transfer); ``"naive"`` (one reward model on the union of all
        teachers' labels, one SAC)
    :param teachers: override the scripted teachers with any :class:`Teacher` implementations (e.g. a human), in the
        order of ``config.teachers``; their ``start_step`` still comes from the config
    :param log_formats: SB3 logger formats
    :param verbose: 0 or 1
    """

    ALGOS: tuple[str, ...] = VARIANTS
    # Whether this method's reward models handle segments padded after a termination (FPbRL, MORAL and PbMORL do not).
    pads_terminations: bool = True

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
        algo: str = "lemur",
    ):
        if algo not in type(self).ALGOS:
            raise ConfigError(f"unknown algo {algo!r} for {type(self).__name__}: use one of {', '.join(type(self).ALGOS)}")
        self.algo = "oracle" if oracle else algo
        oracle = self.algo == "oracle"
        self.env_id = env_id
        self.config = config
        self.run_dir = Path(run_dir)
        self.seed = seed
        self.oracle = oracle
        self.verbose = verbose
        self.log_formats = log_formats or (["stdout", "csv", "tensorboard"] if verbose else ["csv"])
        set_random_seed(seed)
        self.env = make_vec_env(env_id, config.n_envs, seed=seed, env_kwargs=config.env_kwargs)
        self.eval_env = make_mo_env(env_id, **config.env_kwargs)
        check_sac_action_space(self.env)
        native_dim = reward_space_of(self.eval_env).shape[0]
        humans = [tc.name for tc in config.teachers if tc.kind == "human"]
        if humans and (self.algo != "lemur" or type(self) is not LEMUR):
            raise ConfigError(
                f"human teachers ({', '.join(humans)}) need --algo lemur: {self.algo} reads every teacher's ground truth "
                "or pools their labels"
            )
        for tc in config.teachers:
            if tc.kind == "human" and tc.weights is None:
                tc.weights = [1.0 / native_dim] * native_dim  # a person's declared anchor: the simplex centre
            if len(tc.weights) != native_dim:
                raise ConfigError(
                    f"teacher {tc.name!r} has {len(tc.weights)} weights but {env_id} has {native_dim} native objectives"
                )
        check_episode_length(self.eval_env, config.segment_length, env_id)
        for i, teacher in enumerate(teachers or []):
            try:
                check_name(teacher.name, f"teachers[{i}].name")
            except UnsafeNameError as error:
                raise ConfigError(str(error)) from None
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.all_teachers: list[Teacher] = teachers or [
            build_teacher(t, seed + 101 * i, config.human) for i, t in enumerate(config.teachers)
        ]
        for teacher in self.all_teachers:
            if isinstance(teacher, HumanTeacher):
                teacher.budget = config.total_queries
                if teacher.anchor is None:
                    teacher.anchor = np.full(native_dim, 1.0 / native_dim, dtype=np.float32)
        self.labelling: Any = None  # the labelling server, once started
        self.start_steps = {t.name: t.start_step for t in config.teachers}
        self.active = [t.name for t in config.teachers if t.start_step == 0]
        self.explorer_timesteps = 0
        self.last_feedback_step: int | None = None
        self.sessions = 0
        self.last_checkpoint_step = 0
        self.wall_time_s = 0.0
        self.last_fit: dict[str, Any] = {}
        self.last_alignment: dict[str, Any] | None = None

        self.explorer, self.buffer = make_explorer(
            self.env,
            buffer_size=config.buffer_size,
            seed=seed,
            entropy_kwargs=self._entropy_kwargs(),
            batch_size=config.explorer.batch_size,
            learning_rate=config.explorer.learning_rate,
            learning_starts=config.explorer.learning_starts,
            policy_kwargs=dict(net_arch=config.explorer.net_arch),
            # Pre-training always relabels its k-NN reward; ``population.relabel`` applies to the MORL stage only.
            replay_buffer_kwargs=dict(relabel=True, scalarization=config.population.scalarization),
            device=config.device,
            verbose=0,
        )  # fmt: skip
        panel = TeacherPanel([self.teacher(name) for name in self.active])
        self.learner: PreferenceRewardLearner | None
        self.reward: Any
        self.learner, self.reward = self._make_reward_source(panel)
        self.population: MORLDPopulation | None = None
        if config.population.engine == "batched":
            try:
                check_batched_engine(self.env.action_space, self._member_kwargs())
            except ValueError as error:
                raise ConfigError(f"{env_id}: {error}") from None

    # ------------------------------------------------------------------ hooks of the baselines built on this pipeline
    def _make_reward_source(self, panel: TeacherPanel) -> tuple[PreferenceRewardLearner | None, Any]:
        """The reward learner (None for the Oracle) and the vector reward the policies optimise.

        :param panel: the teachers active at step 0
        """
        if self.oracle:
            return None, GroundTruthTeacherReward(self.ground_truth_weights(0))
        config = self.config
        learner_class: type[PreferenceRewardLearner] = PreferenceRewardLearner
        extra: dict[str, Any] = {}
        if self.algo == "naive":
            from sb3_lemur.baselines.naive import PooledRewardLearner

            learner_class = PooledRewardLearner
            extra["pooled_anchor"] = np.mean([t.weights for t in config.teachers], axis=0)
        learner = learner_class(
            panel, self.env.observation_space, self.env.action_space, self.run_dir / "preferences", config.reward_model,
            config.segment_length, make_query_sampler(config.query_sampler, pad_terminations=self._pad_terminations()),
            seed=self.seed, **extra,
        )  # fmt: skip
        return learner, learner.vector_reward

    def _pre_morl_stage(self) -> None:
        """Work between pre-training and the MORL stage (MORAL's experts and AIRL); resumable: called again after a
        restart until the population exists."""

    def _after_turn(self) -> None:
        """Called after every MORL turn (e.g. FPbRL refreshes its GGF weights)."""

    def _feedback_interval(self) -> int:
        """MORL steps between feedback sessions."""
        return self.config.feedback_interval

    def _extra_state(self) -> dict[str, Any]:
        """JSON-able counters of a subclass, saved in the checkpoint's state file."""
        return {}

    def _save_extra(self, directory: Path) -> None:
        """Write a subclass's files into the checkpoint folder being built.

        :param directory: the new checkpoint folder
        """

    def _restore_extra(self, state: dict[str, Any], checkpoint: Path) -> None:
        """Restore what :meth:`_extra_state` and :meth:`_save_extra` wrote (called by :meth:`load`, before the
        population is rebuilt).

        :param state: the saved state file's contents
        :param checkpoint: the checkpoint folder
        """

    def _extra_results(self) -> dict[str, Any]:
        """A subclass's additional ``results.json`` entries."""
        return {}

    def _entropy_kwargs(self) -> dict[str, Any]:
        explorer = self.config.explorer
        return dict(k=explorer.k, log_distance=explorer.log_distance, max_reference=explorer.max_reference)

    # ------------------------------------------------------------------ teachers
    def teacher(self, name: str) -> Teacher:
        """A configured teacher by name."""
        for teacher in self.all_teachers:
            if teacher.name == name:
                return teacher
        raise KeyError(name)

    def ground_truth_weights(self, step: int) -> np.ndarray | None:
        """(m, d) current ground-truth weights of the active scripted teachers (reporting and the Oracle), or None."""
        rows = []
        for name in self.active:
            teacher = self.teacher(name)
            if not hasattr(teacher, "weights_at"):
                return None
            rows.append(teacher.weights_at(step))  # type: ignore[attr-defined]
        return np.asarray(rows, dtype=np.float32)

    def add_teacher(self, teacher: Teacher | str) -> None:
        """Bring a teacher in now (mid-run included): a fresh reward model, one more reward component, re-spread member
        weights; the members keep their networks.

        :param teacher: a new teacher, or the name of a configured one whose ``start_step`` is later
        """
        if isinstance(teacher, str):
            teacher = self.teacher(teacher)
        elif teacher.name not in [t.name for t in self.all_teachers]:
            self.all_teachers.append(teacher)
        if teacher.name in self.active:
            raise ValueError(f"teacher {teacher.name!r} is already active")
        self.active.append(teacher.name)
        step = self.num_timesteps
        if self.oracle:
            self.reward.set_teacher_weights(self.ground_truth_weights(step))
        else:
            assert self.learner is not None
            self.learner.add_teacher(teacher)
            if self.query_store().size() >= self.config.segment_length:
                self._feedback([teacher.name], step)
        if self.population is not None:
            self.population.teacher_names = list(self.active)
            self.population.objective_names = self._objective_names()
            self.population.ref_point = self._active_ref_point()
            self.population.teacher_weights = self.ground_truth_weights(step)
            self.population.set_reward_function(self.reward)

    # ------------------------------------------------------------------ stages
    @property
    def num_timesteps(self) -> int:
        """Environment steps of the MORL stage so far."""
        return 0 if self.population is None else self.population.num_timesteps

    def queries_used(self) -> dict[str, int]:
        """Labels stored per active teacher."""
        return {} if self.learner is None else self.learner.queries_used()

    # ------------------------------------------------------------------ human teachers
    def human_teachers(self) -> list[HumanTeacher]:
        """The run's human teachers (active or not)."""
        return [t for t in self.all_teachers if isinstance(t, HumanTeacher)]

    def start_labelling(self, host: str | None = None, port: int | None = None, quiet: bool = False) -> dict[str, str]:
        """Serve the labelling page of the human teachers (idempotent; :meth:`learn` calls it) and print their URLs.

        :param host: interface to bind (default: the config's ``human.host``, 127.0.0.1)
        :param port: TCP port (default: the config's ``human.port``; 0 picks a free one)
        :param quiet: do not print the URLs
        :return: teacher name -> URL of their page (empty without human teachers)
        """
        humans = self.human_teachers()
        if not humans:
            return {}
        if self.labelling is None:
            from sb3_lemur.human.clips import ClipRenderer
            from sb3_lemur.human.server import LabellingServer

            settings = self.config.human
            env_id, env_kwargs = self.env_id, dict(self.config.env_kwargs)
            renderer = ClipRenderer(
                lambda: make_mo_env(env_id, render_mode="rgb_array", **env_kwargs), settings.fps, settings.frame_size
            )
            self.labelling = LabellingServer(
                humans, renderer, settings.host if host is None else host, settings.port if port is None else port
            ).start()
            if not quiet:
                for name, url in self.labelling.urls.items():
                    print(f"labelling page for teacher {name}: {url}", flush=True)
        return self.labelling.urls

    def close(self) -> None:
        """Stop the labelling server (unanswered queries stay on disk: a resumed run serves them again)."""
        if self.labelling is not None:
            self.labelling.stop()
            self.labelling = None

    def _refit_human_teachers(self) -> None:
        """Between MORL turns: refit every human teacher's model that got ``human.refit_labels`` new labels."""
        if self.learner is None:
            return
        for teacher in self.human_teachers():
            teacher.current_step = self.num_timesteps
        due = [
            n for n in self.learner.asynchronous_teachers()
            if n in self.active and self.learner.new_labels(n) >= self.config.human.refit_labels
        ]  # fmt: skip
        if due:
            fits = self.learner.update(teachers=due)
            self.last_fit.update(
                {n: {"loss": f.loss, "accuracy": f.accuracy, "queries": f.n_queries} for n, f in fits.items()}
            )
            if fits and self.config.relabel_all:
                self.buffer.relabel_all()

    def _feedback(self, names: list[str], step: int) -> None:
        """One feedback session at ``step``: up to M queries per teacher, then a fit on the labels given so far.

        Labels on disk from a previous process at this same step (a session a crash interrupted, or a run restarted
        from the beginning) are reused: only the missing queries are asked (see ``PreferenceRewardLearner.collect``).
        The budget counts the labels of earlier steps, and the fit uses labels up to ``step``, so a replayed run asks and
        fits exactly as the uninterrupted one did.
        """
        assert self.learner is not None
        budget = self.config.total_queries
        waiting = set(self.learner.asynchronous_teachers())
        # Sessions of scripted teachers count the labels of earlier steps (a replayed run may hold later ones on disk);
        # a human teacher's answers arrive at any time, so all of them count, and so do its queries still waiting.
        before, every = self.learner.queries_used(up_to_step=step - 1), self.learner.queries_used()
        used = {n: every[n] + self.learner.outstanding(n) if n in waiting else before[n] for n in names}
        due = {n: min(self.config.queries_per_session, budget - used[n]) for n in names}
        due = {n: q for n, q in due.items() if q > 0}
        store = self.query_store()
        for name, n_queries in due.items():
            self.learner.collect(store, n_queries, step, teachers=[name])
        refit = self.config.human.refit_labels
        fits = self.learner.update(
            teachers=[
                n for n in names
                if len(self.learner.datasets[n]) > 0 and (n not in waiting or self.learner.new_labels(n) >= refit)
            ],
            up_to_step=step,
        )  # fmt: skip
        self.last_fit.update({n: fit_summary(f) for n, f in fits.items()})
        if fits and isinstance(self.population, MORLDPopulation) and self.population.weight_adaptation == "psa":
            self.population.refresh_archive()  # PSA compares members with archived policies under the updated rewards
        if fits and self.config.relabel_all:
            if isinstance(self.population, MORLDPopulation):
                self.population.relabel_all()  # every member's storage without a shared buffer
            else:
                self.buffer.relabel_all()
        self.sessions += 1
        self.last_feedback_step = step

    def _pad_terminations(self) -> bool:
        """Whether query segments may end in termination (padded with the absorbing state)."""
        return self.config.pad_terminations and self.pads_terminations

    def query_store(self) -> Any:
        """Where queries are cut from: the shared buffer, or what the members collected when they do not share one."""
        population = self.population
        if isinstance(population, MORLDPopulation) and getattr(population, "shared_buffer", True) is False:
            return population.collected_store()
        return self.buffer

    def _segments_available(self) -> bool:
        return len(valid_segment_starts(self.query_store(), self.config.segment_length, self._pad_terminations())[0]) > 0

    def _budget_left(self) -> bool:
        learner = self.learner
        if learner is None:
            return False
        used = learner.queries_used(up_to_step=self.num_timesteps)
        return any(v + learner.outstanding(n) < self.config.total_queries for n, v in used.items())

    def _active_ref_point(self) -> np.ndarray | None:
        """The configured reference point restricted to the active teachers, in their order."""
        if self.config.ref_point is None:
            return None
        names = [t.name for t in self.config.teachers]
        return np.asarray([self.config.ref_point[names.index(n)] for n in self.active], dtype=np.float64)

    def _objective_names(self) -> list[str]:
        return ["pooled"] if self.algo == "naive" else list(self.active)

    def _single_policy(self) -> bool:
        """True where one SAC optimises an aggregated reward (a population of 1 at the simplex centre, no PSA, no
        transfer): the Utilitarian and Naive baselines here, MORAL in its subclass."""
        return self.algo in ("utilitarian", "naive")

    def _member_kwargs(self) -> dict[str, Any]:
        """SB3 keyword arguments of every SAC member, from the config's ``member`` section."""
        config, member = self.config, self.config.member
        member_kwargs: dict[str, Any] = dict(
            learning_rate=member.learning_rate, batch_size=member.batch_size, tau=member.tau,
            learning_starts=member.learning_starts,
            train_freq=member.train_freq, gradient_steps=member.gradient_steps, policy_kwargs=dict(net_arch=member.net_arch),
            device=config.device,
        )  # fmt: skip
        if not hasattr(self.env.action_space, "n"):  # MO-SAC's options apply to continuous-action members
            if member.critic_learning_rate is not None:
                member_kwargs["critic_learning_rate"] = member.critic_learning_rate
            member_kwargs.update(
                ent_coef_learning_rate=member.ent_coef_learning_rate, actor_update_freq=member.actor_update_freq,
                vector_critic=member.vector_critic, network_init=member.network_init,
            )  # fmt: skip
        if member.target_entropy_scale is not None:
            member_kwargs["target_entropy_scale"] = member.target_entropy_scale
            member_kwargs["target_entropy_convention"] = member.target_entropy_convention
        return member_kwargs

    def _make_population(self) -> MORLDPopulation:
        config, pop = self.config, self.config.population
        single = self._single_policy()
        member = config.member
        member_kwargs = self._member_kwargs()
        ref = (
            None
            if config.ref_point is None
            else [config.ref_point[[t.name for t in config.teachers].index(n)] for n in self.active]
        )
        population_class, env = MORLDPopulation, self.env
        if pop.engine == "batched":
            # One env per member, seeded from the run seed (member i's env: seed + 1000 + i).
            population_class = BatchedMORLDPopulation
            env = make_vec_env(self.env_id, 1 if single else pop.pop_size, seed=self.seed + 1000, env_kwargs=config.env_kwargs)
        population = population_class(
            env, self.reward, self.eval_env, pop_size=1 if single else pop.pop_size, storage=self.buffer,
            exchange_every=pop.exchange_every, update_passes=pop.update_passes, neighborhood_size=pop.neighborhood_size,
            weight_adaptation=None if single else pop.weight_adaptation, delta=pop.delta,
            transfer=pop.transfer and not single, transfer_rule=pop.transfer_rule, shared_buffer=pop.shared_buffer,
            weight_init="mean" if single else "spread", objective_names=self._objective_names(),
            relabel=pop.relabel, scalarization=pop.scalarization, eval_episodes=config.eval_episodes, gamma=member.gamma,
            teacher_weights=self.ground_truth_weights(0), teacher_names=list(self.active), ref_point=ref,
            member_kwargs=member_kwargs, seed=self.seed, log_dir=self.run_dir, log_formats=self.log_formats,
            verbose=self.verbose,
        )  # fmt: skip
        population.on_log = self._log_extras
        if population.shared_buffer:
            self.buffer = population.storage  # the batched engine regroups it into one column per member
        self.buffer._weight = None  # the explorer's 1-dim weight; members sample through their own views
        return population

    def learn(
        self, total_timesteps: int | None = None, callback: BaseCallback | None = None, progress_bar: bool = False
    ) -> LEMUR:
        """Run (or continue) LEMUR until the MORL stage has ``total_timesteps`` env steps (default: the config's).

        Stages: k-NN pre-training for ``explorer_steps`` -> first feedback session (M queries per teacher, first fit)
        -> MORL/D turns, with a feedback session every ``feedback_interval`` steps while the query budget lasts.

        :param total_timesteps: MORL-stage env steps in total (not added: a resumed run stops at the same budget)
        :param callback: SB3 callback passed to the explorer's and every member's ``learn``
        :param progress_bar: progress bars (explorer, then the MORL stage)
        """
        start = time.perf_counter()
        config = self.config
        target = config.n_timesteps if total_timesteps is None else int(total_timesteps)
        self.start_labelling()
        try:
            # Stage 0: unsupervised pre-training, in checkpointed chunks.
            while self.explorer_timesteps < config.explorer_steps:
                chunk = config.explorer_steps - self.explorer_timesteps
                if config.checkpoint_freq > 0:
                    chunk = min(chunk, config.checkpoint_freq)
                pretrain(self.explorer, chunk, callback=callback, progress_bar=progress_bar)
                self.explorer_timesteps = int(self.explorer.num_timesteps)
                self.save()
            if self.population is None:
                self._pre_morl_stage()
                self.explorer = None  # its buffer lives on in the population
                if self.buffer.relabel != config.population.relabel:
                    # relabel: false (the ablation) freezes the MORL stage's learned rewards at insertion; the
                    # pre-training transitions get theirs frozen at first use (their k-NN values are dropped).
                    self.buffer.relabel = config.population.relabel
                    self.buffer.cache_versions.fill(-1)
                self.population = self._make_population()
            # Stage 1: the first feedback session (and for teachers that joined while the run was down).
            if self.learner is not None and self.last_feedback_step is None and self._segments_available():
                self._feedback(list(self.active), self.num_timesteps)
                self.save()
            # Stages 2-3: MORL/D on the learned vector reward, with periodic feedback.
            bar = None
            callbacks = [] if callback is None else [callback]
            if progress_bar and self.num_timesteps < target:
                from tqdm.rich import tqdm

                bar = tqdm(total=target, initial=self.num_timesteps, desc="LEMUR MORL/D")
                callbacks.append(PopulationProgress(bar))
            try:
                while self.num_timesteps < target:
                    self._due_events()
                    steps = min(self.population.exchange_every, target - self.num_timesteps)
                    if not self.population.train_turn(steps, CallbackList(list(callbacks))):
                        break
                    self._after_turn()
                    if config.checkpoint_freq > 0 and self.num_timesteps - self.last_checkpoint_step >= config.checkpoint_freq:
                        self.save()
            finally:
                if bar is not None:
                    bar.close()
            self.save()
        finally:
            self.wall_time_s += time.perf_counter() - start
        return self

    def _due_events(self) -> None:
        assert self.population is not None
        step = self.num_timesteps
        for name, start in self.start_steps.items():
            if name not in self.active and start <= step:
                self.add_teacher(name)
        truth = self.ground_truth_weights(step)
        if truth is not None:
            self.population.teacher_weights = truth
            if self.oracle and not np.allclose(truth, self.reward.teacher_weights):
                self.reward.set_teacher_weights(truth)
        self._refit_human_teachers()
        if self.learner is not None and self._budget_left():
            if self.last_feedback_step is None:
                # Without pre-training the first session waits until the buffer holds one segment per query.
                if self._segments_available():
                    self._feedback(list(self.active), step)
            elif step - self.last_feedback_step >= self._feedback_interval():
                self._feedback(list(self.active), step)

    # ------------------------------------------------------------------ logging and results
    def _log_extras(self, logger: Any) -> None:
        # Labels given so far: a restarted run replaying its past does not count the later ones already on disk.
        used_now = self.queries_used() if self.learner is None else self.learner.queries_used(up_to_step=self.num_timesteps)
        for name, used in used_now.items():
            logger.record(f"reward/{name}_queries", used)
            if self.learner is not None and name in self.learner.asynchronous_teachers():
                logger.record(f"reward/{name}_waiting", self.learner.outstanding(name))
        for name, fit in self.last_fit.items():
            logger.record(f"reward/{name}_loss", fit["loss"])
            logger.record(f"reward/{name}_accuracy", fit["accuracy"])
            if fit.get("validation_queries"):
                logger.record(f"reward/{name}_val_loss", fit["validation_loss"])
                logger.record(f"reward/{name}_val_accuracy", fit["validation_accuracy"])
                logger.record(f"reward/{name}_best_epoch", fit["best_epoch"])
        logger.record("reward/feedback_sessions", self.sessions)
        self.last_alignment = self.alignment()
        if self.last_alignment is not None:
            for key in ALIGNMENT_KEYS:
                logger.record(f"alignment/{key}", self.last_alignment[key])

    def _learned_utility(self, learned: np.ndarray, teacher_index: int) -> np.ndarray:
        """Teacher ``teacher_index``'s learned utility along an episode, from the learned vector reward (T, m).

        The Naive baseline's single pooled utility stands for every teacher's.

        :param learned: (T, m) learned vector rewards
        :param teacher_index: position of the teacher among the active ones
        """
        return learned[:, teacher_index if learned.shape[1] == len(self.active) else 0]

    def alignment(self) -> dict[str, Any] | None:
        """Reward-alignment metrics of the learned models on the last evaluation episodes (None for the Oracle)."""
        population = self.population
        truth = self.ground_truth_weights(self.num_timesteps)
        if self.oracle or population is None or not population.evaluations or truth is None:
            return None
        predicted: dict[str, list[np.ndarray]] = {n: [] for n in self.active}
        true: dict[str, list[np.ndarray]] = {n: [] for n in self.active}
        policy_ids = []
        for member, evaluation in enumerate(population.evaluations):
            for episode in evaluation.episodes:
                learned = learned_rewards(self.reward, episode, population.weights[member])
                for j, name in enumerate(self.active):
                    predicted[name].append(self._learned_utility(learned, j))
                    true[name].append(episode.native_rewards @ truth[j])
                policy_ids.append(member)
        return reward_alignment(predicted, true, gamma=self.config.member.gamma, policy_ids=policy_ids)

    def results(self) -> dict[str, Any]:
        """The run's figures, as ``results.json`` holds them (see the README for the schema; undefined figures are
        None, never NaN, so the file is strict JSON)."""
        return _without_nan(self._results())

    def _results(self) -> dict[str, Any]:
        population = self.population
        if population is not None and not population.evaluations:
            population.evaluate()  # e.g. a run resumed after its budget was spent: evaluations are not checkpointed
        report = population.report() if population is not None else {}
        alignment = self.alignment()
        return {
            "env": self.env_id,
            "algo": self.algo,
            "seed": self.seed,
            "env_steps": self.num_timesteps,
            "explorer_steps": self.explorer_timesteps,
            "queries_per_teacher": self.queries_used(),
            "wall_time_s": self.wall_time_s,
            "teacher_names": list(self.active),
            "front": report.get("front"),
            "front_discounted": report.get("front_discounted"),
            "hypervolume": report.get("hypervolume"),
            "hypervolume_discounted": report.get("hypervolume_discounted"),
            "ref_point": None if population is None or population.ref_point is None else population.ref_point.tolist(),
            "sparsity": report.get("sparsity"),
            "eum": report.get("eum"),
            "cardinality": report.get("cardinality"),
            "weights": report.get("weights"),
            "reward_alignment": None if alignment is None else {k: alignment[k] for k in ALIGNMENT_KEYS},
            "success_rate": report.get("success_rate"),
            **evaluation_protocol(self.config),
            **self._extra_results(),
        }  # fmt: skip

    # ------------------------------------------------------------------ use
    def pareto_front(self) -> list[dict[str, Any]]:
        """The members at the last evaluation: weight, learned and ground-truth returns, whether non-dominated."""
        if self.population is None or not self.population.evaluations:
            return []
        report = self.population.report()
        out = []
        for i, evaluation in enumerate(self.population.evaluations):
            out.append(
                {
                    "member": i,
                    "weight": self.population.weights[i].tolist(),
                    "learned_return": evaluation.learned_return.tolist(),
                    "teacher_return": None if evaluation.teacher_return is None else evaluation.teacher_return.tolist(),
                    "non_dominated": report.get("non_dominated", [None] * (i + 1))[i],
                }
            )
        return out

    def predict(
        self, observation: np.ndarray, weight: np.ndarray | None = None, deterministic: bool = True
    ) -> tuple[Any, Any]:
        """Act with the member whose weight is closest to ``weight`` (a trade-off between the teachers).

        :param observation: as SB3's ``predict``
        :param weight: (m,) desired trade-off; default: the middle of the simplex
        :param deterministic: as SB3's ``predict``
        """
        if self.population is None:
            raise RuntimeError("LEMUR has no population yet: call learn() first")
        m = self.population.m
        target = np.full(m, 1.0 / m) if weight is None else np.asarray(weight, dtype=np.float32)
        if target.shape != (m,):
            raise ValueError(f"weight has shape {target.shape}, expected ({m},): one entry per teacher")
        index = int(np.argmin(np.linalg.norm(self.population.weights - target, axis=1)))
        return self.population.members[index].predict(observation, deterministic=deterministic)

    # ------------------------------------------------------------------ checkpoints
    def save(self, path: str | os.PathLike | None = None) -> None:
        """Write a checkpoint atomically (a new folder, then swapped in; the one it replaces is kept as
        ``checkpoint.prev``); labels are already on disk.

        :param path: the run directory (default: this run's)
        """
        run_dir = Path(path) if path is not None else self.run_dir
        tmp, final, previous = run_dir / f"{CHECKPOINT}.tmp", run_dir / CHECKPOINT, run_dir / f"{CHECKPOINT}.prev"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        if self.population is None and self.explorer is not None:
            self.explorer.save(tmp / "explorer.zip")
        elif self.population is not None:
            self.population.save(tmp / "population")
        self._save_extra(tmp)
        if self.learner is not None:
            self.learner.save_models(tmp / "reward_models")
        save_to_pkl(tmp / "buffer.pkl", self.buffer)
        rng = {
            "numpy": np.random.get_state(),  # noqa: NPY002  (SB3 samples batches from the global generator)
            "torch": th.get_rng_state(),
            "python": random.getstate(),
            "query": None if self.learner is None else self.learner.query_rng.bit_generator.state,
            "trainers": {} if self.learner is None else self.learner.rng_states(),
            "teachers": {t.name: t.rng.bit_generator.state for t in self.all_teachers if hasattr(t, "rng")},
        }  # fmt: skip
        with open(tmp / "rng.pkl", "wb") as handle:
            pickle.dump(rng, handle)
        state = {
            "env_id": self.env_id, "seed": self.seed, "oracle": self.oracle, "algo": self.algo,
            "config": self.config.to_dict(),
            "explorer_timesteps": self.explorer_timesteps, "num_timesteps": self.num_timesteps, "active": self.active,
            "last_feedback_step": self.last_feedback_step, "sessions": self.sessions, "wall_time_s": self.wall_time_s,
            "has_population": self.population is not None,
            "extra": self._extra_state(),
        }  # fmt: skip
        (tmp / STATE_FILE).write_text(json.dumps(state, indent=2))
        commit_directory(tmp, final, previous)
        self.last_checkpoint_step = self.num_timesteps

    @staticmethod
    def checkpoint_dirs(run_dir: str | os.PathLike) -> list[Path]:
        """The run's checkpoint folders that hold a state file, newest first: ``checkpoint``, then ``checkpoint.prev``
        (and ``checkpoint.old``, the name of older versions)."""
        run_dir = Path(run_dir)
        return [run_dir / name for name in CHECKPOINTS if (run_dir / name / STATE_FILE).exists()]

    @staticmethod
    def checkpoint_dir(run_dir: str | os.PathLike) -> Path:
        """The newest checkpoint folder of a run whose files match their manifest."""
        found = LEMUR.checkpoint_dirs(run_dir)
        for checkpoint in found:
            try:
                verify_directory(checkpoint)
                return checkpoint
            except CorruptCheckpointError:
                continue
        if found:
            raise ConfigError(f"every checkpoint of {run_dir} is damaged ({', '.join(p.name for p in found)})")
        raise ConfigError(f"{run_dir} is not a LEMUR run directory: it has no {CHECKPOINT}/{STATE_FILE}")

    @classmethod
    def load(cls, run_dir: str | os.PathLike, log_formats: list[str] | None = None, verbose: int = 1) -> LEMUR:
        """Restore a run from its newest intact checkpoint: counters, RNG states, buffer, reward models, explorer or
        population.

        Each checkpoint folder is checked against its manifest, then loaded; a damaged one (a file missing, truncated or
        altered, or one that fails to load) is reported with the file named, renamed ``<name>.corrupt-<time>`` (so the
        next save cannot rotate it into ``checkpoint.prev``) and the previous checkpoint is tried. Labels written after
        the checkpoint are kept (they are on disk) and count towards the budget.

        :param run_dir: the run directory
        :param log_formats: SB3 logger formats
        :param verbose: 0 or 1
        :raises ConfigError: when the run has no checkpoint, or none is intact
        """
        found = cls.checkpoint_dirs(run_dir)
        if not found:
            raise ConfigError(f"{run_dir} is not a LEMUR run directory: it has no {CHECKPOINT}/{STATE_FILE}")
        errors = []
        for checkpoint in found:
            try:
                verify_directory(checkpoint)
                return cls._load_checkpoint(checkpoint, Path(run_dir), log_formats, verbose)
            except ConfigError:
                raise
            except (
                CorruptCheckpointError,
                OSError,
                EOFError,
                json.JSONDecodeError,
                pickle.UnpicklingError,
                zipfile.BadZipFile,
                RuntimeError,
            ) as error:
                # A file that cannot be read (torch and SB3 raise RuntimeError / BadZipFile on a damaged archive); any
                # other exception is a bug and propagates, leaving the folders as they are.
                message = f"checkpoint {checkpoint} is damaged: {error}"
                errors.append(message)
                damaged = checkpoint.with_name(f"{checkpoint.name}.corrupt-{time.strftime('%Y%m%dT%H%M%S')}")
                os.replace(checkpoint, damaged)
                warnings.warn(f"{message}; moved to {damaged.name}, trying the previous checkpoint", stacklevel=2)
        raise ConfigError(f"no intact checkpoint in {run_dir}: {'; '.join(errors)}")

    @classmethod
    def _load_checkpoint(
        cls, checkpoint: Path, run_dir: Path, log_formats: list[str] | None = None, verbose: int = 1
    ) -> LEMUR:
        """Restore a run from one checkpoint folder (see :meth:`load`)."""
        state = json.loads((checkpoint / STATE_FILE).read_text())
        drop_lost_progress(run_dir, checkpoint, state)
        config = parse_config(state["config"], where=f"{checkpoint / STATE_FILE}")
        algo = state.get("algo", "lemur")
        if algo not in cls.ALGOS:
            from sb3_lemur.algorithms import algorithm_class

            cls = algorithm_class(algo)  # a run of a baseline restores as that baseline
        lemur = cls(
            state["env_id"], config, run_dir, state["seed"], state["oracle"], log_formats=log_formats, verbose=verbose,
            algo=state.get("algo", "lemur"),
        )  # fmt: skip
        for name in state["active"]:
            if name not in lemur.active:
                lemur.active.append(name)
                if lemur.learner is not None:
                    lemur.learner.add_teacher(lemur.teacher(name))
        if lemur.oracle:
            lemur.reward.set_teacher_weights(lemur.ground_truth_weights(state["num_timesteps"]))
        buffer: RelabelingReplayBuffer = load_from_pkl(checkpoint / "buffer.pkl")
        buffer.device = lemur.buffer.device
        lemur.buffer = buffer
        lemur.explorer_timesteps = state["explorer_timesteps"]
        lemur.last_feedback_step = state["last_feedback_step"]
        lemur.sessions = state["sessions"]
        lemur.wall_time_s = state["wall_time_s"]
        lemur._restore_extra(state.get("extra", {}), checkpoint)
        if lemur.learner is not None and (checkpoint / "reward_models").exists():
            lemur.learner.load_models(checkpoint / "reward_models")
        if state["has_population"]:
            lemur.explorer = None
            lemur.population = lemur._make_population()
            lemur.population.load_members(checkpoint / "population")
        elif (checkpoint / "explorer.zip").exists():
            from sb3_lemur.exploration import KNNStateEntropyReward

            explorer = type(lemur.explorer).load(checkpoint / "explorer.zip", env=lemur.env, device=config.device)
            buffer.set_reward_function(KNNStateEntropyReward(buffer, seed=lemur.seed, **lemur._entropy_kwargs()))
            buffer.weight = [1.0]
            explorer.replay_buffer = buffer
            lemur.explorer = explorer
        buffer.start_new_episodes()  # the env restarts: no segment may join the pieces before and after the crash
        with open(checkpoint / "rng.pkl", "rb") as handle:
            rng = pickle.load(handle)
        np.random.set_state(rng["numpy"])  # noqa: NPY002
        th.set_rng_state(rng["torch"])
        random.setstate(rng["python"])
        if lemur.learner is not None and rng["query"] is not None:
            lemur.learner.query_rng.bit_generator.state = rng["query"]
            for name, trainer_state in (rng["trainers"] or {}).items():
                if name in lemur.learner.trainers:
                    lemur.learner.trainers[name].rng.bit_generator.state = trainer_state
        for teacher in lemur.all_teachers:
            if teacher.name in rng["teachers"] and hasattr(teacher, "rng"):
                teacher.rng.bit_generator.state = rng["teachers"][teacher.name]
        lemur.last_checkpoint_step = lemur.num_timesteps
        return lemur
