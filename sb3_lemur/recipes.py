"""Recipes: an algorithm as an assembly of parts (a reward source, a population, its config section), and the recipes of
LEMUR's own pipeline (LEMUR, the Oracle, Utilitarian, Naive), which are made of core parts only.

The registry of every algorithm, the baselines' recipes included, is :mod:`sb3_lemur.algorithms`, above the core.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_lemur.pooled_learner import PooledRewardLearner
from sb3_lemur.populations import PopulationFactory, morld_population, single_policy_population
from sb3_lemur.preferences.teachers import TeacherPanel
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_source import GroundTruthRewardSource, RewardSource, preference_source

RewardSourceFactory = Callable[[Any, TeacherPanel], RewardSource]


@dataclass(frozen=True)
class Recipe:
    """One algorithm as parts.

    :param name: its ``--algo`` name
    :param reward_source: builds the reward source from the run and the teachers active at step 0
    :param population: builds the population once pre-training is over
    :param section: the config section that belongs to the algorithm (None: LEMUR's keys only)
    :param pads_terminations: whether its reward models handle segments padded after a termination
    :param accepts_humans: whether a person may be one of its teachers (methods that read every teacher's ground truth
        or pool their labels cannot have one)
    """

    name: str
    reward_source: RewardSourceFactory
    population: PopulationFactory
    section: str | None = None
    pads_terminations: bool = True
    accepts_humans: bool = False


def per_teacher_source(lemur: Any, panel: TeacherPanel) -> RewardSource:
    """One preference-trained reward model per teacher (LEMUR's).

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    return preference_source(PreferenceRewardLearner, lemur, panel)


def pooled_source(lemur: Any, panel: TeacherPanel) -> RewardSource:
    """One reward model on the union of every teacher's labels, conditioned on the mean of their anchors (Naive's).

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    anchor = np.mean([t.weights for t in lemur.config.teachers], axis=0)
    return preference_source(PooledRewardLearner, lemur, panel, pooled_anchor=anchor)


def ground_truth_source(lemur: Any, panel: TeacherPanel) -> RewardSource:
    """The teachers' ground-truth utilities (the Oracle's upper bound: nothing is asked).

    :param lemur: the run
    :param panel: the teachers active at step 0
    """
    return GroundTruthRewardSource(lemur.ground_truth_weights(0))


LEMUR_RECIPE = Recipe("lemur", per_teacher_source, morld_population, accepts_humans=True)
ORACLE_RECIPE = Recipe("oracle", ground_truth_source, morld_population)
UTILITARIAN_RECIPE = Recipe("utilitarian", per_teacher_source, single_policy_population)
NAIVE_RECIPE = Recipe("naive", pooled_source, single_policy_population)
# LEMUR's pipeline and the baselines that differ from it only in how the teachers' signals are aggregated.
CORE_RECIPES: dict[str, Recipe] = {r.name: r for r in (LEMUR_RECIPE, ORACLE_RECIPE, UTILITARIAN_RECIPE, NAIVE_RECIPE)}


__all__ = [
    "CORE_RECIPES",
    "Recipe",
    "RewardSourceFactory",
    "ground_truth_source",
    "per_teacher_source",
    "pooled_source",
]
