"""LEMUR against the Oracle (ground-truth teacher utilities) at the same reduced budget and seed.

    python bench/lemur_vs_oracle.py [--env mo-halfcheetah-v5] [--steps 50000] [--explorer-steps 10000] [--seed 0]

Both runs use the env's block of zoo_configs/lemur.yml with the overrides below (smaller budget, batch 256). Prints one
JSON object on its last line: both hypervolumes (ground-truth teacher returns of the final members, the config's
reference point), their ratio, the same for each run's Pareto archive (every archived policy re-played: the set MORL/D
returns, as morl-baselines reports it), and LEMUR's reward-alignment figures.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch as th

from sb3_lemur.config import load_zoo_config
from sb3_lemur.lemur import LEMUR


def run(env_id: str, oracle: bool, overrides: list[str], seed: int, run_dir: str) -> dict:
    config = load_zoo_config("lemur", env_id, overrides=overrides)
    start = time.perf_counter()
    lemur = LEMUR(env_id, config, run_dir, seed=seed, oracle=oracle, log_formats=["csv"], verbose=0)
    lemur.learn()
    results = lemur.results()
    results["wall_time_s"] = time.perf_counter() - start
    # MORL/D's output set as morl-baselines reports it: every archived policy, re-played and scored by the teachers.
    results["archive"] = lemur.population.evaluate_archive() if lemur.population is not None else {}
    return results


def ratio(lemur_hypervolume: float | None, oracle_hypervolume: float | None) -> float | None:
    """LEMUR's hypervolume over the Oracle's, or None where either is missing or the Oracle's is zero."""
    if lemur_hypervolume is None or not oracle_hypervolume:
        return None
    return lemur_hypervolume / oracle_hypervolume


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="mo-halfcheetah-v5")
    parser.add_argument("--steps", type=int, default=50_000, help="MORL-stage env steps")
    parser.add_argument("--explorer-steps", type=int, default=10_000)
    parser.add_argument("--exchange-every", type=int, default=5_000)
    parser.add_argument("--feedback-interval", type=int, default=10_000)
    parser.add_argument("--queries", type=int, default=300, help="queries per teacher and session")
    parser.add_argument("--total-queries", type=int, default=1_200, help="query budget per teacher")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--log-dir", default=None, help="keep the two runs here (default: a temporary folder)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    overrides = [
        f"n_timesteps:{args.steps}",
        f"explorer_steps:{args.explorer_steps}",
        f"population.exchange_every:{args.exchange_every}",
        f"feedback_interval:{args.feedback_interval}",
        f"queries_per_session:{args.queries}",
        f"total_queries:{args.total_queries}",
        f"member.batch_size:{args.batch_size}",
        f"buffer_size:{args.steps + args.explorer_steps}",
        "checkpoint_freq:0",
    ]
    base = args.log_dir or tempfile.mkdtemp(prefix="lemur_vs_oracle_")
    lemur = run(args.env, False, overrides, args.seed, f"{base}/lemur")
    print("lemur:", json.dumps(lemur), flush=True)
    oracle = run(args.env, True, overrides, args.seed, f"{base}/oracle")
    print("oracle:", json.dumps(oracle), flush=True)
    summary = {
        "env": args.env,
        "seed": args.seed,
        "morl_steps": args.steps,
        "explorer_steps": args.explorer_steps,
        "queries_per_teacher": lemur["queries_per_teacher"],
        "ref_point": lemur["ref_point"],
        "lemur_hypervolume": lemur["hypervolume"],
        "oracle_hypervolume": oracle["hypervolume"],
        "hypervolume_ratio": ratio(lemur["hypervolume"], oracle["hypervolume"]),
        "lemur_archive_hypervolume": lemur["archive"].get("hypervolume"),
        "oracle_archive_hypervolume": oracle["archive"].get("hypervolume"),
        "archive_hypervolume_ratio": ratio(lemur["archive"].get("hypervolume"), oracle["archive"].get("hypervolume")),
        "lemur_spearman": (lemur["reward_alignment"] or {}).get("spearman"),
        "lemur_reward_alignment": lemur["reward_alignment"],
        "lemur_front": lemur["front"],
        "oracle_front": oracle["front"],
        "lemur_wall_time_s": lemur["wall_time_s"],
        "oracle_wall_time_s": oracle["wall_time_s"],
        "overrides": overrides,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
