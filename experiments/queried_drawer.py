"""Was the drawer closed in the segments each teacher was asked about? Per feedback session, from a run's labels.

``python experiments/queried_drawer.py RUN_DIR [RUN_DIR ...] [--radius 0.055] [--near=X,Y,Z] [--near-radius 0.1]``

The MO-MetaWorld Drawer-Close twin of ``queried_speed.py``. Reads every teacher's label file under
``RUN_DIR/preferences/`` (read-only) and, for each session (the MORL step the queries were drawn at), prints the share of
queried segments in which the drawer is closed at some step, the share in which it closes (open at the segment's
first step, closed at its last), and the share of labelled states with a closed drawer. A state's drawer is closed when
the handle is within ``--radius`` of the goal along the drawer's axis (observation entries 5 and 37, the handle's and
the goal's y): Meta-World's success test, 0.04 + 0.015. With ``--near=X,Y,Z`` (the ``=`` lets X be negative) it also
counts the labelled states whose hand (entries 0 to 2) is within ``--near-radius`` of that point, all of them and those
with a closed drawer: where a policy the learned reward misjudges keeps its hand, and whether the labels ever showed
the model that place.
The last line is one JSON object: ``{run_dir: {teacher: [{step, queries, closed, closing, closed_states,
near, near_closed}, ...]}}``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sb3_lemur.preferences.datasets import PreferenceDataset

sys.path.insert(0, str(Path(__file__).resolve().parent))
from queried_speed import print_sessions  # noqa: E402

HAND, HANDLE_Y, GOAL_Y = slice(0, 3), 5, 37


def session_drawer(
    directory: Path, radius: float = 0.055, near: np.ndarray | None = None, near_radius: float = 0.1
) -> list[dict[str, float]]:
    """Per session of one teacher's label file: how much of the queried segments show a closed drawer.

    :param directory: a teacher's preference folder (``labels.bin`` and ``meta.json``)
    :param radius: the handle's largest distance from the goal, along the drawer's axis, of a closed drawer
    :param near: a hand position whose neighbourhood is counted (None: not counted)
    :param near_radius: the neighbourhood's radius
    """
    dataset = PreferenceDataset.open(directory, read_only=True)
    segments = np.concatenate([dataset.observations0, dataset.observations1])  # (2N, H, obs_dim)
    steps = np.concatenate([dataset.steps, dataset.steps])
    closed = np.abs(segments[..., GOAL_Y] - segments[..., HANDLE_Y]) <= radius  # (2N, H)
    rows = []
    for step in np.unique(steps):
        chosen = steps == step
        row = {
            "step": int(step),
            "queries": int(chosen.sum() // 2),
            "closed": float(closed[chosen].any(1).mean()),
            "closing": float((~closed[chosen, 0] & closed[chosen, -1]).mean()),
            "closed_states": float(closed[chosen].mean()),
        }
        if near is not None:
            is_near = np.linalg.norm(segments[chosen][..., HAND] - near, axis=-1) <= near_radius
            row["near"] = int(is_near.sum())
            row["near_closed"] = int((is_near & closed[chosen]).sum())
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path, help="run directories (each holds preferences/<teacher>/)")
    parser.add_argument("--radius", type=float, default=0.055, help="handle-to-goal distance of a closed drawer")
    parser.add_argument("--near", help="X,Y,Z: count the labelled states with the hand near this point")
    parser.add_argument("--near-radius", type=float, default=0.1, help="radius of the --near neighbourhood")
    args = parser.parse_args()
    near = None
    if args.near is not None:
        near = np.asarray([float(x) for x in args.near.split(",")])
        if near.shape != (3,):
            raise SystemExit(f"error: --near {args.near}: give three numbers, X,Y,Z")
    summary = print_sessions(
        args.run_dirs,
        lambda folder: session_drawer(folder, args.radius, near, args.near_radius),
        lambda r: f"{r['step']}: closed {r['closed']:.2f}, closing {r['closing']:.2f}",
    )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
