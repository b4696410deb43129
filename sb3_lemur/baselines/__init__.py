"""Baselines of the paper run through LEMUR's pipeline (Utilitarian, Naive); see ``sb3_lemur.lemur.VARIANTS``."""

from sb3_lemur.baselines.naive import PooledRewardLearner

__all__ = ["PooledRewardLearner"]
