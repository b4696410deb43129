"""How long a person waits for the clips of each query on the labelling page.

A simulated labeller takes queries in serving order and answers each ``--think`` seconds after its clips are ready;
the clips are drawn by the run's renderer (a separate process, ``--render-ahead`` queries ahead). The wait of a query
is the time from the previous answer (or, for the first, from the session's start) until both its clips are ready.
Segments are random-action MO-HalfCheetah segments of 50 steps (the env's ``segment_length``).

Prints one JSON object on its last line: the first clip's wait, the median and max wait of the later queries, and the
median seconds to draw one query (two clips). With ``--compare``, the same session is run first with the renderer's
slow settings (MuJoCo's shadows and floor reflections drawn, ffmpeg's own choice of encoder threads) for
``--compare-queries`` queries, then with the chosen settings, and the ratios of their draw times are reported.

    MUJOCO_GL=osmesa python bench/labelling_clips.py --queries 6 --think 5 [--compare --compare-queries 2]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from sb3_lemur.env_util import make_mo_env
from sb3_lemur.human.clips import ClipRenderer, EnvMaker
from sb3_lemur.human.teacher import HumanTeacher
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.segments import SegmentBatch


def random_segments(env_id: str, n: int, length: int, seed: int) -> SegmentBatch:
    env = make_mo_env(env_id)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    observations, actions, next_observations = [], [], []
    for _ in range(n * length):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        next_obs, _, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        next_observations.append(next_obs)
        obs = env.reset()[0] if terminated or truncated else next_obs
    shape = (n, length, -1)
    return SegmentBatch(
        np.asarray(observations, np.float32).reshape(shape),
        np.asarray(actions, np.float32).reshape(shape),
        np.asarray(next_observations, np.float32).reshape(shape),
    )


SLOW_SETTINGS = {"shadows": True, "reflections": True, "encoder_threads": 0}


def session(args: argparse.Namespace, queries: int, settings: dict) -> dict:
    """One labelling session of ``queries`` queries with the renderer's ``settings``: the waits and draw times."""
    first = random_segments(args.env, queries, args.length, seed=0)
    second = random_segments(args.env, queries, args.length, seed=1)
    with tempfile.TemporaryDirectory() as folder:
        teacher = HumanTeacher("person", min_view_s=0.0)
        obs_dim, action_dim = first.observations.shape[-1], first.actions.shape[-1]
        teacher.attach(PreferenceDataset.open_or_create(Path(folder) / "person", "person", obs_dim, action_dim, args.length))
        teacher.enqueue(first, second, step=0)
        renderer = ClipRenderer(
            EnvMaker(args.env), fps=15, frame_size=args.frame_size, render_ahead=args.render_ahead,
            in_process=args.in_process, frame_stride=args.frame_stride, **settings,
        )  # fmt: skip
        renderer.watch(teacher)
        waits = []
        start = time.perf_counter()
        renderer.start()
        try:
            for _ in range(queries):
                query = teacher.next_query()
                while renderer.status(teacher, query) != "ready":
                    if renderer.status(teacher, query) == "failed":
                        raise SystemExit(f"rendering failed: {renderer.error(teacher, query.query_id)}")
                    time.sleep(0.05)
                waits.append(time.perf_counter() - start)
                time.sleep(args.think)
                teacher.answer(query.query_id, 1)
                start = time.perf_counter()
        finally:
            renderer.stop()
    later = waits[1:] or [0.0]
    return {
        "queries": queries,
        "settings": {"shadows": False, "reflections": False, "encoder_threads": 1, **settings},
        "first_wait_s": round(waits[0], 2),
        "median_wait_s": round(float(np.median(later)), 2),
        "max_wait_s": round(float(np.max(later)), 2),
        "median_query_render_s": round(float(np.median(renderer.render_seconds)), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="mo-halfcheetah-v5")
    parser.add_argument("--queries", type=int, default=6)
    parser.add_argument("--length", type=int, default=50)
    parser.add_argument("--think", type=float, default=5.0, help="seconds the labeller watches before answering")
    parser.add_argument("--render-ahead", type=int, default=8)
    parser.add_argument("--frame-size", type=int, default=256)
    parser.add_argument("--frame-stride", type=int, default=1, help="draw every k-th step (human.frame_stride)")
    parser.add_argument("--shadows", action="store_true", help="draw MuJoCo's shadows (human.shadows)")
    parser.add_argument("--reflections", action="store_true", help="draw MuJoCo's reflections (human.reflections)")
    parser.add_argument("--in-process", action="store_true", help="draw in a thread of this process instead")
    parser.add_argument("--compare", action="store_true", help="run the slow settings first, in the same call")
    parser.add_argument("--compare-queries", type=int, default=2, help="queries of the slow-settings session")
    args = parser.parse_args()

    chosen = {"shadows": args.shadows, "reflections": args.reflections}
    result = {
        "env": args.env,
        "segment_length": args.length,
        "think_s": args.think,
        "frame_size": args.frame_size,
        "frame_stride": args.frame_stride,
        "render_ahead": args.render_ahead,
        "renderer": "thread" if args.in_process else "process",
    }
    if args.compare:
        slow = session(args, args.compare_queries, SLOW_SETTINGS)
        print(f"slow settings: {json.dumps(slow)}", flush=True)
    now = session(args, args.queries, chosen)
    result.update(now)
    if args.compare:
        result["slow_settings"] = slow
        result["render_speedup"] = round(slow["median_query_render_s"] / max(now["median_query_render_s"], 1e-9), 1)
        result["first_wait_speedup"] = round(slow["first_wait_s"] / max(now["first_wait_s"], 1e-9), 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
