"""Reward models learned from preferences: per-teacher models, their training, and the stacked vector reward."""

from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.reward_models.oracle import GroundTruthTeacherReward
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel
from sb3_lemur.reward_models.training import FitResult, PreferenceData, PreferenceTrainer, bradley_terry_loss
from sb3_lemur.reward_models.vector_reward import VectorRewardModel, load_teacher_model, save_teacher_model

__all__ = [
    "FitResult",
    "GroundTruthTeacherReward",
    "PreferenceData",
    "PreferenceTrainer",
    "RewardModelConfig",
    "TeacherRewardModel",
    "TransitionReward",
    "VectorRewardModel",
    "bradley_terry_loss",
    "load_teacher_model",
    "save_teacher_model",
]
