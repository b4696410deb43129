"""PbMORL (Mu et al., 2025) extended to several teachers, as the LEMUR paper's Appendix F runs it.

PbMORL learns a d-dim reward over the *native objectives* from pairwise preferences given under a weight, and optimises
a multi-objective policy over those objectives: Envelope Q-learning (Yang et al., 2019) on discrete actions, MORL/D on
continuous ones (the paper's only structural substitution). Its reward model is LEMUR's weight-conditioned MLP
f(s, a, w) -> R^d. Each teacher answers every query under its own fixed weight vector (its anchor), as in LEMUR.

- ``pbmorl_naive``: one shared model over the pooled labels of all teachers; each label is conditioned on and
  projected with the weight it was asked at (``label_weights: dirichlet``: a Dirichlet draw around its teacher's
  anchor; ``anchor``: fresh draws around, and projection on, its teacher's anchor).
- ``pbmorl_utilitarian``: one model per teacher, trained on that teacher's labels only; the d-dim reward is their
  uniform average.

Choices where the paper is silent:

- At relabelling time every model is conditioned on a fixed weight, so the d-dim reward is a function of the transition
  and the model version (cached by the buffer, and a plain vector as Envelope's target needs): the utilitarian variant
  conditions each model on its own teacher's anchor (LEMUR's convention), the naive one conditions its shared model on
  the mean of the teachers' anchors (the Naive baseline's convention).
- The population's weights live on the d-simplex of native objectives; the front is still reported in ground-truth
  teacher-utility space, like every method's.
- Query budget: the paper's table gives PbMORL 300 queries per session in total, split across the teachers; the zoo
  configs set ``queries_per_session`` (and ``total_queries``) per teacher to that split.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_lemur.feedback_channels import preference_data
from sb3_lemur.pooled_learner import POOLED, PooledRewardLearner
from sb3_lemur.preferences.teachers import TeacherPanel
from sb3_lemur.recipes import Recipe, morld_population
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel
from sb3_lemur.reward_models.training import FitResult, PreferenceData
from sb3_lemur.reward_source import PreferenceRewardSource, RewardSource, preference_source
from sb3_lemur.run_context import RunContext
from sb3_lemur.runner import Runner

VARIANTS = ("pbmorl_naive", "pbmorl_utilitarian")


class NativeObjectiveReward(TransitionReward):
    """The d-dim learned reward over native objectives: the mean of weight-conditioned models' predicted objectives.

    Each model is conditioned on a fixed weight (its own anchor, or ``conditioning`` when given), so the output is
    cacheable.

    :param models: weight-conditioned teacher reward models (all predicting the same d objectives)
    :param conditioning: (d,) a fixed conditioning weight for every model; None conditions each on its anchor
    """

    def __init__(self, models: list[TeacherRewardModel], conditioning: np.ndarray | None = None):
        super().__init__()
        self.models: list[TeacherRewardModel] = []
        self.conditioning = None if conditioning is None else th.as_tensor(np.asarray(conditioning, dtype=np.float32))
        for model in models:
            self.add_teacher(model)

    @property
    def reward_dim(self) -> int:
        if not self.models:
            raise ValueError("NativeObjectiveReward has no model yet: add a teacher first")
        return self.models[0].native_dim

    def add_teacher(self, model: TeacherRewardModel) -> None:
        """Average one more model in (cached values become stale).

        :param model: a weight-conditioned model with the same objectives as the others
        """
        if not model.is_weight_conditioned:
            raise ValueError("PbMORL needs weight-conditioned reward models: set reward_model.kind: weight_conditioned")
        if self.models and model.native_dim != self.models[0].native_dim:
            raise ValueError(f"model of {model.teacher_name!r} predicts {model.native_dim} objectives, not {self.reward_dim}")
        self.models.append(model)
        self.bump_version()

    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        device = self.models[0].device
        obs, act, nxt = (x.to(device, th.float32) for x in (observations, actions, next_observations))
        with th.no_grad():
            predictions = []
            for model in self.models:
                cond = None if self.conditioning is None else self.conditioning.to(device)
                predictions.append(model.native_objectives(obs, act, nxt, cond))
            return th.stack(predictions).mean(0).to(observations.device)


class PbMORLUtilitarianLearner(PreferenceRewardLearner):
    """One weight-conditioned model per teacher (LEMUR's), exposed as their uniform average over native objectives."""

    def add_teacher(self, teacher: Any, config: Any = None) -> TeacherRewardModel:
        if not isinstance(self.vector_reward, NativeObjectiveReward):
            self.vector_reward = NativeObjectiveReward([])  # type: ignore[assignment]  # PbMORL's reward is the native-objective vector, not per-teacher utilities
        return super().add_teacher(teacher, config)


class PbMORLNaiveLearner(PooledRewardLearner):
    """One weight-conditioned model fitted on every teacher's labels, each label under its own teacher's weight: with
    ``label_weights: dirichlet`` the weight it was asked at (a draw around that teacher's anchor), else the anchor."""

    pooled_label_weights = None

    def add_teacher(self, teacher: Any, config: Any = None) -> TeacherRewardModel:
        if not isinstance(self.vector_reward, NativeObjectiveReward):
            conditioning = self._pooled_anchor if self._pooled_anchor is not None else np.asarray(teacher.anchor)
            self.vector_reward = NativeObjectiveReward([], conditioning=conditioning)  # type: ignore[assignment]  # PbMORL's reward is the native-objective vector, not per-teacher utilities
        return super().add_teacher(teacher, config)

    def update(
        self, epochs: int | None = None, teachers: list[str] | None = None, up_to_step: int | None = None
    ) -> dict[str, FitResult]:
        """Fit the shared model on the union of the labels (up to ``up_to_step``), each projected on its teacher's
        anchor."""
        data = {name: preference_data(dataset, up_to_step) for name, dataset in self.datasets.items()}
        names = [name for name, part in data.items() if len(part) > 0]
        if not names:
            return {}
        parts = [data[name] for name in names]
        union = PreferenceData.concatenate(parts, self.trainers[POOLED].model.native_dim)
        rows = [np.asarray(self.panel[name].anchor, dtype=np.float32) for name in names]
        anchors = np.concatenate([np.repeat(row[None], len(part), axis=0) for row, part in zip(rows, parts)])
        trainer = self.trainers[POOLED]
        config = trainer.model.config
        n_epochs = epochs or (config.epochs_update if self.fitted[POOLED] else config.epochs_first)
        result = trainer.fit(union, n_epochs, anchors=anchors)
        self.fitted[POOLED] = True
        self.vector_reward.bump_version()
        return {POOLED: result}


def _check_weight_conditioned(config: Any) -> None:
    if config.reward_model.kind != "weight_conditioned":
        raise ValueError("PbMORL's reward model is weight-conditioned: set reward_model.kind: weight_conditioned")


def pooled_native_source(lemur: RunContext, panel: TeacherPanel) -> RewardSource:
    """PbMORL-naive's reward source: one weight-conditioned model over native objectives on every teacher's labels,
    conditioned at relabelling time on the mean of the teachers' anchors.

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    _check_weight_conditioned(lemur.config)
    anchor = np.mean(np.asarray([t.weights for t in lemur.config.teachers], dtype=np.float64), axis=0)
    return NativeObjectiveSource.wrap(preference_source(PbMORLNaiveLearner, lemur, panel, pooled_anchor=anchor))


def per_teacher_native_source(lemur: RunContext, panel: TeacherPanel) -> RewardSource:
    """PbMORL-utilitarian's reward source: one weight-conditioned model per teacher, averaged over native objectives.

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    _check_weight_conditioned(lemur.config)
    return NativeObjectiveSource.wrap(preference_source(PbMORLUtilitarianLearner, lemur, panel))


class NativeObjectiveSource(PreferenceRewardSource):
    """A preference reward source whose reward is over the d native objectives: a teacher's learned utility is its
    anchor applied to the learned objectives."""

    @classmethod
    def wrap(cls, source: PreferenceRewardSource) -> NativeObjectiveSource:
        """The same learner and budget as ``source``, read over native objectives.

        :param source: a preference reward source
        """
        assert source.learner is not None
        return cls(source.learner, source.queries_per_session, source.total_queries, source.refit_labels)

    def objective_names(self, active: list[str]) -> list[str]:
        return [f"obj{i}" for i in range(self.reward.reward_dim)]  # short: SB3's stdout logger truncates keys

    def learned_utility(self, learned: np.ndarray, index: int, anchor: np.ndarray) -> np.ndarray:
        return learned @ anchor


def native_objective_population(lemur: RunContext) -> Any:
    """MORL/D over the d native objectives on continuous actions; Envelope Q-learning on discrete ones.

    :param lemur: the run
    """
    if not isinstance(lemur.env.action_space, spaces.Discrete):
        return morld_population(lemur)
    from sb3_lemur.baselines.envelope import EnvelopePopulation

    config = lemur.config
    return EnvelopePopulation(
        env=lemur.env, reward_function=lemur.reward, eval_env=lemur.eval_env, pop_size=config.population.pop_size,
        storage=lemur.buffer, exchange_every=config.population.exchange_every, eval_episodes=config.eval_episodes,
        gamma=config.member.gamma, teacher_weights=lemur.ground_truth_weights(0), teacher_names=list(lemur.active),
        ref_point=lemur.active_ref_point(), objective_names=lemur.objective_names(),
        envelope_kwargs=asdict(config.envelope), seed=lemur.seed, log_dir=lemur.run_dir, log_formats=lemur.log_formats,
        verbose=lemur.verbose, buffer_size=config.buffer_size, total_timesteps=config.n_timesteps, device=config.device,
    )  # fmt: skip


# Its reward models have no absorbing state: segments are never padded.
RECIPES = {
    name: Recipe(name, source, native_objective_population, section="envelope", pads_terminations=False)
    for name, source in (("pbmorl_naive", pooled_native_source), ("pbmorl_utilitarian", per_teacher_native_source))
}


class PbMORL(Runner):
    """PbMORL-naive / PbMORL-utilitarian on LEMUR's pipeline (same explorer, teachers, query schedule, checkpoints):
    LEMUR's loop with PbMORL's recipe (:data:`RECIPES`).

    The learned reward is d-dim (native objectives, see the module docstring); MORL/D (continuous actions) or
    :class:`~sb3_lemur.baselines.envelope.EnvelopePopulation` (discrete actions) optimises it.

    :param algo: ``"pbmorl_naive"`` (the default) or ``"pbmorl_utilitarian"``; other parameters as :class:`LEMUR`
    """

    RECIPES = RECIPES


__all__ = [
    "RECIPES",
    "NativeObjectiveReward",
    "NativeObjectiveSource",
    "PbMORL",
    "PbMORLNaiveLearner",
    "PbMORLUtilitarianLearner",
]
