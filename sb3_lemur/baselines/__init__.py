"""Baselines of the paper as recipes of LEMUR's parts (PbMORL, FPbRL, MORAL); Utilitarian and Naive are LEMUR's own
recipes (``sb3_lemur.recipes``); the registry of all is ``sb3_lemur.algorithms``."""

import sb3_lemur.baselines.settings  # noqa: F401  (registers the envelope, ppo, fpbrl and moral config sections)
from sb3_lemur.baselines.naive import PooledRewardLearner

__all__ = ["PooledRewardLearner"]
