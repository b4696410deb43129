"""Markdown tables and comparison figures over every finished run of a log tree: ``python -m sb3_lemur.report LOG_DIR``.

    python -m sb3_lemur.report LOG_DIR [-o OUT.md] [--no-plots]

Collects every ``results.json`` under ``LOG_DIR`` (at any depth: a train log tree ``LOG_DIR/<algo>/<env>_<n>/`` or
an experiment tree ``LOG_DIR/<name>/seed_<s>/<algo>/<env>_1/``, see :mod:`sb3_lemur.experiment`), groups the runs by
env and method, and writes tables, each cell the mean ± sample standard deviation (ddof=1) over the group's runs
(``n`` of them, one per seed):

- front quality: hypervolume, sparsity and expected utility (EUM) of the final members' front, and the hypervolume as
  a fraction of the Oracle's on the same env (the ratio of the group means); then the same for the policy set (the
  Pareto archive re-played at the end of the run: MORL/D's output set, what morl-baselines reports and
  ``results.json``'s headline front), where runs have one (older runs: after ``python -m sb3_lemur.evaluate RUN_DIR
  --archive``);
- discounted returns: the same two hypervolumes over the teachers' discounted returns (the members' gamma: what they
  optimise, and what morl-baselines' MORL/D scores its fronts on), and their fractions of the Oracle's;
- native objectives and success, where runs have them: the native returns' hypervolume at ``native_ref_point`` and
  the success (landing) rates;
- reward models: the learned rewards' alignment with the teachers' true utilities (spearman, pearson, voc_traj,
  kendall_tau, tac); ``-`` where a method learns none (the Oracle);
- fairness (FPbRL's own criterion, for every method): the Generalized Gini welfare (weights proportional to 1/2^i on the
  sorted teacher returns), coefficient of variation and minimum teacher return of each run's fairest final member
  (the one of highest welfare; FPbRL has one policy);
- budget: MORL-stage env steps, preference queries per teacher and wall time.

A method is the experiment entry's name in an experiment tree (with its algo in brackets where they differ), else the
algo. A cell whose metric is null in some runs averages the others and says over how many, ``(n=k)``. Per env, the
learning curves (one panel per teacher's ground-truth return and the hypervolume) and the final fronts of all methods
are drawn side by side with :mod:`sb3_lemur.plot` into ``plots/`` beside ``OUT.md`` and linked from it, with the
learned rewards' alignment (Spearman, TAC) over training where runs logged it. The Markdown
goes to stdout and to ``OUT.md`` (default ``LOG_DIR/report.md``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_lemur import plot
from sb3_lemur.metrics.fairness import fairness_metrics, ggf, ggf_weights

RESULTS_FILE = "results.json"
EVALUATION_FILE = "evaluation.json"  # python -m sb3_lemur.evaluate RUN_DIR --archive
ALIGNMENT_KEYS = ("spearman", "pearson", "voc_traj", "kendall_tau", "tac")
_SEED_FOLDER = re.compile(r"^seed_\d+$")
_SEED_SUFFIX = re.compile(r"^(?P<name>.+)_s\d+$")  # the evidence layout: <method>_s<seed>/results.json


# ---------------------------------------------------------------------- collecting the runs
def _method(run: plot.Run) -> str:
    """The experiment entry's name for ``<name>/seed_<s>/<algo>/<env>_<n>``, the method's for ``<method>_s<seed>``,
    else the algo."""
    tree = run.path.parent.parent
    algo = str((run.results or {}).get("algo") or run.algo)
    if _SEED_FOLDER.match(tree.name):
        name = tree.parent.name
    elif match := _SEED_SUFFIX.match(run.path.name):
        name = match["name"]
    else:
        return algo
    return name if name == algo else f"{name} ({algo})"


def find_runs(log_dir: str | Path) -> list[plot.Run]:
    """Every run under ``log_dir`` with a readable ``results.json``, its ``algo`` set to its method (see the module doc).

    :param log_dir: any folder above the runs
    :return: the runs, sorted by env, method and path
    """
    root = Path(log_dir)
    run_dirs = {path.parent.resolve() for path in root.rglob(RESULTS_FILE) if path.is_file()}
    runs = []
    # plot.load_runs reads a tree <tree>/<algo>/<run>/: call it on each tree that holds a result, keep those runs only.
    for tree in sorted({run_dir.parent.parent for run_dir in run_dirs}):
        for run in plot.load_runs(tree):
            if run.path.resolve() in run_dirs and run.results is not None:
                runs.append(dataclasses.replace(run, algo=_method(run), results=_with_fronts(_with_archive(run))))
    return sorted(runs, key=lambda run: (run.env, run.algo, str(run.path)))


def _with_archive(run: plot.Run) -> dict[str, Any] | None:
    """``results.json``, plus under ``"archive"`` the archive evaluation that ``python -m sb3_lemur.evaluate RUN_DIR
    --archive`` wrote to ``evaluation.json`` (when there is one)."""
    path = run.path / EVALUATION_FILE
    if run.results is None or not path.is_file():
        return run.results
    try:
        archive = json.loads(path.read_text()).get("archive")
    except (OSError, ValueError, AttributeError):
        warnings.warn(f"{path}: unreadable, leaving its archive evaluation out", stacklevel=3)
        return run.results
    return {**run.results, "archive": archive} if isinstance(archive, dict) and archive else run.results


def _with_fronts(results: dict[str, Any] | None) -> dict[str, Any] | None:
    """``results.json`` with both fronts where the tables read them: ``final_members`` (in files without that key,
    the headline front, which was the final members') and ``policy_set`` (the archive's, or None)."""
    if results is None:
        return None
    return {**results, "final_members": plot.final_members_front(results), "policy_set": plot.archive_front(results)}


def group_runs(runs: Sequence[plot.Run]) -> dict[tuple[str, str], list[plot.Run]]:
    """Runs keyed by (env, method), in sorted key order."""
    groups: dict[tuple[str, str], list[plot.Run]] = {}
    for run in runs:
        groups.setdefault((run.env, run.algo), []).append(run)
    return dict(sorted(groups.items()))


# ---------------------------------------------------------------------- numbers
def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _decimals(value: float) -> int:
    """Decimals that show about 4 significant digits, none for numbers of 1000 and above (3 for zero)."""
    if value == 0:
        return 3
    return 0 if abs(value) >= 1000 else min(6, 3 - math.floor(math.log10(abs(value))))


def format_number(value: float, decimals: int | None = None) -> str:
    """``value`` with ~4 significant digits; scientific notation outside [1e-4, 1e9)."""
    if value != 0 and not 1e-4 <= abs(value) < 1e9:
        return f"{value:.3e}"
    return f"{value:.{_decimals(value) if decimals is None else decimals}f}"


def mean_std(values: Sequence[Any], n: int | None = None) -> str:
    """``mean ± std`` (sample std, ddof=1) of the numbers among ``values``; ``-`` if none.

    :param values: one per run; None and non-numbers are left out
    :param n: the group's run count: where fewer values are numbers, ``(n=k)`` says over how many
    :return: the cell text; a single number shows without ``± std``
    """
    numbers = [number for value in values if (number := _number(value)) is not None]
    if not numbers:
        return "-"
    mean = float(np.mean(numbers))
    std = float(np.std(numbers, ddof=1)) if len(numbers) > 1 else None
    decimals = _decimals(mean) if mean == 0 or 1e-4 <= abs(mean) < 1e9 else None
    if all(isinstance(value, int) for value in values if _number(value) is not None) and mean.is_integer():
        decimals = 0 if std is None or std.is_integer() else 1  # counts (steps, labels): 200, not 200.0 ± 0.0
    text = format_number(mean, decimals)
    if std is not None:
        text += f" ± {format_number(std, decimals)}"
    if n is not None and len(numbers) < n:
        text += f" (n={len(numbers)})"
    return text


def _queries(runs: Sequence[plot.Run]) -> str:
    """Labels per teacher, ``A: 20 ± 0, B: ...``; ``-`` where no run asked any teacher (the Oracle)."""
    per_run = [(run.results or {}).get("queries_per_teacher") or {} for run in runs]
    teachers = list(dict.fromkeys(name for queries in per_run if isinstance(queries, dict) for name in queries))
    if not teachers:
        return "-"
    return ", ".join(f"{name}: {mean_std([queries.get(name) for queries in per_run], len(runs))}" for name in teachers)


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(cell).replace("|", "\\|") for cell in row) + " |" for row in rows]
    return "\n".join(lines)


Column = tuple[str, Callable[[list[plot.Run]], str]]


def _metric(key: str, section: str | None = None) -> Callable[[list[plot.Run]], str]:
    def cell(runs: list[plot.Run]) -> str:
        if section is None:
            values = [(run.results or {}).get(key) for run in runs]
        else:
            values = [((run.results or {}).get(section) or {}).get(key) for run in runs]
        return mean_std(values, len(runs))

    return cell


def fairest_member(results: dict[str, Any]) -> dict[str, float] | None:
    """Fairness figures of the front's member of highest GGF welfare (None without a front).

    :param results: a run's ``results.json``
    """
    front = (plot.final_members_front(results) or {}).get("front")
    if not front:
        return None
    points = np.asarray(front, dtype=np.float64)
    omega = ggf_weights(points.shape[1])
    return fairness_metrics(points[int(np.argmax([ggf(p, omega) for p in points]))], omega)


def _fairness(key: str) -> Callable[[list[plot.Run]], str]:
    def cell(runs: list[plot.Run]) -> str:
        values = [(fairest_member(run.results or {}) or {}).get(key) for run in runs]
        return mean_std([v if v is None or math.isfinite(v) else None for v in values], len(runs))

    return cell


FRONT_COLUMNS: list[Column] = [
    ("final members HV", _metric("hypervolume", "final_members")),
    ("sparsity", _metric("sparsity", "final_members")),
    ("EUM", _metric("eum", "final_members")),
]


def _is_oracle(runs: Sequence[plot.Run]) -> bool:
    return all(str((run.results or {}).get("algo")) == "oracle" for run in runs)


def _mean_hypervolume(runs: Sequence[plot.Run], section: str | None = None) -> float | None:
    sections = [(run.results or {}) if section is None else ((run.results or {}).get(section) or {}) for run in runs]
    values = [v for v in (_number(values.get("hypervolume")) for values in sections) if v is not None]
    return float(np.mean(values)) if values else None


def oracle_ratio_column(groups: dict[tuple[str, str], list[plot.Run]], section: str | None = None) -> Column:
    """``HV / Oracle``: a group's mean hypervolume over the mean of the Oracle's runs on the same env (``-`` without
    an Oracle group on that env, or for the Oracle itself).

    :param groups: as :func:`group_runs` returns them
    :param section: where the hypervolume is: ``"final_members"``, ``"policy_set"``, or None (the headline)
    """
    oracle = {env: _mean_hypervolume(runs, section) for (env, _), runs in groups.items() if _is_oracle(runs)}

    def cell(runs: list[plot.Run]) -> str:
        reference = oracle.get(runs[0].env)
        mean = _mean_hypervolume(runs, section)
        if _is_oracle(runs) or reference is None or mean is None or reference <= 0:
            return "-"
        return f"{mean / reference:.2f}"

    return ("HV / Oracle" if section in (None, "final_members") else f"{section.replace('_', ' ')} HV / Oracle", cell)


def archive_columns(groups: dict[tuple[str, str], list[plot.Run]]) -> list[Column]:
    """The policy set's (the Pareto archive re-played) hypervolume, EUM and HV / Oracle, where some run has one: every
    run that writes both fronts, and older runs re-evaluated with ``python -m sb3_lemur.evaluate RUN_DIR --archive``.

    :param groups: as :func:`group_runs` returns them
    """
    if not any((run.results or {}).get("policy_set") for runs in groups.values() for run in runs):
        return []
    return [
        ("policy set HV", _metric("hypervolume", "policy_set")),
        ("policy set EUM", _metric("eum", "policy_set")),
        oracle_ratio_column(groups, "policy_set"),
    ]


def _policy_set_native_hypervolume(results: dict[str, Any], key: str = "native_hypervolume") -> Any:
    return results.get(key) if results.get("front_set") == "archive" else None


# (header, the figure in a run's results.json): shown where some run has the figure
OPTIONAL_FIGURES: list[tuple[str, Callable[[dict[str, Any]], Any]]] = [
    ("final members native HV", lambda results: (results.get("final_members") or {}).get("native_hypervolume")),
    ("policy set native HV", _policy_set_native_hypervolume),
    (
        "final members native HV, discounted",
        lambda results: (results.get("final_members") or {}).get("native_hypervolume_discounted"),
    ),
    (
        "policy set native HV, discounted",
        lambda results: _policy_set_native_hypervolume(results, "native_hypervolume_discounted"),
    ),
    ("success rate", lambda results: results.get("success_rate")),
    ("policy set success rate", lambda results: results.get("policy_set_success_rate")),
]


# (header, the figure): the hypervolume of the teachers' discounted returns (gamma of the members), at ``ref_point``
DISCOUNTED_FIGURES: list[tuple[str, Callable[[dict[str, Any]], Any]]] = [
    ("final members HV", lambda results: (plot.final_members_front(results) or {}).get("hypervolume_discounted")),
    ("policy set HV", lambda results: (plot.archive_front(results) or {}).get("hypervolume_discounted")),
]


def _figure_cell(figure: Callable[[dict[str, Any]], Any]) -> Callable[[list[plot.Run]], str]:
    def cell(runs: list[plot.Run]) -> str:
        return mean_std([figure(run.results or {}) for run in runs], len(runs))

    return cell


def optional_columns(groups: dict[tuple[str, str], list[plot.Run]]) -> list[Column]:
    """The hypervolume of the native returns at the config's ``native_ref_point`` (the final members', the policy
    set's) and the success rates (the env's ``info["success"]``: Meta-World's task success, MO-LunarLander's landing),
    each where some run has it.

    :param groups: as :func:`group_runs` returns them
    """
    runs = [run for group in groups.values() for run in group]
    columns: list[Column] = []
    for header, figure in OPTIONAL_FIGURES:
        if any(_number(figure(run.results or {})) is not None for run in runs):
            columns.append((header, _figure_cell(figure)))
            if "native HV" in header:
                columns.append((f"{header} / Oracle", _figure_ratio_cell(groups, figure)))
    return columns


def _mean_figure(runs: Sequence[plot.Run], figure: Callable[[dict[str, Any]], Any]) -> float | None:
    values = [v for v in (_number(figure(run.results or {})) for run in runs) if v is not None]
    return float(np.mean(values)) if values else None


def _figure_ratio_cell(
    groups: dict[tuple[str, str], list[plot.Run]], figure: Callable[[dict[str, Any]], Any]
) -> Callable[[list[plot.Run]], str]:
    """A group's mean of ``figure`` over the mean of the Oracle's runs on the same env (``-`` as in HV / Oracle)."""
    oracle = {env: _mean_figure(runs, figure) for (env, _), runs in groups.items() if _is_oracle(runs)}

    def cell(runs: list[plot.Run]) -> str:
        reference, mean = oracle.get(runs[0].env), _mean_figure(runs, figure)
        if _is_oracle(runs) or reference is None or mean is None or reference <= 0:
            return "-"
        return f"{mean / reference:.2f}"

    return cell


def native_ref_points(runs: Sequence[plot.Run]) -> dict[str, list[float]]:
    """Each env's ``native_ref_point`` (the first run's that has one), for the report's text."""
    points: dict[str, list[float]] = {}
    for run in runs:
        point = (run.results or {}).get("native_ref_point")
        if point and run.env not in points:
            points[run.env] = point
    return points


REWARD_COLUMNS: list[Column] = [(key, _metric(key, "reward_alignment")) for key in ALIGNMENT_KEYS]
FAIRNESS_COLUMNS: list[Column] = [
    ("welfare (GGF)", _fairness("welfare")),
    ("coefficient of variation", _fairness("coefficient_of_variation")),
    ("min teacher return", _fairness("min_objective")),
]
BUDGET_COLUMNS: list[Column] = [
    ("env steps", _metric("env_steps")),
    ("queries per teacher", _queries),
    ("wall time (s)", _metric("wall_time_s")),
]


def table(groups: dict[tuple[str, str], list[plot.Run]], columns: Sequence[Column]) -> str:
    """A Markdown table: one row per (env, method), ``n`` runs, then one cell per column.

    :param groups: as :func:`group_runs` returns them
    :param columns: (header, cell function of the group's runs)
    """
    rows = [[env, method, str(len(runs)), *(cell(runs) for _, cell in columns)] for (env, method), runs in groups.items()]
    return _markdown_table(["env", "method", "n", *(header for header, _ in columns)], rows)


# ---------------------------------------------------------------------- the report
ALIGNMENT_CURVE_KEYS = ("alignment/spearman", "alignment/tac")


def draw_plots(runs: Sequence[plot.Run], out_dir: Path) -> list[Path]:
    """Per env, learning curves, final fronts and, where runs learned rewards, their alignment over training, one
    colour per method (:mod:`sb3_lemur.plot`'s figures)."""
    with warnings.catch_warnings():
        # A run without progress (e.g. cut short before its first evaluation) is simply not drawn.
        warnings.simplefilter("ignore", UserWarning)
        return (
            plot.plot_learning_curves(runs, out_dir)
            + plot.plot_both_fronts(runs, out_dir)
            + plot.plot_learning_curves(runs, out_dir, keys=ALIGNMENT_CURVE_KEYS, stem="reward_alignment")
        )


def native_and_success(groups: dict[tuple[str, str], list[plot.Run]], runs: Sequence[plot.Run]) -> list[str]:
    """The report's section of native-objective hypervolumes and success rates, where some run has one (else none).

    :param groups: as :func:`group_runs` returns them
    :param runs: the runs
    """
    columns = optional_columns(groups)
    if not columns:
        return []
    points = native_ref_points(runs)
    where = "; ".join(f"{env}: {point}" for env, point in points.items()) or "none"
    return [
        "## Native objectives and success (hypervolume of the native vector returns at the config's "
        f"`native_ref_point`, {where}, undiscounted and, in the columns that say so, discounted with the members' "
        'gamma; success: the share of evaluation episodes with `info["success"]`)',
        table(groups, columns),
    ]


def discounted_fronts(groups: dict[tuple[str, str], list[plot.Run]], runs: Sequence[plot.Run]) -> list[str]:
    """The report's section of hypervolumes over the teachers' discounted returns, the objective the members optimise
    (where some run has one, else none).

    :param groups: as :func:`group_runs` returns them
    :param runs: the runs
    """
    columns: list[Column] = []
    for header, figure in DISCOUNTED_FIGURES:
        if any(_number(figure(run.results or {})) is not None for run in runs):
            columns += [(header, _figure_cell(figure)), (f"{header} / Oracle", _figure_ratio_cell(groups, figure))]
    if not columns:
        return []
    return [
        "## Discounted returns (hypervolume of the teachers' discounted returns, with the members' gamma: the "
        "objective they optimise; at the same `ref_point`)",
        table(groups, columns),
    ]


def render(runs: Sequence[plot.Run], log_dir: str | Path, figures: Sequence[Path] = (), base: Path | None = None) -> str:
    """The report as Markdown.

    :param runs: as :func:`find_runs` returns them
    :param log_dir: shown in the title
    :param figures: PNG files to link
    :param base: folder the links are relative to (that of the Markdown file)
    """
    groups = group_runs(runs)
    parts = [
        f"# Report: {log_dir}",
        f"{len(runs)} runs (`results.json`) in {len(groups)} groups. Cells: mean ± sample std (ddof=1) over the "
        "group's n runs; `-`: no value (e.g. the Oracle learns no reward model); `(n=k)`: only k runs have a value.",
        "## Front quality (teacher returns of the final members, then of the policy set: the Pareto archive re-played "
        "at the end of the run, where runs have one; learned returns, and no hypervolume, for human teachers)",
        table(groups, [*FRONT_COLUMNS, oracle_ratio_column(groups, "final_members"), *archive_columns(groups)]),
        *discounted_fronts(groups, runs),
        *native_and_success(groups, runs),
        "## Reward models (alignment of the learned rewards with the teachers' true utilities)",
        table(groups, REWARD_COLUMNS),
        "## Fairness (the fairest final member: highest Generalized Gini welfare of its teacher returns)",
        table(groups, FAIRNESS_COLUMNS),
        "## Budget",
        table(groups, BUDGET_COLUMNS),
    ]
    if figures:
        parts.append("## Figures")
        for figure in figures:
            link = Path(os.path.relpath(figure, base)) if base is not None else figure
            parts.append(f"![{figure.stem}]({link.as_posix()})")
    return "\n\n".join(parts) + "\n"


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(prog="python -m sb3_lemur.report", description=__doc__.split("\n")[0])
    parser.add_argument("log_dir", type=Path, help="folder above the runs")
    parser.add_argument("-o", "--out", type=Path, default=None, help="Markdown file to write (default LOG_DIR/report.md)")
    parser.add_argument("--no-plots", action="store_true", help="skip the learning-curve and front figures")
    args = parser.parse_args(argv)
    if not args.log_dir.is_dir():
        print(f"error: log directory {args.log_dir} does not exist", file=sys.stderr)
        raise SystemExit(2)
    runs = find_runs(args.log_dir)
    if not runs:
        print(f"error: no readable {RESULTS_FILE} under {args.log_dir}: are the runs finished?", file=sys.stderr)
        raise SystemExit(2)
    out = args.out if args.out is not None else args.log_dir / "report.md"
    figures = [] if args.no_plots else draw_plots(runs, out.parent / "plots")
    markdown = render(runs, args.log_dir, figures, out.parent)
    print(markdown, end="")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown)
    print(f"report: {out}", file=sys.stderr)
    return markdown


if __name__ == "__main__":
    main()
