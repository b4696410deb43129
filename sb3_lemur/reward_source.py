"""Reward sources (Algorithm 1's reward learning): where the vector reward the population optimises comes from.

A reward source turns the teachers' feedback into a :class:`~sb3_lemur.reward_models.base.TransitionReward`: one
preference-trained model per teacher (LEMUR), one pooled model over every teacher's labels (Naive), or the teachers'
ground-truth utilities (the Oracle, which asks nothing). LEMUR's loop sees only :class:`RewardSource`, the base class
whose defaults a source that asks nothing keeps (:class:`QuietRewardSource`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sb3_lemur.preferences.segments import EpisodeStore
from sb3_lemur.preferences.teachers import Teacher
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.oracle import GroundTruthTeacherReward
from sb3_lemur.reward_models.training import FitResult
from sb3_lemur.run_context import RunContext


def fit_summary(fit: FitResult) -> dict[str, Any]:
    """What a run keeps of one reward-model fit (logged, checkpointed): training and validation loss and accuracy.

    :param fit: the fit's result
    """
    return {
        "loss": fit.loss, "accuracy": fit.accuracy, "queries": fit.n_queries, "validation_loss": fit.validation_loss,
        "validation_accuracy": fit.validation_accuracy, "validation_queries": fit.n_validation,
        "best_epoch": fit.best_epoch, "epochs": fit.epochs,
    }  # fmt: skip


class RewardSource:
    """What LEMUR's loop asks of a reward source, each with its trivial default: a source that asks no teacher, learns
    nothing and has no reward yet. A source overrides what it does.

    ``reward`` is the vector reward the members optimise (None until the source has one, e.g. MORAL's before AIRL);
    ``learner`` the preference learner behind it (None where nothing is learned from preferences); ``last_fit`` the
    summaries of the latest fits, per model, for the logs.
    """

    learner: PreferenceRewardLearner | None = None

    def __init__(self) -> None:
        self.last_fit: dict[str, dict[str, Any]] = {}

    @property
    def reward(self) -> Any:
        """The vector reward the members optimise (None until there is one)."""
        return None

    def objective_names(self, active: list[str]) -> list[str]:
        """Names of the reward's components, for log keys.

        :param active: the active teachers, in order
        """
        return list(active)

    def learned_utility(self, learned: np.ndarray, index: int, anchor: np.ndarray) -> np.ndarray:
        """Teacher ``index``'s learned utility along an episode, from the learned vector reward (T, reward_dim).

        :param learned: (T, reward_dim) learned rewards
        :param index: the teacher's position among the active ones
        :param anchor: (d,) its anchor
        """
        return learned[:, index]

    def add_teacher(self, teacher: Teacher, truth: np.ndarray | None) -> None:
        """A teacher joins: one more component (or one more dataset of a pooled model).

        :param teacher: the new teacher
        :param truth: (m, d) the active teachers' ground-truth weights (the Oracle's reward), or None
        """

    def follow_teachers(self, truth: np.ndarray | None) -> None:
        """The teachers' ground-truth weights now (only the Oracle reads them).

        :param truth: (m, d), or None when a teacher has none (a person)
        """

    def queries_used(self, up_to_step: int | None = None) -> dict[str, int]:
        """Labels stored per teacher (given at steps up to ``up_to_step`` when it is given).

        :param up_to_step: count only earlier labels (a restarted run replaying its past)
        """
        return {}

    def budget_left(self, step: int) -> bool:
        """Whether any teacher has queries left at ``step``.

        :param step: the MORL step
        """
        return False

    def feedback(self, names: list[str], step: int, store: EpisodeStore) -> dict[str, FitResult]:
        """One feedback session at ``step``: ask the due queries, then refit.

        :param names: the teachers asked
        :param step: the MORL step
        :param store: where segments are cut from
        :return: the fits made (empty when no model changed)
        """
        return {}

    def refit_asynchronous(self, step: int, active: list[str]) -> dict[str, FitResult]:
        """Between MORL turns: refit the models of teachers who answer later (people) that got enough new labels.

        :param step: the MORL step
        :param active: the active teachers
        """
        return {}

    def state(self) -> dict[str, Any]:
        """JSON-able counters of the source, saved in the checkpoint's state file."""
        return {}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state` returned.

        :param state: its contents (empty for a checkpoint that has none)
        """

    def save(self, directory: Path) -> None:
        """Write the models (with optimiser state) into a checkpoint folder being built.

        :param directory: the new checkpoint folder
        """

    def load(self, directory: Path) -> None:
        """Restore what :meth:`save` wrote.

        :param directory: the checkpoint folder
        """

    def rng_state(self) -> dict[str, Any]:
        """The random generators' states (query sampling, minibatch order), for ``rng.pkl``."""
        return {"query": None, "trainers": {}}

    def set_rng_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`rng_state` returned.

        :param state: the saved states
        """


class PreferenceRewardSource(RewardSource):
    """Reward models learned from the teachers' preferences: one per teacher (LEMUR), or one pooled model (Naive), as
    the wrapped learner decides.

    A session asks each teacher up to M = ``queries_per_session`` queries within its budget ``total_queries``, then
    refits on the labels given so far. Labels on disk from a previous process at this same step (a session a crash
    interrupted, or a run restarted from the beginning) are reused: only the missing queries are asked (see
    ``PreferenceRewardLearner.collect``). The budget counts the labels of earlier steps and the fit uses labels up to
    ``step``, so a replayed run asks and fits exactly as the uninterrupted one did.

    :param learner: the preference learner (its ``vector_reward`` is the source's reward)
    :param queries_per_session: M
    :param total_queries: the per-teacher budget
    :param refit_labels: new labels of a teacher who answers later (a person) that trigger a refit
    """

    def __init__(self, learner: PreferenceRewardLearner, queries_per_session: int, total_queries: int, refit_labels: int):
        super().__init__()
        self.learner: PreferenceRewardLearner | None = learner
        self.queries_per_session = queries_per_session
        self.total_queries = total_queries
        self.refit_labels = refit_labels

    @property
    def reward(self) -> Any:
        """The learned vector reward."""
        return self.preference_learner.vector_reward

    @property
    def preference_learner(self) -> PreferenceRewardLearner:
        """The preference learner (never None for this source)."""
        assert self.learner is not None
        return self.learner

    def objective_names(self, active: list[str]) -> list[str]:
        return list(self.reward.teacher_names)  # the active teachers, or the pooled model's one name

    def learned_utility(self, learned: np.ndarray, index: int, anchor: np.ndarray) -> np.ndarray:
        # A pooled model's single utility stands for every teacher's.
        return learned[:, index if learned.shape[1] > 1 else 0]

    def add_teacher(self, teacher: Teacher, truth: np.ndarray | None) -> None:
        self.preference_learner.add_teacher(teacher)

    def queries_used(self, up_to_step: int | None = None) -> dict[str, int]:
        return self.preference_learner.queries_used(up_to_step=up_to_step)

    def budget_left(self, step: int) -> bool:
        learner = self.preference_learner
        used = learner.queries_used(up_to_step=step)
        return any(v + learner.outstanding(n) < self.total_queries for n, v in used.items())

    def feedback(self, names: list[str], step: int, store: EpisodeStore) -> dict[str, FitResult]:
        learner = self.preference_learner
        waiting = set(learner.asynchronous_teachers())
        # Sessions of scripted teachers count the labels of earlier steps (a replayed run may hold later ones on disk);
        # a human teacher's answers arrive at any time, so all of them count, and so do its queries still waiting.
        before, every = learner.queries_used(up_to_step=step - 1), learner.queries_used()
        used = {n: every[n] + learner.outstanding(n) if n in waiting else before[n] for n in names}
        due = {n: min(self.queries_per_session, self.total_queries - used[n]) for n in names}
        for name, n_queries in due.items():
            if n_queries > 0:
                learner.collect(store, n_queries, step, teachers=[name])
        fits = learner.update(
            teachers=[
                n for n in names
                if len(learner.datasets[n]) > 0 and (n not in waiting or learner.new_labels(n) >= self.refit_labels)
            ],
            up_to_step=step,
        )  # fmt: skip
        self.last_fit.update({n: fit_summary(f) for n, f in fits.items()})
        return fits

    def refit_asynchronous(self, step: int, active: list[str]) -> dict[str, FitResult]:
        learner = self.preference_learner
        due = [n for n in learner.asynchronous_teachers() if n in active and learner.new_labels(n) >= self.refit_labels]
        if not due:
            return {}
        fits = learner.update(teachers=due)
        self.last_fit.update({n: {"loss": f.loss, "accuracy": f.accuracy, "queries": f.n_queries} for n, f in fits.items()})
        return fits

    def save(self, directory: Path) -> None:
        self.preference_learner.save_models(directory / "reward_models")

    def load(self, directory: Path) -> None:
        if (directory / "reward_models").exists():
            self.preference_learner.load_models(directory / "reward_models")

    def rng_state(self) -> dict[str, Any]:
        learner = self.preference_learner
        return {"query": learner.query_rng.bit_generator.state, "trainers": learner.rng_states()}

    def set_rng_state(self, state: dict[str, Any]) -> None:
        if state.get("query") is None:
            return
        self.preference_learner.query_rng.bit_generator.state = state["query"]
        for name, trainer_state in (state.get("trainers") or {}).items():
            if name in self.preference_learner.trainers:
                self.preference_learner.trainers[name].rng.bit_generator.state = trainer_state


class QuietRewardSource(RewardSource):
    """A reward source that asks no teacher and learns nothing: its reward is given (or set later by the algorithm).

    :param reward: the vector reward, or None until there is one
    """

    reward: Any = None  # given, or set by the algorithm (MORAL's AIRL rewards); shadows the base property

    def __init__(self, reward: Any = None):
        super().__init__()
        self.reward = reward


class GroundTruthRewardSource(QuietRewardSource):
    """The Oracle's reward source: the active teachers' ground-truth utilities, read directly (no query is asked).

    :param truth: (m, d) the teachers' ground-truth weights at step 0
    """

    def __init__(self, truth: np.ndarray | None):
        if truth is None:
            raise ValueError("the Oracle reads every teacher's ground-truth weights: use scripted teachers")
        super().__init__(GroundTruthTeacherReward(truth))

    def add_teacher(self, teacher: Teacher, truth: np.ndarray | None) -> None:
        self.reward.set_teacher_weights(truth)

    def follow_teachers(self, truth: np.ndarray | None) -> None:
        if truth is not None and not np.allclose(truth, self.reward.teacher_weights):
            self.reward.set_teacher_weights(truth)


def preference_source(
    learner_class: type[PreferenceRewardLearner], lemur: RunContext, panel: Any, **learner_kwargs: Any
) -> PreferenceRewardSource:
    """A :class:`PreferenceRewardSource` whose learner is ``learner_class`` on a run's spaces, folder and config.

    :param learner_class: :class:`PreferenceRewardLearner` or a subclass (pooled, welfare, ...)
    :param lemur: the run (env spaces, run directory, config, seed, whether segments may be padded)
    :param panel: the teachers active at step 0
    :param learner_kwargs: further keyword arguments of the learner
    """
    from sb3_lemur.preferences.query_sampling import make_query_sampler, query_source_kwargs

    config = lemur.config
    learner = learner_class(
        panel, lemur.env.observation_space, lemur.env.action_space, Path(lemur.run_dir) / "preferences",
        config.reward_model, config.segment_length,
        make_query_sampler(
            config.query_sampler, pad_terminations=lemur.pad_terminations(), max_padded_share=config.max_padded_share,
            **query_source_kwargs(config),
        ),
        seed=lemur.seed,
        **learner_kwargs,
    )  # fmt: skip
    return PreferenceRewardSource(learner, config.queries_per_session, config.total_queries, config.human.refit_labels)


def log_feedback(logger: Any, source: RewardSource, step: int, sessions: int) -> None:
    """Record the feedback so far: labels per teacher (given up to ``step``: a restarted run replaying its past does
    not count the later ones already on disk), queries a person has not answered yet, the last fits, sessions.

    :param logger: the SB3 logger
    :param source: the reward source
    :param step: the MORL step
    :param sessions: feedback sessions so far
    """
    learner = source.learner
    waiting = [] if learner is None else learner.asynchronous_teachers()
    for name, used in source.queries_used(up_to_step=step).items():
        logger.record(f"reward/{name}_queries", used)
        if learner is not None and name in waiting:
            logger.record(f"reward/{name}_waiting", learner.outstanding(name))
    for name, fit in source.last_fit.items():
        logger.record(f"reward/{name}_loss", fit["loss"])
        logger.record(f"reward/{name}_accuracy", fit["accuracy"])
        if fit.get("validation_queries"):
            logger.record(f"reward/{name}_val_loss", fit["validation_loss"])
            logger.record(f"reward/{name}_val_accuracy", fit["validation_accuracy"])
            logger.record(f"reward/{name}_best_epoch", fit["best_epoch"])
    logger.record("reward/feedback_sessions", sessions)


__all__ = [
    "GroundTruthRewardSource",
    "PreferenceRewardSource",
    "QuietRewardSource",
    "RewardSource",
    "fit_summary",
    "preference_source",
]
