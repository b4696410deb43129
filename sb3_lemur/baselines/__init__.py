"""Baselines of the paper as recipes of LEMUR's parts (PbMORL, FPbRL, MORAL); Utilitarian and Naive are LEMUR's own
recipes (``sb3_lemur.recipes``); the registry of all is ``sb3_lemur.algorithms``."""

from sb3_lemur.baselines.naive import PooledRewardLearner

__all__ = ["PooledRewardLearner"]
