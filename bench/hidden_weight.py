"""A simulated person: does LEMUR's weight-conditioned reward model recover the utility of a teacher who ignores the
weight each query is asked at?

    python bench/hidden_weight.py [--env mo-two-goal-point-v0] [--queries 300] [--epochs 30] [--seeds 0,1]

LEMUR asks teacher j each query at a weight w ~ Dir(kappa a_j) and trains the weight-conditioned model on the label as
given at w. A person on the labelling page is not shown w and answers by their own preferences. This bench asks the
env's scripted teachers (the zoo config's, LEMUR's reward model settings) on random-policy segments, as
:class:`~sb3_lemur.reward_learner.PreferenceRewardLearner` does in a run, under these rows:

- ``asked``: the teacher answers at the asked weight (B-Pref's teacher, the paper's reading);
- ``own``: the teacher ignores the asked weight and answers by its own fixed utility (``answers_at: own``), while the
  model is trained on the labels as given at the asked (Dirichlet) weights;
- ``own_at_anchor``: the same teacher, every label recorded at its anchor (``label_weights: anchor``: what the
  labelling page records for a person);
- ``own_shuffled``: the ``own`` teacher's answers shuffled among its pairs (a broken setup, the floor of the scores).

Each row with the teacher's own weight equal to its anchor (``--own anchor``) and with a fixed weight away from it
(``--own shifted``: half-way from the anchor to the corner of its largest entry; the anchor the learner is told stays
the declared one). Scores, per teacher, against the teacher's fixed utility ``w_own . r`` (the asked-weight row against
its anchor utility, what it answers at on average), of the learned utility at the anchor weight (the run's reward):

- ``spearman``: per-state Spearman on held-out random-policy states;
- ``ordered``: the share of held-out segment pairs (H steps each) whose learned returns are ordered as their true ones.

The last line is one JSON object: per row, own-weight setting and seed, the means over teachers, and the means over
seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import load_zoo_config
from sb3_lemur.metrics import per_state_correlations
from sb3_lemur.preferences import ScriptedTeacher, TeacherPanel
from sb3_lemur.preferences.query_sampling import make_query_sampler
from sb3_lemur.preferences.segments import SegmentBatch, sample_segments
from sb3_lemur.reward_learner import PreferenceRewardLearner

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reward_learning import ENV_KWARGS, fill  # noqa: E402

# row -> (how the teacher answers, the reward model's label_weights, whether its answers are shuffled among its pairs)
ROWS = {
    "asked": ("asked", "dirichlet", False),
    "own": ("own", "dirichlet", False),
    "own_at_anchor": ("own", "anchor", False),
    "own_shuffled": ("own", "dirichlet", True),
}
OWN_SETTINGS = ("anchor", "shifted")


class ShuffledTeacher(ScriptedTeacher):
    """A broken setup: the scripted teacher's answers to a batch, handed back in a random order (each label lands on
    another pair)."""

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int, weight: np.ndarray | None = None) -> np.ndarray:
        labels = super().label(first, second, step, weight)
        return labels[self.rng.permutation(len(labels))]


def own_weight(anchor: np.ndarray, setting: str) -> np.ndarray:
    """The teacher's own fixed weight: its anchor, or half-way from it to the corner of its largest entry."""
    anchor = np.asarray(anchor, dtype=np.float64)
    if setting == "anchor":
        return anchor
    corner = np.eye(len(anchor))[int(np.argmax(anchor))]
    return 0.5 * (anchor + corner)


def make_teachers(config: Any, row: str, setting: str, seed: int) -> TeacherPanel:
    """The config's teachers, answering as the row says, with their own weights as the setting says."""
    answers_at, _, shuffled = ROWS[row]
    cls = ShuffledTeacher if shuffled else ScriptedTeacher
    teachers = []
    for i, entry in enumerate(config.teachers):
        anchor = np.asarray(entry.weights, dtype=np.float64)
        own = anchor if answers_at == "asked" else own_weight(anchor, setting)
        teachers.append(cls(entry.name, own, anchor=anchor, seed=seed + i, answers_at=answers_at))
    return TeacherPanel(teachers)


def held_out_pairs(store: Any, n_pairs: int, segment_length: int, seed: int) -> tuple[SegmentBatch, SegmentBatch]:
    """Pairs of held-out segments of H real steps (no termination padding)."""
    rng = np.random.default_rng(seed)
    return tuple(sample_segments(store, n_pairs, segment_length, rng, pad_terminations=False) for _ in range(2))


def score(
    learner: PreferenceRewardLearner, panel: TeacherPanel, heldout: RelabelingReplayBuffer, pairs: tuple, step: int = 0
) -> dict[str, dict[str, float]]:
    """Per teacher: per-state Spearman and the share of ordered segment pairs, against its own fixed utility."""
    n = heldout.size()
    tensors = [th.as_tensor(a[:n, 0]) for a in (heldout.observations, heldout.actions, heldout.next_observations)]
    with th.no_grad():
        predicted = learner.vector_reward(*tensors).numpy()
        returns = []
        for batch in pairs:
            arrays = (batch.observations, batch.actions, batch.next_observations)
            flat = [th.as_tensor(a.reshape(-1, a.shape[-1])) for a in arrays]
            returns.append(learner.vector_reward(*flat).numpy().reshape(len(batch), -1, predicted.shape[1]).sum(axis=1))
    native = heldout.native_rewards[:n, 0].astype(np.float64)
    result = {}
    for j, name in enumerate(learner.teacher_names):
        teacher = panel[name]
        own = teacher.weights_at(step).astype(np.float64)
        true_pairs = [(batch.native_rewards.astype(np.float64) @ own).sum(axis=1) for batch in pairs]
        differs = true_pairs[0] != true_pairs[1]
        ordered = np.sign(returns[1][:, j] - returns[0][:, j]) == np.sign(true_pairs[1] - true_pairs[0])
        result[name] = {
            "spearman": per_state_correlations(predicted[:, j], native @ own)["spearman"],
            "ordered": float(ordered[differs].mean()),
        }
    return result


def fit_and_score(
    config: Any, env_id: str, row: str, setting: str, queries: int, epochs: int, seed: int,
    buffer: RelabelingReplayBuffer, heldout: RelabelingReplayBuffer, pairs: tuple,
) -> dict[str, Any]:  # fmt: skip
    """Ask the row's teachers ``queries`` queries each on ``buffer``, fit their models, score them on held-out data."""
    panel = make_teachers(config, row, setting, seed)
    model_config = dataclasses.replace(config.reward_model, label_weights=ROWS[row][1])
    th.manual_seed(seed)
    with tempfile.TemporaryDirectory() as data_dir:
        learner = PreferenceRewardLearner(
            panel, buffer.observation_space, buffer.action_space, data_dir, model_config, config.segment_length,
            make_query_sampler("uniform"), seed=seed,
        )  # fmt: skip
        learner.collect(buffer, queries, step=0)
        learner.update(epochs=epochs)
        per_teacher = score(learner, panel, heldout, pairs)
    return {
        "spearman": float(np.mean([v["spearman"] for v in per_teacher.values()])),
        "ordered": float(np.mean([v["ordered"] for v in per_teacher.values()])),
        "per_teacher": per_teacher,
    }


def run(
    env_id: str = "mo-two-goal-point-v0", queries: int = 300, epochs: int = 30, seeds: tuple[int, ...] = (0,),
    rows: tuple[str, ...] = tuple(ROWS), settings: tuple[str, ...] = OWN_SETTINGS, buffer_steps: int = 10_000,
    heldout_steps: int = 3_000, heldout_pairs: int = 500, verbose: bool = True,
) -> dict[str, Any]:  # fmt: skip
    """The bench as a function (the test calls it on a small budget); see the module docstring.

    :return: ``{"results": {row: {setting: {"spearman", "ordered", "seeds": {seed: ...}}}}, ...}``
    """
    config = load_zoo_config("lemur", env_id)
    results: dict[str, dict[str, Any]] = {}
    for seed in seeds:
        buffer = fill(env_id, buffer_steps, seed)
        heldout = fill(env_id, heldout_steps, seed + 1000)
        pairs = held_out_pairs(heldout, heldout_pairs, config.segment_length, seed + 2000)
        for row in rows:
            for setting in settings:
                if row == "asked" and setting != "anchor":
                    continue  # a teacher answering at the asked weight has no own weight
                start = time.perf_counter()
                entry = fit_and_score(config, env_id, row, setting, queries, epochs, seed, buffer, heldout, pairs)
                entry["seconds"] = round(time.perf_counter() - start, 1)
                results.setdefault(row, {}).setdefault(setting, {"seeds": {}})["seeds"][str(seed)] = entry
                if verbose:
                    brief = {k: entry[k] for k in ("spearman", "ordered", "seconds")}
                    print(f"{env_id} {row} own={setting} seed {seed}: {json.dumps(brief)}", flush=True)
    for settings_of_row in results.values():
        for summary in settings_of_row.values():
            for key in ("spearman", "ordered"):
                summary[key] = float(np.mean([entry[key] for entry in summary["seeds"].values()]))
    return {
        "env": env_id,
        "queries_per_teacher": queries,
        "epochs": epochs,
        "segment_length": config.segment_length,
        "kappa": config.reward_model.kappa,
        "teachers": {t.name: t.weights for t in config.teachers},
        "seeds": list(seeds),
        "env_kwargs": ENV_KWARGS.get(env_id, {}),
        "results": results,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="mo-two-goal-point-v0", help="an env of zoo_configs/lemur.yml")
    parser.add_argument("--queries", type=int, default=300, help="labels per teacher")
    parser.add_argument("--epochs", type=int, default=30, help="epochs of the fit")
    parser.add_argument("--seeds", default="0", help="comma-separated seeds")
    parser.add_argument("--rows", default=",".join(ROWS), help=f"comma-separated subset of {list(ROWS)}")
    parser.add_argument("--own", default=",".join(OWN_SETTINGS), help=f"comma-separated subset of {list(OWN_SETTINGS)}")
    parser.add_argument("--buffer-steps", type=int, default=10_000, help="random-policy transitions to query from")
    parser.add_argument("--heldout-steps", type=int, default=3_000, help="held-out random-policy transitions")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    rows, settings = tuple(args.rows.split(",")), tuple(args.own.split(","))
    unknown = [r for r in rows if r not in ROWS] + [s for s in settings if s not in OWN_SETTINGS]
    if unknown:
        parser.error(f"unknown row or --own setting {unknown[0]!r}: rows are {list(ROWS)}, settings {list(OWN_SETTINGS)}")
    summary = run(
        args.env, args.queries, args.epochs, tuple(int(s) for s in args.seeds.split(",")), rows, settings,
        args.buffer_steps, args.heldout_steps,
    )  # fmt: skip
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
