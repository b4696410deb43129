"""Query coverage benchmark: does each teacher's learned reward see what running is worth, given where its queries
come from?

    python bench/query_coverage.py [--cache bench/results/query_coverage] [--explorer-steps 8000,30000]
                                   [--oracle-run RUN_DIR] [--budgets 300,1200] [--rows base,recent,...] [--epochs 20]

Stage 1 (built once, cached under ``--cache``; later calls reuse it) is a pool of behaviour data on MO-HalfCheetah:

- the k-NN state-entropy explorer's buffer (:mod:`sb3_lemur.exploration`) after each of ``--explorer-steps``, and its
  policy at those points;
- an Oracle run (LEMUR's pipeline on the true utilities, ``--algo oracle``) trained once by the bench with
  ``--oracle-args`` (or loaded from ``--oracle-run``): its shared buffer holds pre-training then the members' data in
  the order they were collected, so a buffer prefix is what a run's buffer held at a MORL step; its final members run;
- rollouts of a fixed policy set: keeping still (zero action), uniformly random, the explorer at the shortest cached
  length, and the Oracle's members at the teachers' one-hot weights; plus held-out rollouts of the members.

Stage 2 fits, for every row (a query source and the levers around it) and label budget, each scripted teacher's model
with the project's own :class:`~sb3_lemur.reward_learner.PreferenceRewardLearner` (teachers of
:mod:`sb3_lemur.preferences.teachers`, samplers and query sources of :mod:`sb3_lemur.preferences.query_sampling`) and
reports per teacher:

- ``ordered``: the share of policy pairs of the fixed set whose learned returns are ordered as their true returns;
- ``runners_above_still``: whether every running Oracle member (forward-velocity return per episode above
  :data:`RUNNING_RETURN`) that the teacher truly prefers to keeping still also has a learned return above keeping
  still's;
- ``spearman``: per-state Spearman of the learned reward against the teacher's utility on held-out states of the
  Oracle's running members.

Sessions follow a schedule of fractions of the MORL stage: a session at fraction f draws its queries from the Oracle
run's buffer as it was at MORL step f * (its MORL steps), the budget split evenly over the sessions. Models are fitted
once after the last session (a sampler that needs a model, entropy or disagreement, gets a fit after every session).

The last line is one JSON object: per row and budget, the per-teacher figures and their means.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_lemur.env_util import make_mo_env
from sb3_lemur.metrics import per_state_correlations
from sb3_lemur.morld.evaluation import Episode, play_episodes
from sb3_lemur.preferences import ScriptedTeacher, TeacherPanel
from sb3_lemur.preferences.query_sampling import make_query_sampler, query_source_kwargs
from sb3_lemur.preferences.segments import chronological_positions
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models.settings import RewardModelConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
from learned_return_probe import archived_policy  # noqa: E402
from reward_learning import PAPER_LR, PAPER_TEACHERS  # noqa: E402

ENV_ID = "mo-halfcheetah-v5"
DEFAULT_CACHE = Path(__file__).resolve().parent / "results" / "query_coverage"
# The Oracle the bench trains: the evidence runs' pre-training (8k) and turn length, 2 members (the teachers' one-hot
# weights) over 30k MORL steps, so that each member runs after about 15k own steps.
ORACLE_ARGS = [
    "explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:30000", "population.pop_size:2",
    "population.exchange_every:5000", "eval_episodes:1", "checkpoint_freq:10000",
]  # fmt: skip
EPISODE_SEED = 1000  # fixed-set rollouts; held-out member rollouts use EPISODE_SEED + 500
# Sessions as fractions of the MORL stage: the first evidence runs' (0, 15k, 30k, 45k of 60k), one that asks earlier
# (0, 5k, 10k, 20k, 40k of 60k) and the later sessions of the shipped evidence (0, 10k, 25k, 40k, 50k of 60k).
SCHEDULES = {
    "evidence": [0.0, 0.25, 0.5, 0.75],
    "early": [0.0, 1 / 12, 1 / 6, 1 / 3, 2 / 3],
    "later": [0.0, 1 / 6, 5 / 12, 2 / 3, 5 / 6],
    "once": [0.0],
}


# ---------------------------------------------------------------------------------------------------- the pool
@dataclass
class ArrayStore:
    """A replay buffer's arrays (one env column), oldest first: what the segment samplers read (``EpisodeStore``).

    :param observations: (N, 1, obs_dim)
    :param actions: (N, 1, action_dim)
    :param next_observations: (N, 1, obs_dim)
    :param native_rewards: (N, 1, d)
    :param episode_ids: (N, 1)
    :param dones: (N, 1)
    :param timeouts: (N, 1)
    """

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    native_rewards: np.ndarray
    episode_ids: np.ndarray
    dones: np.ndarray
    timeouts: np.ndarray
    n_envs: int = 1
    full: bool = False
    pos: int = field(init=False)
    buffer_size: int = field(init=False)

    def __post_init__(self) -> None:
        self.pos = self.buffer_size = len(self.observations)

    FIELDS = ("observations", "actions", "next_observations", "native_rewards", "episode_ids", "dones", "timeouts")

    @classmethod
    def of_buffer(cls, buffer: Any) -> ArrayStore:
        """The first env column of a (possibly wrapped-around) replay buffer, in chronological order."""
        positions = chronological_positions(buffer)
        return cls(*(np.asarray(getattr(buffer, name)[positions, :1]) for name in cls.FIELDS))

    @classmethod
    def of_episodes(cls, episodes: list[Episode]) -> ArrayStore:
        """Rollouts as a store, one episode id each, each ending in a truncation (the time limit)."""
        steps = [len(ep.observations) for ep in episodes]
        ids = np.concatenate([np.full(n, i) for i, n in enumerate(steps)])
        ends = np.zeros(sum(steps), dtype=np.float32)
        ends[np.cumsum(steps) - 1] = 1.0
        arrays = (np.concatenate([getattr(ep, f) for ep in episodes]) for f in cls.FIELDS[:4])
        return cls(*(a[:, None] for a in (*arrays, ids, ends, ends)))

    def prefix(self, n: int) -> ArrayStore:
        """The first ``n`` transitions (the buffer as it was after n steps)."""
        return ArrayStore(*(getattr(self, name)[:n] for name in self.FIELDS))

    def last(self, window: int) -> ArrayStore:
        """The last ``window`` transitions."""
        start = max(0, self.pos - window)
        return ArrayStore(*(getattr(self, name)[start:] for name in self.FIELDS))

    def save(self, path: Path) -> None:
        np.savez_compressed(path, **{name: getattr(self, name) for name in self.FIELDS})

    @classmethod
    def load(cls, path: Path) -> ArrayStore:
        with np.load(path) as data:
            return cls(*(data[name] for name in cls.FIELDS))


def adopt_pretraining(cache: Path, start: Path) -> None:
    """Take a run's pre-training checkpoint (``explorer.zip``, ``buffer.pkl`` and ``lemur.json`` of a LEMUR or Oracle
    checkpoint written before its MORL stage) as the explorer's first milestone and the state later ones continue from.
    """
    from stable_baselines3.common.save_util import load_from_pkl

    steps = int(json.loads((start / "lemur.json").read_text())["explorer_timesteps"])
    ArrayStore.of_buffer(load_from_pkl(start / "buffer.pkl")).save(cache / f"explorer_{steps}.npz")
    shutil.copyfile(start / "explorer.zip", cache / f"explorer_{steps}.zip")
    shutil.copyfile(start / "explorer.zip", cache / "explorer_last.zip")
    shutil.copyfile(start / "buffer.pkl", cache / "explorer_last_buffer.pkl")
    (cache / "explorer_state.json").write_text(json.dumps({"steps": steps}))
    print(f"explorer: {steps} steps taken from {start}", flush=True)


def build_explorer(cache: Path, milestones: list[int], seed: int, start: Path | None = None) -> None:
    """Pre-train the k-NN explorer, saving its buffer and its policy at every milestone (env steps).

    The explorer and its buffer are also kept at the last milestone reached, so a later call with a longer milestone
    continues from there instead of starting again. With ``start`` (see :func:`adopt_pretraining`), a run's own
    pre-training is the first milestone.
    """
    from stable_baselines3 import SAC
    from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

    from sb3_lemur.env_util import make_vec_env
    from sb3_lemur.exploration import KNNStateEntropyReward, make_explorer, pretrain

    state = cache / "explorer_state.json"
    if start is not None and not state.exists():
        adopt_pretraining(cache, start)
    todo = sorted(n for n in milestones if not (cache / f"explorer_{n}.npz").exists())
    if not todo:
        return
    capacity = max(todo[-1], 100_000)
    done = json.loads(state.read_text())["steps"] if state.exists() else 0
    if done and done < todo[0]:
        env = make_vec_env(ENV_ID, n_envs=1, seed=seed)
        explorer = SAC.load(cache / "explorer_last.zip", env=env, device="cpu")
        buffer = load_from_pkl(cache / "explorer_last_buffer.pkl")
        buffer.set_reward_function(KNNStateEntropyReward(buffer, seed=seed))
        buffer.weight = [1.0]
        explorer.replay_buffer = buffer
        print(f"explorer: continuing from {done} steps", flush=True)
    else:
        explorer, buffer = make_explorer(ENV_ID, buffer_size=capacity, seed=seed, learning_starts=1000)
        done = 0
    for n in todo:
        start = time.perf_counter()
        pretrain(explorer, n - done)
        print(f"explorer: {n} steps ({(n - done) / (time.perf_counter() - start):.1f} steps/s wall)", flush=True)
        done = n
        ArrayStore.of_buffer(buffer).save(cache / f"explorer_{n}.npz")
        explorer.save(cache / f"explorer_{n}.zip", exclude=["replay_buffer"])
        explorer.save(cache / "explorer_last.zip", exclude=["replay_buffer"])
        save_to_pkl(cache / "explorer_last_buffer.pkl", buffer)
        state.write_text(json.dumps({"steps": n}))


def build_oracle(cache: Path, oracle_args: list[str], seed: int) -> Path:
    """Train the Oracle once with the project's CLI (its run folder under the cache); return the run directory."""
    log_folder = cache / "oracle_logs"
    run_dir = log_folder / "oracle" / f"{ENV_ID}_1"
    if (run_dir / "results.json").exists():
        return run_dir
    command = [sys.executable, "-m", "sb3_lemur.train", "--algo", "oracle", "--env", ENV_ID, "--seed", str(seed),
               "-f", str(log_folder), "--no-plots", "--verbose", "0", "-params", *oracle_args]  # fmt: skip
    if run_dir.exists():
        command = [sys.executable, "-m", "sb3_lemur.train", "--resume", str(run_dir), "--no-plots", "--verbose", "0"]
    print("oracle:", " ".join(command), flush=True)
    start = time.perf_counter()
    subprocess.run(command, check=True)
    print(f"oracle: trained in {time.perf_counter() - start:.0f} s", flush=True)
    return run_dir


def fixed_policies(cache: Path, oracle: Any, milestones: list[int]) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """The fixed policy set: keeping still, random, the explorer at the shortest pre-training, the Oracle's members."""
    from stable_baselines3 import SAC

    env = make_mo_env(ENV_ID)
    low, high = env.action_space.low, env.action_space.high
    env.close()
    rng = np.random.default_rng(EPISODE_SEED)
    policies: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        "still": lambda obs: np.zeros(low.shape, dtype=np.float32),
        "random": lambda obs: np.asarray(rng.uniform(low, high), dtype=np.float32),
    }
    model = SAC.load(cache / f"explorer_{min(milestones)}.zip", device="cpu")
    policies[f"explorer_{min(milestones)}"] = lambda obs: model.predict(obs, deterministic=True)[0]
    m = len(oracle.active)
    for i, name in enumerate(oracle.active):
        policies[f"oracle_{name}"] = archived_policy(oracle, np.eye(m)[i])
    return policies


def build_rollouts(cache: Path, oracle_run: Path, milestones: list[int], episodes: int) -> None:
    """Roll out the fixed policy set (and held-out member episodes) once; cache the Oracle's buffer as a store."""
    from sb3_lemur.algorithms import load_run

    if (cache / "rollouts.npz").exists() and (cache / "oracle_buffer.npz").exists():
        return
    oracle = load_run(oracle_run, log_formats=["csv"], verbose=0)
    ArrayStore.of_buffer(oracle.buffer).save(cache / "oracle_buffer.npz")
    env = make_mo_env(ENV_ID)
    stores: dict[str, ArrayStore] = {}
    for label, policy in fixed_policies(cache, oracle, milestones).items():
        stores[label] = ArrayStore.of_episodes(play_episodes(policy, env, episodes, EPISODE_SEED))
        if label.startswith("oracle_"):
            stores[f"heldout_{label}"] = ArrayStore.of_episodes(play_episodes(policy, env, episodes, EPISODE_SEED + 500))
        returns = stores[label].native_rewards.sum(0)[0] / episodes
        print(f"rollouts: {label}: native return per episode {np.round(returns, 1).tolist()}", flush=True)
    env.close()
    flat = {f"{label}/{name}": getattr(store, name) for label, store in stores.items() for name in ArrayStore.FIELDS}
    np.savez_compressed(cache / "rollouts.npz", **flat)
    (cache / "oracle_meta.json").write_text(
        json.dumps({"morl_steps": int(oracle.num_timesteps), "explorer_steps": int(oracle.config.explorer_steps)})
    )


@dataclass
class Pool:
    """The cached behaviour data."""

    explorer: dict[int, ArrayStore]
    oracle_buffer: ArrayStore
    oracle_explorer_steps: int
    oracle_morl_steps: int
    rollouts: dict[str, ArrayStore]

    @classmethod
    def load(cls, cache: Path, milestones: list[int]) -> Pool:
        meta = json.loads((cache / "oracle_meta.json").read_text())
        rollouts: dict[str, dict[str, np.ndarray]] = {}
        with np.load(cache / "rollouts.npz") as data:
            for key in data.files:
                label, name = key.split("/")
                rollouts.setdefault(label, {})[name] = data[key]
        return cls(
            {n: ArrayStore.load(cache / f"explorer_{n}.npz") for n in milestones if (cache / f"explorer_{n}.npz").exists()},
            ArrayStore.load(cache / "oracle_buffer.npz"),
            int(meta["explorer_steps"]),
            int(meta["morl_steps"]),
            {label: ArrayStore(*(arrays[name] for name in ArrayStore.FIELDS)) for label, arrays in rollouts.items()},
        )

    def run_buffer(self, fraction: float) -> ArrayStore:
        """The Oracle run's buffer as it was at ``fraction`` of its MORL stage."""
        return self.oracle_buffer.prefix(self.oracle_explorer_steps + int(round(fraction * self.oracle_morl_steps)))


def markdown_table(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table: one line per row and budget, per teacher ordered share, whether the running
    members it prefers to keeping still are learned so, and held-out Spearman."""

    def mark(value: bool | None) -> str:
        return "-" if value is None else ("yes" if value else "no")

    lines = [
        "| row | source | schedule | query source | sampler | model | labels | ordered A, B | runners > still A, B "
        "| Spearman A, B (mean) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, budgets in summary["results"].items():
        row = summary["rows"][name]
        model = ", ".join(f"{k}: {v}" for k, v in row["model"].items()) or "default"
        for budget, entry in budgets.items():
            teachers = entry["per_teacher"]
            ordered = ", ".join(f"{t['ordered']:.2f}" for t in teachers.values())
            above = ", ".join(mark(t["runners_above_still"]) for t in teachers.values())
            spearman = ", ".join(f"{t['spearman']:.2f}" for t in teachers.values())
            lines.append(
                f"| {name} | {row['source']} | {row['schedule']} | {row['query_source']} | {row['sampler']} | {model} "
                f"| {budget} | {ordered} | {above} | {spearman} ({entry['spearman']:.3f}) |"
            )
    return "\n".join(lines)


def build_pool(args: argparse.Namespace) -> Path:
    """Stage 1: the Oracle run, the explorer's milestones and the rollouts, each built once."""
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    oracle_run = Path(args.oracle_run) if args.oracle_run else build_oracle(cache, args.oracle_args, args.seed)
    build_explorer(cache, args.explorer_steps, args.seed, Path(args.explorer_start) if args.explorer_start else None)
    build_rollouts(cache, oracle_run, args.explorer_steps, args.episodes)
    return oracle_run


# ---------------------------------------------------------------------------------------------------- the rows
@dataclass(frozen=True)
class Row:
    """One way of asking: where the queries come from and the levers around it.

    :param source: ``run`` (sessions over the Oracle run's buffer as it grew), ``pre<N>+run`` (the same with the
        explorer's N-step buffer in place of the run's own pre-training), ``explorer_<N>`` (every label from the
        N-step pre-training buffer, one session) or ``runners`` (one session over the Oracle members' last 10k steps)
    :param schedule: a key of :data:`SCHEDULES` (sessions as fractions of the MORL stage)
    :param query_source: ``uniform``, ``recent`` or ``mixture`` (the config's ``query_source``)
    :param sampler: the config's ``query_sampler``
    :param model: reward-model overrides (``reward_model`` section)
    """

    source: str
    schedule: str = "evidence"
    query_source: str = "uniform"
    sampler: str = "uniform"
    model: tuple[tuple[str, Any], ...] = ()


RECENT_SHARE = 0.5  # the mixture's share of recent segments (the config default)
ROWS = {
    # pre-training only: what the first session of a run sees
    "pretrain_8k": Row("explorer_8000", "once"),
    "pretrain_30k": Row("explorer_30000", "once"),
    "pretrain_60k": Row("explorer_60000", "once"),
    "pretrain_100k": Row("explorer_100000", "once"),
    "runners": Row("runners", "once"),
    # a run's sessions (the evidence runs' schedule)
    "run_uniform": Row("run"),
    "run_recent": Row("run", query_source="recent"),
    "run_mixture": Row("run", query_source="mixture"),
    "run_uniform_early": Row("run", "early"),
    "run_recent_early": Row("run", "early", "recent"),
    "run_mixture_early": Row("run", "early", "mixture"),
    "run_entropy": Row("run", sampler="entropy"),
    "run_disagreement": Row("run", sampler="disagreement"),
    "run_mixture_early_disagreement": Row("run", "early", "mixture", "disagreement"),
    "run_unnormalised": Row("run", model=(("normalize_inputs", False),)),
    # L2 weight decay on the reward model: a smaller extrapolation off the data (keeping still's zero actions)
    "run_mixture_early_wd1e-4": Row("run", "early", "mixture", model=(("weight_decay", 1e-4),)),
    "run_mixture_early_wd1e-3": Row("run", "early", "mixture", model=(("weight_decay", 1e-3),)),
    "run_mixture_early_disagreement_wd1e-3": Row("run", "early", "mixture", "disagreement", model=(("weight_decay", 1e-3),)),
    "run_pre30k": Row("pre30000+run"),
    "run_pre30k_mixture_early": Row("pre30000+run", "early", "mixture"),
    "run_pre100k": Row("pre100000+run"),
    "run_pre100k_mixture_early": Row("pre100000+run", "early", "mixture"),
    # the paper's main ablation at equal labels
    "run_uniform_ensemble": Row("run", model=(("kind", "ensemble"),)),
    "run_mixture_early_ensemble": Row("run", "early", "mixture", model=(("kind", "ensemble"),)),
    "run_disagreement_ensemble": Row("run", sampler="disagreement", model=(("kind", "ensemble"),)),
    # the shipped MO-HalfCheetah queries (disagreement over the mixture) at the evidence runs' later sessions
    "run_shipped": Row("run", "later", "mixture", "disagreement"),
    "run_shipped_ensemble": Row("run", "later", "mixture", "disagreement", model=(("kind", "ensemble"),)),
}
# What one call runs by default (about 40 s per row and budget pair on a free core at 10 epochs); the other rows
# through --rows. Rows whose pre-training length is not cached are skipped.
DEFAULT_ROWS = (
    "pretrain_8k", "run_uniform", "run_mixture_early", "run_uniform_ensemble", "runners", "run_recent", "run_mixture",
    "run_uniform_early", "run_disagreement", "run_mixture_early_ensemble", "run_unnormalised", "run_entropy",
    "pretrain_30k", "run_pre30k", "run_pre30k_mixture_early",
)  # fmt: skip


def pretraining_of(row: Row) -> int | None:
    """The explorer milestone a row's source needs (None: the Oracle run's own data only)."""
    if row.source.startswith("explorer_"):
        return int(row.source.split("_")[1])
    if row.source.startswith("pre") and row.source.endswith("+run"):
        return int(row.source[3:-4])
    return None


def concatenate(first: ArrayStore, second: ArrayStore) -> ArrayStore:
    """Two stores one after the other (the second's episode ids shifted past the first's)."""
    arrays = {name: np.concatenate([getattr(first, name), getattr(second, name)]) for name in ArrayStore.FIELDS}
    arrays["episode_ids"][len(first.observations) :] += first.episode_ids.max() + 1
    return ArrayStore(*(arrays[name] for name in ArrayStore.FIELDS))


def session_store(pool: Pool, row: Row, fraction: float) -> ArrayStore:
    """The buffer a session at ``fraction`` of the MORL stage draws from."""
    if row.source == "run":
        return pool.run_buffer(fraction)
    if row.source.startswith("pre") and row.source.endswith("+run"):
        explorer = pool.explorer[int(pretraining_of(row))]
        morl = pool.oracle_buffer.prefix(pool.oracle_explorer_steps + int(round(fraction * pool.oracle_morl_steps)))
        return concatenate(explorer, ArrayStore(*(getattr(morl, n)[pool.oracle_explorer_steps :] for n in ArrayStore.FIELDS)))
    if row.source == "runners":
        return pool.oracle_buffer.last(10_000)
    return pool.explorer[int(pretraining_of(row))]


def fit_row(args: argparse.Namespace, pool: Pool, row: Row, budget: int, spaces: tuple[Any, Any]) -> PreferenceRewardLearner:
    """Ask the scripted teachers along the row's sessions and fit their models with the project's learner."""
    teachers = TeacherPanel(
        ScriptedTeacher(name, w, seed=args.seed + i) for i, (name, w) in enumerate(PAPER_TEACHERS[ENV_ID].items())
    )
    config = RewardModelConfig(learning_rate=PAPER_LR[ENV_ID], **dict(row.model))
    # The window in the bench's Oracle steps: one member turn (5000) of its 30k MORL steps, 10k of a 60k run.
    window = max(1, int(round(args.recent_fraction * pool.oracle_morl_steps)))
    source = {"query_source": row.query_source, "query_recent_steps": window, "query_recent_share": RECENT_SHARE}
    sampler = make_query_sampler(row.sampler, **query_source_kwargs(argparse.Namespace(**source)))
    fractions = SCHEDULES[row.schedule]
    counts = np.diff(np.linspace(0, budget, len(fractions) + 1).round().astype(int))
    needs_model = row.sampler != "uniform"
    th.manual_seed(args.seed)
    with tempfile.TemporaryDirectory() as data_dir:
        learner = PreferenceRewardLearner(teachers, *spaces, data_dir, config, args.segment_length, sampler, seed=args.seed)
        for fraction, count in zip(fractions, counts):
            learner.collect(session_store(pool, row, fraction), int(count), step=int(fraction * 60_000))
            if needs_model and fraction != fractions[-1]:
                learner.update(epochs=args.session_epochs)
        learner.update(epochs=args.epochs)
    return learner


RUNNING_RETURN = 100.0  # forward-velocity return per episode above which a member runs (keeping still: 0)


def running_members(pool: Pool, episodes: int) -> list[str]:
    """The Oracle members of the fixed set that run forward (velocity return above :data:`RUNNING_RETURN`)."""
    return [
        label
        for label, store in pool.rollouts.items()
        if label.startswith("oracle_") and store.native_rewards[:, 0, 0].sum() / episodes > RUNNING_RETURN
    ]


def beats_still(returns: dict[str, dict[str, float]], runners: list[str]) -> bool | None:
    """Whether the learned return of every running member that the teacher truly prefers to keeping still is above
    keeping still's (None when the teacher prefers none of them).

    :param returns: policy -> {"true", "learned"} returns of one teacher
    :param runners: the running members
    """
    eligible = [label for label in runners if returns[label]["true"] > returns["still"]["true"]]
    if not eligible:
        return None
    return all(returns[label]["learned"] > returns["still"]["learned"] for label in eligible)


def summarise(per_teacher: dict[str, dict[str, Any]], runners: list[str]) -> dict[str, Any]:
    """A (row, budget)'s means over the teachers; each teacher's ``runners_above_still`` from its returns."""
    for scores in per_teacher.values():
        scores["runners_above_still"] = beats_still(scores["returns"], runners)
    return {
        "ordered": float(np.mean([v["ordered"] for v in per_teacher.values()])),
        "runners_above_still": int(sum(bool(v["runners_above_still"]) for v in per_teacher.values())),
        "spearman": float(np.mean([v["spearman"] for v in per_teacher.values()])),
    }


def score(learner: PreferenceRewardLearner, pool: Pool, episodes: int) -> dict[str, dict[str, Any]]:
    """Per teacher: ordered policy pairs, running members above keeping still, held-out Spearman on their states."""

    def predict(store: ArrayStore) -> np.ndarray:
        tensors = (th.as_tensor(getattr(store, n)[:, 0]) for n in ("observations", "actions", "next_observations"))
        with th.no_grad():
            return learner.vector_reward(*tensors).numpy()

    policies = [label for label in pool.rollouts if not label.startswith("heldout_")]
    learned = {label: predict(pool.rollouts[label]).sum(0) / episodes for label in policies}
    runners = running_members(pool, episodes)
    heldout = pool.rollouts[f"heldout_{runners[0]}"] if runners else None
    for label in runners[1:]:
        heldout = concatenate(heldout, pool.rollouts[f"heldout_{label}"])
    if heldout is None:  # no member runs: score the held-out states of all of them
        heldout = concatenate(*(pool.rollouts[label] for label in pool.rollouts if label.startswith("heldout_")))
    heldout_predicted = predict(heldout)
    result = {}
    for j, name in enumerate(learner.teacher_names):
        anchor = np.asarray(learner.panel[name].anchor, dtype=np.float64)
        true = {label: float(pool.rollouts[label].native_rewards[:, 0].astype(np.float64).sum(0) @ anchor) / episodes
                for label in policies}  # fmt: skip
        pairs = [(a, b) for i, a in enumerate(policies) for b in policies[i + 1 :] if true[a] != true[b]]
        ordered = [np.sign(learned[a][j] - learned[b][j]) == np.sign(true[a] - true[b]) for a, b in pairs]
        heldout_true = heldout.native_rewards[:, 0].astype(np.float64) @ anchor
        result[name] = {
            "ordered": float(np.mean(ordered)),
            "spearman": per_state_correlations(heldout_predicted[:, j], heldout_true)["spearman"],
            "returns": {
                label: {"true": round(true[label], 1), "learned": round(float(learned[label][j]), 2)} for label in policies
            },  # fmt: skip
        }
    return result


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """Stage 2: every row at every budget; one printed line each, and the summary."""
    pool = Pool.load(Path(args.cache), args.explorer_steps)
    env = make_mo_env(ENV_ID)
    spaces = (env.observation_space, env.action_space)
    env.close()
    names = args.rows.split(",") if args.rows else list(DEFAULT_ROWS)
    unknown = [name for name in names if name not in ROWS]
    if unknown:
        raise SystemExit(f"error: --rows: unknown row {unknown[0]!r}: the rows are {', '.join(ROWS)}")
    available = [name for name in names if pretraining_of(ROWS[name]) in (None, *pool.explorer)]
    results: dict[str, dict[str, Any]] = {}
    runners = running_members(pool, args.episodes)
    # Each (row, budget) is appended to a results file as it finishes; a later call with the same settings reuses it.
    done_file = Path(args.cache) / f"results_e{args.epochs}_s{args.session_epochs}_seed{args.seed}.jsonl"
    done = {}
    if done_file.exists():
        for line in done_file.read_text().splitlines():
            record = json.loads(line)
            done[(record["row"], record["budget"], json.dumps(record["definition"]))] = record["entry"]
    for name in available:
        row = ROWS[name]
        definition = json.loads(json.dumps(row.__dict__ | {"model": dict(row.model)}))
        for budget in args.budgets:
            key = (name, budget, json.dumps(definition))
            if key in done:
                entry = done[key]
            else:
                start = time.perf_counter()
                per_teacher = score(fit_row(args, pool, row, budget, spaces), pool, args.episodes)
                entry = {"seconds": round(time.perf_counter() - start, 1), "per_teacher": per_teacher}
                with done_file.open("a") as handle:
                    handle.write(json.dumps({"row": name, "budget": budget, "definition": definition, "entry": entry}) + "\n")
            per_teacher = entry["per_teacher"]
            entry = {**summarise(per_teacher, runners), "seconds": entry["seconds"], "per_teacher": per_teacher}
            results.setdefault(name, {})[str(budget)] = entry
            brief = {t: {k: v[k] for k in ("ordered", "runners_above_still", "spearman")} for t, v in per_teacher.items()}
            means = {k: entry[k] for k in ("ordered", "runners_above_still", "spearman", "seconds")}
            print(f"{name} {budget}: {json.dumps(means)} {json.dumps(brief)}", flush=True)
    true_returns = {label: store.native_rewards[:, 0].sum(0).round(1).tolist() for label, store in pool.rollouts.items()}
    return {
        "env": ENV_ID,
        "budgets": args.budgets,
        "epochs": args.epochs,
        "explorer_steps": sorted(pool.explorer),
        "oracle_morl_steps": pool.oracle_morl_steps,
        "native_returns": {k: [round(x / args.episodes, 1) for x in v] for k, v in true_returns.items()},
        "running_members": runners,
        "rows": {
            name: {
                "source": ROWS[name].source,
                "schedule": ROWS[name].schedule,
                "query_source": ROWS[name].query_source,
                "sampler": ROWS[name].sampler,
                "model": dict(ROWS[name].model),
            }
            for name in results
        },  # fmt: skip
        "results": results,
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cache", default=str(DEFAULT_CACHE), help="where the pool is built and reused")
    parser.add_argument(
        "--explorer-steps", default="8000,30000",
        help="pre-training lengths to cache, comma-separated (each 1e4 more steps: about 4 min at 47 steps/s)",
    )  # fmt: skip
    parser.add_argument("--oracle-run", default=None, help="an Oracle run folder with a checkpoint (default: train one)")
    parser.add_argument(
        "--explorer-start", default=None,
        help="a pre-training checkpoint folder (explorer.zip, buffer.pkl, lemur.json) to start the explorer's milestones from",
    )  # fmt: skip
    parser.add_argument("--oracle-args", nargs="+", default=ORACLE_ARGS, help="-params of the Oracle the bench trains")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per policy of the fixed set")
    parser.add_argument("--budgets", default="300,1200", help="labels per teacher, comma-separated")
    parser.add_argument("--rows", default=None, help="comma-separated rows of ROWS (default: DEFAULT_ROWS)")
    parser.add_argument("--epochs", type=int, default=10, help="epochs of the final fit (the paper: 100 then 30)")
    parser.add_argument("--session-epochs", type=int, default=5, help="epochs of a fit between sessions")
    parser.add_argument("--segment-length", type=int, default=50)
    parser.add_argument(
        "--recent-fraction", type=float, default=1 / 6,
        help="the recent window as a share of the Oracle's MORL steps (1/6: one member turn, 10k steps of a 60k run)",
    )  # fmt: skip
    parser.add_argument("--build-only", action="store_true", help="build the pool and stop")
    parser.add_argument("--markdown", action="store_true", help="print a Markdown table before the JSON line")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    args.explorer_steps = sorted(int(n) for n in str(args.explorer_steps).split(","))
    args.budgets = [int(n) for n in str(args.budgets).split(",")]
    return args


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    th.set_num_threads(args.threads)
    build_pool(args)
    if args.build_only:
        print(json.dumps({"cache": args.cache, "built": True}))
        return {}
    summary = evaluate(args)
    if args.markdown:
        print(markdown_table(summary))
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
