"""How long one run takes at a budget, from a short run at the same config: CPU seconds per stage, extrapolated.

    python bench/paper_budget_time.py --env mo-lunar-lander-v3 [--algo lemur] [--explorer-steps 2000]
        [--morl-steps 3000] [--target-explorer 50000] [--target-morl 100000] [-params key:value ...]

Runs ``--algo`` on the env's zoo block (plus ``-params``) for ``--explorer-steps`` + ``--morl-steps`` env steps on one
torch thread, timing each stage in CPU seconds of this process (``time.process_time``: one core's time, whatever else
the machine runs): pre-training, each feedback session's queries and reward-model fit, the members' collection and
training, the evaluations. The target budget (``--target-*`` and the config's own sessions, M and epochs, with any
``-params`` applied to it too) is then estimated stage by stage: pre-training and MORL steps at the measured CPU per
step; fits at the measured CPU per label-epoch times the target's label-epochs (the first session's ``epochs_first``
on M labels, each later one ``epochs_update`` on every label so far); one evaluation per turn at the measured CPU per
evaluation step, with episodes as long as measured and, as a bound, as long as the env's horizon. Prints one JSON
object on its last line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch as th

import sb3_lemur.lemur as lemur_module
from sb3_lemur.config import load_zoo_config
from sb3_lemur.lemur import LEMUR
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.morld.reporting import FrontReporter
from sb3_lemur.reward_learner import PreferenceRewardLearner

SECONDS: dict[str, float] = defaultdict(float)
CALLS: dict[str, int] = defaultdict(int)


def timed(name: str, function: Callable[..., Any]) -> Callable[..., Any]:
    """``function`` that adds its CPU seconds to ``SECONDS[name]``."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            SECONDS[name] += time.process_time() - start
            CALLS[name] += 1

    return wrapper


def label_epochs(sessions: int, per_session: int, epochs_first: int, epochs_update: int) -> int:
    """Labels times epochs over a run's fits, per teacher: ``epochs_first`` on the first session's labels, then
    ``epochs_update`` on every label so far after each later session.

    :param sessions: feedback sessions
    :param per_session: M
    :param epochs_first: epochs of the first fit
    :param epochs_update: epochs of each later fit
    """
    return epochs_first * per_session + sum(epochs_update * per_session * k for k in range(2, sessions + 1))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", required=True)
    parser.add_argument("--algo", default="lemur", choices=["lemur", "oracle"])
    parser.add_argument("--explorer-steps", type=int, default=2000)
    parser.add_argument("--morl-steps", type=int, default=3000)
    parser.add_argument("--target-explorer", type=int, default=None, help="default: the config's explorer_steps")
    parser.add_argument("--target-morl", type=int, default=None, help="default: the config's n_timesteps")
    parser.add_argument("-params", nargs="*", default=[], help="overrides of the measured run and of the target")
    args = parser.parse_args(argv)
    th.set_num_threads(1)

    target = load_zoo_config("lemur", args.env, overrides=list(args.params))
    short = [f"explorer_steps:{args.explorer_steps}", f"n_timesteps:{args.morl_steps}", "checkpoint_freq:0"]
    measured = load_zoo_config("lemur", args.env, overrides=[*args.params, *short])
    lemur_module.pretrain = timed("pretraining", lemur_module.pretrain)
    PreferenceRewardLearner.collect = timed("queries", PreferenceRewardLearner.collect)  # type: ignore[method-assign]
    PreferenceRewardLearner.update = timed("fits", PreferenceRewardLearner.update)  # type: ignore[method-assign]
    MORLDPopulation._collect_and_train = timed("morl_training", MORLDPopulation._collect_and_train)  # type: ignore[method-assign]
    FrontReporter.evaluate = timed("evaluation", FrontReporter.evaluate)  # type: ignore[method-assign]
    FrontReporter.evaluate_archive = timed("archive_replay", FrontReporter.evaluate_archive)  # type: ignore[method-assign]

    start_cpu, start_wall = time.process_time(), time.perf_counter()
    with tempfile.TemporaryDirectory() as run_dir:
        run = LEMUR(args.env, measured, run_dir=run_dir, seed=0, oracle=args.algo == "oracle", verbose=0)
        run.learn()
        population = run.population
        # The last evaluation's episodes (each evaluation keeps only its own): their mean length stands for all.
        last_steps = sum(len(e.observations) for ev in population.evaluations for e in ev.episodes)
        last_episodes = sum(len(ev.episodes) for ev in population.evaluations)
        eval_episodes = last_episodes * CALLS["evaluation"]
        eval_steps = round(last_steps / max(1, last_episodes) * eval_episodes)
        labels = dict(run.queries_used())
        morl_steps = run.num_timesteps
    total_cpu, total_wall = time.process_time() - start_cpu, time.perf_counter() - start_wall

    horizon = run.eval_env.spec.max_episode_steps if run.eval_env.spec is not None else None
    per_label_epoch = None
    n_labels = sum(labels.values())
    if args.algo == "lemur" and n_labels:
        # The measured run's fits: the first on M labels per teacher with epochs_first, later ones on all labels so far.
        sessions = max(1, CALLS["fits"])
        m = measured.queries_per_session
        done = label_epochs(sessions, m, measured.reward_model.epochs_first, measured.reward_model.epochs_update) * len(labels)
        per_label_epoch = SECONDS["fits"] / done
    target_explorer = args.target_explorer if args.target_explorer is not None else target.explorer_steps
    target_morl = args.target_morl if args.target_morl is not None else target.n_timesteps
    target_sessions = min(
        math.ceil(target.total_queries / target.queries_per_session),
        len(target.feedback_steps) if target.feedback_steps else math.floor((target_morl - 1) / target.feedback_interval) + 1,
    )
    turns = math.ceil(target_morl / target.population.exchange_every)
    per_eval_step = SECONDS["evaluation"] / max(1, eval_steps)
    episodes_per_eval = target.eval_episodes * target.population.pop_size
    estimate = {
        "pretraining": SECONDS["pretraining"] / max(1, args.explorer_steps) * target_explorer,
        "morl_training": SECONDS["morl_training"] / max(1, morl_steps) * target_morl,
        "fits": 0.0 if per_label_epoch is None else per_label_epoch * len(labels) * label_epochs(
            target_sessions, target.queries_per_session, target.reward_model.epochs_first, target.reward_model.epochs_update
        ),
        "queries": 0.0 if args.algo == "oracle" else SECONDS["queries"] / max(1, CALLS["fits"]) * target_sessions,
        "evaluation": per_eval_step * turns * episodes_per_eval * (eval_steps / max(1, eval_episodes)),
    }  # fmt: skip
    bound = dict(estimate, evaluation=per_eval_step * turns * episodes_per_eval * (horizon or 0))
    out = {
        "env": args.env,
        "algo": args.algo,
        "measured": {
            "explorer_steps": args.explorer_steps,
            "morl_steps": morl_steps,
            "labels": labels,
            "cpu_s": round(total_cpu, 1),
            "wall_s": round(total_wall, 1),
            "stage_cpu_s": {k: round(v, 2) for k, v in SECONDS.items()},
            "other_cpu_s": round(total_cpu - sum(SECONDS.values()), 1),
            "stage_calls": dict(CALLS),
            "pretraining_steps_per_cpu_s": round(args.explorer_steps / max(1e-9, SECONDS["pretraining"]), 1),
            "morl_steps_per_cpu_s": round(morl_steps / max(1e-9, SECONDS["morl_training"]), 1),
            "eval_steps_per_cpu_s": round(eval_steps / max(1e-9, SECONDS["evaluation"]), 1),
            "mean_eval_episode_steps": round(eval_steps / max(1, eval_episodes), 1),
            "fit_cpu_s_per_label_epoch": per_label_epoch,
        },
        "target": {
            "explorer_steps": target_explorer,
            "morl_steps": target_morl,
            "sessions": target_sessions,
            "queries_per_session": target.queries_per_session,
            "turns": turns,
            "episodes_per_evaluation": episodes_per_eval,
        },
        "estimate_cpu_s": {k: round(v) for k, v in estimate.items()},
        "estimate_cpu_h": round(sum(estimate.values()) / 3600, 2),
        "estimate_cpu_h_episodes_at_horizon": round(sum(bound.values()) / 3600, 2),
    }
    print(json.dumps(out), flush=True)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
