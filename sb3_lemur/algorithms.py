"""The registry of every ``--algo``: its recipe (parts and config section) and the class that runs it; restoring a run
by its algorithm.

This module sits above the core: it imports the baselines, the core (:mod:`sb3_lemur.lemur` and its parts) never
imports it. Each runner is a thin subclass of :class:`~sb3_lemur.runner.Runner` that names its recipes (LEMUR's, or
a baseline's) and overrides nothing (what differs, e.g. MORAL's pre-MORL stage and active queries or FPbRL's GGF
weights, is in the recipe's :class:`~sb3_lemur.recipes.RunPart` parts); all share the run directory, checkpoints, resume and
``results.json``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, NamedTuple

from sb3_lemur.baselines.fpbrl import FPbRL
from sb3_lemur.baselines.moral import MORAL
from sb3_lemur.baselines.pbmorl import PbMORL
from sb3_lemur.baselines.settings import EnvelopeConfig, FPbRLConfig, MORALConfig, PPOConfig
from sb3_lemur.config import ConfigError, register_section
from sb3_lemur.lemur import LEMUR
from sb3_lemur.recipes import Recipe
from sb3_lemur.run_store import RunStore
from sb3_lemur.runner import Runner


class Algorithm(NamedTuple):
    """One registry entry.

    :param runner: the class that runs it
    :param recipe: its parts and config section
    """

    runner: type[Runner]
    recipe: Recipe


#: The baselines' config sections, by key (the core's config knows only its own sections): registered here, with the
#: algorithms that read them, so that every config block may hold them once the registry is imported.
BASELINE_SECTIONS: dict[str, type] = {"envelope": EnvelopeConfig, "ppo": PPOConfig, "fpbrl": FPbRLConfig, "moral": MORALConfig}
for _name, _model in BASELINE_SECTIONS.items():
    register_section(_name, _model)

RUNNERS: tuple[type[Runner], ...] = (LEMUR, PbMORL, FPbRL, MORAL)
ALGORITHMS: dict[str, Algorithm] = {
    name: Algorithm(runner, recipe) for runner in RUNNERS for name, recipe in runner.RECIPES.items()
}
ALGOS = tuple(ALGORITHMS)


def algorithm(algo: str) -> Algorithm:
    """The registry entry of ``algo``.

    :param algo: an ``--algo`` name
    :raises ConfigError: for an unknown name, listing the known ones
    """
    if algo not in ALGORITHMS:
        raise ConfigError(f"unknown --algo {algo!r}: use one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[algo]


def algorithm_class(algo: str) -> type[Runner]:
    """The class that runs ``algo`` (built as ``cls(env_id, config, run_dir, seed=..., algo=algo)``).

    :param algo: an ``--algo`` name
    :raises ConfigError: for an unknown name, listing the known ones
    """
    return algorithm(algo).runner


def make_algorithm(algo: str, env_id: str, config: Any, run_dir: str | os.PathLike, **kwargs: Any) -> Runner:
    """A new run of ``algo``.

    :param algo: an ``--algo`` name
    :param env_id: the env id
    :param config: the run's configuration
    :param run_dir: its run directory
    :param kwargs: further keyword arguments of :class:`~sb3_lemur.runner.Runner` (seed, teachers, verbose, ...)
    """
    return algorithm_class(algo)(env_id, config, run_dir, algo=algo, **kwargs)


def run_algo(run_dir: str | os.PathLike) -> str:
    """The algorithm a run directory's newest checkpoint was written by (``lemur`` or ``oracle`` for runs older than
    the ``algo`` entry).

    :param run_dir: the run directory
    :raises ConfigError: when it has no checkpoint
    """
    found = RunStore(run_dir).checkpoint_dirs()
    if not found:
        RunStore(run_dir).newest_intact()  # raises the one-line "not a run directory" message
    try:
        state = RunStore.read_state(found[0])
    except (OSError, ValueError):
        return "lemur"  # a damaged state file: the runner's load reports it and tries the previous checkpoint
    return state.get("algo", "oracle" if state.get("oracle") else "lemur")


def load_run(run_dir: str | os.PathLike, log_formats: list[str] | None = None, verbose: int = 1) -> Runner:
    """Restore a run of any algorithm from its newest intact checkpoint (see :meth:`LEMUR.load
    <sb3_lemur.runner.Runner.load>`), as the class that runs its algorithm.

    :param run_dir: the run directory
    :param log_formats: SB3 logger formats
    :param verbose: 0 or 1
    :raises ConfigError: when the run has no intact checkpoint, or its algorithm is unknown to this version
    """
    algo = run_algo(run_dir)
    if algo not in ALGORITHMS:
        raise ConfigError(f"{run_dir} is a run of --algo {algo!r}, which this version does not have: {', '.join(ALGOS)}")
    return algorithm_class(algo).load(Path(run_dir), log_formats=log_formats, verbose=verbose)


__all__ = [
    "ALGORITHMS",
    "ALGOS",
    "BASELINE_SECTIONS",
    "Algorithm",
    "algorithm",
    "algorithm_class",
    "load_run",
    "make_algorithm",
    "run_algo",
]
