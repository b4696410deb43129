"""The learned rewards a finished LEMUR run trains its members on, against the truth, on the run's own replay buffer.

    python bench/learned_reward_sign.py RUN_DIR [--samples 20000] [--seed 0]

RUN_DIR is a run folder (``.../lemur/<env>_1``); its newest intact checkpoint is read. The final per-teacher reward
models relabel a random sample of the checkpointed buffer (as the members' minibatches are relabelled: the vector
reward after the absorbing-state shift), and each teacher's learned utility is compared with its true utility (the
stored native vector reward times the teacher's anchor): sign agreement, the fraction that is negative, means, and
Spearman.
Prints one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path

import numpy as np
import torch as th
from scipy.stats import spearmanr

from sb3_lemur.reward_models.vector_reward import VectorRewardModel, load_teacher_model
from sb3_lemur.run_store import RunStore


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--samples", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    checkpoint = RunStore(args.run_dir).newest_intact()
    with open(checkpoint / "buffer.pkl", "rb") as handle:
        buffer = pickle.load(handle)  # noqa: S301  (the run's own checkpoint)
    names = RunStore.read_state(checkpoint)["active"]  # the teachers whose models the run relabels with
    models = [load_teacher_model(checkpoint / "reward_models" / f"{name}.pt") for name in names]
    vector_reward = VectorRewardModel(models)
    buffer.set_reward_function(vector_reward)
    rng = np.random.default_rng(args.seed)
    size = buffer.size()
    rows = rng.integers(0, size, args.samples)
    cols = rng.integers(0, buffer.n_envs, args.samples)
    with th.no_grad():
        anchor = vector_reward.anchors[0].numpy()
        learned = buffer.vector_rewards(rows, cols, anchor).cpu().numpy()
    native = buffer.native_rewards[rows, cols].astype(np.float64)
    out: dict = {"run_dir": str(args.run_dir), "transitions": int(size * buffer.n_envs), "samples": args.samples}
    for j, model in enumerate(models):
        truth = native @ model.anchor.numpy().astype(np.float64)
        out[model.teacher_name] = {
            "sign_agreement": float(np.mean(np.sign(learned[:, j]) == np.sign(truth))),
            "learned_negative_fraction": float(np.mean(learned[:, j] < 0)),
            "true_negative_fraction": float(np.mean(truth < 0)),
            "learned_mean": float(learned[:, j].mean()),
            "true_mean": float(truth.mean()),
            "spearman": float(spearmanr(learned[:, j], truth).statistic),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
