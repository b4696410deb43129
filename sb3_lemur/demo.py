"""Reward-learning demo: two scripted teachers who disagree label random-policy segments; one reward model per teacher.

    python -m sb3_lemur.demo [--env mo-two-goal-point-v0] [--queries 200] [-f logs/demo] [--seed 0]

It prints, per teacher, how well the learned utility ranks held-out transitions (Spearman against the teacher's
ground-truth utility, which the learner never saw), and where the labels and models were written.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch as th

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_vec_env
from sb3_lemur.metrics import per_state_correlations
from sb3_lemur.preferences import ScriptedTeacher, TeacherPanel
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.settings import RewardModelConfig

DEMO_TEACHERS = {
    "mo-two-goal-point-v0": {"A": [0.8, 0.2], "B": [0.2, 0.8]},
    "mo-halfcheetah-v5": {"A": [0.6, 0.4], "B": [0.4, 0.6]},
}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description="sb3-lemur reward-learning demo")
    parser.add_argument("--env", default="mo-two-goal-point-v0", choices=sorted(DEMO_TEACHERS))
    parser.add_argument("--queries", type=int, default=200, help="queries per teacher")
    parser.add_argument("--segment-length", type=int, default=25)
    parser.add_argument("--buffer-steps", type=int, default=20_000)
    parser.add_argument("--epochs", type=int, default=50)
    parser.add_argument("-f", "--log-folder", default="logs/demo")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    th.manual_seed(args.seed)
    out = Path(args.log_folder)
    env = make_vec_env(args.env, 1, seed=args.seed)
    buffer = RelabelingReplayBuffer(args.buffer_steps, env.observation_space, env.action_space, device="cpu")
    collect_random(buffer, env, args.buffer_steps, seed=args.seed)
    heldout_env = make_vec_env(args.env, 1, seed=args.seed + 1)
    heldout = RelabelingReplayBuffer(5_000, env.observation_space, env.action_space, device="cpu")
    collect_random(heldout, heldout_env, 5_000, seed=args.seed + 1)

    teachers = TeacherPanel(
        ScriptedTeacher(n, w, seed=args.seed + i) for i, (n, w) in enumerate(DEMO_TEACHERS[args.env].items())
    )
    learner = PreferenceRewardLearner(
        teachers,
        env.observation_space,
        env.action_space,
        out / "preferences",
        RewardModelConfig(learning_rate=1e-3),
        segment_length=args.segment_length,
        seed=args.seed,
    )
    reports = learner.collect(buffer, args.queries, step=0)
    fits = learner.update(epochs=args.epochs)
    learner.vector_reward.save(out / "reward_models")

    obs, act, nxt = (th.as_tensor(a[:, 0]) for a in (heldout.observations, heldout.actions, heldout.next_observations))
    predicted = learner.vector_reward(obs, act, nxt).numpy()
    summary: dict = {"env": args.env, "queries_per_teacher": args.queries, "teachers": {}}
    for j, name in enumerate(learner.teacher_names):
        true = heldout.native_rewards[:, 0] @ np.asarray(teachers[name].anchor)
        corr = per_state_correlations(predicted[:, j], true)
        summary["teachers"][name] = {
            "anchor": [round(float(x), 4) for x in teachers[name].anchor],
            "labels": reports[name].total,
            "train_accuracy": round(fits[name].accuracy, 3),
            "heldout_spearman": round(corr["spearman"], 3),
        }
        print(
            f"teacher {name} {summary['teachers'][name]['anchor']}: {reports[name].total} labels, "
            f"held-out Spearman {corr['spearman']:.3f} (train accuracy {fits[name].accuracy:.3f})"
        )
    print(f"preference datasets: {out / 'preferences'}\nreward models: {out / 'reward_models'}")
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
