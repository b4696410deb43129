"""Throughput and memory of the relabelling buffer, the k-NN explorer and the MORL/D population against plain SB3 SAC.

    python bench/throughput.py [--env mo-halfcheetah-v5] [--repeats 5] [--quick]

Each comparison interleaves repeated measurements of both sides in one process and reports medians and their ratio
(timings on a shared machine are noisy). Prints one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_mo_env, make_vec_env
from sb3_lemur.exploration import make_explorer
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.reward_models import (
    GroundTruthTeacherReward,
    RewardModelConfig,
    TeacherRewardModel,
    TransitionReward,
    VectorRewardModel,
)

TEACHERS = np.array([[0.6, 0.4], [0.4, 0.6]])


def interleaved(measure_a: Callable[[], float], measure_b: Callable[[], float], repeats: int) -> dict[str, float]:
    """Median rates of two sides measured alternately, and their ratio b / a."""
    rates_a, rates_b = [], []
    for _ in range(repeats):
        rates_a.append(measure_a())
        rates_b.append(measure_b())
    a, b = float(np.median(rates_a)), float(np.median(rates_b))
    return {"baseline_per_s": a, "ours_per_s": b, "ratio": b / a}


def learned_vector_reward(env) -> VectorRewardModel:
    models = [
        TeacherRewardModel.from_spaces(env.observation_space, env.action_space, w, RewardModelConfig(), teacher_name=n)
        for n, w in zip("AB", TEACHERS)
    ]
    return VectorRewardModel(models)


class Uncached(TransitionReward):
    """The same reward, declared non-cacheable: the buffer recomputes it for every sampled batch."""

    cacheable = False

    def __init__(self, inner: TransitionReward):
        super().__init__()
        self.inner = inner

    @property
    def reward_dim(self) -> int:
        return self.inner.reward_dim

    def __call__(self, *args, **kwargs) -> th.Tensor:
        return self.inner(*args, **kwargs)


def copy_into_plain(source: RelabelingReplayBuffer, target: ReplayBuffer) -> None:
    n = source.size()
    for name in ("observations", "next_observations", "actions", "dones", "timeouts"):
        getattr(target, name)[:n] = getattr(source, name)[:n]
    target.rewards[:n] = source.native_rewards[:n] @ TEACHERS[0]
    target.pos, target.full = source.pos, source.full


def gradient_steps(args: argparse.Namespace, env, filled: RelabelingReplayBuffer) -> dict:
    """SAC gradient steps/s: relabelling buffer (2 weight-conditioned 2x256 teacher models) vs SB3's ReplayBuffer."""
    out = {}
    reward = learned_vector_reward(env)
    for batch_size in (256, 1024):
        plain = SAC("MlpPolicy", env, buffer_size=args.buffer, batch_size=batch_size, seed=0)
        copy_into_plain(filled, plain.replay_buffer)
        ours = SAC("MlpPolicy", env, buffer_size=1, batch_size=batch_size, seed=0)
        ours.replay_buffer = filled.view([0.5, 0.5])
        filled.set_reward_function(reward)
        for model in (plain, ours):
            model.set_logger(Logger(folder=None, output_formats=[]))  # type: ignore[arg-type]  # train() logs

        def timed(model: SAC, before: Callable[[], None] | None = None, batch_size: int = batch_size) -> Callable[[], float]:
            def run() -> float:
                if before is not None:
                    before()
                start = time.perf_counter()
                model.train(gradient_steps=args.grad_steps, batch_size=batch_size)
                return args.grad_steps / (time.perf_counter() - start)

            return run

        filled.relabel_all()
        warm = interleaved(timed(plain), timed(ours), args.repeats)
        # Uncached reference: every batch recomputes both models (what the cache saves).
        filled.set_reward_function(Uncached(reward))
        uncached = interleaved(timed(plain), timed(ours), args.repeats)
        filled.set_reward_function(reward)
        # Right after a reward-model update: the cache is stale and refills while sampling.
        stale = interleaved(timed(plain), timed(ours, reward.bump_version), args.repeats)
        out[f"batch_{batch_size}"] = {"cached": warm, "after_model_update": stale, "uncached": uncached}
    return out


def explorer_steps(args: argparse.Namespace, filled: RelabelingReplayBuffer) -> dict:
    """Env steps/s (collect + 1 gradient step each) of the k-NN explorer vs plain SAC, both over a filled buffer."""
    env_a = make_vec_env(args.env, 1, seed=1)
    env_b = make_vec_env(args.env, 1, seed=2)
    plain = SAC("MlpPolicy", env_a, buffer_size=args.buffer + 100_000, batch_size=128, learning_starts=0, seed=0)
    copy_into_plain(filled, plain.replay_buffer)
    explorer, buffer = make_explorer(env_b, buffer_size=args.buffer + 100_000, seed=0, learning_starts=0)
    n = filled.size()
    buffer.native_rewards = np.zeros((buffer.buffer_size, 1, filled.reward_dim), dtype=np.float32)
    for name in ("observations", "next_observations", "actions", "native_rewards", "dones", "timeouts"):
        getattr(buffer, name)[:n] = getattr(filled, name)[:n]
    buffer.episode_ids[:n] = filled.episode_ids[:n]
    buffer.pos = n

    def timed(model: SAC) -> Callable[[], float]:
        def run() -> float:
            start = time.perf_counter()
            model.learn(args.env_steps, reset_num_timesteps=False)
            return args.env_steps / (time.perf_counter() - start)

        return run

    result = interleaved(timed(plain), timed(explorer), args.repeats)
    result["buffer_states"] = n
    result["max_reference"] = buffer.reward_function.max_reference  # type: ignore[union-attr]
    return result


def population_steps(args: argparse.Namespace) -> dict:
    """Env steps/s of a 6-member Oracle population (evaluation excluded) vs one plain SAC, same budget and batch."""
    member = dict(batch_size=256, learning_starts=1000)
    rates_plain, rates_pop, eval_seconds = [], [], []
    for repeat in range(args.repeats):
        plain = SAC("MlpPolicy", make_vec_env(args.env, 1, seed=repeat), buffer_size=args.buffer, seed=repeat, **member)
        start = time.perf_counter()
        plain.learn(args.pop_steps)
        rates_plain.append(args.pop_steps / (time.perf_counter() - start))
        population = MORLDPopulation(
            make_vec_env(args.env, 1, seed=repeat), GroundTruthTeacherReward(TEACHERS), make_mo_env(args.env), pop_size=6,
            buffer_size=args.buffer, exchange_every=args.pop_steps // 6, update_passes=10, teacher_weights=TEACHERS,
            member_kwargs=member, seed=repeat,
        )  # fmt: skip
        population.learn(args.pop_steps)
        rates_pop.append(args.pop_steps / population.timings["train_seconds"])
        eval_seconds.append(population.timings["eval_seconds"])
    a, b = float(np.median(rates_plain)), float(np.median(rates_pop))
    return {
        "baseline_per_s": a,
        "ours_per_s": b,
        "ratio": b / a,
        "eval_seconds_per_run": float(np.median(eval_seconds)),
        "turns_per_run": 6,
        "budget": args.pop_steps,
    }


MEMORY_CHILD = """
import sys, resource, numpy as np, torch as th
from stable_baselines3 import SAC
from sb3_lemur.env_util import make_vec_env, make_mo_env
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.reward_models import GroundTruthTeacherReward
which, env_id, size = sys.argv[1], sys.argv[2], int(sys.argv[3])
W = np.array([[0.6, 0.4], [0.4, 0.6]])
if which == "sac":
    buffer = SAC("MlpPolicy", make_vec_env(env_id, 1, seed=0), buffer_size=size).replay_buffer
else:
    pop = MORLDPopulation(make_vec_env(env_id, 1, seed=0), GroundTruthTeacherReward(W), make_mo_env(env_id), pop_size=6,
                          buffer_size=size, teacher_weights=W)
    buffer = pop.storage
    pop.evaluate()  # fills the archive with parameter copies
for name, array in vars(buffer).items():
    if isinstance(array, np.ndarray) and array.size > 1000:
        array.fill(1)  # touch every page, as a full buffer would
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def memory(args: argparse.Namespace) -> dict:
    """Peak RSS (fresh processes, buffers fully written) of the 6-member population vs one SAC, same buffer size."""
    peaks = {}
    for which in ("sac", "population"):
        result = subprocess.run(
            [sys.executable, "-c", MEMORY_CHILD, which, args.env, str(args.memory_buffer)],
            capture_output=True,
            text=True,
            check=True,
        )
        peaks[which] = int(result.stdout.strip().splitlines()[-1]) / 1024  # ru_maxrss is in KiB on Linux
    ratio = peaks["population"] / peaks["sac"]
    return {
        "sac_peak_mib": peaks["sac"],
        "population_peak_mib": peaks["population"],
        "ratio": ratio,
        "buffer_size": args.memory_buffer,
    }


def morl_baselines(args: argparse.Namespace) -> dict:
    try:
        import morl_baselines  # noqa: F401
    except ImportError:
        return {"skipped": "morl-baselines is not installed (pip install morl-baselines)"}
    return {"skipped": "comparison not implemented yet"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="mo-halfcheetah-v5")
    parser.add_argument("--buffer", type=int, default=100_000, help="transitions in the filled buffer")
    parser.add_argument("--grad-steps", type=int, default=200, help="gradient steps per measurement")
    parser.add_argument("--env-steps", type=int, default=500, help="explorer env steps per measurement")
    parser.add_argument("--pop-steps", type=int, default=6000, help="population / SAC budget per measurement")
    parser.add_argument("--memory-buffer", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    parser.add_argument("--only", default="gradient,explorer,population,memory,morl_baselines")
    args = parser.parse_args()
    if args.quick:
        args.buffer, args.grad_steps, args.env_steps, args.pop_steps, args.memory_buffer, args.repeats = (
            5000, 20, 50, 1200, 20_000, 2,
        )  # fmt: skip
    th.set_num_threads(args.threads)
    only = set(args.only.split(","))
    env = make_vec_env(args.env, 1, seed=0)
    filled = RelabelingReplayBuffer(args.buffer, env.observation_space, env.action_space, device="cpu")
    collect_random(filled, env, args.buffer, seed=0)
    results: dict = {"env": args.env, "threads": args.threads, "repeats": args.repeats}
    if "gradient" in only:
        results["sac_gradient_steps"] = gradient_steps(args, env, filled)
        print("gradient steps:", json.dumps(results["sac_gradient_steps"]), flush=True)
    if "explorer" in only:
        results["explorer_env_steps"] = explorer_steps(args, filled)
        print("explorer:", json.dumps(results["explorer_env_steps"]), flush=True)
    if "population" in only:
        results["population_env_steps"] = population_steps(args)
        print("population:", json.dumps(results["population_env_steps"]), flush=True)
    if "memory" in only:
        results["memory"] = memory(args)
        print("memory:", json.dumps(results["memory"]), flush=True)
    if "morl_baselines" in only:
        results["morl_baselines"] = morl_baselines(args)
    results["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(results))


if __name__ == "__main__":
    main()
