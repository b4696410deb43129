"""Does a run's learned reward prefer keeping still to running? A probe of its final reward models.

``python experiments/learned_return_probe.py RUN_DIR ORACLE_RUN_DIR [--episodes N]``

Plays N episodes each of six policies on a fresh env: keeping still (zero action), uniformly random, the Oracle run's
archived policies chosen for each teacher (weights (1, 0) and (0, 1)), and the run's own archived policies chosen for
the same weights. For each policy it prints, per teacher,
the mean ground-truth return (the teacher's utility of the native reward vector) and the mean return under the run's
learned reward model for that teacher. Where a teacher's learned return of keeping still is above that of the
Oracle's running policies while its true return is far below, the learned reward steers the members to keep still.
The run's own policies tell whether the learned reward still ranks what the run itself found above keeping still: a
reward can value the behaviour in the states its labels were cut from and not in the Oracle's (say, a hand parked
where the labelled segments never held a closed drawer).
The last line is one JSON object. Both runs need their checkpoints (``evaluate`` loads them the same way).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_lemur.algorithms import load_run
from sb3_lemur.env_util import make_mo_env
from sb3_lemur.morld.evaluation import learned_rewards, play_episodes


def archived_policy(run: Any, weight: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The run's archived policy chosen for ``weight`` (its policy set), as a deterministic policy."""
    return lambda obs: np.asarray(run.predict(obs, weight=weight)[0])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", help="a LEMUR (or Utilitarian) run with a checkpoint")
    parser.add_argument("oracle_run_dir", help="an Oracle run on the same env, whose members give the running policies")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args(argv)
    run = load_run(args.run_dir, log_formats=["csv"], verbose=0)
    oracle = load_run(args.oracle_run_dir, log_formats=["csv"], verbose=0)
    env_id = run.env_id
    space = run.eval_env.action_space
    teacher_weights = run.ground_truth_weights(run.num_timesteps)  # (m, d): what the reports score returns by
    if not isinstance(space, gym.spaces.Box) or teacher_weights is None:
        raise SystemExit(f"error: {args.run_dir}: the probe needs a Box action space and scripted teachers")
    low, high = np.asarray(space.low), np.asarray(space.high)
    rng = np.random.default_rng(args.seed)
    m = len(run.active)
    policies: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        "still": lambda obs: np.zeros(low.shape, dtype=np.float32),
        "random": lambda obs: np.asarray(rng.uniform(low, high), dtype=np.float32),
    }
    for i, name in enumerate(run.active):
        weight = np.eye(m)[i]
        policies[f"oracle_member_for_{name}"] = archived_policy(oracle, weight)
        policies[f"own_policy_for_{name}"] = archived_policy(run, weight)
    reward = run.source.reward
    columns = [reward.teacher_names.index(name) for name in run.active]
    env = make_mo_env(env_id)
    table: dict[str, dict[str, dict[str, float]]] = {}
    for label, policy in policies.items():
        episodes = play_episodes(policy, env, args.episodes, args.seed)
        true = np.mean([(ep.native_rewards.astype(np.float64) @ teacher_weights.T).sum(0) for ep in episodes], axis=0)
        learned = np.mean([learned_rewards(reward, ep)[:, columns].sum(0) for ep in episodes], axis=0)
        table[label] = {n: {"true": float(true[i]), "learned": float(learned[i])} for i, n in enumerate(run.active)}
        print(label, {n: f"true {v['true']:.1f}, learned {v['learned']:.1f}" for n, v in table[label].items()})
    env.close()
    result = {"run_dir": str(args.run_dir), "oracle_run_dir": str(args.oracle_run_dir), "episodes": args.episodes,
              "returns": table}  # fmt: skip
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
