"""Learned rewards on an env that ends early: does the per-step learned utility have the sign of the truth?

Scripted teachers label segments of MO-Hopper data that contains falls, per-teacher models are fitted, and the learned
vector reward (what the policies optimise) is scored on held-out transitions of the same kind: the fraction of states
where its sign agrees with the teacher's true utility (positive almost everywhere on Hopper: the healthy bonus), and
the per-state Spearman correlation.

    python bench/termination.py [--queries 300] [--variants absorbing,today]

Variants: ``absorbing`` (the defaults: segments padded after a termination, at most 35 % of the queried ones
(``max_padded_share``), a learned constant absorbing reward (``reward_model.absorbing_reward: constant``) at 1000x the
model's learning rate (``absorbing_learning_rate_scale``), the vector reward shifted so that the absorbing state is
worth zero), ``capped35_lr1`` (the same at the model's learning rate), ``fast_absorbing`` / ``fast_absorbing_capped25``
/ ``fast_absorbing_uncapped`` (at 100x, capped at 35 % / 25 % / not capped), ``today`` (``pad_terminations=False``,
``reward_model.absorbing=False``: no padding and no absorbing reward), ``embedding`` (uniform padded
segments, the absorbing reward as a learned input embedding), ``constant`` (uniform padded segments, constant absorbing
reward), ``pad_only`` (padded segments, padded steps fixed at zero learned reward, no learned absorbing reward), and
bench-only samplers: ``capped25`` / ``capped10`` and ``constant_capped35/25/10`` (exactly 35 / 25 / 10 % of the queried
segments padded, :class:`CappedPaddedSampler`; with the embedding or the constant), ``minreal25`` / ``minreal10``
(padded segments need at least 25 / 10 real steps, :class:`MinRealPaddedSampler`). Data: a
pre-training-like mix, each episode played with Gaussian actions of a scale drawn from {0, 0.1, 0.3, 1} (episodes of
about 15 to 200 steps, every one ending in a fall).
Prints one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np
import torch as th
from scipy.stats import spearmanr

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import make_vec_env
from sb3_lemur.metrics import per_state_correlations
from sb3_lemur.preferences import ScriptedTeacher, TeacherPanel
from sb3_lemur.preferences.query_sampling import UniformQuerySampler
from sb3_lemur.preferences.segments import episode_ends, gather_segments, valid_segment_starts
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.settings import RewardModelConfig

TEACHERS = {"mo-hopper-v5": {"A": [0.8, 0.1, 0.1], "B": [0.3, 0.5, 0.2]}}  # zoo_configs/lemur.yml
ACTION_SCALES = (0.0, 0.1, 0.3, 1.0)
NEAR_END = 20  # held-out steps this close to their episode's end (a fall) are scored apart
VARIANTS = {
    # the defaults: padded segments (at most 35 % of the queried ones), a learned constant absorbing reward, shifted
    "absorbing": {
        "pad_terminations": True,
        "absorbing": True,
        "absorbing_reward": "constant",
        "max_padded_share": 0.35,
        "lr_scale": 1000.0,
    },
    # the same at the model's learning rate (the defaults of commit 8a63186)
    "capped35_lr1": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "constant", "max_padded_share": 0.35},
    "today": {"pad_terminations": False, "absorbing": False},
    "fast_absorbing": {
        "pad_terminations": True,
        "absorbing": True,
        "absorbing_reward": "constant",
        "max_padded_share": 0.35,
        "lr_scale": 100.0,
    },
    "fast_absorbing_capped25": {
        "pad_terminations": True,
        "absorbing": True,
        "absorbing_reward": "constant",
        "max_padded_share": 0.25,
        "lr_scale": 100.0,
    },
    "fast_absorbing_uncapped": {
        "pad_terminations": True,
        "absorbing": True,
        "absorbing_reward": "constant",
        "lr_scale": 100.0,
    },
    # the defaults before: uniform padded segments and the absorbing reward as a learned input embedding
    "embedding": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "embedding"},
    "constant": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "constant"},
    "pad_only": {"pad_terminations": True, "absorbing": False},
    "capped25": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "embedding", "cap": 0.25},
    "capped10": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "embedding", "cap": 0.10},
    "constant_capped35": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "constant", "cap": 0.35},
    "constant_capped25": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "constant", "cap": 0.25},
    "constant_capped10": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "constant", "cap": 0.10},
    "minreal25": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "embedding", "min_real": 25},
    "minreal10": {"pad_terminations": True, "absorbing": True, "absorbing_reward": "embedding", "min_real": 10},
}


class CappedPaddedSampler(UniformQuerySampler):
    """Uniform segments, except that each one is padded with probability ``cap`` and full otherwise.

    :param cap: the fraction of the queried segments that end in a termination (padded)
    """

    def __init__(self, cap: float):
        super().__init__(pad_terminations=True)
        self.cap = cap

    def sample_pairs(self, store, n_pairs, segment_length, rng, model=None):  # type: ignore[no-untyped-def]
        starts, columns = valid_segment_starts(store, segment_length, True)
        full = set(zip(*(a.tolist() for a in valid_segment_starts(store, segment_length, False))))
        is_full = np.array([(start, column) in full for start, column in zip(starts.tolist(), columns.tolist())])
        padded_rows, full_rows = np.flatnonzero(~is_full), np.flatnonzero(is_full)
        n = 2 * n_pairs
        from_padded = rng.random(n) < self.cap
        choice = np.where(
            from_padded, padded_rows[rng.integers(0, len(padded_rows), n)], full_rows[rng.integers(0, len(full_rows), n)]
        )
        both = gather_segments(store, starts[choice], columns[choice], segment_length)
        return both[np.arange(n_pairs)], both[np.arange(n_pairs, n)]


class MinRealPaddedSampler(UniformQuerySampler):
    """Uniform segments over the full ones and the padded ones with at least ``min_real`` real steps.

    :param min_real: the fewest real (not absorbing) steps a padded segment may hold
    """

    def __init__(self, min_real: int):
        super().__init__(pad_terminations=True)
        self.min_real = min_real

    def sample_pairs(self, store, n_pairs, segment_length, rng, model=None):  # type: ignore[no-untyped-def]
        starts, columns = valid_segment_starts(store, segment_length, True)
        ends, _ = episode_ends(store)
        real = np.minimum(ends[starts, columns] - starts + 1, segment_length)
        keep = real >= min(self.min_real, segment_length)
        starts, columns = starts[keep], columns[keep]
        choice = rng.integers(0, len(starts), 2 * n_pairs)
        both = gather_segments(store, starts[choice], columns[choice], segment_length)
        return both[np.arange(n_pairs)], both[np.arange(n_pairs, 2 * n_pairs)]


def fill(env_id: str, steps: int, seed: int) -> tuple[RelabelingReplayBuffer, np.ndarray]:
    """A buffer of ``steps`` transitions; each episode's actions are Gaussian with a scale drawn from ACTION_SCALES.

    :return: the buffer and the lengths of its finished episodes
    """
    env = make_vec_env(env_id, 1, seed=seed)
    buffer = RelabelingReplayBuffer(steps, env.observation_space, env.action_space, device="cpu")
    rng = np.random.default_rng(seed)
    obs = env.reset()
    scale, length, lengths = rng.choice(ACTION_SCALES), 0, []
    for _ in range(steps):
        action = np.clip(scale * rng.standard_normal((1, env.action_space.shape[0])), -1.0, 1.0).astype(np.float32)
        next_obs, rewards, dones, infos = env.step(action)
        real_next = next_obs.copy()
        if dones[0] and infos[0].get("terminal_observation") is not None:
            real_next[0] = infos[0]["terminal_observation"]
        buffer.add(obs, real_next, action, rewards, dones, infos)
        obs, length = next_obs, length + 1
        if dones[0]:
            lengths.append(length)
            scale, length = rng.choice(ACTION_SCALES), 0
    env.close()
    return buffer, np.asarray(lengths)


def run_variant(
    args: argparse.Namespace, variant: dict, buffer: RelabelingReplayBuffer, heldout: RelabelingReplayBuffer
) -> dict:
    anchors = TEACHERS[args.env]
    teachers = TeacherPanel(ScriptedTeacher(name, w, seed=args.seed + i) for i, (name, w) in enumerate(anchors.items()))
    config = RewardModelConfig(
        learning_rate=args.lr,
        absorbing=variant["absorbing"],
        absorbing_reward=variant.get("absorbing_reward", "constant"),
        absorbing_learning_rate_scale=variant.get("lr_scale", 1.0),
    )
    if "cap" in variant:
        sampler: UniformQuerySampler = CappedPaddedSampler(variant["cap"])
    elif "min_real" in variant:
        sampler = MinRealPaddedSampler(variant["min_real"])
    else:
        sampler = UniformQuerySampler(variant["pad_terminations"], variant.get("max_padded_share"))
    with tempfile.TemporaryDirectory() as data_dir:
        learner = PreferenceRewardLearner(
            teachers,
            buffer.observation_space,
            buffer.action_space,
            data_dir,
            config,
            args.segment_length,
            sampler,
            seed=args.seed,
        )
        learner.collect(buffer, args.queries, step=0)
        padded = float(np.mean([learner.datasets[n].absorbing0.any(axis=1).mean() for n in learner.teacher_names]))
        start = time.perf_counter()
        fits = learner.update(epochs=args.epochs)
        fit_seconds = time.perf_counter() - start
    n = heldout.size()
    obs, act, nxt = (th.as_tensor(a[:n, 0]) for a in (heldout.observations, heldout.actions, heldout.next_observations))
    with th.no_grad():
        predicted = learner.vector_reward(obs, act, nxt).numpy()
    # Steps from each held-out transition to the end of its episode (every episode of this data ends in a fall):
    # the Spearman of the states far from a fall against those in its last NEAR_END steps.
    dones = heldout.dones[:n, 0] > 0
    to_end = np.zeros(n, dtype=np.int64)
    for t in range(n - 2, -1, -1):
        to_end[t] = 0 if dones[t] else to_end[t + 1] + 1
    near = to_end < NEAR_END
    per_teacher = {}
    for j, name in enumerate(learner.teacher_names):
        true = heldout.native_rewards[:n, 0] @ np.asarray(anchors[name])
        per_teacher[name] = {
            **per_state_correlations(predicted[:, j], true),
            "spearman_far_from_fall": float(spearmanr(predicted[~near, j], true[~near]).statistic),
            "spearman_near_fall": float(spearmanr(predicted[near, j], true[near]).statistic),
            "near_fall_share": float(near.mean()),
            "sign_agreement": float(np.mean(np.sign(predicted[:, j]) == np.sign(true))),
            "learned_mean": float(predicted[:, j].mean()),
            "learned_negative_fraction": float((predicted[:, j] < 0).mean()),
            "true_mean": float(true.mean()),
            "true_negative_fraction": float((true < 0).mean()),
            "train_accuracy": fits[name].accuracy,
        }
    return {
        "sign_agreement": float(np.mean([v["sign_agreement"] for v in per_teacher.values()])),
        "spearman": float(np.mean([v["spearman"] for v in per_teacher.values()])),
        "spearman_far_from_fall": float(np.mean([v["spearman_far_from_fall"] for v in per_teacher.values()])),
        "spearman_near_fall": float(np.mean([v["spearman_near_fall"] for v in per_teacher.values()])),
        "padded_segment_fraction": padded,
        "fit_seconds": fit_seconds,
        "per_teacher": per_teacher,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="mo-hopper-v5", choices=sorted(TEACHERS))
    parser.add_argument("--queries", type=int, default=300, help="queries per teacher")
    parser.add_argument("--segment-length", type=int, default=50)
    parser.add_argument("--epochs", type=int, default=100)
    parser.add_argument("--lr", type=float, default=3e-4, help="reward learning rate (zoo_configs/lemur.yml, MO-Hopper)")
    parser.add_argument("--buffer-steps", type=int, default=20_000, help="transitions to query from")
    parser.add_argument("--heldout-steps", type=int, default=5_000, help="held-out transitions to score on")
    parser.add_argument("--variants", default="absorbing,today", help=f"comma-separated subset of {list(VARIANTS)}")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    th.manual_seed(args.seed)
    buffer, lengths = fill(args.env, args.buffer_steps, args.seed)
    heldout, _ = fill(args.env, args.heldout_steps, args.seed + 1000)
    results = {}
    for name in args.variants.split(","):
        results[name] = run_variant(args, VARIANTS[name], buffer, heldout)
        print(f"{name}: {json.dumps(results[name])}", flush=True)
    main_variant = "absorbing" if "absorbing" in results else next(iter(results))
    summary = {
        "env": args.env,
        "queries_per_teacher": args.queries,
        "segment_length": args.segment_length,
        "episodes": len(lengths),
        "episode_length_median": float(np.median(lengths)),
        "episodes_shorter_than_H": float(np.mean(lengths < args.segment_length)),
        "variant": main_variant,
        "sign_agreement": results[main_variant]["sign_agreement"],
        "spearman": results[main_variant]["spearman"],
        "variants": results,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
