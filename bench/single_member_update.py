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
import json
import os
import time

import numpy as np
import torch as th

# Run as ``python bench/single_member_update.py``, this folder is on the path: the member and buffer are the sibling's.
from population_engine import filled_storage, learned_reward, population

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
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="mo-halfcheetah-v5")
    parser.add_argument("--steps", type=int, default=200, help="gradient steps per measurement")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--prefill", type=int, default=5000, help="random transitions in the buffer before measuring")
    parser.add_argument("--buffer", type=int, default=100_000)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[256, 1024])
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    out: dict = {"env": args.env, "steps_per_measurement": args.steps, "repeats": args.repeats}
    out["conditions"] = {
        "torch_threads": th.get_num_threads(), "cpu_count": os.cpu_count(), "loadavg_start": os.getloadavg(),
        "device": args.device, "torch": th.__version__,
    }  # fmt: skip
    start = time.perf_counter()
    for batch_size in args.batch_sizes:
        out[f"batch_{batch_size}"] = measure(args, batch_size)
        print(json.dumps({f"batch_{batch_size}": out[f"batch_{batch_size}"]}), flush=True)
    out["conditions"]["loadavg_end"] = os.getloadavg()
    out["wall_seconds"] = time.perf_counter() - start
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
