"""MORL/D on Stable-Baselines3: population, members (SAC, SACDiscrete), weights, archive, evaluation."""

from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.evaluation import MemberEvaluation, evaluate_member, front_metrics
from sb3_lemur.morld.members import check_sac_action_space, learner_state, load_learner_state, make_member
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.morld.sac_discrete import SACDiscrete
from sb3_lemur.morld.weights import initial_weights, neighborhoods, psa_weight

__all__ = [
    "MORLDPopulation",
    "MemberEvaluation",
    "ParetoArchive",
    "SACDiscrete",
    "check_sac_action_space",
    "evaluate_member",
    "front_metrics",
    "initial_weights",
    "learner_state",
    "load_learner_state",
    "make_member",
    "neighborhoods",
    "psa_weight",
]
