"""How fast was the cheetah in the segments each teacher was asked about? Per feedback session, from a run's labels.

``python experiments/queried_speed.py RUN_DIR [RUN_DIR ...] [--index 8] [--threshold 1.0]``

Reads every teacher's label file under ``RUN_DIR/preferences/`` (read-only) and, for each session (the MORL step the
queries were drawn at), prints the mean over both segments of each query of the observation entry ``--index``
averaged over the segment, and the share of segments whose average is above ``--threshold``. On MO-HalfCheetah the
default entry 8 is the torso's forward velocity (the observation is ``qpos[1:]`` then ``qvel``), so the share says how
much running the teacher saw: a teacher who is never shown running cannot teach its reward model what running is
worth. The last line is one JSON object: ``{run_dir: {teacher: [{step, mean, share_above, max}, ...]}}``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sb3_lemur.preferences.datasets import PreferenceDataset


def session_speeds(directory: Path, index: int, threshold: float) -> list[dict[str, float]]:
    """Per session of one teacher's label file: the mean, the share above ``threshold`` and the max of the segment
    averages of observation entry ``index``.

    :param directory: a teacher's preference folder (``labels.bin`` and ``meta.json``)
    :param index: the observation entry
    :param threshold: the level whose share is reported
    """
    dataset = PreferenceDataset.open(directory, read_only=True)
    averages = np.stack([dataset.observations0[..., index].mean(1), dataset.observations1[..., index].mean(1)], 1)
    rows = []
    for step in np.unique(dataset.steps):
        chosen = averages[dataset.steps == step]
        rows.append(
            {
                "step": int(step),
                "queries": int(len(chosen)),
                "mean": float(chosen.mean()),
                "share_above": float(np.mean(chosen > threshold)),
                "max": float(chosen.max()),
            }
        )
    return rows


def print_sessions(
    run_dirs: list[Path],
    rows_of: Callable[[Path], list[dict[str, float]]],
    cell: Callable[[dict[str, float]], str],
) -> dict[str, dict[str, list[dict[str, float]]]]:
    """For every teacher's label folder of every run: its per-session rows, printed one line per teacher.

    :param run_dirs: run directories (each holds ``preferences/<teacher>/``)
    :param rows_of: a teacher's label folder to its rows, one per session
    :param cell: a row to the text printed for it
    :return: ``{run_dir: {teacher: rows}}``
    """
    summary: dict[str, dict[str, list[dict[str, float]]]] = {}
    for run_dir in run_dirs:
        teachers = sorted(path for path in (run_dir / "preferences").iterdir() if (path / "meta.json").is_file())
        if not teachers:
            raise SystemExit(f"{run_dir}: no preferences/<teacher>/ label files; pass a run directory")
        summary[str(run_dir)] = {}
        print(run_dir)
        for teacher in teachers:
            rows = rows_of(teacher)
            summary[str(run_dir)][teacher.name] = rows
            print(f"  {teacher.name}  " + " | ".join(cell(r) for r in rows))
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path, help="run directories (each holds preferences/<teacher>/)")
    parser.add_argument("--index", type=int, default=8, help="observation entry (MO-HalfCheetah: 8, forward velocity)")
    parser.add_argument("--threshold", type=float, default=1.0, help="level whose share is reported")
    args = parser.parse_args()
    summary = print_sessions(
        args.run_dirs,
        lambda folder: session_speeds(folder, args.index, args.threshold),
        lambda r: f"{r['step']}: mean {r['mean']:.2f}, >{args.threshold:g} {r['share_above']:.2f}",
    )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
