"""The run store: a run directory's checkpoints as files (written atomically, verified, resumed newest intact first), the
``progress.csv`` rows a resume drops, the global RNG states, and the figures of ``results.json`` (front, alignment).
What goes into a checkpoint is each part's own (the runner's counters, the schedule's, the reward source's, the
population's, the recipe's parts': see :meth:`Runner.save <sb3_lemur.runner.Runner.save>`).

The file names here are the saved-run format every version reads: ``checkpoint/`` (``checkpoint.prev`` the one before;
``checkpoint.old`` its name in older versions), its state file ``lemur.json``, ``rng.pkl`` and ``buffer.pkl``; beside
them the CLI's ``args.yml``, ``config.yml`` and ``results.json``.
"""

from __future__ import annotations

import json
import os
import pickle
import random
import shutil
import time
import warnings
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch as th

from sb3_lemur.atomic_io import CorruptCheckpointError, commit_directory, verify_directory
from sb3_lemur.config import ConfigError
from sb3_lemur.csv_logging import drop_rows_after
from sb3_lemur.metrics.alignment import reward_alignment
from sb3_lemur.morld.evaluation import front_metrics, learned_rewards
from sb3_lemur.run_context import RunContext
from sb3_lemur.tensorboard_logs import drop_events_after
from sb3_lemur.write_errors import checkpoint_write_error, is_write_error

CHECKPOINT = "checkpoint"
# The folders a run may resume from, newest first (``checkpoint.old``: the previous folder's name in older versions).
CHECKPOINTS = (CHECKPOINT, f"{CHECKPOINT}.prev", f"{CHECKPOINT}.old")
STATE_FILE = "lemur.json"
RNG_FILE = "rng.pkl"
BUFFER_FILE = "buffer.pkl"
ARGS_FILE = "args.yml"
CONFIG_FILE = "config.yml"
RESULTS_FILE = "results.json"
ALIGNMENT_KEYS = ("spearman", "pearson", "voc_traj", "kendall_tau", "tac")
# What a damaged checkpoint raises while it loads (torch and SB3 raise RuntimeError / BadZipFile on a damaged archive);
# any other exception is a bug and propagates, leaving the folders as they are.
DAMAGE = (CorruptCheckpointError, OSError, EOFError, json.JSONDecodeError, pickle.UnpicklingError, zipfile.BadZipFile,
          RuntimeError)  # fmt: skip

T = TypeVar("T")


def next_run_dir(log_folder: Path, algo: str, env_id: str) -> Path:
    """``LOG_DIR/<algo>/<env>_<n>`` with n one above the highest existing (rl-zoo's numbering).

    :param log_folder: the log root
    :param algo: the algorithm's name
    :param env_id: the env id
    """
    base = log_folder / algo
    numbers = [int(p.name.rsplit("_", 1)[1]) for p in base.glob(f"{env_id}_*") if p.name.rsplit("_", 1)[1].isdigit()]
    return base / f"{env_id}_{max(numbers, default=0) + 1}"


def drop_lost_progress(run_dir: Path, checkpoint: Path, state: dict[str, Any]) -> None:
    """Remove the ``progress.csv`` rows logged after the checkpoint a run resumes from (work lost, done again), so env
    steps never go backwards and a plot of the resumed run matches an uninterrupted one; the members' own logs too.

    :param run_dir: the run directory
    :param checkpoint: the checkpoint folder resumed from
    :param state: its state file's contents
    """
    population_done = state["num_timesteps"] if state["has_population"] else -1
    drop_rows_after(run_dir / "progress.csv", "population/env_steps", population_done)
    drop_events_after(run_dir, population_done)  # the population's TensorBoard rows, stepped by its env steps
    population_file = checkpoint / "population" / "population.json"
    # Populations of one learner (Envelope, PPO) keep no per-member counters: their members log nothing of their own.
    member_steps = json.loads(population_file.read_text()).get("member_timesteps", []) if population_file.exists() else []
    for member_log in run_dir.glob("member_*/progress.csv"):
        index = int(member_log.parent.name.rsplit("_", 1)[1])
        done = member_steps[index] if index < len(member_steps) else -1
        drop_rows_after(member_log, "time/total_timesteps", done)
    for member_dir in run_dir.glob("member_*"):
        if not member_dir.is_dir() or not member_dir.name.rsplit("_", 1)[1].isdigit():
            continue
        index = int(member_dir.name.rsplit("_", 1)[1])
        drop_events_after(member_dir, member_steps[index] if index < len(member_steps) else -1)


class RunStore:
    """A run directory's checkpoints.

    :param run_dir: the run directory
    """

    def __init__(self, run_dir: str | os.PathLike):
        self.run_dir = Path(run_dir)

    def checkpoint_dirs(self) -> list[Path]:
        """The checkpoint folders that hold a state file, newest first."""
        return [self.run_dir / name for name in CHECKPOINTS if (self.run_dir / name / STATE_FILE).exists()]

    def newest_intact(self) -> Path:
        """The newest checkpoint folder whose files match their manifest.

        :raises ConfigError: when there is none
        """
        found = self.checkpoint_dirs()
        for checkpoint in found:
            try:
                verify_directory(checkpoint)
                return checkpoint
            except CorruptCheckpointError:
                continue
        if found:
            raise ConfigError(f"every checkpoint of {self.run_dir} is damaged ({', '.join(p.name for p in found)})")
        raise ConfigError(f"{self.run_dir} is not a LEMUR run directory: it has no {CHECKPOINT}/{STATE_FILE}")

    def write(self, fill: Callable[[Path], dict[str, Any]]) -> None:
        """Write a checkpoint atomically: ``fill`` writes a new folder and returns the state file's contents, then the
        folder is swapped in (the one it replaces is kept as ``checkpoint.prev``).

        :param fill: writes the checkpoint's files into the folder it is given
        :raises CheckpointWriteError: when the filesystem refuses the write (full, quota, read-only, permission): the
            half-written folder is removed, the previous checkpoints are as they were
        """
        tmp, final, previous = (self.run_dir / f"{CHECKPOINT}{suffix}" for suffix in (".tmp", "", ".prev"))
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            tmp.mkdir(parents=True)
            state = fill(tmp)
            (tmp / STATE_FILE).write_text(json.dumps(state, indent=2))
            commit_directory(tmp, final, previous)
        except (OSError, RuntimeError) as error:  # torch reports a failed write as a RuntimeError
            if not is_write_error(error) and not (isinstance(error, RuntimeError) and "writ" in str(error).lower()):
                raise
            newest = next(iter(self.checkpoint_dirs()), None)
            raise checkpoint_write_error(error, tmp, self.run_dir, newest) from error

    def restore(self, load: Callable[[Path, dict[str, Any]], T]) -> T:
        """Load the newest intact checkpoint with ``load(folder, state)``.

        Each folder is checked against its manifest, then loaded; a damaged one (a file missing, truncated or altered,
        or one that fails to load) is reported with the file named, renamed ``<name>.corrupt-<time>`` (so the next save
        cannot rotate it into ``checkpoint.prev``) and the previous checkpoint is tried.

        :param load: builds the run from a folder and its state file's contents
        :raises ConfigError: when the run has no checkpoint, or none is intact
        """
        found = self.checkpoint_dirs()
        if not found:
            raise ConfigError(f"{self.run_dir} is not a LEMUR run directory: it has no {CHECKPOINT}/{STATE_FILE}")
        errors = []
        for checkpoint in found:
            try:
                verify_directory(checkpoint)
                return load(checkpoint, self.read_state(checkpoint))
            except ConfigError:
                raise
            except DAMAGE as error:
                message = f"checkpoint {checkpoint} is damaged: {error}"
                errors.append(message)
                damaged = checkpoint.with_name(f"{checkpoint.name}.corrupt-{time.strftime('%Y%m%dT%H%M%S')}")
                os.replace(checkpoint, damaged)
                warnings.warn(f"{message}; moved to {damaged.name}, trying the previous checkpoint", stacklevel=3)
        raise ConfigError(f"no intact checkpoint in {self.run_dir}: {'; '.join(errors)}")

    @staticmethod
    def read_state(checkpoint: Path) -> dict[str, Any]:
        """A checkpoint's state file.

        :param checkpoint: the folder
        """
        return json.loads((checkpoint / STATE_FILE).read_text())


def save_rng(path: Path, extra: dict[str, Any]) -> None:
    """Write the global generators' states (numpy, torch, Python) and ``extra`` (the parts' own) to ``rng.pkl``.

    :param path: the checkpoint folder
    :param extra: more states, by name
    """
    rng = {
        "numpy": np.random.get_state(),  # noqa: NPY002  (SB3 samples batches from the global generator)
        "torch": th.get_rng_state(),
        "python": random.getstate(),
        **extra,
    }
    with open(path / RNG_FILE, "wb") as handle:
        pickle.dump(rng, handle)


def load_rng(path: Path) -> dict[str, Any]:
    """Restore the global generators from ``rng.pkl``; return every state it holds (the parts' too).

    :param path: the checkpoint folder
    """
    with open(path / RNG_FILE, "rb") as handle:
        rng = pickle.load(handle)
    np.random.set_state(rng["numpy"])  # noqa: NPY002
    th.set_rng_state(rng["torch"])
    random.setstate(rng["python"])
    return rng


def without_nan(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (``results.json`` is strict JSON).

    :param value: nested dicts, lists and numbers
    """
    if isinstance(value, dict):
        return {k: without_nan(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [without_nan(v) for v in value]
    if isinstance(value, float | np.floating):
        return None if not np.isfinite(value) else float(value)
    return value


def evaluation_protocol(config: Any) -> dict[str, Any]:
    """How ``results.json``'s returns were measured: episodes per member, and which figures are discounted.

    :param config: the run's configuration
    """
    return {
        "eval_episodes": config.eval_episodes,
        "returns_discounted": {"front": False, "hypervolume": False, "front_discounted": True,
                               "hypervolume_discounted": True},
        "gamma": config.member.gamma,
    }  # fmt: skip


def front_alignment(
    reward: Any,
    population: Any,
    active: Sequence[str],
    truth: np.ndarray | None,
    learned_utility: Callable[[np.ndarray, int], np.ndarray],
    gamma: float,
) -> dict[str, Any] | None:
    """Reward-alignment metrics of the learned reward on the population's last evaluation episodes.

    :param reward: the learned vector reward
    :param population: the population (its members' weights and evaluations), or None
    :param active: the active teachers
    :param truth: (m, d) their ground-truth weights, or None (a person: nothing to align with)
    :param learned_utility: teacher j's learned utility along an episode, from the (T, reward_dim) learned rewards
    :param gamma: discount of the trajectory figures
    """
    if population is None or not population.evaluations or truth is None:
        return None
    predicted: dict[str, list[np.ndarray]] = {n: [] for n in active}
    true: dict[str, list[np.ndarray]] = {n: [] for n in active}
    policy_ids = []
    for member, evaluation in enumerate(population.evaluations):
        for episode in evaluation.episodes:
            learned = learned_rewards(reward, episode, population.weights[member])
            for j, name in enumerate(active):
                predicted[name].append(learned_utility(learned, j))
                true[name].append(episode.native_rewards @ truth[j])
            policy_ids.append(member)
    return reward_alignment(predicted, true, gamma=gamma, policy_ids=policy_ids)  # type: ignore[arg-type]  # lists of arrays where its stub says Sequence[ndarray]: the same values


FRONT_KEYS = ("front", "front_discounted", "hypervolume", "hypervolume_discounted", "sparsity", "eum", "cardinality")


def native_hypervolume(
    section: dict[str, Any], native_ref_point: Sequence[float] | None, key: str = "native_front"
) -> float | None:
    """The hypervolume of a front's native vector returns (``section[key]``) at a reference point in the env's native
    objectives (``native_ref_point``: MO-LunarLander's is the MORL-Generalization benchmark's), or None without either.

    :param section: a front as ``results.json`` holds it (the headline, ``final_members``)
    :param native_ref_point: one entry per native objective, or None
    :param key: ``native_front`` (undiscounted returns) or ``native_front_discounted``
    """
    points = section.get(key)
    if native_ref_point is None or not points:
        return None
    reference = np.asarray(native_ref_point, dtype=np.float64)
    return float(front_metrics(np.asarray(points, dtype=np.float64), reference)["hypervolume"])


def final_members_front(population: Any) -> dict[str, Any]:
    """The final members' front, as ``results.json["final_members"]`` holds it: their true teacher returns with
    scripted teachers, their learned returns with human teachers (``front_returns`` says which), weights, metrics.

    :param population: the population, evaluated
    """
    report = population.report()
    out: dict[str, Any] = {key: report.get(key) for key in FRONT_KEYS}
    out.update(weights=report.get("weights"), success_rate=report.get("success_rate"), front_returns="true")
    if report.get("front") is None and population.evaluations:  # no ground truth: the learned returns are the front
        learned = np.stack([evaluation.learned_return for evaluation in population.evaluations])
        out.update(front_metrics(learned, None), front=learned.tolist(), front_returns="learned")
        out["front_discounted"] = report.get("learned_front")
    out["learned_front"] = [evaluation.learned_return.tolist() for evaluation in population.evaluations]
    out["native_front"] = report.get("native_front")
    out["native_front_discounted"] = report.get("native_front_discounted")
    return out


def run_results(run: RunContext, alignment: dict[str, Any] | None, extra: dict[str, Any]) -> dict[str, Any]:
    """A run's figures, as ``results.json`` holds them (the schema is in the user guide, "Runs, logs, results,
    resume"; undefined figures are None, never NaN, so the file is strict JSON).

    The headline ``front`` and ``hypervolume`` (and the other front figures) are the Pareto archive's, re-played on
    fresh episodes (:meth:`~sb3_lemur.morld.reporting.FrontReporter.evaluate_archive`); ``final_members`` holds the final
    members' front. ``front_set`` says which set the headline is (``"final_members"`` only when the archive is empty)
    and ``front_returns`` whether its returns are true teacher returns or learned ones (human teachers). With a
    ``native_ref_point`` in the config, ``native_hypervolume`` (and ``final_members``' own) is the hypervolume of the
    native vector returns (``native_front``) at that point, next to the teacher-utility ``hypervolume``, and
    ``native_hypervolume_discounted`` that of the discounted ones (``native_front_discounted``).

    :param run: the run (a :class:`~sb3_lemur.runner.Runner`)
    :param alignment: its reward-alignment metrics, or None
    :param extra: the algorithm's own entries
    """
    population = run.population
    if population is not None and not population.evaluations:
        population.evaluate()  # e.g. a run resumed after its budget was spent: evaluations are not checkpointed
    final = final_members_front(population) if population is not None else {}
    archive = run.replay_archive() if population is not None else {}
    headline = archive if archive else final
    native_ref_point = run.config.native_ref_point
    if final:
        final["native_hypervolume"] = native_hypervolume(final, native_ref_point)
        final["native_hypervolume_discounted"] = native_hypervolume(final, native_ref_point, "native_front_discounted")
    return without_nan({
        "env": run.env_id,
        "algo": run.algo,
        "seed": run.seed,
        "env_steps": run.num_timesteps,
        "explorer_steps": run.explorer_timesteps,
        "queries_per_teacher": run.queries_used(),
        "wall_time_s": run.wall_time_s,
        "teacher_names": list(run.active),
        "front_set": "archive" if archive else "final_members",
        "front_returns": headline.get("front_returns"),
        **{key: headline.get(key) for key in FRONT_KEYS},
        "ref_point": None if population is None or population.ref_point is None else population.ref_point.tolist(),
        "weights": headline.get("weights"),
        "native_front": headline.get("native_front"),
        "native_ref_point": native_ref_point,
        "native_hypervolume": native_hypervolume(headline, native_ref_point),
        "native_front_discounted": headline.get("native_front_discounted"),
        "native_hypervolume_discounted": native_hypervolume(headline, native_ref_point, "native_front_discounted"),
        "reward_alignment": None if alignment is None else {k: alignment[k] for k in ALIGNMENT_KEYS},
        "success_rate": final.get("success_rate"),
        "policy_set_success_rate": archive.get("success_rate") if archive else None,
        "final_members": final or None,
        "archive": None if not archive else {
            key: archive[key] for key in ("learned_front", "steps", "members", "episodes", "replay_seconds")
        },
        **evaluation_protocol(run.config),
        **extra,
    })  # fmt: skip


__all__ = [
    "ALIGNMENT_KEYS",
    "ARGS_FILE",
    "CHECKPOINT",
    "CHECKPOINTS",
    "CONFIG_FILE",
    "FRONT_KEYS",
    "RESULTS_FILE",
    "STATE_FILE",
    "RunStore",
    "drop_lost_progress",
    "evaluation_protocol",
    "final_members_front",
    "front_alignment",
    "load_rng",
    "native_hypervolume",
    "next_run_dir",
    "run_results",
    "save_rng",
    "without_nan",
]
