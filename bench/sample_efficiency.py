"""Sample efficiency against morl-baselines' MORL/D on ground-truth teacher utilities, at equal env steps.

Both populations: 6 members, shared buffer, PSA, exchange every ``--exchange`` env steps, 10 update passes, batch 256,
learning starts 1000 (population steps), no weight transfer, the two teachers' ground-truth utilities (anchors
[0.6, 0.4] / [0.4, 0.6]) as the vector reward. Ours runs SB3 ``SAC`` members (a ``MemberSAC`` for the variants that
need one) through :class:`MORLDPopulation`; the peer is morl-baselines' ``MORLD`` with ``MOSAC`` members.

Both final fronts are computed by the same code: ``--eval-episodes`` deterministic episodes per member on a fresh env,
undiscounted teacher returns, hypervolume at ``--ref-point``.

Each (side, variant, seed) is one job, run in its own process (``--jobs`` at a time, ``--threads`` torch threads each)
and written to ``--out/<side>-<variant>-s<seed>.json``; a rerun skips finished jobs, so the bench resumes.

    python bench/sample_efficiency.py                                 # ours:default and peer:default, seeds 0 1
    python bench/sample_efficiency.py --runs ours:sb3 ours:sb3+q_lr --seeds 0
    python bench/sample_efficiency.py --runs ours:default@batched peer:default   # our batched engine against the peer

The last line is one JSON object: ``{"ours": {"hypervolume", "env_steps", ...}, "peer": {...}, "ratio": ..., "runs": ...}``
(``--summary-only``: from the jobs already in ``--out``, running none) with ``ratio`` = HV ours / HV peer (means over
the seeds found) for the first ours and the first peer run asked for, and
``time_ratio``: the wall time our run needs to first reach the peer's final hypervolume (on its own evaluation after
each turn), over the peer's wall time for its whole run. ``ours:<variant>@<engine>`` picks our population engine
(``sequential``, ``batched``, ``batched-warmup``: batched after a first iteration of solo turns, each in the six env
copies; ``batched-seqwarmup``: batched after a first iteration run as the sequential engine's turns; ``batched-seqwarmup3``:
the same after only three such turns).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

# Import the package next to this file (a worktree or a clone), not whichever copy pip installed.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TEACHERS = np.array([[0.6, 0.4], [0.4, 0.6]])
REF_POINT = np.array([-100.0, -500.0])

# Our member variants: keyword arguments of every member (SB3 SAC hyperparameters, MemberSAC options).
# "sb3" is the project's previous setting (SB3 SAC, one learning rate 3e-4, the paper's target_entropy_scale 0.3 read
# as -0.3 * action_dim = -1.8 on MO-HalfCheetah); each "+x" adds one of MO-SAC's differences to it.
OURS: dict[str, dict[str, Any]] = {
    "sb3": dict(learning_rate=3e-4, target_entropy=-1.8),
    "sb3+auto_entropy": dict(learning_rate=3e-4),
    "sb3+q_lr": dict(learning_rate=3e-4, critic_learning_rate=1e-3, target_entropy=-1.8),
    "sb3+actor_freq": dict(learning_rate=3e-4, target_entropy=-1.8, actor_update_freq=2),
    "sb3+vector_critic": dict(learning_rate=3e-4, target_entropy=-1.8, vector_critic=True),
    "q_lr+auto_entropy": dict(learning_rate=3e-4, critic_learning_rate=1e-3),
    "q_lr+ent_lr+auto_entropy": dict(learning_rate=3e-4, critic_learning_rate=1e-3, ent_coef_learning_rate=1e-3),
    "q_lr+ent_lr+auto_entropy+init": dict(
        learning_rate=3e-4, critic_learning_rate=1e-3, ent_coef_learning_rate=1e-3, network_init="mo_sac"
    ),
    "mosac": dict(
        learning_rate=3e-4, critic_learning_rate=1e-3, ent_coef_learning_rate=1e-3, actor_update_freq=2, vector_critic=True
    ),
    "paper": dict(learning_rate=3e-4, critic_learning_rate=3e-4, target_entropy=-1.8, batch_size=1024),
}
# What zoo_configs/lemur.yml's MO-HalfCheetah block now uses (the bench's "default").
ALIASES = {"default": "q_lr+ent_lr+auto_entropy+init"}
# Our population engines: a run "ours:<variant>@<engine>" trains the variant's members with that engine.
ENGINES: dict[str, dict[str, Any]] = {
    "sequential": dict(),
    "batched": dict(engine="batched"),
    "batched-warmup": dict(engine="batched", warmup_turns=6),
    "batched-seqwarmup": dict(engine="batched", warmup_turns=6, warmup_engine="sequential"),
    "batched-seqwarmup3": dict(engine="batched", warmup_turns=3, warmup_engine="sequential"),
}
# The peer's variants: MOSAC arguments. "default" is morl-baselines' (q_lr 1e-3) at batch 256; "paper" the paper's
# Appendix E values on Cheetah (Q LR 3e-4, batch 1024).
PEER: dict[str, dict[str, Any]] = {
    "default": dict(),
    "paper": dict(q_lr=3e-4, batch_size=1024),
}


class TeacherUtilities:
    """Wraps an MO env so its vector reward is the teachers' utilities ``W @ r`` (for the peer, which reads it)."""

    @staticmethod
    def make(env_id: str, weights: np.ndarray):
        import gymnasium as gym
        import mo_gymnasium as mo_gym

        class _Wrapper(gym.Wrapper):
            def __init__(self, env: gym.Env):
                super().__init__(env)
                self.reward_space = gym.spaces.Box(-np.inf, np.inf, (len(weights),), dtype=np.float32)
                self.unwrapped.reward_space = self.reward_space  # MOSAC reads env.unwrapped.reward_space

            def step(self, action):
                obs, reward, terminated, truncated, info = self.env.step(action)
                return obs, (weights @ np.asarray(reward)).astype(np.float32), terminated, truncated, info

        return _Wrapper(mo_gym.make(env_id))


def evaluate_front(act, env_id: str, episodes: int, seed: int) -> list[list[float]]:
    """Mean undiscounted teacher returns of ``episodes`` deterministic episodes, for one policy ``act(obs) -> action``."""
    import mo_gymnasium as mo_gym

    env = mo_gym.make(env_id)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, done = np.zeros(TEACHERS.shape[1]), False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += np.asarray(reward, dtype=np.float64)
            done = terminated or truncated
        returns.append(TEACHERS @ total)
    env.close()
    return np.mean(returns, axis=0).tolist()


def run_ours(variant: str, args: argparse.Namespace, seed: int) -> dict[str, Any]:
    from sb3_lemur.env_util import make_mo_env, make_vec_env
    from sb3_lemur.morld.batched import BatchedMORLDPopulation
    from sb3_lemur.morld.evaluation import greedy_action
    from sb3_lemur.morld.population import MORLDPopulation
    from sb3_lemur.reward_models.oracle import GroundTruthTeacherReward

    variant, _, engine = variant.partition("@")
    options = dict(ENGINES[engine or "sequential"])
    kwargs = dict(batch_size=256, learning_starts=1000, policy_kwargs=dict(net_arch=[256, 256]))
    kwargs.update(OURS[variant])
    batched = options.pop("engine", None) == "batched"
    if options.get("warmup_engine") == "sequential":
        options["solo_env"] = make_vec_env(args.env, 1, seed=seed)  # the sequential engine's env and seed
    population_class = BatchedMORLDPopulation if batched else MORLDPopulation
    population = population_class(
        make_vec_env(args.env, 6 if batched else 1, seed=seed), GroundTruthTeacherReward(TEACHERS), make_mo_env(args.env),
        pop_size=6, buffer_size=args.steps + 1000, exchange_every=args.exchange, update_passes=10, transfer=False,
        gamma=0.99, teacher_weights=TEACHERS, ref_point=REF_POINT, member_kwargs=kwargs, seed=seed, **options,
    )  # fmt: skip
    start = time.perf_counter()
    curve = []  # [env steps, wall seconds since the start, hypervolume of the population's own evaluation]
    while population.num_timesteps < args.steps:
        population.train_turn(min(args.exchange, args.steps - population.num_timesteps))
        curve.append([population.num_timesteps, time.perf_counter() - start, population.report().get("hypervolume")])
    wall = time.perf_counter() - start
    front = [
        evaluate_front(lambda obs, m=member: greedy_action(m.policy, obs), args.env, args.eval_episodes, 10_000)
        for member in population.members
    ]
    return {
        "env_steps": population.num_timesteps,
        "wall_s": wall,
        "train_s": population.timings["train_seconds"],
        "per_s": population.num_timesteps / wall,
        "per_s_train": population.num_timesteps / population.timings["train_seconds"],
        "curve": curve,
        "front": front,
        "member_kwargs": {k: v for k, v in kwargs.items() if k != "policy_kwargs"},
        "engine": engine or "sequential",
    }


def run_peer(variant: str, args: argparse.Namespace, seed: int) -> dict[str, Any]:
    import torch as th
    from morl_baselines.multi_policy.morld.morld import MORLD

    policy_args = dict(batch_size=256, buffer_size=args.steps + 1000, learning_starts=1000, net_arch=[256, 256])
    policy_args.update(PEER[variant])
    with contextlib.redirect_stdout(io.StringIO()):
        model = MORLD(
            TeacherUtilities.make(args.env, TEACHERS), policy_name="MOSAC", pop_size=6, exchange_every=args.exchange,
            shared_buffer=True, sharing_mechanism=[], update_passes=10, weight_adaptation_method="PSA", gamma=0.99,
            seed=seed, log=False, policy_args=policy_args,
        )  # fmt: skip
        start = time.perf_counter()
        model.train(args.steps, TeacherUtilities.make(args.env, TEACHERS), ref_point=REF_POINT, checkpoints=False)
        wall = time.perf_counter() - start

    def act(obs, agent):
        with th.no_grad():
            _, _, mean = agent.actor.get_action(th.as_tensor(obs).float().unsqueeze(0).to(agent.device))
        return mean[0].cpu().numpy()

    front = [
        evaluate_front(lambda obs, a=p.wrapped: act(obs, a), args.env, args.eval_episodes, 10_000) for p in model.population
    ]
    return {"env_steps": int(model.global_step), "wall_s": wall, "per_s": model.global_step / wall, "front": front,
            "policy_args": policy_args}  # fmt: skip


def job(args: argparse.Namespace) -> None:
    import torch as th

    th.set_num_threads(args.threads)
    side, variant = args.job.split(":")
    out = run_ours(variant, args, args.seed) if side == "ours" else run_peer(variant, args, args.seed)
    from sb3_lemur.metrics.front import hypervolume

    out["hypervolume"] = float(hypervolume(np.asarray(out["front"]), REF_POINT))
    out.update(side=side, variant=variant, seed=args.seed, env=args.env, threads=args.threads)
    path = Path(args.out) / f"{side}-{variant}-s{args.seed}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, path)


def summary(runs: list[str], args: argparse.Namespace) -> dict[str, Any]:
    table: dict[str, Any] = {}
    for run in runs:
        side, variant = run.split(":")
        rows = []
        for seed in args.seeds:
            path = Path(args.out) / f"{side}-{variant}-s{seed}.json"
            if path.exists():
                rows.append(json.loads(path.read_text()))
        if not rows:
            continue
        hv = [r["hypervolume"] for r in rows]
        table[run] = {
            "hypervolume": float(np.mean(hv)),
            "hypervolume_std": float(np.std(hv)),
            "hypervolume_per_seed": hv,
            "seeds": [r["seed"] for r in rows],
            "env_steps": int(np.mean([r["env_steps"] for r in rows])),
            "per_s": float(np.mean([r["per_s"] for r in rows])),
            "fronts": [r["front"] for r in rows],
            "wall_s": float(np.mean([r["wall_s"] for r in rows])),
            "curves": [r.get("curve") for r in rows],
        }
    out: dict[str, Any] = {"env": args.env, "ref_point": REF_POINT.tolist(), "runs": table}
    ours = next((table[r] for r in runs if r.startswith("ours:") and r in table), None)
    peer = next((table[r] for r in runs if r.startswith("peer:") and r in table), None)
    if ours is not None:
        out["ours"] = {k: ours[k] for k in ("hypervolume", "env_steps", "per_s")}
    if peer is not None:
        out["peer"] = {k: peer[k] for k in ("hypervolume", "env_steps", "per_s")}
    if ours is not None and peer is not None:
        out["ratio"] = ours["hypervolume"] / peer["hypervolume"] if peer["hypervolume"] > 0 else None
        out["speed_ratio"] = ours["per_s"] / peer["per_s"]
        # Time to front: the wall time at which each of our seeds first reaches the peer's final hypervolume (mean over
        # seeds) on its own evaluations after each turn, against the peer's wall time for its whole run.
        reached = [time_to(curve, peer["hypervolume"]) for curve in ours["curves"] if curve]
        out["time_to_peer_hypervolume_s"] = reached
        if reached and all(t is not None for t in reached):
            out["time_ratio"] = float(np.mean(reached)) / peer["wall_s"]
    return out


def resolve_alias(run: str) -> str:
    """``ours:default@batched`` -> ``ours:<the default's variant>@batched``; peer runs as they are."""
    if not run.startswith("ours:"):
        return run
    variant, at, engine = run[5:].partition("@")
    return f"ours:{ALIASES.get(variant, variant)}{at}{engine}"


def time_to(curve: list[list[float]], target: float) -> float | None:
    """Wall seconds at the first point of ``curve`` ([steps, seconds, hypervolume] rows) at or above ``target``."""
    for _, seconds, hv in curve:
        if hv is not None and hv >= target:
            return float(seconds)
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="mo-halfcheetah-v5")
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--exchange", type=int, default=5000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--runs", nargs="+", default=["ours:default", "peer:default"])
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2, help="jobs at a time")
    parser.add_argument("--summary-only", action="store_true", help="print the summary of the finished jobs; run none")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per job")
    parser.add_argument("--out", default="bench/results/sample_efficiency")
    parser.add_argument("--job", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    args.runs = [resolve_alias(r) for r in args.runs]
    if args.job:
        args.job = resolve_alias(args.job)
    for run in args.runs:
        side, _, variant = run.partition(":")
        variant, _, engine = variant.partition("@")
        if variant not in (OURS if side == "ours" else PEER if side == "peer" else {}) or (
            engine and (side != "ours" or engine not in ENGINES)
        ):
            parser.error(f"--runs {run!r}: use ours:<{'|'.join(OURS)}>[@<{'|'.join(ENGINES)}>] or peer:<{'|'.join(PEER)}>")
    if not args.summary_only and any(run.startswith("peer:") for run in [*args.runs, args.job or ""]):
        import importlib.util

        if importlib.util.find_spec("morl_baselines") is None:
            parser.error("--runs peer:...: morl-baselines is not installed; pip install -e '.[bench]'")
    if args.summary_only:
        print(json.dumps(summary(args.runs, args)))
        return
    Path(args.out).mkdir(parents=True, exist_ok=True)
    if args.job:
        job(args)
        return
    todo = [(run, seed) for seed in args.seeds for run in args.runs
            if not (Path(args.out) / f"{run.replace(':', '-')}-s{seed}.json").exists()]  # fmt: skip
    running: list[subprocess.Popen] = []
    common = ["--env", args.env, "--steps", str(args.steps), "--exchange", str(args.exchange), "--out", args.out,
              "--eval-episodes", str(args.eval_episodes), "--threads", str(args.threads)]  # fmt: skip
    while todo or running:
        running = [p for p in running if p.poll() is None]
        while todo and len(running) < args.jobs:
            run, seed = todo.pop(0)
            env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
            command = [sys.executable, __file__, "--job", run, "--seed", str(seed), *common]
            running.append(subprocess.Popen(command, env=env))
        time.sleep(2)
    print(json.dumps(summary(args.runs, args)))


if __name__ == "__main__":
    main()
