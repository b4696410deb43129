"""Naive pooling (the paper's RLHF-style baseline): its reward source, the pooled learner, is a core part
(:mod:`sb3_lemur.pooled_learner`); this name stays for code that imported it from here."""

from sb3_lemur.pooled_learner import POOLED, PooledRewardLearner

__all__ = ["POOLED", "PooledRewardLearner"]
