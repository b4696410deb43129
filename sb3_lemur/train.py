"""Train from a zoo config: ``python -m sb3_lemur.train --algo lemur --env ENV [-f LOG_DIR] [-params key:value ...]``.

Flags follow rl-zoo3 where they exist. A run writes ``LOG_DIR/<algo>/<env>_<run>/`` with the resolved ``config.yml``,
``args.yml``, SB3 logs (``progress.csv``, TensorBoard events, ``member_<i>/``), ``preferences/`` (the labels),
``checkpoint/`` (reward models, members as SB3 zips, the buffer, counters, RNG states), ``results.json`` and
``plots/``. ``--resume RUN_DIR`` continues a killed run from its last intact checkpoint (or restarts it from the
beginning, keeping its labels, when it was killed before the first one); the user guide's "Runs, logs, results,
resume" says what it keeps.

SIGINT (Ctrl-C) or SIGTERM stops a run at the next safe point with a checkpoint and one line giving the ``--resume``
command, exit status 75; a second signal exits at once (128 + the signal). A write the filesystem refuses (full,
quota, read-only, permission) ends with one line naming the folder and the bytes needed, exit status 74, the previous
checkpoint and the labels intact. See ``docs/runs-and-resume.md``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import torch as th
import yaml

from sb3_lemur.algorithms import ALGOS, algorithm_class, load_run
from sb3_lemur.atomic_io import write_atomically
from sb3_lemur.config import ConfigError, available_algos, load_zoo_config, parse_config, saved_run_config
from sb3_lemur.run_store import ARGS_FILE, CHECKPOINT, CONFIG_FILE, RESULTS_FILE, drop_lost_progress, next_run_dir
from sb3_lemur.runner import Runner
from sb3_lemur.safe_paths import path_under
from sb3_lemur.stopping import STOPPED_EXIT, WRITE_ERROR_EXIT, RunStopped, stop_on_signals
from sb3_lemur.write_errors import is_write_error, write_error_line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_lemur.train", description=__doc__.split("\n")[0])
    parser.add_argument("--algo", help=f"algorithm: {', '.join(ALGOS)} (default lemur)")
    parser.add_argument("--env", help="env id (a block of the zoo config)")
    parser.add_argument("-conf", "--conf-file", dest="conf_file", help="config file (default zoo_configs/<algo>.yml)")
    parser.add_argument(
        "-n", "--n-timesteps", dest="n_timesteps", type=int, help="MORL-stage env steps (overrides the config)"
    )
    parser.add_argument("--seed", type=int, help="run seed (default 0)")
    parser.add_argument("-f", "--log-folder", dest="log_folder", default="logs")
    parser.add_argument(
        "-params",
        "--hyperparams",
        dest="hyperparams",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="config overrides, dotted keys for sections: population.pop_size:4 reward_model.kind:ensemble",
    )
    parser.add_argument("-P", "--progress", action="store_true", help="show progress bars")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (default 1: small SB3 networks run fastest on one thread)"
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots at the end")
    parser.add_argument("--verbose", type=int, default=1)
    parser.add_argument(
        "--host", help="interface the labelling page of human teachers binds to (default 127.0.0.1: this machine only)"
    )
    parser.add_argument("--port", type=int, help="TCP port of the labelling page (default: a free one)")
    return parser


def write_yaml(path: Path, data: dict[str, Any]) -> None:
    write_atomically(path, yaml.safe_dump(data, sort_keys=False))


def write_results(run_dir: Path, results: dict[str, Any]) -> Path:
    path = run_dir / RESULTS_FILE
    write_atomically(path, json.dumps(results, indent=2, allow_nan=False))
    return path


def check_args(args: argparse.Namespace) -> None:
    """The CLI arguments that need no config: one-line ConfigErrors naming the flag and the fix."""
    if args.threads < 1:
        raise ConfigError(f"--threads must be a positive number of torch threads, got {args.threads}")
    if args.n_timesteps is not None and args.n_timesteps < 1:
        raise ConfigError(f"-n/--n-timesteps must be a positive number of MORL-stage env steps, got {args.n_timesteps}")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.verbose not in (0, 1, 2):
        raise ConfigError(f"--verbose must be 0, 1 or 2, got {args.verbose}")
    log_folder = Path(args.log_folder)
    if log_folder.exists() and not log_folder.is_dir():
        raise ConfigError(f"-f/--log-folder {log_folder} is a file: give a folder (created if missing)")


def _resume(args: argparse.Namespace) -> tuple[Runner, Path, int | None]:
    """``--resume RUN_DIR``: the run as it was started; flags that would change it are refused, ``-n`` is honoured."""
    run_dir = Path(args.resume)
    if not (run_dir / ARGS_FILE).is_file():
        raise ConfigError(f"--resume {run_dir}: not a run directory (no {ARGS_FILE}); give LOG_DIR/<algo>/<env>_<n>")
    try:
        saved = yaml.safe_load((run_dir / ARGS_FILE).read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"--resume {run_dir}: {ARGS_FILE} is not valid YAML ({error})") from None
    if not isinstance(saved, dict):
        raise ConfigError(f"--resume {run_dir}: {ARGS_FILE} is not a mapping of the run's arguments")
    for flag, key in (("--algo", "algo"), ("--env", "env"), ("-conf", "conf_file"), ("-params", "hyperparams"),
                      ("--seed", "seed")):  # fmt: skip
        given = getattr(args, key)
        if given not in (None, []) and given != saved.get(key):
            raise ConfigError(
                f"--resume continues {run_dir} as it was started ({flag} {saved.get(key)!r}): drop {flag} {given!r}, "
                "or start a new run without --resume"
            )
    if Runner.checkpoint_dirs(run_dir):
        lemur = load_run(run_dir, verbose=args.verbose)
    else:
        # Killed before its first checkpoint: start again from step 0 in the same folder, keeping the labels on disk.
        try:
            saved_config = yaml.safe_load((run_dir / CONFIG_FILE).read_text())
        except (OSError, yaml.YAMLError) as error:
            raise ConfigError(
                f"--resume {run_dir}: it has no checkpoint and its {CONFIG_FILE} is unreadable ({error})"
            ) from None
        config = parse_config(saved_run_config(saved_config), where=f"{run_dir / CONFIG_FILE}")
        drop_lost_progress(run_dir, run_dir / CHECKPOINT, {"num_timesteps": 0, "has_population": False})
        lemur = algorithm_class(saved["algo"])(
            saved["env"], config, run_dir, seed=saved["seed"], algo=saved["algo"], verbose=args.verbose
        )
        labels = sum(lemur.queries_used().values())
        print(f"{run_dir} has no checkpoint yet: restarting it from the beginning, reusing its {labels} labels on disk")
    target = saved.get("n_timesteps")
    if args.n_timesteps is not None and args.n_timesteps != target:
        if args.n_timesteps < lemur.num_timesteps:
            raise ConfigError(
                f"-n {args.n_timesteps} is below the {lemur.num_timesteps} MORL steps {run_dir} has done: "
                "give a larger -n, or drop -n to finish the run's own budget"
            )
        print(f"-n {args.n_timesteps} with --resume: {run_dir} continues to {args.n_timesteps} MORL steps (was {target})")
        target = args.n_timesteps
        write_yaml(run_dir / ARGS_FILE, {**saved, "n_timesteps": target})
    elif (run_dir / RESULTS_FILE).exists() and lemur.num_timesteps >= (target or 0):
        print(f"{run_dir} already finished its {target} MORL steps: re-evaluating it (give -n N to train it further)")
    return lemur, run_dir, target


def setup(args: argparse.Namespace) -> tuple[Runner, Path, int | None]:
    """Everything that can fail on user input, turned into one-line ConfigErrors, before any env step.

    A new run's folder exists only once its config is valid and its algorithm is built (a failure removes it), so a
    failed start leaves nothing that ``--resume`` or the run numbering would trip over.
    """
    check_args(args)
    if args.resume:
        return _resume(args)
    args.algo = args.algo or "lemur"
    args.seed = 0 if args.seed is None else args.seed
    if args.algo not in ALGOS:
        raise ConfigError(
            f"unknown --algo {args.algo!r}: use one of {', '.join(ALGOS)} (configs: {', '.join(available_algos())})"
        )
    if not args.env:
        raise ConfigError("--env is required (e.g. --env mo-two-goal-point-v0)")
    config = load_zoo_config(args.algo, args.env, args.conf_file, args.hyperparams)
    if args.n_timesteps is not None:
        config.n_timesteps = args.n_timesteps
    log_folder = Path(args.log_folder)
    run_dir = path_under(log_folder, *next_run_dir(log_folder, args.algo, args.env).relative_to(log_folder).parts)
    created = not run_dir.exists()
    try:
        lemur = algorithm_class(args.algo)(args.env, config, run_dir, seed=args.seed, algo=args.algo, verbose=args.verbose)
        write_yaml(run_dir / CONFIG_FILE, config.to_dict())
        write_yaml(run_dir / ARGS_FILE, {**vars(args), "run_dir": str(run_dir), "n_timesteps": config.n_timesteps})
    except BaseException:
        if created:
            shutil.rmtree(run_dir, ignore_errors=True)
        raise
    return lemur, run_dir, config.n_timesteps


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    with stop_on_signals():  # from the start: a signal during setup stops the run at its first safe point
        return run(args)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Set up, train, write ``results.json`` and the plots; the exit statuses of ``docs/runs-and-resume.md``."""
    try:
        lemur, run_dir, n_timesteps = setup(args)
    except (ConfigError, ValueError, FileNotFoundError) as error:
        print(f"error: {' '.join(str(error).split())}", file=sys.stderr)
        raise SystemExit(2) from None
    th.set_num_threads(args.threads)
    print(f"run directory: {run_dir}")
    try:
        lemur.start_labelling(args.host, args.port)
    except OSError as error:
        print(f"error: the labelling page cannot listen on {args.host}:{args.port}: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    try:
        try:
            lemur.learn(n_timesteps, progress_bar=args.progress)
        finally:
            lemur.close()
        results = lemur.results()
        path = write_results(run_dir, results)
    except RunStopped as stopped:
        print(stopped.line(), file=sys.stderr, flush=True)
        raise SystemExit(STOPPED_EXIT) from None
    except (OSError, RuntimeError) as error:
        if not is_write_error(error):
            raise
        print(f"error: {write_error_line(error, run_dir)}", file=sys.stderr, flush=True)
        raise SystemExit(WRITE_ERROR_EXIT) from None
    print(f"results: {path}")
    print(f"hypervolume {results['hypervolume']}, queries per teacher {results['queries_per_teacher']}")
    if not args.no_plots:
        from sb3_lemur.plot import main as plot_main

        # Every run of this log folder, side by side, so LEMUR and Oracle runs compare at a glance.
        plot_main([str(run_dir.parent.parent), "-o", str(run_dir / "plots")])
        print(f"plots: {run_dir / 'plots'}")
    return results


if __name__ == "__main__":
    main()
