"""Every ``--algo``: the class that runs it (LEMUR's pipeline or a baseline built on it), imported on demand."""

from __future__ import annotations

import importlib
from typing import Any

from sb3_lemur.config import ConfigError

# algo -> "module:Class". Each class is a LEMUR subclass (or LEMUR itself): same run directory, checkpoints, resume and
# results.json; they differ in how the teachers' signals are learned, aggregated and optimised.
ALGORITHMS: dict[str, str] = {
    "lemur": "sb3_lemur.lemur:LEMUR",
    "oracle": "sb3_lemur.lemur:LEMUR",
    "utilitarian": "sb3_lemur.lemur:LEMUR",
    "naive": "sb3_lemur.lemur:LEMUR",
    "pbmorl_naive": "sb3_lemur.baselines.pbmorl:PbMORL",
    "pbmorl_utilitarian": "sb3_lemur.baselines.pbmorl:PbMORL",
    "fpbrl": "sb3_lemur.baselines.fpbrl:FPbRL",
    "moral": "sb3_lemur.baselines.moral:MORAL",
}


def algorithm_class(algo: str) -> Any:
    """The class that runs ``algo``.

    :param algo: an ``--algo`` name
    :raises ConfigError: for an unknown name, listing the known ones
    """
    if algo not in ALGORITHMS:
        raise ConfigError(f"unknown --algo {algo!r}: use one of {', '.join(ALGORITHMS)}")
    module, name = ALGORITHMS[algo].split(":")
    return getattr(importlib.import_module(module), name)


__all__ = ["ALGORITHMS", "algorithm_class"]
