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
    buffer.native_rewards = np.zeros((buffer.buffer_size, 1, filled.native_dim), dtype=np.float32)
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


# Native-objective reference point for mo-halfcheetah-v5 (forward velocity return, -sum(a^2) return over 1000 steps):
# -6000 is the worst energy return possible (|a_i| <= 1, 6 joints), so no front point is clipped on that objective.
MORL_BASELINES_REF_POINT = np.array([-300.0, -6000.0])


def _timed_methods(agent, names: tuple[str, ...], clock: dict[str, float]) -> None:
    """Wrap an object's methods so the outermost call's wall time adds to ``clock["seconds"]`` (nested calls once)."""
    for name in names:
        method = getattr(agent, name)

        def wrapper(*a, _method=method, **kw):
            clock["depth"] += 1
            start = time.perf_counter()
            try:
                return _method(*a, **kw)
            finally:
                clock["depth"] -= 1
                if clock["depth"] == 0:
                    clock["seconds"] += time.perf_counter() - start

        setattr(agent, name, wrapper)


def _mosac_native_return(agent, env, seed: int) -> list[float]:
    """Undiscounted native vector return of one deterministic (tanh of the mean action) episode of a MOSAC actor."""
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        with th.no_grad():
            _, _, mean = agent.actor.get_action(th.as_tensor(obs).float().unsqueeze(0).to(agent.device))
        obs, reward, terminated, truncated, _ = env.step(mean[0].cpu().numpy())
        total, done = total + np.asarray(reward, dtype=np.float64), terminated or truncated
    return np.asarray(total).tolist()


def morl_baselines(args: argparse.Namespace) -> dict:
    """Same 6-member population (shared buffer + PSA, batch 256, same budget) against morl-baselines' MORL/D (MOSAC).

    Both optimise the env's native objectives: ours gets the identity as teacher weights. Train wall time excludes
    evaluation on both sides (theirs: time inside its members' ``train`` / ``update`` calls). Each final front is
    one deterministic, undiscounted episode per member on a fresh env; hypervolumes use the same function and point.
    """
    try:
        import mo_gymnasium as mo_gym
        from morl_baselines.multi_policy.morld.morld import MORLD
    except ImportError:
        return {"skipped": "morl-baselines is not installed (pip install morl-baselines)"}
    import contextlib
    import io

    from sb3_lemur.morld.evaluation import front_metrics

    native = np.eye(2)
    ref = MORL_BASELINES_REF_POINT
    steps, exchange = args.pop_steps, max(1, args.pop_steps // 6)
    learning_starts = 1000
    out: dict = {"budget": steps, "pop_size": 6, "exchange_every": exchange, "batch_size": 256, "ref_point": ref.tolist()}

    # Ours.
    population = MORLDPopulation(
        make_vec_env(args.env, 1, seed=0), GroundTruthTeacherReward(native), make_mo_env(args.env), pop_size=6,
        buffer_size=args.buffer, exchange_every=exchange, update_passes=10, transfer=False, gamma=0.99,
        teacher_weights=native, ref_point=ref, member_kwargs=dict(batch_size=256, learning_starts=learning_starts),
        seed=0,
    )  # fmt: skip
    start = time.perf_counter()
    population.learn(steps)
    ours_wall = time.perf_counter() - start
    report = population.report()
    ours = {
        "env_steps": population.num_timesteps,
        "train_seconds": population.timings["train_seconds"],
        "total_seconds": ours_wall,
        "per_s": population.num_timesteps / population.timings["train_seconds"],
        "per_s_total": population.num_timesteps / ours_wall,
        "front": report["front"],
        "hypervolume": float(report["hypervolume"]),
    }
    out["ours"] = ours

    # Theirs: first a tiny probe with weight transfer (the issue reports a crash there), then the matched run.
    quiet = io.StringIO()
    try:
        with contextlib.redirect_stdout(quiet):
            probe = MORLD(
                mo_gym.make(args.env), policy_name="MOSAC", pop_size=6, exchange_every=20, shared_buffer=True,
                sharing_mechanism=["transfer"], weight_adaptation_method="PSA", gamma=0.99, seed=0, log=False,
                policy_args=dict(batch_size=256, buffer_size=1000, learning_starts=10),
            )  # fmt: skip
            probe.train(40, mo_gym.make(args.env, max_episode_steps=5), ref_point=ref, checkpoints=False)
        out["transfer_probe"] = "ok"
    except Exception as error:  # noqa: BLE001 - reported, not fatal
        out["transfer_probe"] = f"crashed: {type(error).__name__}: {error}"
    clock = {"seconds": 0.0, "depth": 0}
    try:
        with contextlib.redirect_stdout(quiet):
            theirs_model = MORLD(
                mo_gym.make(args.env), policy_name="MOSAC", pop_size=6, exchange_every=exchange, shared_buffer=True,
                sharing_mechanism=[], update_passes=10, weight_adaptation_method="PSA", gamma=0.99, seed=0, log=False,
                policy_args=dict(batch_size=256, buffer_size=args.buffer, learning_starts=learning_starts),
            )  # fmt: skip
            for member in theirs_model.population:
                _timed_methods(member.wrapped, ("train", "update"), clock)
            start = time.perf_counter()
            theirs_model.train(steps, mo_gym.make(args.env), ref_point=ref, checkpoints=False)
            theirs_wall = time.perf_counter() - start
        eval_env = mo_gym.make(args.env)
        front = [_mosac_native_return(member.wrapped, eval_env, seed=10_000) for member in theirs_model.population]
        eval_env.close()
        theirs = {
            "env_steps": int(theirs_model.global_step),
            "train_seconds": clock["seconds"],
            "total_seconds": theirs_wall,
            "per_s": theirs_model.global_step / clock["seconds"],
            "per_s_total": theirs_model.global_step / theirs_wall,
            "front": front,
            "hypervolume": front_metrics(np.asarray(front), ref)["hypervolume"],
        }
        out["theirs"] = theirs
        out["ratio"] = ours["per_s"] / theirs["per_s"]
        out["ratio_total"] = ours["per_s_total"] / theirs["per_s_total"]
    except Exception as error:  # noqa: BLE001 - reported, not fatal
        out["theirs"] = {"crashed": f"{type(error).__name__}: {error}"}
    out["notes"] = (
        "Both: shared buffer, PSA, no weight transfer, 10 update passes, learning_starts 1000 (population steps), "
        "gamma 0.99, 256x256 nets, one gradient step per env step, same buffer size. Differences: theirs is CleanRL-style "
        "MOSAC (vector critic, q_lr 1e-3, actor updated twice every 2 steps) vs SB3 SAC (scalar critic on the "
        "scalarised reward, lr 3e-4); their weights are equally spaced and PSA-adapted on discounted returns of 5 "
        "stochastic eval episodes per member per turn (total_seconds includes it, per_s does not), ours on 1 "
        "deterministic episode. Fronts: one deterministic undiscounted episode per final member, native objectives "
        "(forward velocity return, -sum(a^2) return)."
    )
    return out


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
