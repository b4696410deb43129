"""Baselines of the paper run through LEMUR's pipeline (Utilitarian, Naive); see ``sb3_lemur.lemur.VARIANTS``."""

import sb3_lemur.baselines.settings  # noqa: F401  (registers the envelope, ppo, fpbrl and moral config sections)
from sb3_lemur.baselines.naive import PooledRewardLearner

__all__ = ["PooledRewardLearner"]
