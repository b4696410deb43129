"""Reward learning benchmark: scripted teachers label random-policy segments, per-teacher models are fitted, and the
learned rewards are scored against the ground truth on held-out states.

    python bench/reward_learning.py [--envs mo-halfcheetah-v5,mo-hopper-v5] [--queries 300,1000]
                                    [--variants weight_conditioned,anchor_only,ensemble,validation]

One run compares, for every env and query budget: the faithful weight-conditioned model (labels at Dirichlet-drawn
weights, ``label_weights: dirichlet``), the anchor-only model (``label_weights: anchor``: every label at the anchor) and
the ensemble; ``validation`` is the faithful model with a 10 % validation share and early stopping. Per teacher: the
Spearman of the learned anchor utility, and for weight-conditioned models the Spearman of each predicted native
objective (conditioned on the anchor) against the true one.

Prints one JSON line per (env, queries, model) and one JSON object on its last line: today's keys for the default model
(the faithful one) at the first env and budget, plus ``"models"``: per model, the mean over teachers, envs and budgets,
with each setting beside it.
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
from sb3_lemur.reward_models.settings import RewardModelConfig

# The zoo configs' teachers; reward learning rates of the paper's Appendix E.
PAPER_TEACHERS = {
    "mo-halfcheetah-v5": {"A": [0.6, 0.4], "B": [0.4, 0.6]},
    "mo-hopper-v5": {"A": [0.8, 0.1, 0.1], "B": [0.3, 0.5, 0.2]},
}
PAPER_LR = {"mo-halfcheetah-v5": 2.5e-4, "mo-hopper-v5": 3e-4}
# A random Hopper falls within ~20-40 steps, shorter than H = 50: keep it running so random segments exist (the
# bench measures reward learning, not the termination rule).
ENV_KWARGS = {"mo-hopper-v5": {"terminate_when_unhealthy": False}}
VARIANTS = {
    "weight_conditioned": {},  # the default: labels at w ~ Dir(kappa * anchor), logit w . sum f(s, a, w)
    "anchor_only": {"label_weights": "anchor"},  # every label at the anchor (``label_weights: anchor``)
    "ensemble": {"kind": "ensemble"},  # 3 unconditioned MLPs (the paper's ablation)
    "validation": {"validation_fraction": 0.1, "early_stopping_patience": 10},  # weight_conditioned + early stopping
    "paper": {"use_next_obs": False},  # the paper's (s, a, w) inputs
    "no_normalization": {"normalize_inputs": False},
}
ALIASES = {"default": "weight_conditioned"}
DEFAULT_MODEL = "weight_conditioned"
SATURATED_LOGIT = 10.0  # |R1 - R0| above this: sigmoid'(x) < 5e-5, the pair gives almost no gradient


def fill(env_id: str, steps: int, seed: int) -> RelabelingReplayBuffer:
    env = make_vec_env(env_id, 1, seed=seed, env_kwargs=ENV_KWARGS.get(env_id, {}))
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
        weights = th.as_tensor(np.array(data.weights)) if model.learns_from_query_weights else None
        with th.no_grad():
            r0, r1 = (
                model.segment_returns(*(th.as_tensor(a) for a in segment), weights, weights)
                for segment in (
                    (data.observations0, data.actions0, data.next_observations0),
                    (data.observations1, data.actions1, data.next_observations1),
                )
            )
        fractions.append(float(((r1 - r0).abs() > SATURATED_LOGIT).float().mean()))
    return float(np.mean(fractions))


def run_variant(
    args: argparse.Namespace,
    env_id: str,
    queries: int,
    overrides: dict,
    buffer: RelabelingReplayBuffer,
    heldout: RelabelingReplayBuffer,
) -> dict:
    teachers = TeacherPanel(
        ScriptedTeacher(name, w, seed=args.seed + i) for i, (name, w) in enumerate(PAPER_TEACHERS[env_id].items())
    )
    config = RewardModelConfig(learning_rate=args.lr or PAPER_LR[env_id], **overrides)
    th.manual_seed(args.seed)
    with tempfile.TemporaryDirectory() as data_dir:
        learner = PreferenceRewardLearner(
            teachers, buffer.observation_space, buffer.action_space, data_dir, config, args.segment_length,
            make_query_sampler(args.sampler), seed=args.seed,
        )  # fmt: skip
        learner.collect(buffer, queries, step=0)
        saturation = saturated_fraction(learner)
        start = time.perf_counter()
        fits = learner.update(epochs=args.epochs)
        fit_seconds = time.perf_counter() - start
        trained_saturation = saturated_fraction(learner)
    n = heldout.size()
    obs, act, nxt = (th.as_tensor(a[:n, 0]) for a in (heldout.observations, heldout.actions, heldout.next_observations))
    native_true = heldout.native_rewards[:n, 0]
    predicted = learner.vector_reward(obs, act, nxt).numpy()
    per_teacher = {}
    for j, name in enumerate(learner.teacher_names):
        true = native_true @ np.asarray(teachers[name].anchor)
        fit = fits[name]
        scores = {**per_state_correlations(predicted[:, j], true), "train_accuracy": fit.accuracy, "epochs": fit.epochs}
        if fit.n_validation:
            scores.update(validation_accuracy=fit.validation_accuracy, validation_loss=fit.validation_loss)
        model = learner.model(name)
        if model.is_weight_conditioned:
            with th.no_grad():
                objectives = model.native_objectives(obs, act, nxt).numpy()
            scores["native_spearman"] = [
                per_state_correlations(objectives[:, k], native_true[:, k])["spearman"] for k in range(native_true.shape[1])
            ]
        per_teacher[name] = scores
    result = {
        "spearman": float(np.mean([v["spearman"] for v in per_teacher.values()])),
        "pearson": float(np.mean([v["pearson"] for v in per_teacher.values()])),
        "fit_seconds": fit_seconds,
        "saturated_fraction_initial": saturation,
        "saturated_fraction_trained": trained_saturation,
        "per_teacher": per_teacher,
    }
    if all("native_spearman" in v for v in per_teacher.values()):
        result["native_spearman"] = float(np.nanmean([np.nanmean(v["native_spearman"]) for v in per_teacher.values()]))
    return result


def summarise(settings: dict[str, dict]) -> dict:
    """One model's results over the settings: means over teachers and settings, each setting beside them."""
    summary = {
        "spearman": float(np.mean([r["spearman"] for r in settings.values()])),
        "pearson": float(np.mean([r["pearson"] for r in settings.values()])),
        "fit_seconds": float(np.sum([r["fit_seconds"] for r in settings.values()])),
    }
    if all("native_spearman" in r for r in settings.values()):
        summary["native_spearman"] = float(np.mean([r["native_spearman"] for r in settings.values()]))
    summary["settings"] = settings
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default=None, choices=sorted(PAPER_TEACHERS), help="one env only (overrides --envs)")
    parser.add_argument("--envs", default=",".join(PAPER_TEACHERS), help="comma-separated envs")
    parser.add_argument("--queries", default="300,1000", help="queries per teacher, comma-separated")
    parser.add_argument("--segment-length", type=int, default=50)
    parser.add_argument(
        "--epochs",
        type=int,
        default=10,
        help="epochs per fit (the paper: 100; 10 keeps the full grid under ~10 min on 2 cores)",
    )
    parser.add_argument("--lr", type=float, default=None, help="reward learning rate (default: the paper's per env)")
    parser.add_argument("--buffer-steps", type=int, default=20_000, help="random-policy transitions to query from")
    parser.add_argument("--heldout-steps", type=int, default=5_000, help="held-out random-policy transitions to score on")
    parser.add_argument("--sampler", default="uniform", choices=["uniform", "entropy"])
    parser.add_argument(
        "--variants",
        default="weight_conditioned,anchor_only,ensemble,validation",
        help=f"comma-separated subset of {list(VARIANTS)} ('default' = weight_conditioned)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    envs = [args.env] if args.env else args.envs.split(",")
    budgets = [int(q) for q in str(args.queries).split(",")]
    variants = [ALIASES.get(v, v) for v in args.variants.split(",")]
    unknown = [v for v in variants + envs if v not in VARIANTS and v not in PAPER_TEACHERS]
    if unknown:
        parser.error(f"unknown variant or env {unknown[0]!r}: variants are {list(VARIANTS)}, envs {list(PAPER_TEACHERS)}")
    results: dict[str, dict[str, dict]] = {v: {} for v in variants}
    for env_id in envs:
        buffer = fill(env_id, args.buffer_steps, args.seed)
        heldout = fill(env_id, args.heldout_steps, args.seed + 1000)
        for queries in budgets:
            for name in variants:
                result = run_variant(args, env_id, queries, VARIANTS[name], buffer, heldout)
                results[name][f"{env_id}/{queries}"] = result
                print(f"{env_id} {queries} {name}: {json.dumps(result)}", flush=True)
    main_variant = DEFAULT_MODEL if DEFAULT_MODEL in results else variants[0]
    first = results[main_variant][f"{envs[0]}/{budgets[0]}"]
    summary = {
        "env": envs[0],
        "queries_per_teacher": budgets[0],
        "segment_length": args.segment_length,
        "sampler": args.sampler,
        "variant": main_variant,
        "spearman": first["spearman"],
        "pearson": first["pearson"],
        "fit_seconds": first["fit_seconds"],
        "variants": {name: settings[f"{envs[0]}/{budgets[0]}"] for name, settings in results.items()},
        "envs": envs,
        "budgets": budgets,
        "models": {name: summarise(settings) for name, settings in results.items()},
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
