"""Cost of the policy set (the Pareto archive): memory, disk, and the re-play at the end of a run, and how
``population.archive_size`` and ``population.archive_episodes`` bound them.

    python bench/archive_cost.py [--steps 3000] [--sizes 1,2,4] [--hopper-steps 2000]

Part 1, measured on a run: a LEMUR run on the shipped ``mo-two-goal-point-v0`` (its zoo config, ``--steps`` MORL steps)
writes its checkpoint and ``policy_set/``; the bench reports the archive's entries, their bytes in memory (policy
parameters, and the evaluation episodes kept to rescore them after every reward update), ``archive.pt`` and
``policy_set/`` on disk, and the re-play time, then the same with the archive pruned to each of ``--sizes`` entries
(crowding distance, as ``archive_size`` does) and with more re-play episodes.

Part 2, per entry on MO-Hopper (the zoo config's member, ``net_arch [256, 256]``): the bytes of one archived policy
(parameters; its zip in ``policy_set/``), of one 1000-step evaluation episode, and the re-play time per 1000 env steps
(an untrained member: Hopper episodes end early, so the time is measured over ``--hopper-steps`` steps and scaled).
Prints one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import torch as th

from sb3_lemur.algorithms import load_run
from sb3_lemur.config import load_zoo_config
from sb3_lemur.env_util import make_mo_env, make_scalarized_env
from sb3_lemur.morld.archive import ArchiveEntry
from sb3_lemur.morld.evaluation import play_episodes
from sb3_lemur.morld.members import make_member
from sb3_lemur.policy_set import plain_sac
from sb3_lemur.recipes import member_kwargs
from sb3_lemur.train import main as train_main


def tensor_bytes(state: dict[str, th.Tensor]) -> int:
    return int(sum(value.numel() * value.element_size() for value in state.values()))


def episode_bytes(episodes: list[Any] | None) -> int:
    arrays = ("observations", "actions", "next_observations", "native_rewards")
    return int(sum(getattr(e, name).nbytes for e in episodes or [] for name in arrays))


def folder_bytes(path: Path) -> int:
    return int(sum(p.stat().st_size for p in path.rglob("*") if p.is_file()))


def entry_memory(entries: list[ArchiveEntry]) -> dict[str, int]:
    return {
        "policy_bytes": sum(tensor_bytes(e.policy_state) for e in entries),
        "episode_bytes": sum(episode_bytes(e.episodes) for e in entries),
    }


def replay(run: Any, entries: list[ArchiveEntry], episodes: int) -> float:
    """Seconds to re-play ``entries`` for ``episodes`` each (the cache cleared first)."""
    population = run.population
    kept = population.archive.entries
    population.archive.entries = entries
    population.front.archive_replay = None
    try:
        return float(population.evaluate_archive(episodes)["replay_seconds"])
    finally:
        population.archive.entries = kept
        population.front.archive_replay = None


def measured_run(steps: int, sizes: list[int]) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        train_main(["--algo", "lemur", "--env", "mo-two-goal-point-v0", "-f", tmp, "-n", str(steps), "--verbose", "0",
                    "--no-plots"])  # fmt: skip
        (run_dir,) = Path(tmp).glob("lemur/*")
        results = json.loads((run_dir / "results.json").read_text())
        run = load_run(run_dir, log_formats=["csv"], verbose=0)
        entries = list(run.population.archive.entries)
        out: dict[str, Any] = {
            "env": "mo-two-goal-point-v0", "morl_steps": steps, "archive_size": len(entries),
            **entry_memory(entries),
            "archive_pt_bytes": (run_dir / "checkpoint" / "population" / "archive.pt").stat().st_size,
            "policy_set_bytes": folder_bytes(run_dir / "policy_set"),
            "replay_seconds_at_end": results["archive"]["replay_seconds"],
            "replay_episodes": results["archive"]["episodes"],
            "final_members_hv": results["final_members"]["hypervolume"], "policy_set_hv": results["hypervolume"],
        }  # fmt: skip
        bounded = []
        for size in sizes:
            archive = copy.copy(run.population.archive)
            archive.entries = list(entries)
            archive.prune(size)
            bounded.append({
                "archive_size": size, "entries": len(archive.entries), **entry_memory(archive.entries),
                "replay_seconds_1_episode": replay(run, archive.entries, 1),
                "replay_seconds_5_episodes": replay(run, archive.entries, 5),
            })  # fmt: skip
        out["bounded"] = bounded
        return out


def hopper_entry(hopper_steps: int) -> dict[str, Any]:
    config = load_zoo_config("lemur", "mo-hopper-v5")
    env = make_scalarized_env("mo-hopper-v5")
    member = make_member(env, **{k: v for k, v in member_kwargs(config, env.action_space).items() if k != "device"})
    state = {k: v.detach().cpu().clone() for k, v in member.policy.state_dict().items()}
    with tempfile.TemporaryDirectory() as tmp:
        zip_path = Path(tmp) / "policy.zip"
        plain_sac(member, state).save(zip_path)
        zip_bytes = zip_path.stat().st_size
    eval_env = make_mo_env("mo-hopper-v5")
    policy = member.policy
    policy.set_training_mode(False)
    obs_dim, act_dim = eval_env.observation_space.shape[0], eval_env.action_space.shape[0]
    native_dim = 3
    step_bytes = 4 * (2 * obs_dim + act_dim + native_dim)  # float32 observations, next observations, action, reward
    played, start, seed = 0, time.perf_counter(), 0
    while played < hopper_steps:
        episodes = play_episodes(lambda o: member.predict(o, deterministic=True)[0], eval_env, 1, seed)
        played += len(episodes[0].actions)
        seed += 1
    per_1000 = (time.perf_counter() - start) / played * 1000
    return {
        "env": "mo-hopper-v5", "net_arch": list(config.member.net_arch), "policy_bytes": tensor_bytes(state),
        "policy_zip_bytes": zip_bytes, "episode_bytes_1000_steps": 1000 * step_bytes,
        "replay_seconds_per_1000_steps": per_1000, "eval_episodes": config.eval_episodes, "steps_timed": played,
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="MORL steps of the measured run")
    parser.add_argument("--sizes", default="1,2,4", help="archive bounds to measure")
    parser.add_argument("--hopper-steps", type=int, default=2000, help="MO-Hopper env steps to time the re-play over")
    args = parser.parse_args()
    th.set_num_threads(1)
    out = {
        "run": measured_run(args.steps, [int(s) for s in args.sizes.split(",")]),
        "hopper_entry": hopper_entry(args.hopper_steps),
        "threads": 1,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
