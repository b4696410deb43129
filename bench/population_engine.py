"""Env steps/s of the batched population engine against the sequential one and one plain SB3 SAC, in one run.

    python bench/population_engine.py [--env mo-halfcheetah-v5] [--steps 1200] [--repeats 3] [--threads 2]

Six members (the zoo's default member: MemberSAC, 2x256 nets, critic and entropy lr 1e-3, MO-SAC's init) learn from
learned, cached rewards (two randomly initialised weight-conditioned teacher models: what the throughput depends on,
not what they learned) over a buffer pre-filled with random transitions. One measurement is one turn of ``--steps``
env steps (over all members) for a population, ``learn(--steps)`` for the plain SAC; the sides alternate, the median
of ``--repeats`` is reported, evaluation is excluded (``timings["train_seconds"]``). The sequential engine's
``update_passes`` is scaled to the turn length (the shipped configs give 10 per 10,000-step turn).
``batched_shared_per_s`` is the batched engine drawing one index set for all members per gradient step instead of
one each. The last line is one JSON object; ``ratio`` = batched / sequential, ``ratio_vs_sac`` = batched / plain SAC.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import time
from collections.abc import Callable

import numpy as np
import torch as th
from stable_baselines3 import SAC

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_mo_env, make_vec_env
from sb3_lemur.morld.batched import BatchedMORLDPopulation
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.reward_models import RewardModelConfig, TeacherRewardModel, VectorRewardModel

TEACHERS = np.array([[0.6, 0.4], [0.4, 0.6]])
POP_SIZE = 6


def learned_reward(env) -> VectorRewardModel:
    models = [
        TeacherRewardModel.from_spaces(env.observation_space, env.action_space, w, RewardModelConfig(), teacher_name=n)
        for n, w in zip("AB", TEACHERS)
    ]
    return VectorRewardModel(models)


def filled_storage(args: argparse.Namespace, env, reward) -> RelabelingReplayBuffer:
    storage = RelabelingReplayBuffer(args.buffer, env.observation_space, env.action_space, "cpu", 1)
    collect_random(storage, env, args.prefill, seed=0)
    storage.set_reward_function(reward)
    storage.relabel_all()
    return storage


def member_kwargs(batch_size: int, device: str) -> dict:
    # zoo_configs/lemur.yml's default member: MemberSAC, critic and entropy lr 1e-3, MO-SAC's init, SB3's auto target.
    return dict(
        batch_size=batch_size, learning_starts=0, learning_rate=3e-4, critic_learning_rate=1e-3,
        ent_coef_learning_rate=1e-3, network_init="mo_sac", policy_kwargs=dict(net_arch=[256, 256]), device=device,
    )  # fmt: skip


def population(args: argparse.Namespace, batch_size: int, engine: str, storage, reward, shared: bool = False):
    options = dict(
        pop_size=POP_SIZE, buffer_size=args.buffer, storage=storage, exchange_every=args.steps,
        update_passes=max(1, round(10 * args.steps / 10_000)),  # the shipped configs' share: 10 per 10k-step turn
        teacher_weights=TEACHERS, member_kwargs=member_kwargs(batch_size, args.device), seed=0,
    )  # fmt: skip
    eval_env = make_mo_env(args.env, max_episode_steps=5)  # evaluation is excluded from the rates: keep it short
    if engine == "batched":
        env = make_vec_env(args.env, POP_SIZE, seed=1000)
        return BatchedMORLDPopulation(env, reward, eval_env, shared_minibatch=shared, **options)
    return MORLDPopulation(make_vec_env(args.env, 1, seed=1000), reward, eval_env, **options)


def turn_rate(pop) -> float:
    before, seconds = pop.num_timesteps, pop.timings["train_seconds"]
    pop.learn(pop.exchange_every)
    return (pop.num_timesteps - before) / (pop.timings["train_seconds"] - seconds)


def sac_rate(model: SAC, steps: int) -> float:
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def measure(args: argparse.Namespace, batch_size: int) -> dict:
    env = make_vec_env(args.env, 1, seed=0)
    reward = learned_reward(env)
    storage = filled_storage(args, env, reward)

    def copy_of(buffer: RelabelingReplayBuffer) -> RelabelingReplayBuffer:
        clone = copy.deepcopy(buffer)
        clone.set_reward_function(reward)
        clone.relabel_all()
        return clone

    sides = {
        "sequential": population(args, batch_size, "sequential", copy_of(storage), reward),
        "batched": population(args, batch_size, "batched", copy_of(storage), reward),
        "batched_shared": population(args, batch_size, "batched", copy_of(storage), reward, shared=True),
    }
    plain = SAC("MlpPolicy", make_vec_env(args.env, 1, seed=1000), buffer_size=args.buffer, batch_size=batch_size,
                learning_starts=0, policy_kwargs=dict(net_arch=[256, 256]), device=args.device, seed=0)  # fmt: skip
    n = storage.size()
    for name in ("observations", "next_observations", "actions", "dones", "timeouts"):
        getattr(plain.replay_buffer, name)[:n] = getattr(storage, name)[:n]
    plain.replay_buffer.pos = n
    rates: dict[str, list[float]] = {name: [] for name in (*sides, "sac")}
    for pop in sides.values():  # warm-up turn (allocations, first relabelling), not measured
        pop.exchange_every = max(POP_SIZE, args.steps // 10)
        pop.learn(pop.exchange_every)
        pop.exchange_every = args.steps
    plain.learn(max(1, args.steps // 10))
    for _ in range(args.repeats):
        for name, pop in sides.items():
            rates[name].append(turn_rate(pop))
        rates["sac"].append(sac_rate(plain, args.steps))
    medians = {f"{name}_per_s": float(np.median(values)) for name, values in rates.items()}
    medians["ratio"] = medians["batched_per_s"] / medians["sequential_per_s"]
    medians["ratio_shared"] = medians["batched_shared_per_s"] / medians["sequential_per_s"]
    medians["ratio_vs_sac"] = medians["batched_per_s"] / medians["sac_per_s"]
    medians["all_rates"] = rates
    return medians


def arguments(doc: str, steps: int, steps_help: str, repeats: int, threads: int, device: str) -> argparse.ArgumentParser:
    """The options this bench and bench/single_member_update.py share: the env, the buffer, the batch sizes.

    :param doc: the script's docstring (its ``--help``)
    :param steps: the default of ``--steps``
    :param steps_help: what ``--steps`` counts
    :param repeats: the default of ``--repeats``
    :param threads: the default of ``--threads``
    :param device: the default of ``--device``
    """
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="mo-halfcheetah-v5")
    parser.add_argument("--steps", type=int, default=steps, help=steps_help)
    parser.add_argument("--repeats", type=int, default=repeats)
    parser.add_argument("--threads", type=int, default=threads)
    parser.add_argument("--prefill", type=int, default=5000, help="random transitions in the buffer before measuring")
    parser.add_argument("--buffer", type=int, default=100_000)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[256, 1024])
    parser.add_argument("--device", default=device)
    return parser


def run(args: argparse.Namespace, measure: Callable[[argparse.Namespace, int], dict], out: dict) -> dict:
    """Measure at each batch size, printing each as it comes and then the whole as one JSON object on the last line.

    :param args: the parsed options (``--threads`` is applied here)
    :param measure: ``measure(args, batch_size)`` gives one batch size's figures
    :param out: the figures so far (the run's settings); the conditions and the wall time are added
    """
    th.set_num_threads(args.threads)
    out["conditions"] = {
        "torch_threads": th.get_num_threads(), "cpu_count": os.cpu_count(), "loadavg_start": os.getloadavg(),
        "device": "cuda" if args.device == "auto" and th.cuda.is_available() else args.device, "torch": th.__version__,
    }  # fmt: skip
    start = time.perf_counter()
    for batch_size in args.batch_sizes:
        out[f"batch_{batch_size}"] = measure(args, batch_size)
        print(json.dumps({f"batch_{batch_size}": out[f"batch_{batch_size}"]}), flush=True)
    out["conditions"]["loadavg_end"] = os.getloadavg()
    out["wall_seconds"] = time.perf_counter() - start
    print(json.dumps(out))
    return out


def main() -> None:
    args = arguments(__doc__, 1200, "env steps per measurement (over all members)", 3, 2, "auto").parse_args()
    run(args, measure, {"env": args.env, "pop_size": POP_SIZE, "steps_per_measurement": args.steps, "repeats": args.repeats})


if __name__ == "__main__":
    main()
