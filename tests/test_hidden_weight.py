"""A simulated person (a scripted teacher that ignores the weight it is asked at): its answers, its config key, and the
weight-conditioned model recovering its utility (bench/hidden_weight.py on a small budget)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_lemur.config import ConfigError, load_zoo_config
from sb3_lemur.preferences import ScriptedTeacher, SegmentBatch
from sb3_lemur.teacher_setup import build_teacher

BENCH = Path(__file__).resolve().parents[1] / "bench" / "hidden_weight.py"


def batch(native: np.ndarray) -> SegmentBatch:
    n, horizon = native.shape[:2]
    zeros = np.zeros((n, horizon, 2), np.float32)
    return SegmentBatch(zeros, zeros, zeros, native_rewards=native.astype(np.float32))


def test_a_teacher_answering_by_its_own_weight_ignores_the_asked_weight() -> None:
    # Segment 0 is worth more of objective 0, segment 1 more of objective 1.
    first = batch(np.array([[[1.0, 0.0]]] * 2))
    second = batch(np.array([[[0.0, 1.0]]] * 2))
    asked = np.array([[0.9, 0.1], [0.1, 0.9]], np.float32)
    faithful = ScriptedTeacher("A", [0.5, 0.5], anchor=[0.5, 0.5])
    person = ScriptedTeacher("P", [0.8, 0.2], anchor=[0.5, 0.5], answers_at="own")
    assert faithful.label(first, second, 0, weight=asked).tolist() == [0.0, 1.0]  # at each asked weight
    assert person.label(first, second, 0, weight=asked).tolist() == [0.0, 0.0]  # by its own [0.8, 0.2], both times
    with pytest.raises(ValueError, match="answers_at"):
        ScriptedTeacher("X", [0.5, 0.5], answers_at="anchor")


def test_the_answers_at_key_builds_a_simulated_person_and_a_wrong_value_is_refused() -> None:
    people = "teachers:[{name: P, weights: [0.8, 0.2], answers_at: own}, {name: Q, weights: [0.2, 0.8]}]"
    config = load_zoo_config("lemur", "mo-two-goal-point-v0", overrides=[people])
    teacher = build_teacher(config.teachers[0], seed=0)
    assert isinstance(teacher, ScriptedTeacher) and teacher.answers_at == "own"
    assert build_teacher(config.teachers[1], seed=0).answers_at == "asked"  # the default: B-Pref's teacher
    with pytest.raises(ConfigError, match="answers_at 'mine'.*'asked'.*'own'"):
        load_zoo_config("lemur", "mo-two-goal-point-v0", overrides=[people.replace("own", "mine")])


def test_the_weight_conditioned_model_recovers_a_teacher_that_ignores_the_asked_weight(load_script) -> None:
    bench = load_script(BENCH, register=True)
    summary = bench.run(
        "mo-two-goal-point-v0", queries=100, epochs=10, rows=("own", "own_shuffled"), settings=("shifted",),
        buffer_steps=3000, heldout_steps=1000, heldout_pairs=300, verbose=False,
    )  # fmt: skip
    results = summary["results"]
    own, shuffled = results["own"]["shifted"], results["own_shuffled"]["shifted"]
    # The person answers by [0.9, 0.1] and [0.1, 0.9] while the model is told the Dirichlet weights around the anchors
    # [0.8, 0.2] and [0.2, 0.8]: the model's anchor utility still orders states and segments as the person does.
    for name, scores in own["seeds"]["0"]["per_teacher"].items():
        assert scores["spearman"] > 0.85 and scores["ordered"] > 0.85, (name, scores)
    # The same answers shuffled among their pairs (a broken setup) recover nothing of the kind.
    for name, scores in shuffled["seeds"]["0"]["per_teacher"].items():
        assert scores["spearman"] < 0.5 and scores["ordered"] < 0.7, (name, scores)
