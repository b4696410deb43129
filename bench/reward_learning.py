"""Reward learning benchmark: scripted teachers label random-policy segments, per-teacher models are fitted, and the
learned utilities are scored against the ground truth on held-out states.

    python bench/reward_learning.py [--env mo-halfcheetah-v5] [--queries 300] [--variants default,paper,...]

Prints one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np
import torch as th

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_vec_env
from sb3_lemur.metrics import per_state_correlations
from sb3_lemur.preferences import ScriptedTeacher, TeacherPanel
from sb3_lemur.preferences.query_sampling import make_query_sampler
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.config import RewardModelConfig

PAPER_TEACHERS = {"mo-halfcheetah-v5": {"A": [0.6, 0.4], "B": [0.4, 0.6]}}
VARIANTS = {
    "default": {},  # weight-conditioned, (s, a, s', w), normalised inputs
    "paper": {"use_next_obs": False},  # the paper's (s, a, w) inputs
    "no_normalization": {"normalize_inputs": False},
    "ensemble": {"kind": "ensemble"},  # 3 unconditioned MLPs (the paper's ablation)
}
SATURATED_LOGIT = 10.0  # |R1 - R0| above this: sigmoid'(x) < 5e-5, the pair gives almost no gradient


def fill(env_id: str, steps: int, seed: int) -> RelabelingReplayBuffer:
    env = make_vec_env(env_id, 1, seed=seed)
    buffer = RelabelingReplayBuffer(steps, env.observation_space, env.action_space, device="cpu")
    collect_random(buffer, env, steps, seed=seed)
    env.close()
    return buffer


def saturated_fraction(learner: PreferenceRewardLearner) -> float:
    """Fraction of labelled pairs whose summed-logit difference |R1 - R0| is saturated (gives almost no gradient)."""
    fractions = []
    for name in learner.teacher_names:
        model, data = learner.model(name), learner.datasets[name]
        if model.config.normalize_inputs:
            model.fit_normalizer(
                np.concatenate([data.observations0, data.observations1]), np.concatenate([data.actions0, data.actions1])
            )
        with th.no_grad():
            r0 = model.segment_returns(
                *(th.as_tensor(a) for a in (data.observations0, data.actions0, data.next_observations0))
            )
            r1 = model.segment_returns(
                *(th.as_tensor(a) for a in (data.observations1, data.actions1, data.next_observations1))
            )
        fractions.append(float(((r1 - r0).abs() > SATURATED_LOGIT).float().mean()))
    return float(np.mean(fractions))


def run_variant(
    args: argparse.Namespace, overrides: dict, buffer: RelabelingReplayBuffer, heldout: RelabelingReplayBuffer
) -> dict:
    teachers = TeacherPanel(
        ScriptedTeacher(name, w, seed=args.seed + i) for i, (name, w) in enumerate(PAPER_TEACHERS[args.env].items())
    )
    config = RewardModelConfig(learning_rate=args.lr, **overrides)
    with tempfile.TemporaryDirectory() as data_dir:
        learner = PreferenceRewardLearner(
            teachers,
            buffer.observation_space,
            buffer.action_space,
            data_dir,
            config,
            args.segment_length,
            make_query_sampler(args.sampler),
            seed=args.seed,
        )
        learner.collect(buffer, args.queries, step=0)
        saturation = saturated_fraction(learner)
        start = time.perf_counter()
        fits = learner.update(epochs=args.epochs)
        fit_seconds = time.perf_counter() - start
        trained_saturation = saturated_fraction(learner)
    n = heldout.size()
    obs, act, nxt = (th.as_tensor(a[:n, 0]) for a in (heldout.observations, heldout.actions, heldout.next_observations))
    predicted = learner.vector_reward(obs, act, nxt).numpy()
    per_teacher = {}
    for j, name in enumerate(learner.teacher_names):
        true = heldout.native_rewards[:n, 0] @ np.asarray(teachers[name].anchor)
        per_teacher[name] = {**per_state_correlations(predicted[:, j], true), "train_accuracy": fits[name].accuracy}
    return {
        "spearman": float(np.mean([v["spearman"] for v in per_teacher.values()])),
        "pearson": float(np.mean([v["pearson"] for v in per_teacher.values()])),
        "fit_seconds": fit_seconds,
        "saturated_fraction_initial": saturation,
        "saturated_fraction_trained": trained_saturation,
        "per_teacher": per_teacher,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="mo-halfcheetah-v5", choices=sorted(PAPER_TEACHERS))
    parser.add_argument("--queries", type=int, default=300, help="queries per teacher")
    parser.add_argument("--segment-length", type=int, default=50)
    parser.add_argument("--epochs", type=int, default=100)
    parser.add_argument("--lr", type=float, default=2.5e-4, help="reward learning rate (the paper's MO-Cheetah value)")
    parser.add_argument("--buffer-steps", type=int, default=50_000, help="random-policy transitions to query from")
    parser.add_argument("--heldout-steps", type=int, default=10_000, help="held-out random-policy transitions to score on")
    parser.add_argument("--sampler", default="uniform", choices=["uniform", "entropy"])
    parser.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated subset of {list(VARIANTS)}")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    th.manual_seed(args.seed)
    buffer = fill(args.env, args.buffer_steps, args.seed)
    heldout = fill(args.env, args.heldout_steps, args.seed + 1000)
    results = {}
    for name in args.variants.split(","):
        results[name] = run_variant(args, VARIANTS[name], buffer, heldout)
        print(f"{name}: {json.dumps(results[name])}", flush=True)
    main_variant = "default" if "default" in results else next(iter(results))
    summary = {
        "env": args.env,
        "queries_per_teacher": args.queries,
        "segment_length": args.segment_length,
        "sampler": args.sampler,
        "variant": main_variant,
        "spearman": results[main_variant]["spearman"],
        "pearson": results[main_variant]["pearson"],
        "fit_seconds": results[main_variant]["fit_seconds"],
        "variants": results,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
