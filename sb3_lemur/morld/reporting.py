"""The front reporter every population composes (Algorithm 1's evaluation): evaluate the members, offer them to the
Pareto archive, report the ground-truth front and its metrics, log it (the populations' shared base is
:class:`~sb3_lemur.populations.PopulationBase`).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.logger import HumanOutputFormat, Logger, configure

from sb3_lemur.csv_logging import ResumableCSVOutputFormat
from sb3_lemur.metrics.front import discounted_return, non_dominated_mask
from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.evaluation import MemberEvaluation, evaluate_member, front_metrics, learned_rewards
from sb3_lemur.reward_models.base import TransitionReward

REPORTED_KEYS = ("hypervolume", "hypervolume_discounted", "sparsity", "eum", "cardinality", "success_rate")


class FrontReporter:
    """Evaluates a population's members, keeps the Pareto archive of evaluated policies, reports and logs the front.

    The archive is offered discounted *learned* returns (what MORL/D decides on); ground-truth teacher utilities
    (``teacher_weights``) are computed for reporting only.

    :param m: dimension of the reward the members optimise
    :param eval_env: a separate, non-vectorised MO env for evaluation (vector rewards)
    :param eval_episodes: deterministic episodes per member evaluation
    :param gamma: discount of the discounted figures
    :param seed: run seed (evaluation episodes are seeded from it and the iteration)
    :param teacher_weights: (m_teachers, d) ground-truth teacher weights, for reporting only
    :param teacher_names: one per teacher (default "0", "1", ...)
    :param ref_point: hypervolume reference point of the ground-truth teacher returns (one entry per teacher)
    :param objective_names: names of the m reward components (default: the teacher names when they match)
    :param log_dir: folder of the SB3 loggers; None logs to stdout only if verbose
    :param log_formats: SB3 logger formats
    :param verbose: 0 or 1
    """

    def __init__(
        self,
        m: int,
        eval_env: gym.Env,
        eval_episodes: int = 1,
        gamma: float = 0.99,
        seed: int = 0,
        teacher_weights: np.ndarray | None = None,
        teacher_names: list[str] | None = None,
        ref_point: Sequence[float] | np.ndarray | None = None,
        objective_names: list[str] | None = None,
        log_dir: str | os.PathLike | None = None,
        log_formats: list[str] | None = None,
        verbose: int = 0,
    ):
        self.eval_env = eval_env
        self.eval_episodes = eval_episodes
        self.gamma = gamma
        self.seed = seed
        self.verbose = verbose
        self.set_reporting(m, teacher_weights, teacher_names, ref_point, objective_names)
        self.archive = ParetoArchive()
        self.archive_replay: tuple[Any, dict[str, Any]] | None = None  # the last re-play of the archive, and its key
        self.evaluations: list[MemberEvaluation] = []
        self.on_log: Callable[[Logger], None] | None = None  # adds keys to each evaluation's log record
        self.eval_seconds = 0.0
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.log_formats = log_formats or (["stdout"] if verbose else [])
        self.logger = self.make_logger(None)

    def set_reporting(
        self,
        m: int,
        teacher_weights: np.ndarray | None,
        teacher_names: list[str] | None,
        ref_point: Sequence[float] | np.ndarray | None,
        objective_names: list[str] | None,
    ) -> None:
        """What evaluation reports: ground-truth teacher weights and names, objective names, reference point (checked).

        :param m: dimension of the reward
        :param teacher_weights: (m_teachers, d) or None
        :param teacher_names: one per teacher (default "0", "1", ...)
        :param ref_point: one entry per teacher, or None
        :param objective_names: one per reward component (default: the teacher names when they match)
        """
        self.teacher_weights = None if teacher_weights is None else np.asarray(teacher_weights, dtype=np.float32)
        n_teachers = m if self.teacher_weights is None else len(self.teacher_weights)
        self.teacher_names = teacher_names or [str(j) for j in range(n_teachers)]
        if len(self.teacher_names) != n_teachers:
            raise ValueError(f"{len(self.teacher_names)} teacher names for {n_teachers} teachers: give one name per teacher")
        self.objective_names = objective_names or (self.teacher_names if n_teachers == m else [str(j) for j in range(m)])
        if len(self.objective_names) != m:
            raise ValueError(f"{len(self.objective_names)} objective names for a {m}-dim reward: give one per component")
        self.ref_point = None if ref_point is None else np.asarray(ref_point, dtype=np.float64)
        if self.ref_point is not None and len(self.ref_point) != n_teachers:
            raise ValueError(f"ref_point has {len(self.ref_point)} entries, expected {n_teachers} (one per teacher)")

    def make_logger(self, name: str | None) -> Logger:
        """An SB3 logger: the population's (``name`` None, ``log_dir/progress.csv``) or a member's (``log_dir/name``).

        :param name: the sub-folder, or None
        """
        if self.log_dir is None:
            outputs: list[Any] = [HumanOutputFormat(sys.stdout)] if self.verbose and name is None else []
            return Logger(folder=None, output_formats=outputs)
        folder = self.log_dir if name is None else self.log_dir / name
        formats = self.log_formats if name is None else [f for f in self.log_formats if f != "stdout"]
        logger = configure(str(folder), [f for f in formats if f != "csv"])
        if "csv" in formats:
            # SB3's CSV writer truncates progress.csv; a resumed run must keep the rows written before the crash.
            logger.output_formats.append(ResumableCSVOutputFormat(folder / "progress.csv"))
        return logger

    def evaluate(
        self, members: Sequence[Any], weights: np.ndarray, reward_function: TransitionReward, num_timesteps: int,
        iteration: int,
    ) -> list[MemberEvaluation]:  # fmt: skip
        """Evaluate every member; offer each to the Pareto archive (on discounted learned returns, as MORL/D).

        :param members: the members (anything with ``predict`` and ``policy``)
        :param weights: (N, m) their weights
        :param reward_function: the reward they optimise
        :param num_timesteps: the population's env steps (archived with each entry)
        :param iteration: the population's iteration (seeds the episodes)
        """
        start = time.perf_counter()
        self.evaluations = [
            evaluate_member(
                member, self.eval_env, reward_function, self.eval_episodes, self.gamma, self.teacher_weights, weights[i],
                seed=self.seed + 10_000 + iteration,
            )
            for i, member in enumerate(members)
        ]  # fmt: skip
        for i, (member, evaluation) in enumerate(zip(members, self.evaluations)):
            self.archive.add(evaluation.learned_discounted, member.policy, weights[i], i, num_timesteps, evaluation.episodes)
        self.eval_seconds += time.perf_counter() - start
        return self.evaluations

    def learned_front(self) -> np.ndarray:
        """(N, m) members' discounted learned returns at the last evaluation."""
        return np.stack([e.learned_discounted for e in self.evaluations])

    def evaluate_archive(self, member: Any, reward_function: TransitionReward, episodes: int | None = None) -> dict[str, Any]:
        """Re-play every archived policy on fresh episodes: the set MORL/D returns, as morl-baselines reports it.

        The archive was chosen on learned returns (the agent never sees the ground truth); here each archived policy is
        loaded into ``member`` (restored afterwards) and played for fresh deterministic episodes. Their learned returns
        are always reported; with scripted teachers (``teacher_weights`` known) the teachers' true utilities score the
        front, for the report only; with human teachers the learned returns are the front (``front_returns``). The
        result is cached until the archive, the reward version or the episodes change.

        :param member: a member whose policy class matches the archived parameters
        :param reward_function: the learned vector reward (for the learned returns)
        :param episodes: episodes per policy (default: ``eval_episodes``)
        :return: ``front`` (one row per entry: true teacher returns, or learned returns), ``front_returns``
            (``"true"`` or ``"learned"``), ``front_discounted``, ``learned_front`` (undiscounted learned returns),
            ``native_front`` (undiscounted native vector returns, for reporting), ``weights``, ``steps``, ``members``,
            ``episodes``, ``success_rate`` (mean over the policies; None where the env reports no success),
            ``replay_seconds`` and the front metrics (hypervolume only for true returns: the reference point is in
            teacher-utility units); empty without an archive
        """
        if len(self.archive) == 0:
            return {}
        episodes = int(episodes or self.eval_episodes)
        key = (
            tuple(id(entry) for entry in self.archive.entries), getattr(reward_function, "version", None), episodes,
            None if self.teacher_weights is None else np.asarray(self.teacher_weights).tobytes(),
        )  # fmt: skip
        if self.archive_replay is not None and self.archive_replay[0] == key:
            return self.archive_replay[1]
        start = time.perf_counter()
        saved = {name: value.clone() for name, value in member.policy.state_dict().items()}
        replays = []
        try:
            for entry in self.archive.entries:
                member.policy.load_state_dict(entry.policy_state)
                replays.append(
                    evaluate_member(
                        member,
                        self.eval_env,
                        reward_function,
                        episodes,
                        self.gamma,
                        self.teacher_weights,
                        entry.weight,
                        seed=self.seed + 20_000,
                    )  # fmt: skip
                )
        finally:
            member.policy.load_state_dict(saved)
        learned = np.stack([replay.learned_return for replay in replays])
        true = self.teacher_weights is not None
        front = np.stack([replay.teacher_return for replay in replays]) if true else learned  # type: ignore[misc]  # true: every replay has ground-truth returns
        discounted = (
            np.stack([replay.teacher_discounted for replay in replays])  # type: ignore[misc]  # true: every replay has ground-truth returns
            if true
            else np.stack([replay.learned_discounted for replay in replays])
        )
        out: dict[str, Any] = {
            "front": front.tolist(),
            "front_returns": "true" if true else "learned",
            "front_discounted": discounted.tolist(),
            "learned_front": learned.tolist(),
            "native_front": [replay.native_return.tolist() for replay in replays],
            "native_front_discounted": [replay.native_discounted.tolist() for replay in replays],
            "weights": [np.asarray(entry.weight).tolist() for entry in self.archive.entries],
            "steps": [int(entry.step) for entry in self.archive.entries],
            "members": [int(entry.member) for entry in self.archive.entries],
            "episodes": episodes,
        }
        out.update(front_metrics(front, self.ref_point if true else None))
        if true and self.ref_point is not None:
            out["hypervolume_discounted"] = front_metrics(discounted, self.ref_point)["hypervolume"]
        rates = [replay.success_rate for replay in replays if replay.success_rate is not None]
        out["success_rate"] = float(np.mean(rates)) if rates else None
        out["replay_seconds"] = time.perf_counter() - start
        self.archive_replay = (key, out)
        return out

    def refresh_archive(self, reward_function: TransitionReward) -> int:
        """Rescore the Pareto archive under the current vector reward (after every reward-model update), so that PSA
        compares members with archived policies under the same rewards.

        :param reward_function: the updated reward
        :return: the entries kept
        """

        def score(entry: Any) -> np.ndarray:
            rewards = [learned_rewards(reward_function, episode, entry.weight) for episode in entry.episodes]
            return np.mean(np.stack([discounted_return(r, self.gamma) for r in rewards]), axis=0)

        return self.archive.rescore(score)

    def report(self, weights: np.ndarray, num_timesteps: int) -> dict[str, Any]:
        """The last evaluation as plain numbers: ground-truth front and its metrics (when teacher weights are known).

        :param weights: (N, m) the members' weights
        :param num_timesteps: the population's env steps
        """
        out: dict[str, Any] = {"env_steps": num_timesteps, "weights": weights.tolist()}
        if not self.evaluations:
            return out
        out["learned_front"] = self.learned_front().tolist()
        out["native_front"] = [e.native_return.tolist() for e in self.evaluations]  # reporting only, as the front
        out["native_front_discounted"] = [e.native_discounted.tolist() for e in self.evaluations]
        if self.teacher_weights is not None:
            front = np.stack([e.teacher_return for e in self.evaluations])  # type: ignore[misc]  # with teacher weights every evaluation has ground-truth returns
            discounted = np.stack([e.teacher_discounted for e in self.evaluations])  # type: ignore[misc]  # with teacher weights every evaluation has ground-truth returns
            out["front"] = front.tolist()
            out["front_discounted"] = discounted.tolist()
            out.update(front_metrics(front, self.ref_point))
            if self.ref_point is not None:
                out["hypervolume_discounted"] = front_metrics(discounted, self.ref_point)["hypervolume"]
            out["non_dominated"] = non_dominated_mask(front).tolist()
        rates = [e.success_rate for e in self.evaluations if e.success_rate is not None]
        if rates:
            out["success_rate"] = float(np.mean(rates))
        return out

    def log(
        self,
        weights: np.ndarray,
        num_timesteps: int,
        iteration: int,
        member_steps: list[tuple[int, int]] | None = None,
        timings: dict[str, float] | None = None,
    ) -> None:
        """Record the last evaluation through the SB3 logger and dump it.

        :param weights: (N, m) the members' weights
        :param num_timesteps: the population's env steps
        :param iteration: the population's iteration
        :param member_steps: each member's own env steps and gradient steps so far, logged per member (how an engine
            spreads its experience and updates over the members)
        :param timings: seconds spent so far by stage (``train_seconds``, ``eval_seconds``), logged as ``time/<key>``
        """
        logger = self.logger
        logger.record("population/env_steps", num_timesteps)
        logger.record("population/iteration", iteration)
        logger.record("population/archive_size", len(self.archive))
        for key, seconds in (timings or {}).items():
            logger.record(f"time/{key}", float(seconds))
        for i, (own_steps, gradient_steps) in enumerate(member_steps or []):
            logger.record(f"train/member_{i}/own_env_steps", own_steps)
            logger.record(f"train/member_{i}/gradient_steps", gradient_steps)
        for i, evaluation in enumerate(self.evaluations):
            for j, name in enumerate(self.objective_names):
                logger.record(f"eval/member_{i}/learned_return_{name}", float(evaluation.learned_return[j]))
                logger.record(f"eval/member_{i}/weight_{name}", float(weights[i, j]))
            if evaluation.teacher_return is not None:  # reporting only: the member's true teacher returns
                for j, name in enumerate(self.teacher_names):
                    logger.record(f"validation/member_{i}/gt_teacher_{name}_return", float(evaluation.teacher_return[j]))
        report = self.report(weights, num_timesteps)
        if "front" in report:
            front = np.asarray(report["front"])
            for j, name in enumerate(self.teacher_names):
                logger.record(f"validation/gt_teacher_{name}_return", float(front[:, j].max()))
                logger.record(f"validation/gt_teacher_{name}_return_mean", float(front[:, j].mean()))
            for key in REPORTED_KEYS:
                if key in report:
                    logger.record(f"validation/{key}", report[key])
        if self.on_log is not None:
            self.on_log(logger)
        logger.dump(num_timesteps)


__all__ = ["FrontReporter"]
