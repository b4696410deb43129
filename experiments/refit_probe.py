"""Would another reward-model setting, fitted on the labels a run collected, rank running above keeping still?

``python experiments/refit_probe.py RUN_DIR ORACLE_RUN_DIR [--set weight_decay=1e-3 ...] [--epochs 100] [--seeds 0 1]``

The learned-return probe (``experiments/learned_return_probe.py``) asks a run's final reward models whether keeping
still (zero action) is worth less than the Oracle's running policy. When it fails, the labels or the model may be the
cause. This refits each teacher's model from scratch on all of the run's labels (its label log, as written during the
run), once per ``--set`` group (reward-model keys, e.g. ``weight_decay=1e-3``; no group: the run's own settings) and
seed, and plays the probe's policies (keeping still, uniformly random, the Oracle run's policy for each teacher's
one-hot weight, and the run's own policy for it) under each refitted model. The labels stay the run's: only the model
and its fit change.

The last line is one JSON object: per setting, seed and teacher, the learned returns of the policies, and whether the
running policy is above keeping still.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml

from sb3_lemur.algorithms import load_run
from sb3_lemur.env_util import make_mo_env
from sb3_lemur.morld.evaluation import learned_rewards, play_episodes
from sb3_lemur.reward_models import TeacherRewardModel, VectorRewardModel
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.training import PreferenceTrainer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learned_return_probe import archived_policy  # noqa: E402

RUNNING = "oracle_member_for_{}"
OWN = "own_policy_for_{}"


def parse_setting(text: str) -> dict[str, Any]:
    """``"weight_decay=1e-3,epochs_first=200"`` -> ``{"weight_decay": 0.001, "epochs_first": 200}`` (YAML values)."""
    out: dict[str, Any] = {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        out[key.strip()] = yaml.safe_load(value)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", help="a LEMUR run with a checkpoint and its label logs")
    parser.add_argument("oracle_run_dir", help="an Oracle run on the same env (its policies run)")
    parser.add_argument("--set", dest="settings", action="append", default=[], help="reward-model keys, k=v,k=v")
    parser.add_argument("--epochs", type=int, default=100, help="epochs of the one fit on all labels")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--episodes", type=int, default=2)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    run = load_run(args.run_dir, log_formats=["csv"], verbose=0)
    oracle = load_run(args.oracle_run_dir, log_formats=["csv"], verbose=0)
    learner = run.learner
    teacher_weights = run.ground_truth_weights(run.num_timesteps)
    if learner is None or teacher_weights is None:
        raise SystemExit(f"error: {args.run_dir}: the refit needs a run that learned from scripted teachers' labels")
    names = list(learner.teacher_names)
    space = run.eval_env.action_space
    rng = np.random.default_rng(1000)
    policies = {
        "still": lambda obs: np.zeros(space.shape, dtype=np.float32),
        "random": lambda obs: np.asarray(rng.uniform(space.low, space.high), dtype=np.float32),
    }
    for i, name in enumerate(names):
        weight = np.eye(len(names))[i]
        policies[RUNNING.format(name)] = archived_policy(oracle, weight)
        # The run's own policy for the same weight: on the data its labels were cut from (the Oracle's may run faster).
        policies[OWN.format(name)] = archived_policy(run, weight)
    env = make_mo_env(run.env_id)
    episodes = {label: play_episodes(policy, env, args.episodes, 1000) for label, policy in policies.items()}
    env.close()
    true = {
        label: (np.mean([(ep.native_rewards.astype(np.float64) @ teacher_weights.T).sum(0) for ep in eps], axis=0))
        for label, eps in episodes.items()
    }
    data = {name: learner.channels[name].training_data(None) for name in names}
    results: dict[str, Any] = {"run_dir": str(args.run_dir), "labels": {n: len(d) for n, d in data.items()},
                               "true": {k: v.tolist() for k, v in true.items()}, "settings": {}}  # fmt: skip
    for text in args.settings or [""]:
        overrides = parse_setting(text)
        per_seed = []
        for seed in args.seeds:
            models = []
            for name in names:
                base = learner.model(name)
                config = RewardModelConfig(**{**asdict(base.config), **overrides})
                th.manual_seed(seed)
                model = TeacherRewardModel.from_spaces(
                    run.eval_env.observation_space, space, base.anchor.cpu().numpy(), config, teacher_name=name
                )
                PreferenceTrainer(model, np.random.default_rng(seed)).fit(data[name], args.epochs)
                model.eval()
                models.append(model)
            vector = VectorRewardModel(models)
            learned = {
                label: np.mean([learned_rewards(vector, ep).sum(0) for ep in eps], axis=0).tolist()
                for label, eps in episodes.items()
            }
            above = {
                name: bool(learned[RUNNING.format(name)][i] > learned["still"][i])
                for i, name in enumerate(names)
                if true[RUNNING.format(name)][i] > true["still"][i]
            }
            per_seed.append({"seed": seed, "learned": learned, "running_above_still": above})
            print(text or "(the run's settings)", seed, {k: [round(x, 1) for x in v] for k, v in learned.items()}, above,
                  flush=True)  # fmt: skip
        results["settings"][text or "run"] = per_seed
    print(json.dumps(results))
    return results


if __name__ == "__main__":
    main()
