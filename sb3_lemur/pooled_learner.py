"""The pooled preference learner (the Naive baseline's reward source): one reward model on the union of all teachers'
labels."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch as th

from sb3_lemur.feedback_channels import FeedbackChannel, preference_data
from sb3_lemur.preferences.teachers import Teacher
from sb3_lemur.reward_learner import PreferenceRewardLearner, asked_per_step
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel
from sb3_lemur.reward_models.training import FitResult, PreferenceData, PreferenceTrainer
from sb3_lemur.safe_paths import check_name

POOLED = "pooled"


class PooledRewardLearner(PreferenceRewardLearner):
    """Every teacher keeps its own durable dataset, but a single reward model (``"pooled"``) is fitted on all labels
    together, so the learned reward is one-dimensional: conflicting preferences are averaged away, which is what the
    baseline measures.

    Choice (not in the paper): the pooled model has LEMUR's architecture, conditioned on the mean of the teachers'
    anchors (the first teacher's anchor until a second one is added would bias it, so the mean is taken over the
    anchors given at construction via ``pooled_anchor``).

    Its teachers answer at their anchors (``label_weights: anchor`` whatever the config says): a label's weight would
    tell the pooled model which teacher gave it, which RLHF-style pooling does not know.

    :param pooled_anchor: the anchor of the pooled model (default: the mean of the initial teachers' anchors)
    """

    #: the ``label_weights`` of the pooled model; None keeps the config's (PbMORL-naive)
    pooled_label_weights: str | None = "anchor"

    def __init__(self, *args: object, pooled_anchor: np.ndarray | None = None, **kwargs: object):
        self._pooled_anchor = pooled_anchor
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]  # the base learner's own positional and keyword arguments, passed on

    def add_teacher(self, teacher: Teacher, config: RewardModelConfig | None = None) -> TeacherRewardModel:
        check_name(teacher.name, "teacher name")
        self.panel.add(teacher)
        if POOLED not in self.trainers:
            anchor = self._pooled_anchor if self._pooled_anchor is not None else np.asarray(teacher.anchor)
            model_seed, trainer_seed = np.random.SeedSequence([self.seed, 1, 0]).generate_state(2)
            config = config or self.config
            if self.pooled_label_weights is not None:
                config = dataclasses.replace(config, label_weights=self.pooled_label_weights)
            with th.random.fork_rng(devices=[]):
                th.manual_seed(int(model_seed))
                model = TeacherRewardModel.from_spaces(
                    self.observation_space, self.action_space, anchor, config, teacher_name=POOLED
                ).to(self.device)
            model.eval()
            self.trainers[POOLED] = PreferenceTrainer(model, np.random.default_rng(int(trainer_seed)))
            self.fitted[POOLED] = False
            self.vector_reward.add_teacher(model)
        model = self.trainers[POOLED].model
        self.datasets[teacher.name] = self.open_dataset(teacher.name, model)
        dataset = self.datasets[teacher.name]
        self.asked_on_disk[teacher.name] = asked_per_step(dataset.steps, dataset.query_ids)
        self.channels[teacher.name] = FeedbackChannel(teacher, dataset)  # pooled labels come from scripted teachers
        return model

    def model(self, name: str) -> TeacherRewardModel:
        return self.trainers[POOLED].model

    def fitted_model(self, name: str) -> TeacherRewardModel | None:
        return self.trainers[POOLED].model if self.fitted[POOLED] else None

    def update(
        self, epochs: int | None = None, teachers: list[str] | None = None, up_to_step: int | None = None
    ) -> dict[str, FitResult]:
        """Fit the pooled model on the union of every teacher's labels (given at steps up to ``up_to_step``)."""
        parts = [preference_data(d, up_to_step) for d in self.datasets.values()]
        parts = [part for part in parts if len(part) > 0]
        if not parts:
            return {}
        trainer = self.trainers[POOLED]
        union = PreferenceData.concatenate(parts, trainer.model.native_dim)
        config = trainer.model.config
        n_epochs = epochs or (config.epochs_update if self.fitted[POOLED] else config.epochs_first)
        result = trainer.fit(union, n_epochs)
        self.fitted[POOLED] = True
        self.vector_reward.bump_version()
        return {POOLED: result}


__all__ = ["POOLED", "PooledRewardLearner"]
