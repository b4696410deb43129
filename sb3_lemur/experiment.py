"""Run a grid of training runs from a YAML experiment file, resumably: one ``sb3_lemur.train`` process per run and seed.

    python -m sb3_lemur.experiment FILE.yml [-f LOG_DIR] [--max-procs N] [--threads-per-run T] [--dry-run]
                                   [--backend {local,ray}] [--ray-address ADDRESS]

The file lists the runs; every (run entry, seed) pair is one ``python -m sb3_lemur.train`` subprocess::

    log_dir: logs/exp_small          # optional: default for -f (default logs/<file stem>); relative to the cwd
    seeds: [0, 1]                    # optional: default [0]
    threads_per_run: 1               # optional: torch / OpenMP threads per run (default 1); --threads-per-run wins
    max_procs: 2                     # optional: runs at a time (default 1); --max-procs wins
    backend: local                   # optional: local (default) or ray; --backend wins
    ray_address: auto                # optional: ray.init's address with backend ray; --ray-address wins
    runs:
      - {algo: lemur, env: mo-two-goal-point-v0, params: ["n_timesteps:2000"], name: lemur_small}
      - {algo: oracle, env: mo-two-goal-point-v0, params: {n_timesteps: 2000}, seeds: [0, 1, 2]}

A run entry takes ``algo`` and ``env`` (both required), ``params`` (``-params`` overrides: a list of ``key:value``
strings or a mapping), ``name`` (default ``<algo>_<hash>``, a short hash of env, params and conf_file), ``seeds``
(overrides the file's) and ``conf_file`` (train's ``-conf``). The whole file is validated before anything runs:
unknown keys, algos, envs and overrides are one-line errors that name the entry.

Each run gets a fixed folder, so that a later invocation recognises it: train is called with
``-f LOG_DIR/<name>/seed_<s>``, the run lands in ``LOG_DIR/<name>/seed_<s>/<algo>/<env>_1/``, and the subprocess's
stdout and stderr are appended to ``LOG_DIR/<name>/seed_<s>/stdout.log``. Invoking the runner again is safe:

- a run with ``results.json`` is skipped;
- a run with ``args.yml`` and a complete checkpoint but no ``results.json`` (killed, crashed) is continued with
  ``--resume``;
- anything else is started afresh (a half-created run folder without a checkpoint is removed first).

At the end it prints a table (run, seed, status ``done`` / ``skipped`` / ``resumed`` / ``stopped`` / ``failed``,
hypervolume, time) and exits with status 1 if a run failed (2 for an invalid file). SIGINT or SIGTERM (local backend)
is passed on to the running trains, which stop at their next safe point with a checkpoint; no queued run starts, and
the runner exits with status 75 and the command that continues it (a second signal: at once, as train does).
``--dry-run`` prints what each run would do, and the command, without touching the disk. Per-run plots are not
drawn; ``python -m sb3_lemur.report LOG_DIR`` draws the comparison figures and tables over every run.

Backends (only the dispatch differs: both plan the runs the same way and carry each out with :func:`execute`):

- ``local`` (default): a pool of ``max_procs`` threads on this machine, each waiting on its train subprocess.
- ``ray`` (``pip install 'sb3-lemur[ray]'``): every (run, seed) to carry out is one Ray task that asks for
  ``threads_per_run`` CPUs and runs the same train command as a subprocess on its worker, so runs stay separate,
  resumable processes. ``max_procs`` bounds the tasks in flight (Ray may run fewer while the cluster is busy); the
  outcomes are gathered as they finish, into the same table and exit status. ``--ray-address`` is passed to
  ``ray.init(address=...)``: left out, a local Ray is started for the invocation and shut down after it (one already
  initialised in this process, e.g. by a calling script, is used as it is); ``auto`` joins the cluster that ``ray start``
  runs on this machine; ``ray://HOST:10001`` a remote one. Planning (skip / resume / start) happens on this machine and
  the workers write the runs into the same log tree, so on a cluster the log dir **must be on a filesystem every node
  shares**, at the same path (it is made absolute here). The subprocess uses this machine's interpreter
  (``sys.executable``), working directory and ``PYTHONPATH``, so every node needs the same installation at the same
  paths (a shared filesystem or identical images). Tasks are not retried by Ray: a run lost with its node is
  ``failed``, and the next invocation resumes it from its checkpoint. Tasks ask for CPUs only, so runs train on the CPU.
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Generator
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import closing, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from sb3_lemur.algorithms import ALGOS
from sb3_lemur.config import ConfigError, load_zoo_config
from sb3_lemur.run_store import ARGS_FILE, CHECKPOINTS, CONFIG_FILE, RESULTS_FILE, next_run_dir
from sb3_lemur.safe_paths import UnsafeNameError, check_name
from sb3_lemur.stopping import STOPPED_EXIT, ChildProcesses, stop_on_signals, stop_requested, stop_signal_name

FILE_KEYS = ("log_dir", "seeds", "threads_per_run", "max_procs", "backend", "ray_address", "runs")
RUN_KEYS = ("algo", "env", "params", "name", "seeds", "conf_file")
STDOUT_LOG = "stdout.log"
STATUSES = ("done", "skipped", "resumed", "failed", "stopped")
# The local backend's train subprocesses, to which a stop signal is passed on (see sb3_lemur.stopping).
CHILDREN = ChildProcesses()
BACKENDS = ("local", "ray")
RAY_MISSING = "--backend ray needs Ray: install the ray extra: pip install 'sb3-lemur[ray]'"


class ExperimentError(ValueError):
    """A mistake in an experiment file; the message names the entry, the key and the fix."""


@dataclass(frozen=True)
class RunEntry:
    """One entry of the file's ``runs`` list: a train configuration, run once per seed.

    :param name: folder name under the log dir, unique in the file
    :param algo: train's ``--algo``
    :param env: train's ``--env``
    :param params: train's ``-params`` overrides, ``key:value`` strings
    :param seeds: seeds to run it with
    :param conf_file: train's ``-conf`` (None: the shipped zoo config)
    """

    name: str
    algo: str
    env: str
    params: tuple[str, ...]
    seeds: tuple[int, ...]
    conf_file: str | None = None


@dataclass(frozen=True)
class Experiment:
    """A validated experiment file.

    :param path: the file
    :param runs: its run entries
    :param log_dir: its ``log_dir`` (None: not given)
    :param threads_per_run: torch threads of each run
    :param max_procs: runs at a time
    :param backend: ``local`` or ``ray``
    :param ray_address: ``ray.init``'s address with the ray backend (None: start a local Ray)
    """

    path: Path
    runs: tuple[RunEntry, ...]
    log_dir: Path | None = None
    threads_per_run: int = 1
    max_procs: int = 1
    backend: str = "local"
    ray_address: str | None = None

    def default_log_dir(self) -> Path:
        """The file's ``log_dir``, else ``logs/<file stem>``."""
        return self.log_dir if self.log_dir is not None else Path("logs") / self.path.stem


@dataclass(frozen=True)
class RunSpec:
    """One (entry, seed) pair with its fixed folders and what the runner will do with it.

    :param entry: the run entry
    :param seed: the seed
    :param log_folder: train's ``-f``, ``LOG_DIR/<name>/seed_<seed>``
    :param action: ``start`` (fresh), ``resume`` (has a checkpoint, no results) or ``skip`` (has results)
    """

    entry: RunEntry
    seed: int
    log_folder: Path
    action: str

    @property
    def run_dir(self) -> Path:
        return run_dir_of(self.log_folder, self.entry)

    @property
    def stdout_log(self) -> Path:
        return self.log_folder / STDOUT_LOG


@dataclass
class RunOutcome:
    """What became of one run.

    :param spec: the run
    :param status: ``done``, ``skipped``, ``resumed``, ``stopped`` (by a signal, checkpointed, or not started) or
        ``failed``
    :param hypervolume: ``results.json``'s hypervolume (None when absent or null)
    :param seconds: wall time of the subprocess (0 for a skipped run)
    :param command: the train command line (empty for a skipped run)
    :param message: why it failed (empty otherwise)
    """

    spec: RunSpec
    status: str
    hypervolume: float | None = None
    seconds: float = 0.0
    command: tuple[str, ...] = ()
    message: str = ""


@dataclass(frozen=True)
class Launcher:
    """How train subprocesses start: the driver's interpreter, working directory and ``PYTHONPATH``.

    Captured where the runner was invoked and handed to every :func:`execute`, so that a Ray worker starts train from
    the same installation, and resolves relative paths (``conf_file``) the same way, as the local pool does.

    :param python: the interpreter
    :param cwd: working directory of the subprocess
    :param pythonpath: its ``PYTHONPATH`` (None: unset)
    """

    python: str
    cwd: str
    pythonpath: str | None = None

    @classmethod
    def of_this_process(cls) -> Launcher:
        return cls(sys.executable, os.getcwd(), os.environ.get("PYTHONPATH"))

    def environment(self, threads: int) -> dict[str, str]:
        """This process's environment with the driver's ``PYTHONPATH`` and ``threads`` OpenMP / MKL threads."""
        # Each run gets its share of the cores: without this, OpenMP in every process would claim all of them.
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads), "PYTHONUNBUFFERED": "1"}
        env.pop("PYTHONPATH", None)
        if self.pythonpath:
            env["PYTHONPATH"] = self.pythonpath
        return env


# ---------------------------------------------------------------------- reading and validating the file
def _positive_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ExperimentError(f"{where} must be a positive integer, got {value!r}")
    return value


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value or any(isinstance(s, bool) or not isinstance(s, int) for s in value):
        raise ExperimentError(f"{where} must be a non-empty list of integers, e.g. [0, 1], got {value!r}")
    if len(set(value)) != len(value):
        raise ExperimentError(f"{where} lists a seed twice: {value!r}")
    return tuple(value)


def _override(key: Any, value: Any) -> str:
    # JSON is valid YAML, so train's parse_override reads the value back exactly (strings, lists, null, booleans).
    return f"{key}:{value if isinstance(value, str) else json.dumps(value)}"


def _params(value: Any, where: str) -> tuple[str, ...]:
    """``-params`` overrides from a list of ``key:value`` strings (or one-key mappings) or a mapping."""
    if value is None:
        return ()
    if isinstance(value, dict):
        return tuple(_override(key, item) for key, item in value.items())
    if not isinstance(value, list):
        raise ExperimentError(f"{where} must be a list of 'key:value' strings or a mapping, got {value!r}")
    params = []
    for item in value:
        if isinstance(item, dict) and len(item) == 1:  # `- n_timesteps: 2000`, YAML's reading of an unquoted item
            params.append(_override(*next(iter(item.items()))))
        elif isinstance(item, str) and ":" in item:
            params.append(item)
        else:
            raise ExperimentError(f"{where}: {item!r} is not a 'key:value' string (e.g. \"population.pop_size:4\")")
    return tuple(params)


def default_name(algo: str, env: str, params: tuple[str, ...], conf_file: str | None = None) -> str:
    """``<algo>_<8 hex digits>``: a hash of everything but the seed, the same on every machine and invocation.

    :param algo: the entry's algo
    :param env: the entry's env
    :param params: the entry's overrides
    :param conf_file: the entry's config file
    """
    digest = hashlib.sha1(json.dumps([env, list(params), conf_file]).encode()).hexdigest()
    return f"{algo}_{digest[:8]}"


def _check_keys(values: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key in values:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"valid keys are {', '.join(allowed)}"
            raise ExperimentError(f"{where}: unknown key {key!r}: {hint}")


def _run_entry(values: Any, seeds: tuple[int, ...], where: str) -> RunEntry:
    if not isinstance(values, dict):
        raise ExperimentError(f"{where} must be a mapping like {{algo: lemur, env: ENV}}, got {values!r}")
    _check_keys(values, RUN_KEYS, where)
    algo = values.get("algo")
    if algo not in ALGOS:
        shown = "missing 'algo'" if algo is None else f"unknown algo {algo!r}"
        raise ExperimentError(f"{where}: {shown}: use one of {', '.join(ALGOS)}")
    env = values.get("env")
    if not isinstance(env, str) or not env:
        raise ExperimentError(f"{where}: missing 'env' (e.g. env: mo-two-goal-point-v0)")
    params = _params(values.get("params"), f"{where}.params")
    conf_file = values.get("conf_file")
    if conf_file is not None and not isinstance(conf_file, str):
        raise ExperimentError(f"{where}.conf_file must be a path, got {conf_file!r}")
    try:  # the checks train would make minutes later, in a subprocess
        load_zoo_config(algo, env, conf_file, list(params))
    except ConfigError as error:
        raise ExperimentError(f"{where}: {error}") from None
    name = values.get("name", default_name(algo, env, params, conf_file))
    try:
        check_name(name, f"{where}.name")
    except UnsafeNameError as error:
        raise ExperimentError(str(error)) from None
    run_seeds = _seeds(values["seeds"], f"{where}.seeds") if "seeds" in values else seeds
    return RunEntry(name, algo, env, params, run_seeds, conf_file)


def parse_experiment(values: Any, path: str | Path = "<experiment>") -> Experiment:
    """Validate an experiment file's contents.

    :param values: the parsed YAML
    :param path: the file, for messages and the default log dir
    """
    where = str(path)
    if not isinstance(values, dict):
        raise ExperimentError(f"{where} must be a mapping with a 'runs' list, got {type(values).__name__}")
    _check_keys(values, FILE_KEYS, where)
    runs = values.get("runs")
    if not isinstance(runs, list) or not runs:
        raise ExperimentError(f"{where}: 'runs' must be a non-empty list of {{algo, env, params, name}} entries")
    seeds = _seeds(values["seeds"], f"{where}: seeds") if "seeds" in values else (0,)
    entries = [_run_entry(run, seeds, f"{where}: runs[{i}]") for i, run in enumerate(runs)]
    first: dict[str, int] = {}
    for i, entry in enumerate(entries):
        if entry.name in first:
            raise ExperimentError(
                f"{where}: runs[{i}] has the name {entry.name!r} of runs[{first[entry.name]}]: give each entry its own name"
            )
        first[entry.name] = i
    log_dir = values.get("log_dir")
    if log_dir is not None and not isinstance(log_dir, str):
        raise ExperimentError(f"{where}: log_dir must be a path, got {log_dir!r}")
    backend = values.get("backend", "local")
    if backend not in BACKENDS:
        raise ExperimentError(f"{where}: backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    ray_address = values.get("ray_address")
    if ray_address is not None and (not isinstance(ray_address, str) or not ray_address):
        raise ExperimentError(f"{where}: ray_address must be an address like auto or ray://HOST:10001, got {ray_address!r}")
    return Experiment(
        path=Path(path),
        runs=tuple(entries),
        log_dir=None if log_dir is None else Path(log_dir),
        threads_per_run=_positive_int(values.get("threads_per_run", 1), f"{where}: threads_per_run"),
        max_procs=_positive_int(values.get("max_procs", 1), f"{where}: max_procs"),
        backend=backend,
        ray_address=ray_address,
    )


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment file.

    :param path: the YAML file
    """
    file = Path(path)
    if not file.is_file():
        raise ExperimentError(f"experiment file {file} not found")
    try:
        values = yaml.safe_load(file.read_text())
    except yaml.YAMLError as error:
        raise ExperimentError(f"{file} is not valid YAML: {' '.join(str(error).split())}") from None
    return parse_experiment(values, file)


# ---------------------------------------------------------------------- planning
def has_checkpoint(run_dir: Path) -> bool:
    """Whether ``train --resume`` can continue the run: ``args.yml`` and ``config.yml`` written (train writes them after
    validation, before any work). A run killed before its first checkpoint resumes too: it restarts from the beginning
    and keeps its labels (see the user guide, "Runs, logs, results, resume")."""
    checkpointed = any((run_dir / name / "lemur.json").is_file() for name in CHECKPOINTS)
    return (run_dir / ARGS_FILE).is_file() and ((run_dir / CONFIG_FILE).is_file() or checkpointed)


def run_dir_of(log_folder: Path, entry: RunEntry) -> Path:
    """Where train writes a run given ``-f log_folder``: its first auto-numbered folder, as the log folder holds only it."""
    return log_folder / entry.algo / f"{entry.env}_1"


def run_action(run_dir: Path) -> str:
    """``skip`` (has results), ``resume`` (has a checkpoint) or ``start`` (anything else)."""
    if (run_dir / RESULTS_FILE).is_file():
        return "skip"
    return "resume" if has_checkpoint(run_dir) else "start"


def plan(experiment: Experiment, log_dir: str | Path) -> list[RunSpec]:
    """Every (entry, seed) pair in file order, with the action its folder's state calls for. Reads the disk only.

    :param experiment: the validated file
    :param log_dir: root of the runs' folders
    """
    specs = []
    for entry in experiment.runs:
        for seed in entry.seeds:
            log_folder = Path(log_dir) / entry.name / f"seed_{seed}"
            specs.append(RunSpec(entry, seed, log_folder, run_action(run_dir_of(log_folder, entry))))
    return specs


def train_command(spec: RunSpec, threads: int, python: str | None = None) -> list[str]:
    """The train command line of a run: ``--resume RUN_DIR`` for a checkpointed run, a fresh run otherwise.

    :param spec: the run
    :param threads: torch threads
    :param python: the interpreter (default: this one)
    """
    command = [python or sys.executable, "-m", "sb3_lemur.train"]
    if spec.action == "resume":
        return [*command, "--resume", str(spec.run_dir), "--threads", str(threads), "--no-plots"]
    entry = spec.entry
    command += ["--algo", entry.algo, "--env", entry.env, "-f", str(spec.log_folder), "--seed", str(spec.seed)]
    command += ["--threads", str(threads), "--no-plots"]
    if entry.conf_file is not None:
        command += ["-conf", entry.conf_file]
    if entry.params:
        command += ["-params", *entry.params]  # last: -params takes every argument after it
    return command


# ---------------------------------------------------------------------- running
def _hypervolume(run_dir: Path) -> float | None:
    try:
        value = json.loads((run_dir / RESULTS_FILE).read_text()).get("hypervolume")
    except (OSError, ValueError, AttributeError):
        return None
    return float(value) if isinstance(value, (int, float)) else None


def _last_message(path: Path) -> str:
    """The log's last line of text (an error, a traceback's last line), passing over SB3's table rules and rows."""
    try:
        lines = [line.strip() for line in path.read_text(errors="replace").splitlines()]
    except OSError:
        return ""
    text = [line for line in lines if re.search("[A-Za-z]", line) and not line.startswith(("|", "-", "==="))]
    return text[-1] if text else ""


def _exit_reason(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            pass
    return f"exit status {returncode}"


def _clear_stale(spec: RunSpec) -> str:
    """Remove a half-created run folder (no checkpoint, no results); return why the run cannot start, or ''."""
    if spec.run_dir.exists():
        shutil.rmtree(spec.run_dir)
    # train numbers runs itself: any other <env>_<n> here would push this run off its fixed folder.
    if next_run_dir(spec.log_folder, spec.entry.algo, spec.entry.env) != spec.run_dir:
        return f"{spec.log_folder / spec.entry.algo} holds other {spec.entry.env}_<n> folders: move them away"
    return ""


def run_child(command: list[str], **kwargs: Any) -> subprocess.CompletedProcess:
    """``subprocess.run`` of a train process in its own session, registered in :data:`CHILDREN`: a terminal's Ctrl-C
    reaches the runner only, which passes it on once, so the train stops at its safe point (a second one: at once).

    :param command: the command line
    :param kwargs: ``subprocess.Popen``'s keyword arguments
    """
    with subprocess.Popen(command, start_new_session=True, **kwargs) as process:
        CHILDREN.add(process)
        try:
            returncode = process.wait()
        finally:
            CHILDREN.remove(process)
    return subprocess.CompletedProcess(command, returncode)


def execute(spec: RunSpec, threads: int, launcher: Launcher | None = None) -> RunOutcome:
    """Carry out a run's action: skip it, or run train in a subprocess (output appended to ``stdout.log``).

    Both backends call it: the local pool in a thread here, the ray backend as a Ray task on a worker.

    :param spec: the run, as :func:`plan` returned it
    :param threads: torch and OpenMP threads of the subprocess
    :param launcher: interpreter, working directory and ``PYTHONPATH`` of the subprocess (default: this process's)
    """
    if spec.action == "skip":
        return RunOutcome(spec, "skipped", _hypervolume(spec.run_dir))
    launcher = launcher or Launcher.of_this_process()
    command = train_command(spec, threads, launcher.python)
    if stop_requested():
        return RunOutcome(spec, "stopped", command=tuple(command), message="not started: the experiment was stopped")
    if spec.action == "start" and (problem := _clear_stale(spec)):
        return RunOutcome(spec, "failed", command=tuple(command), message=problem)
    spec.log_folder.mkdir(parents=True, exist_ok=True)
    env = launcher.environment(threads)
    _say(f"{'resuming' if spec.action == 'resume' else 'starting':>9} {_label(spec)}: {spec.stdout_log}")
    start = time.perf_counter()
    with open(spec.stdout_log, "a") as log:
        log.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(command)}\n")
        log.flush()
        run = run_child(command, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=launcher.cwd)
    returncode = run.returncode
    seconds = time.perf_counter() - start
    if returncode == STOPPED_EXIT:
        message = f"{_last_message(spec.stdout_log)} (see {spec.stdout_log})"
        return RunOutcome(spec, "stopped", seconds=seconds, command=tuple(command), message=message)
    if returncode != 0:
        last = _last_message(spec.stdout_log)
        message = f"{_exit_reason(returncode)}{': ' + last if last else ''} (see {spec.stdout_log})"
        return RunOutcome(spec, "failed", seconds=seconds, command=tuple(command), message=message)
    if not (spec.run_dir / RESULTS_FILE).is_file():
        message = f"train exited without writing {spec.run_dir / RESULTS_FILE} (see {spec.stdout_log})"
        return RunOutcome(spec, "failed", seconds=seconds, command=tuple(command), message=message)
    status = "resumed" if spec.action == "resume" else "done"
    return RunOutcome(spec, status, _hypervolume(spec.run_dir), seconds, tuple(command))


def _say(line: str) -> None:
    """Print one line in one write: the local pool's threads announce their runs while the main thread reports the
    finished ones, and ``print`` writes the text and its newline separately, so two lines could share one."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _label(spec: RunSpec) -> str:
    return f"{spec.entry.name} seed {spec.seed}"


Jobs = list[tuple[int, RunSpec]]  # (index in the plan, run) pairs to carry out


def _run_local(jobs: Jobs, threads: int, max_procs: int, launcher: Launcher) -> Generator[tuple[int, RunOutcome], None, None]:
    """The local backend: :func:`execute` in ``max_procs`` threads here; yields the outcomes as they finish."""
    pool = ThreadPoolExecutor(max_workers=max_procs)
    futures = {pool.submit(execute, spec, threads, launcher): index for index, spec in jobs}
    try:
        for future in as_completed(futures):
            yield futures[future], future.result()
    finally:
        # Stopped: the running trains checkpoint and exit, the queued ones do not start. Invoke again to resume.
        pool.shutdown(wait=True, cancel_futures=True)


def import_ray() -> Any:
    """The ``ray`` module, imported only when the ray backend is asked for; a one-line ExperimentError without it."""
    try:
        import ray
    except ImportError:
        raise ExperimentError(RAY_MISSING) from None
    return ray


def _check_ray_cpus(ray: Any, threads: int) -> None:
    """A task asking for more CPUs than any node has would wait forever: say so instead."""
    largest = max((node["Resources"].get("CPU", 0) for node in ray.nodes() if node.get("Alive")), default=0)
    if threads > largest:
        raise ExperimentError(
            f"threads_per_run {threads} asks each Ray task for {threads} CPUs but the largest node has {largest:g}: "
            "lower --threads-per-run"
        )


def _ray_outcome(ray: Any, ref: Any, spec: RunSpec, threads: int, launcher: Launcher) -> RunOutcome:
    """The task's outcome, or a failed one when the task itself died (its worker or node lost)."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayError as error:
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        message = f"the Ray task failed: {lines[-1] if lines else type(error).__name__}; invoke again to resume"
        return RunOutcome(spec, "failed", command=tuple(train_command(spec, threads, launcher.python)), message=message)


def _run_on_ray(
    jobs: Jobs, threads: int, max_procs: int, launcher: Launcher, address: str | None
) -> Generator[tuple[int, RunOutcome], None, None]:
    """The ray backend: each job one Ray task of ``threads`` CPUs running :func:`execute`, at most ``max_procs`` in
    flight; yields the outcomes as they finish (``ray.wait``)."""
    ray = import_ray()
    owns_ray = not ray.is_initialized()
    if owns_ray:
        ray.init(address=address, **({"include_dashboard": False} if address is None else {}))
    try:
        _check_ray_cpus(ray, threads)
        options: dict[str, Any] = {"num_cpus": threads, "max_retries": 0}  # a retry would act on a stale plan
        if launcher.pythonpath:  # so that the worker itself imports sb3_lemur from where the driver does
            options["runtime_env"] = {"env_vars": {"PYTHONPATH": launcher.pythonpath}}
        remote_execute = ray.remote(**options)(execute)
        queue = list(jobs)
        in_flight: dict[Any, tuple[int, RunSpec]] = {}
        try:
            while queue or in_flight:
                while queue and len(in_flight) < max_procs:
                    index, spec = queue.pop(0)
                    in_flight[remote_execute.remote(spec, threads, launcher)] = (index, spec)
                ready, _ = ray.wait(list(in_flight), num_returns=1)
                for ref in ready:
                    index, spec = in_flight.pop(ref)
                    yield index, _ray_outcome(ray, ref, spec, threads, launcher)
        finally:
            # Interrupted: a plain cancel cannot reach a task blocked in subprocess.run, so force it: Ray kills the
            # worker and its child process, the train (resumable from its last checkpoint). Invoke again to resume.
            for ref in in_flight:
                ray.cancel(ref, force=True)
            if in_flight:
                ray.wait(list(in_flight), num_returns=len(in_flight), timeout=30)
    finally:
        if owns_ray:
            ray.shutdown()


def run_experiment(
    experiment: Experiment,
    log_dir: str | Path,
    max_procs: int = 1,
    threads_per_run: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
) -> list[RunOutcome]:
    """Run every (entry, seed) of the file, at most ``max_procs`` at a time; skip or resume what is on disk.

    :param experiment: the validated file
    :param log_dir: root of the runs' folders (relative: to the working directory)
    :param max_procs: subprocesses (local) or Ray tasks (ray) at a time
    :param threads_per_run: torch threads of each subprocess, and CPUs of each Ray task
    :param backend: ``local`` (a thread pool here) or ``ray`` (one Ray task per run)
    :param ray_address: ``ray.init``'s address with the ray backend (None: start a local Ray for this call)
    :return: one outcome per run, in file order
    """
    if backend not in BACKENDS:
        raise ExperimentError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    specs = plan(experiment, Path(log_dir).absolute())  # absolute: a Ray worker's working directory is not ours
    outcomes: dict[int, RunOutcome] = {}
    for i, spec in enumerate(specs):
        if spec.action == "skip":
            outcomes[i] = execute(spec, threads_per_run)
    jobs = [(i, spec) for i, spec in enumerate(specs) if i not in outcomes]
    print(f"{len(specs)} runs under {log_dir}: {len(outcomes)} finished already, {len(jobs)} to run", flush=True)
    if jobs:
        launcher = Launcher.of_this_process()
        if backend == "ray":
            finished = _run_on_ray(jobs, threads_per_run, max_procs, launcher, ray_address)
        else:
            finished = _run_local(jobs, threads_per_run, max_procs, launcher)
        with closing(finished):  # on Ctrl-C too, the backend stops starting runs and cleans up
            for i, outcome in finished:
                outcomes[i] = outcome
                line = f"{outcome.status:>9} {_label(outcome.spec)} in {outcome.seconds:.1f} s {outcome.message}"
                _say(line.rstrip())
    return [outcomes[i] for i in range(len(specs))]


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(str(cell)) for cell in column) for column in zip(header, *rows)]
    lines = [header, ["-" * width for width in widths], *rows]
    return "\n".join("  ".join(str(cell).ljust(width) for cell, width in zip(line, widths)).rstrip() for line in lines)


def summary(outcomes: list[RunOutcome]) -> str:
    """A table of the runs (run, seed, status, hypervolume, seconds), then a count per status and the failures."""
    rows = [
        [o.spec.entry.name, str(o.spec.seed), o.status, "-" if o.hypervolume is None else f"{o.hypervolume:.6g}",
         f"{o.seconds:.1f}", str(o.spec.run_dir)]
        for o in outcomes
    ]  # fmt: skip
    text = _table(["run", "seed", "status", "hypervolume", "seconds", "run_dir"], rows)
    counts = ", ".join(f"{sum(o.status == status for o in outcomes)} {status}" for status in STATUSES)
    failures = [f"failed: {_label(o.spec)}: {o.message}" for o in outcomes if o.status == "failed"]
    return "\n".join([text, f"{len(outcomes)} runs: {counts}", *failures])


# ---------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_lemur.experiment", description=__doc__.split("\n")[0])
    parser.add_argument("file", type=Path, help="experiment YAML file")
    parser.add_argument("-f", "--log-folder", dest="log_dir", type=Path, help="root of the runs (default: the file's log_dir)")
    parser.add_argument("--max-procs", type=int, help="runs at a time (default: the file's max_procs, else 1)")
    parser.add_argument("--threads-per-run", type=int, help="torch threads per run (default: the file's, else 1)")
    parser.add_argument("--dry-run", action="store_true", help="print what each run would do, run nothing")
    parser.add_argument("--backend", choices=BACKENDS, help="where runs execute (default: the file's backend, else local)")
    parser.add_argument(
        "--ray-address", help="ray.init address with --backend ray: auto, ray://HOST:10001 (default: start a local Ray)"
    )
    return parser


def main(argv: list[str] | None = None) -> list[RunOutcome]:
    args = build_parser().parse_args(argv)
    try:
        experiment = load_experiment(args.file)
        max_procs = _positive_int(experiment.max_procs if args.max_procs is None else args.max_procs, "--max-procs")
        threads = _positive_int(
            experiment.threads_per_run if args.threads_per_run is None else args.threads_per_run, "--threads-per-run"
        )
        backend = args.backend or experiment.backend
        if backend == "ray":
            import_ray()  # before anything runs, as for the file's mistakes
        elif args.ray_address is not None:
            raise ExperimentError("--ray-address is only used with --backend ray: add --backend ray or drop it")
        ray_address = args.ray_address if args.ray_address is not None else experiment.ray_address
    except ExperimentError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    log_dir = args.log_dir if args.log_dir is not None else experiment.default_log_dir()
    if args.dry_run:
        specs = plan(experiment, Path(log_dir).absolute())  # the paths the run would use
        rows = [
            [s.entry.name, str(s.seed), s.action, "-" if s.action == "skip" else " ".join(train_command(s, threads))]
            for s in specs
        ]
        print(_table(["run", "seed", "action", "command"], rows))
        return []
    # The local backend passes a stop signal on to its trains, which checkpoint and exit; Ray's tasks are cancelled
    # as on Ctrl-C without it (each run resumes from its last checkpoint).
    CHILDREN.reset()
    signals = stop_on_signals(CHILDREN.pass_on, CHILDREN.pass_on) if backend == "local" else nullcontext()
    try:
        with signals:
            outcomes = run_experiment(experiment, log_dir, max_procs, threads, backend, ray_address)
            stopped = stop_signal_name()
    except ExperimentError as error:  # the cluster cannot take the runs (threads_per_run beyond its nodes)
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    print(summary(outcomes))
    if stopped:
        again = shlex.join(["python", "-m", "sb3_lemur.experiment", str(args.file), "-f", str(log_dir)])
        saved = sum(o.status == "stopped" and not o.message.startswith("not started") for o in outcomes)
        print(f"stopped by {stopped}: {saved} running runs checkpointed; continue with: {again}", file=sys.stderr)
        raise SystemExit(STOPPED_EXIT)
    if any(outcome.status == "failed" for outcome in outcomes):
        raise SystemExit(1)
    return outcomes


if __name__ == "__main__":
    # Run the importable module's main, not this __main__ copy's: Ray pickles execute and the run dataclasses by
    # reference to their module, which a worker can import as sb3_lemur.experiment but not as __main__.
    from sb3_lemur.experiment import main as module_main

    module_main()
