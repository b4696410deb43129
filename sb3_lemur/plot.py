"""Figures from a training log tree: learning curves per teacher (mean and standard error over seeds) and Pareto fronts.

    python -m sb3_lemur.plot LOG_DIR [-o OUT_DIR] [--x population/env_steps] [--keys KEY ...]

``LOG_DIR`` is laid out as the training CLI writes it (rl-zoo style): ``LOG_DIR/<algo>/<env>_<run>/`` per run, holding
``progress.csv`` (the population logger, one row per evaluation) and ``results.json`` (the fronts of teacher-utility
returns: the policy set's and the final members'). Per env it writes ``learning_curves_<env>.png``,
``pareto_front_<env>.png`` (the final members) and ``policy_set_front_<env>.png`` (the policy set, the Pareto archive
re-played at the end of the run) into ``OUT_DIR`` (default ``LOG_DIR/plots``) and prints their paths, one per line.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from sb3_lemur.metrics.front import non_dominated_mask

DEFAULT_X_KEY = "population/env_steps"
HYPERVOLUME_KEY = "validation/hypervolume"
TEACHER_RETURN_KEY = "validation/gt_teacher_{}_return"
ALIGNMENT_PREFIX = "alignment/"
MAX_GRID_POINTS = 500
_TEACHER_RETURN_PATTERN = re.compile(r"^validation/gt_teacher_(.+)_return$")


@dataclass
class Run:
    """One training run of the log tree: ``<algo>/<run_name>/`` with what could be read from it.

    :param algo: algorithm, the name of the run's parent folder
    :param env: environment id (``results.json``'s ``env``, else ``run_name`` without its ``_<number>`` suffix)
    :param run_name: the run's folder name, ``<env>_<run>``
    :param path: the run's folder
    :param progress: ``progress.csv`` as numbers, one row per evaluation, or None when absent or unreadable
    :param results: ``results.json``, or None when absent or unreadable
    """

    algo: str
    env: str
    run_name: str
    path: Path
    progress: pd.DataFrame | None = None
    results: dict[str, Any] | None = None

    @property
    def teacher_names(self) -> list[str]:
        """Teacher names: ``results.json``'s, else those of the ``gt_teacher_<name>_return`` columns, in file order."""
        if self.results is not None and self.results.get("teacher_names"):
            return [str(name) for name in self.results["teacher_names"]]
        if self.progress is None:
            return []
        matches = (_TEACHER_RETURN_PATTERN.match(str(column)) for column in self.progress.columns)
        return [match.group(1) for match in matches if match is not None]


# ---------------------------------------------------------------------- reading the log tree
def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def read_progress(path: str | Path) -> pd.DataFrame | None:
    """Read an SB3 ``progress.csv`` whose columns may have grown while it was written.

    SB3 rewrites the header when a key first appears and pads the earlier rows; a file written otherwise (appended to
    by a resumed run, or by an older logger) may instead hold a second header line mid-file, or rows shorter than the
    header. Each row is read against the last header above it; empty cells and missing columns become NaN, and cells
    that are not numbers are kept as text only in columns where nothing parses as a number.

    :param path: the CSV file
    :return: one row per data line, or None when the file is missing, unreadable or holds no data
    """
    if not Path(path).is_file():
        return None
    try:
        with open(path, newline="", encoding="utf-8") as file:
            lines = [row for row in csv.reader(file) if any(cell.strip() for cell in row)]
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        warnings.warn(f"skipping {path}: {error}", stacklevel=2)
        return None
    if not lines:
        return None
    header, records = lines[0], []
    for row in lines[1:]:
        # A line of names (no number in it) that repeats a known column is a rewritten header, not data.
        if not any(_is_number(cell) for cell in row) and set(row) & set(header):
            header = row
            continue
        records.append({key: cell for key, cell in zip(header, row) if key and cell != ""})
    if not records:
        return None
    frame = pd.DataFrame.from_records(records)
    for column in frame.columns:
        numbers = pd.to_numeric(frame[column], errors="coerce")
        if numbers.notna().any():
            frame[column] = numbers
    return frame


def _read_results(path: Path) -> dict[str, Any] | None:
    try:
        with open(path, encoding="utf-8") as file:
            results = json.load(file)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        warnings.warn(f"skipping {path}: {error}", stacklevel=3)
        return None
    if not isinstance(results, dict):
        warnings.warn(f"skipping {path}: expected a JSON object, found {type(results).__name__}", stacklevel=3)
        return None
    return results


def _env_from_run_name(run_name: str) -> str:
    env, _, run = run_name.rpartition("_")
    return env if env and run.isdigit() else run_name


def load_runs(log_dir: str | Path) -> list[Run]:
    """Every run of a log tree ``log_dir/<algo>/<env>_<run>/`` that holds a ``progress.csv`` or a ``results.json``.

    :param log_dir: root of the log tree
    :return: the runs, sorted by algo then run folder name (empty when there are none)
    """
    root = Path(log_dir)
    runs = []
    for algo_dir in sorted(path for path in root.iterdir() if path.is_dir()) if root.is_dir() else []:
        for run_dir in sorted(path for path in algo_dir.iterdir() if path.is_dir()):
            progress_path, results_path = run_dir / "progress.csv", run_dir / "results.json"
            if not (progress_path.is_file() or results_path.is_file()):
                continue
            progress = read_progress(progress_path)
            results = _read_results(results_path) if results_path.is_file() else None
            env = str(results["env"]) if results is not None and results.get("env") else _env_from_run_name(run_dir.name)
            runs.append(Run(algo_dir.name, env, run_dir.name, run_dir, progress, results))
    return runs


# ---------------------------------------------------------------------- aggregation over seeds
def _clean_curve(x: ArrayLike, y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Finite points sorted by x; of repeated x values the last logged one is kept."""
    x_array, y_array = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    finite = np.isfinite(x_array) & np.isfinite(y_array)
    x_reversed, y_reversed = x_array[finite][::-1], y_array[finite][::-1]
    x_unique, first_in_reversed = np.unique(x_reversed, return_index=True)
    return x_unique, y_reversed[first_in_reversed]


def common_grid(curves: Sequence[tuple[ArrayLike, ArrayLike]], max_points: int = MAX_GRID_POINTS) -> np.ndarray:
    """The x values at which to compare runs: the union of the runs' x values, or a regular grid if that is too dense.

    :param curves: (x, y) per run
    :param max_points: most grid points; above, ``max_points`` evenly spaced values over the union's range
    :return: (n_grid,) increasing x values (empty when no curve has a finite point)
    """
    union = np.unique(np.concatenate([_clean_curve(x, y)[0] for x, y in curves])) if curves else np.empty(0)
    if len(union) > max_points:
        return np.linspace(union[0], union[-1], max_points)
    return union


def aggregate_curves(
    curves: Sequence[tuple[ArrayLike, ArrayLike]], grid: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and standard error over runs of curves logged at different x values.

    Each run is linearly interpolated onto the grid points within its own x range and counts nowhere else, so a run
    that stopped early does not drag the mean beyond its last evaluation.

    :param curves: (x, y) per run; non-finite points are dropped, x need not be sorted
    :param grid: (n_grid,) x values
    :return: mean (NaN where no run covers x), standard error ``std / sqrt(n)`` with the sample std (ddof=1; NaN where
        fewer than 2 runs cover x), and n, the number of runs covering each grid point
    """
    grid_array = np.asarray(grid, dtype=np.float64)
    values = np.full((len(curves), len(grid_array)), np.nan)
    for row, (x, y) in zip(values, curves):
        x_clean, y_clean = _clean_curve(x, y)
        if len(x_clean) == 0:
            continue
        inside = (grid_array >= x_clean[0]) & (grid_array <= x_clean[-1])
        row[inside] = np.interp(grid_array[inside], x_clean, y_clean)
    covered = np.isfinite(values)
    n = covered.sum(axis=0)
    mean = np.full(len(grid_array), np.nan)
    np.divide(np.where(covered, values, 0.0).sum(axis=0), n, out=mean, where=n > 0)
    squares = np.where(covered, (values - mean) ** 2, 0.0).sum(axis=0)
    sem = np.full(len(grid_array), np.nan)
    np.divide(np.sqrt(squares / np.maximum(n - 1, 1)), np.sqrt(n), out=sem, where=n > 1)
    return mean, sem, n


# ---------------------------------------------------------------------- figures
def _by_env(runs: Sequence[Run]) -> dict[str, list[Run]]:
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(run.env, []).append(run)
    return dict(sorted(groups.items()))


def _algo_colours(runs: Sequence[Run]) -> dict[str, str]:
    """One colour per algo over the whole tree, so that an algo has the same colour in every figure."""
    return {algo: f"C{i % 10}" for i, algo in enumerate(sorted({run.algo for run in runs}))}


def _file_stem(env: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", env)


def _ordered_union(lists: Sequence[Sequence[str]]) -> list[str]:
    return list(dict.fromkeys(itertools.chain.from_iterable(lists)))


def _default_keys(runs: Sequence[Run]) -> list[str]:
    """Each teacher's ground-truth return, then the hypervolume: those some run's progress holds.

    Teachers come in ``results.json``'s order, then any other teacher a progress file logged (one that left the panel
    before the end of a run is still drawn).
    """
    frames = [run.progress for run in runs if run.progress is not None]
    columns = list(dict.fromkeys(itertools.chain.from_iterable(frame.columns for frame in frames)))
    logged_keys = [column for column in columns if _TEACHER_RETURN_PATTERN.match(str(column))]
    named_keys = [TEACHER_RETURN_KEY.format(name) for name in _ordered_union([run.teacher_names for run in runs])]
    return [key for key in _ordered_union([named_keys, logged_keys, [HYPERVOLUME_KEY]]) if key in columns]


def _key_title(key: str) -> str:
    match = _TEACHER_RETURN_PATTERN.match(key)
    if match is not None:
        return f"teacher {match.group(1)}"
    if key.startswith(ALIGNMENT_PREFIX):
        return f"reward alignment: {key[len(ALIGNMENT_PREFIX) :]}"
    return "hypervolume" if key == HYPERVOLUME_KEY else key


def _key_ylabel(key: str) -> str:
    # The population logs, per teacher, the best member's return: the paper's learning-curve quantity.
    if _TEACHER_RETURN_PATTERN.match(key):
        return "ground-truth utility return (best member)"
    return "hypervolume" if key == HYPERVOLUME_KEY else key


def _subplots(n_panels: int, panel_size: tuple[float, float] = (4.5, 3.5)) -> tuple[Figure, list[Axes]]:
    """A figure (no pyplot: no display, no global state) with ``n_panels`` axes, at most 3 per row."""
    n_cols = min(n_panels, 3)
    n_rows = math.ceil(n_panels / n_cols)
    figure = Figure(figsize=(panel_size[0] * n_cols, panel_size[1] * n_rows), layout="constrained")
    axes = figure.subplots(n_rows, n_cols, squeeze=False).ravel()
    for unused in axes[n_panels:]:
        unused.set_visible(False)
    return figure, list(axes[:n_panels])


def _numbers(column: pd.Series) -> np.ndarray:
    """A progress column as floats, NaN where a cell is not a number."""
    return pd.to_numeric(column, errors="coerce").to_numpy(dtype=np.float64)


def plot_learning_curves(
    runs: Sequence[Run],
    out_dir: str | Path,
    x_key: str = DEFAULT_X_KEY,
    keys: Sequence[str] | None = None,
    stem: str = "learning_curves",
) -> list[Path]:
    """Per env, ``<stem>_<env>.png``: one panel per key, one line per algo (mean and standard error over runs).

    :param runs: runs as :func:`load_runs` returns them; those without ``x_key`` in their progress are left out
    :param out_dir: folder to write into (created if missing)
    :param x_key: progress column of the x axis
    :param keys: progress columns to draw (default: each teacher's ground-truth return, then the hypervolume); an env
        whose runs logged none of them gets no figure
    :param stem: file name before ``_<env>.png``
    :return: the files written
    """
    out_path = Path(out_dir)
    colours = _algo_colours(runs)
    written = []
    for env, env_runs in _by_env(runs).items():
        logged = [(run, run.progress) for run in env_runs if run.progress is not None and x_key in run.progress.columns]
        for run in env_runs:
            if run.progress is not None and x_key not in run.progress.columns:
                warnings.warn(f"{run.path}: progress.csv has no column {x_key!r}; leaving it out of the curves", stacklevel=2)
        columns = set(itertools.chain.from_iterable(progress.columns for _, progress in logged))
        env_keys = [key for key in keys if key in columns] if keys is not None else _default_keys([run for run, _ in logged])
        if not env_keys:
            continue
        figure, axes = _subplots(len(env_keys))
        for ax, key in zip(axes, env_keys):
            for algo in sorted({run.algo for run, _ in logged}):
                curves = [
                    (_numbers(progress[x_key]), _numbers(progress[key]))
                    for run, progress in logged
                    if run.algo == algo and key in progress.columns
                ]
                grid = common_grid(curves)
                if len(grid) == 0:
                    continue
                mean, sem, _ = aggregate_curves(curves, grid)
                colour = colours[algo]
                ax.plot(grid, mean, color=colour, label=f"{algo} ({len(curves)} runs)")
                ax.fill_between(grid, mean - sem, mean + sem, color=colour, alpha=0.2, linewidth=0)
            ax.set_title(_key_title(key))
            ax.set_xlabel(x_key)
            ax.set_ylabel(_key_ylabel(key))
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize="small")
        figure.suptitle(f"{env}: mean and standard error over runs")
        written.append(_save(figure, out_path / f"{stem}_{_file_stem(env)}.png"))
    return written


FRONT_FIGURES = ("front", "hypervolume", "hypervolume_discounted", "sparsity", "eum", "cardinality", "front_returns")
FRONT_SETS = ("final_members", "archive")
_FRONT_TITLES = {"final_members": "final members", "archive": "policy set (the Pareto archive, re-played)"}


def final_members_front(results: dict[str, Any]) -> dict[str, Any] | None:
    """The final members' front of a ``results.json``: its ``final_members``, or, in files that have none (their
    headline front is the final members'), the headline figures.

    :param results: a run's ``results.json``
    """
    final = results.get("final_members")
    if isinstance(final, dict):
        return final
    if results.get("front_set", "final_members") != "final_members":
        return None
    return {key: results.get(key) for key in FRONT_FIGURES} | {"front_returns": results.get("front_returns") or "true"}


def archive_front(results: dict[str, Any]) -> dict[str, Any] | None:
    """The policy set's front of a ``results.json``: the headline when it is the archive's, else the archive
    re-play that ``python -m sb3_lemur.evaluate RUN_DIR --archive`` wrote (merged under ``"archive"``), else None.

    :param results: a run's ``results.json``
    """
    if results.get("front_set") == "archive":
        return {key: results.get(key) for key in FRONT_FIGURES}
    archive = results.get("archive")
    return archive if isinstance(archive, dict) and archive.get("front") else None


def _front_points(run: Run, which: str = "final_members") -> np.ndarray | None:
    """One of the run's fronts (``which``: ``final_members`` or ``archive``) as an (n, m) array of finite rows, or
    None when the run has none."""
    if run.results is None:
        return None
    section = (final_members_front if which == "final_members" else archive_front)(run.results) or {}
    if not section.get("front"):
        return None
    try:
        points = np.asarray(section["front"], dtype=np.float64)
    except (TypeError, ValueError):
        warnings.warn(f"{run.path}: results.json's front is not a list of equal-length number lists", stacklevel=3)
        return None
    if points.ndim != 2 or points.shape[1] < 1:
        warnings.warn(f"{run.path}: results.json's front has shape {points.shape}, not (n_members, m)", stacklevel=3)
        return None
    points = points[np.all(np.isfinite(points), axis=1)]
    return points if len(points) else None


def plot_fronts(runs: Sequence[Run], out_dir: str | Path, which: str = "final_members") -> list[Path]:
    """Per env, every run's front in teacher returns, one colour per algo: ``pareto_front_<env>.png`` for the final
    members, ``policy_set_front_<env>.png`` for the policy set (the Pareto archive re-played at the end).

    With 2 teachers, each run's non-dominated points are drawn larger and joined in teacher-0 order. With m > 2, one
    panel per pair of teachers, where the points non-dominated in all m returns are drawn larger (a projection has
    no front of its own to join). Returns are true teacher returns, or learned ones for runs with human teachers.

    :param runs: runs as :func:`load_runs` returns them; those without that front in ``results.json`` are left out
    :param out_dir: folder to write into (created if missing)
    :param which: ``final_members`` or ``archive``
    :return: the files written
    """
    if which not in FRONT_SETS:
        raise ValueError(f"which must be one of {', '.join(FRONT_SETS)}, got {which!r}")
    out_path = Path(out_dir)
    colours = _algo_colours(runs)
    written = []
    for env, env_runs in _by_env(runs).items():
        fronts = [(run, points) for run in env_runs if (points := _front_points(run, which)) is not None]
        if not fronts:
            continue
        n_objectives = max(points.shape[1] for _, points in fronts)
        if any(points.shape[1] != n_objectives for _, points in fronts):
            warnings.warn(f"{env}: runs differ in teacher count; drawing the {n_objectives}-teacher ones", stacklevel=2)
            fronts = [(run, points) for run, points in fronts if points.shape[1] == n_objectives]
        names = _ordered_union([run.teacher_names for run, _ in fronts])
        if len(names) != n_objectives:
            names = [str(j) for j in range(n_objectives)]
        # One teacher (a single human, say): each policy's return against its index, in one panel.
        pairs = list(itertools.combinations(range(n_objectives), 2)) or [(0, 1)]
        figure, axes = _subplots(len(pairs), panel_size=(5.5, 4.5))
        labelled: set[str] = set()
        for run, points in fronts:
            colour = colours[run.algo]
            label = None if run.algo in labelled else run.algo
            labelled.add(run.algo)
            if n_objectives == 1:
                points = np.column_stack([np.arange(len(points), dtype=np.float64), points[:, 0]])
            front = points if n_objectives == 1 else points[non_dominated_mask(points)]
            for ax, (i, j) in zip(axes, pairs):
                ax.scatter(points[:, i], points[:, j], s=12, color=colour, alpha=0.35, linewidths=0)
                if n_objectives == 2:
                    front = front[np.argsort(front[:, i])]
                    ax.plot(front[:, i], front[:, j], color=colour, alpha=0.7, linewidth=1)
                ax.scatter(front[:, i], front[:, j], s=30, color=colour, edgecolors="black", linewidths=0.5, label=label)
        for ax, (i, j) in zip(axes, pairs):
            ax.set_xlabel("policy" if n_objectives == 1 else f"teacher {names[i]} return")
            ax.set_ylabel(f"teacher {names[min(j, n_objectives - 1)]} return")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize="small")
        note = "outlined and joined: each run's non-dominated points"
        if n_objectives > 2:
            note = f"outlined: each run's points non-dominated in all {n_objectives} returns"
        figure.suptitle(f"{env}\n{_FRONT_TITLES[which]}: teacher-utility returns\n{note}", fontsize="medium")
        stem = "pareto_front" if which == "final_members" else "policy_set_front"
        written.append(_save(figure, out_path / f"{stem}_{_file_stem(env)}.png"))
    return written


def plot_both_fronts(runs: Sequence[Run], out_dir: str | Path) -> list[Path]:
    """:func:`plot_fronts` of the final members, then of the policy set (where runs have one).

    :param runs: runs as :func:`load_runs` returns them
    :param out_dir: folder to write into
    """
    return [path for which in FRONT_SETS for path in plot_fronts(runs, out_dir, which)]


def _save(figure: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    return path


# ---------------------------------------------------------------------- command line
def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(description="sb3-lemur figures: learning curves and Pareto fronts of a log tree")
    parser.add_argument("log_dir", type=Path, help="root of the log tree, LOG_DIR/<algo>/<env>_<run>/")
    parser.add_argument("-o", "--out-dir", type=Path, default=None, help="where to write the PNGs (default LOG_DIR/plots)")
    parser.add_argument("--x", dest="x_key", default=DEFAULT_X_KEY, help="progress.csv column of the x axis")
    parser.add_argument(
        "--keys", nargs="+", default=None, help="progress.csv columns to draw (default: teachers' returns, hypervolume)"
    )
    args = parser.parse_args(argv)

    if not args.log_dir.is_dir():
        raise SystemExit(f"error: log directory {args.log_dir} does not exist")
    runs = load_runs(args.log_dir)
    if not runs:
        raise SystemExit(
            f"error: no runs under {args.log_dir}: expected {args.log_dir}/<algo>/<env>_<run>/ folders "
            "holding progress.csv or results.json"
        )
    out_dir = args.out_dir if args.out_dir is not None else args.log_dir / "plots"
    written = plot_learning_curves(runs, out_dir, x_key=args.x_key, keys=args.keys) + plot_both_fronts(runs, out_dir)
    if not written:
        raise SystemExit(
            f"error: nothing to plot in the {len(runs)} runs under {args.log_dir}: no progress.csv with column "
            f"{args.x_key!r} and the keys to draw, and no results.json with a front or a learned front"
        )
    for path in written:
        print(path)
    return written


if __name__ == "__main__":
    main()
