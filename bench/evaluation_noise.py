"""How noisy is one evaluation of a run's final members? Re-evaluate them on fresh episodes, several times.

A population's learning curves and hypervolume come from ``eval_episodes`` deterministic episodes per member and
evaluation (5 in the MO-Hopper runs). On an env that ends early a member's teacher return varies a lot from episode to
episode (a fall ends it), so the best member's return, a maximum over members of such means, swings between
evaluations even when no member changes. This bench loads the final members of a finished run (its newest intact
checkpoint) and evaluates each ``--repeats`` times on ``--episodes`` fresh episodes (other seeds than the run's),
then reports, per member, the mean and spread of those evaluations, and the spread of the best member's return.

    python bench/evaluation_noise.py RUN_DIR [--episodes 5] [--repeats 6]

Prints one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch as th
import yaml
from stable_baselines3 import SAC

from sb3_lemur.env_util import make_mo_env
from sb3_lemur.morld.evaluation import run_episodes
from sb3_lemur.run_store import RunStore


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=5, help="episodes per evaluation (the run's eval_episodes)")
    parser.add_argument("--repeats", type=int, default=6, help="evaluations per member")
    parser.add_argument("--seed", type=int, default=10_000, help="seed of the first evaluation episode")
    args = parser.parse_args()
    th.set_num_threads(1)
    run = json.loads((args.run_dir / "results.json").read_text())
    teachers = {t["name"]: t["weights"] for t in yaml.safe_load((args.run_dir / "config.yml").read_text())["teachers"]}
    names = list(run["teacher_names"])
    teacher_weights = np.asarray([teachers[name] for name in names], dtype=np.float64)
    checkpoint = RunStore(args.run_dir).newest_intact()
    members = sorted((checkpoint / "population").glob("member_*.zip"), key=lambda p: int(p.stem.split("_")[1]))
    env = make_mo_env(run["env"])
    # (repeats, members, teachers): each evaluation's mean teacher return over its episodes
    returns = np.zeros((args.repeats, len(members), len(names)))
    lengths = []
    for i, path in enumerate(members):
        model = SAC.load(path, device="cpu")
        for r in range(args.repeats):
            episodes = run_episodes(model, env, args.episodes, seed=args.seed + 1000 * r)
            returns[r, i] = np.mean([e.native_rewards.sum(0) @ teacher_weights.T for e in episodes], axis=0)
            lengths += [len(e.native_rewards) for e in episodes]
    env.close()
    out: dict = {"run_dir": str(args.run_dir), "episodes": args.episodes, "repeats": args.repeats, "members": {}}
    for i in range(len(members)):
        out["members"][str(i)] = {
            name: {"mean": float(returns[:, i, j].mean()), "std": float(returns[:, i, j].std(ddof=1))}
            for j, name in enumerate(names)
        }
    for j, name in enumerate(names):
        best = returns[:, :, j].max(axis=1)  # the best member's return in each evaluation
        out[f"best_{name}"] = {
            "per_evaluation": [round(float(b), 1) for b in best],
            "min": float(best.min()),
            "max": float(best.max()),
            "best_member_mean_over_evaluations": float(returns[:, :, j].mean(axis=0).max()),
        }
    out["episode_length"] = {"median": float(np.median(lengths)), "min": int(min(lengths)), "max": int(max(lengths))}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
