"""sb3-lemur: LEMUR for Stable-Baselines3, multi-objective RL from the preferences of several teachers."""

import sb3_lemur.envs  # noqa: F401  (registers mo-two-goal-point-v0 and mo-metaworld-drawer-close-v3)
from sb3_lemur.algorithms import ALGOS, BASELINE_SECTIONS, load_run, make_algorithm
from sb3_lemur.buffers import MemberBufferView, RelabelingReplayBuffer
from sb3_lemur.config import LemurConfig, load_zoo_config
from sb3_lemur.lemur import LEMUR
from sb3_lemur.morld import MORLDPopulation, SACDiscrete, make_member
from sb3_lemur.preferences import PreferenceDataset, ScriptedTeacher, Teacher, TeacherPanel, WeightSchedule
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models import GroundTruthTeacherReward, RewardModelConfig, TeacherRewardModel, VectorRewardModel

__version__ = "0.1.0"

__all__ = [
    "ALGOS",
    "BASELINE_SECTIONS",
    "LEMUR",
    "GroundTruthTeacherReward",
    "LemurConfig",
    "MORLDPopulation",
    "MemberBufferView",
    "PreferenceDataset",
    "PreferenceRewardLearner",
    "RelabelingReplayBuffer",
    "RewardModelConfig",
    "SACDiscrete",
    "ScriptedTeacher",
    "Teacher",
    "TeacherPanel",
    "TeacherRewardModel",
    "VectorRewardModel",
    "WeightSchedule",
    "load_run",
    "load_zoo_config",
    "make_algorithm",
    "make_member",
]
