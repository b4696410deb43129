"""Cost of one k-NN state-entropy reward batch against a large buffer: exact chunked search vs capped random subset.

    python bench/knn_cost.py [--states 100000] [--dim 17] [--batch 256] [--max-reference 10000] [--device cpu]

The buffer holds random states of MO-HalfCheetah's observation size (17); the cost does not depend on their values.
Prints one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.exploration import DEFAULT_CHUNK_SIZE, KNNStateEntropyReward


def filled_buffer(n_states: int, dim: int, device: str, seed: int) -> RelabelingReplayBuffer:
    space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    buffer = RelabelingReplayBuffer(n_states, space, space, device=device)
    buffer.next_observations[:, 0] = np.random.default_rng(seed).normal(size=(n_states, dim)).astype(np.float32)
    buffer.full = True  # written directly: only the stored states matter here
    return buffer


def time_batches(reward: KNNStateEntropyReward, queries: th.Tensor, repeats: int) -> list[float]:
    """Wall time of each ``reward`` call on ``queries``, in ms, after one warm-up call."""
    zeros = th.zeros(len(queries), 1, device=queries.device)
    reward(queries, zeros, queries)
    times = []
    for _ in range(repeats):
        if queries.is_cuda:
            th.cuda.synchronize()
        start = time.perf_counter()
        reward(queries, zeros, queries)
        if queries.is_cuda:
            th.cuda.synchronize()
        times.append((time.perf_counter() - start) * 1e3)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=100_000)
    parser.add_argument("--dim", type=int, default=17)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--max-reference", type=int, default=10_000)
    parser.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.threads is not None:
        th.set_num_threads(args.threads)

    buffer = filled_buffer(args.states, args.dim, args.device, args.seed)
    batch_inds = np.random.default_rng(args.seed + 1).integers(0, args.states, size=args.batch)
    queries = th.as_tensor(buffer.next_observations[batch_inds, 0], device=args.device)
    result: dict[str, object] = {
        "states": args.states,
        "dim": args.dim,
        "batch": args.batch,
        "k": args.k,
        "chunk_size": args.chunk_size,
        "device": str(buffer.device),
        "torch_threads": th.get_num_threads(),
    }
    for mode, max_reference in (("exact", None), ("capped", args.max_reference)):
        reward = KNNStateEntropyReward(buffer, k=args.k, max_reference=max_reference, chunk_size=args.chunk_size, seed=0)
        times = time_batches(reward, queries, args.repeats)
        result[f"{mode}_ms_per_batch"] = round(float(np.median(times)), 3)
        result[f"{mode}_ms_min"] = round(float(np.min(times)), 3)
        result[f"{mode}_reference_size"] = reward.last_reference_size
        print(f"{mode:>6}: reference {reward.last_reference_size:>7} states, median {np.median(times):8.2f} ms per batch")
    result["speedup"] = round(float(result["exact_ms_per_batch"]) / float(result["capped_ms_per_batch"]), 2)  # type: ignore[arg-type]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
