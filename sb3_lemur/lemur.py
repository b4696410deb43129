"""LEMUR: the method of the paper, one recipe of the :class:`~sb3_lemur.runner.Runner` among the others.

The loop (Algorithm 1) is the runner's; what makes it LEMUR is its recipe (:data:`~sb3_lemur.recipes.LEMUR_RECIPE`:
one preference-trained reward model per teacher, a MORL/D population), and the variants of the same pipeline it runs
too (:data:`~sb3_lemur.recipes.CORE_RECIPES`: the Oracle, Utilitarian, Naive).
"""

from __future__ import annotations

from sb3_lemur.recipes import CORE_RECIPES, Recipe
from sb3_lemur.runner import Runner

# The names of LEMUR's own recipes (its pipeline and the baselines that differ only in how signals are aggregated).
VARIANTS = tuple(CORE_RECIPES)


class LEMUR(Runner):
    """LEMUR on Stable-Baselines3: k-NN pre-training, per-teacher reward models from preferences, a MORL/D population.

    The method of M. Adikari, B. Peng, S. Vinanzi and A. Cangelosi, "LEMUR: Learning to Align with Multi-Objective
    Reinforcement Learning from Preference Feedback" (a manuscript in the AAAI-27 format, Algorithm 1; no public arXiv
    identifier is known to this package): see the documentation's "The paper" page (``docs/paper.md``).

    A LEMUR lives in its run directory (see :class:`~sb3_lemur.runner.Runner`); ``LEMUR.load(run_dir)`` restores it
    and ``learn`` continues where it stopped. With ``oracle=True`` the same pipeline runs on the teachers'
    ground-truth utilities (no queries): the paper's upper bound.

    Parameters are :class:`~sb3_lemur.runner.Runner`'s; ``algo`` is one of its pipeline's recipes: ``"lemur"``
    (default); ``"oracle"``; ``"utilitarian"`` (the m learned rewards, one SAC on their arithmetic mean: a population
    of 1 at the simplex centre, no PSA or transfer); ``"naive"`` (one reward model on the union of all teachers'
    labels, one SAC).
    """

    RECIPES: dict[str, Recipe] = CORE_RECIPES


__all__ = ["LEMUR", "VARIANTS"]
