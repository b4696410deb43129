"""Where a population put its env steps after a given point, and what each member returned at the end.

``python experiments/member_allocation.py RUN_DIR [RUN_DIR ...] [--after 40000] [--teacher A] [--runs-above 300]``

Per run, from its ``progress.csv`` (read by ``sb3_lemur.plot``'s reader): each member's own env steps
(``train/member_<i>/own_env_steps``) between the first evaluation at or after ``--after`` population env steps (a
feedback session falls on the first turn boundary there) and the end of the run, and its final ground-truth return for
``--teacher`` (``validation/member_<i>/gt_teacher_<name>_return``). The sequential engine gives whole turns to some
members and none to others; the batched engine spreads the same steps over all of them. With a learned reward that
becomes useful only after some feedback session, this shows how many steps each member had under it, and whether that
was enough: ``--runs-above`` counts the members whose final return is above the threshold (for MO-HalfCheetah's
teacher A, 300 is a gait that runs).
The last line is one JSON object: ``{run_dir: {"after": step, "members": [{"own_steps_after", "return"}, ...],
"members_above": n}}``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from sb3_lemur.plot import DEFAULT_X_KEY, read_progress


def allocation(progress: Path, after: int, teacher: str, threshold: float) -> dict[str, Any]:
    """Each member's own env steps since the first evaluation at or after ``after``, and its final return for ``teacher``.

    :param progress: the run's ``progress.csv``
    :param after: population env steps
    :param teacher: the teacher whose ground-truth return is reported
    :param threshold: a member counts in ``members_above`` when its final return is above this
    """
    frame = read_progress(progress)
    if frame is None:
        raise ValueError(f"{progress}: missing or empty")
    n = sum(1 for column in frame.columns if column.startswith("train/member_") and column.endswith("/own_env_steps"))
    if n == 0:
        raise ValueError(f"{progress}: no train/member_<i>/own_env_steps columns (a run from before they were logged)")
    returns = [f"validation/member_{i}/gt_teacher_{teacher}_return" for i in range(n)]
    missing = [column for column in returns if column not in frame]
    if missing:
        raise ValueError(f"{progress}: no {missing[0]} column: is the teacher's name {teacher!r}?")
    rows = frame.dropna(subset=[DEFAULT_X_KEY, returns[0]])
    later = rows[rows[DEFAULT_X_KEY] >= after]
    if later.empty:
        raise ValueError(f"{progress}: no evaluation at or after {after} env steps")
    start, end = later.iloc[0], rows.iloc[-1]
    members = []
    for i in range(n):
        own = f"train/member_{i}/own_env_steps"
        members.append({"own_steps_after": int(end[own] - start[own]), "return": float(end[returns[i]])})
    above = sum(1 for member in members if not math.isnan(member["return"]) and member["return"] > threshold)
    return {"after": int(start[DEFAULT_X_KEY]), "end": int(end[DEFAULT_X_KEY]), "members": members, "members_above": above}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--after", type=int, default=40_000, help="population env steps (e.g. a feedback session)")
    parser.add_argument("--teacher", default="A")
    parser.add_argument("--runs-above", type=float, default=300.0, help="final return that counts a member as running")
    args = parser.parse_args(argv)
    out: dict[str, Any] = {}
    for run_dir in args.run_dirs:
        entry = allocation(run_dir / "progress.csv", args.after, args.teacher, args.runs_above)
        out[str(run_dir)] = entry
        cells = "  ".join(f"{m['own_steps_after']}: {m['return']:.0f}" for m in entry["members"])
        print(f"{run_dir}: own steps after {entry['after']} and final {args.teacher} return per member: {cells}; "
              f"{entry['members_above']} above {args.runs_above:g}")  # fmt: skip
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
