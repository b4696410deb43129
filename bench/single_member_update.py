"""Milliseconds per gradient step of one SAC member: SB3's ``SAC.train`` against the batched engine's fused update at N = 1.

    python bench/single_member_update.py [--env mo-halfcheetah-v5] [--steps 200] [--repeats 5] [--threads 1]

The sequential engine trains one member at a time with SB3's ``train``. The batched engine's :class:`StackedSAC`
makes the same update (exact against ``train``, tests/test_batched_engine.py) with stacked tensors. Run on one member,
it shows what a leaner update alone would give the sequential engine, without fusing members. The member is the zoo's
default one (bench/population_engine.py's), over a buffer of random transitions with two learned, cached teacher
rewards. Both sides alternate in one process; medians of ``--repeats`` blocks of ``--steps`` gradient steps. The last
line is one JSON object; ``ratio`` = SB3's ms / the fused ms (above 1: the fused update is faster).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

# Run as ``python bench/single_member_update.py``, this folder is on the path: the member and buffer are the sibling's.
from population_engine import arguments, filled_storage, learned_reward, population, run

from sb3_lemur.env_util import make_vec_env
from sb3_lemur.morld.batched import sample_members
from sb3_lemur.morld.stacked import StackedSAC


def measure(args: argparse.Namespace, batch_size: int) -> dict:
    env = make_vec_env(args.env, 1, seed=0)
    reward = learned_reward(env)
    storage = filled_storage(args, env, reward)
    pop = population(args, batch_size, "sequential", storage, reward)  # the zoo's default member, seed 0
    member, weights = pop.members[0], pop.weights[:1]
    stacked = StackedSAC([member])
    stacked.pull()

    def sb3(steps: int) -> float:
        start = time.perf_counter()
        member.train(gradient_steps=steps, batch_size=batch_size)
        return (time.perf_counter() - start) / steps

    def fused(steps: int) -> float:
        start = time.perf_counter()
        for _ in range(steps):
            stacked.train_step(sample_members(storage, weights, batch_size, False, stacked.device))
        return (time.perf_counter() - start) / steps

    sb3(max(1, args.steps // 10))  # warm-up (allocations, first relabelling), not measured
    fused(max(1, args.steps // 10))
    times: dict[str, list[float]] = {"sb3_train": [], "fused": []}
    for _ in range(args.repeats):
        times["sb3_train"].append(sb3(args.steps))
        times["fused"].append(fused(args.steps))
    out = {f"{name}_ms": 1000.0 * float(np.median(values)) for name, values in times.items()}
    out["ratio"] = out["sb3_train_ms"] / out["fused_ms"]
    out["all_ms"] = {name: [1000.0 * v for v in values] for name, values in times.items()}
    return out


def main(argv: list[str] | None = None) -> dict:
    args = arguments(__doc__, 200, "gradient steps per measurement", 5, 1, "cpu").parse_args(argv)
    return run(args, measure, {"env": args.env, "steps_per_measurement": args.steps, "repeats": args.repeats})


if __name__ == "__main__":
    main()
