"""How much of a front's hypervolume does its single best policy hold? Per run, from its ``results.json``.

``python experiments/front_concentration.py RUN_DIR [RUN_DIR ...] [--steps 60000 100000 150000]``

For the final members and for the policy set (``front``) of each run, prints the hypervolume of the whole front at the
run's reference point, that of its best single point, and their ratio. A ratio near 1 means the teachers' utilities
barely trade off on what the run found: one policy holds almost all the volume, so a method that puts every env step
into one policy (Utilitarian) competes with a population on equal terms or better. ``--steps`` adds the population's
own evaluations at those env steps (``validation/hypervolume`` in ``progress.csv``, read by ``sb3_lemur.plot``'s
reader), to compare methods along the run.
The last line is one JSON object: ``{run_dir: {"final_members": {...}, "policy_set": {...}, "own_evaluation": {...}}}``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from sb3_lemur.metrics.front import hypervolume
from sb3_lemur.plot import DEFAULT_X_KEY, HYPERVOLUME_KEY, read_progress


def concentration(points: Any, ref_point: Any) -> dict[str, float | int]:
    """The hypervolume of ``points``, that of its best single point, and their ratio.

    :param points: (n, m) returns, one row per policy
    :param ref_point: (m,) the reference point
    """
    front = np.asarray(points, dtype=np.float64).reshape(-1, len(ref_point))
    ref = np.asarray(ref_point, dtype=np.float64)
    whole = hypervolume(front, ref)
    single = max(hypervolume(row[None, :], ref) for row in front)
    return {
        "policies": len(front),
        "hypervolume": whole,
        "best_single": single,
        "share": single / whole if whole > 0 else float("nan"),
    }


def own_evaluations(progress: Path, steps: list[int]) -> dict[str, float]:
    """``validation/hypervolume`` at each of ``steps`` (population env steps) that the run logged.

    :param progress: the run's ``progress.csv``
    :param steps: env steps to report
    """
    frame = read_progress(progress)
    if frame is None or HYPERVOLUME_KEY not in frame:
        return {}
    rows = frame[[DEFAULT_X_KEY, HYPERVOLUME_KEY]].dropna()
    logged = {int(step): float(value) for step, value in zip(rows[DEFAULT_X_KEY], rows[HYPERVOLUME_KEY])}
    return {str(step): logged[step] for step in steps if step in logged}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--steps", nargs="*", type=int, default=[])
    args = parser.parse_args(argv)
    out: dict[str, Any] = {}
    for run_dir in args.run_dirs:
        results = json.loads((run_dir / "results.json").read_text())
        ref = results["ref_point"]
        entry = {
            "final_members": concentration(results["final_members"]["front"], ref),
            "policy_set": concentration(results["front"], ref),
            "own_evaluation": own_evaluations(run_dir / "progress.csv", args.steps),
        }
        out[str(run_dir)] = entry
        final, policy_set = entry["final_members"], entry["policy_set"]
        print(
            f"{run_dir}: final members {final['hypervolume']:.3g} (best single {final['share']:.2f}), "
            f"policy set {policy_set['hypervolume']:.3g} (best single {policy_set['share']:.2f})",
            " ".join(f"{step}: {value:.3g}" for step, value in entry["own_evaluation"].items()),
        )
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
