"""Scripted teachers (B-Pref semantics), the teacher panel, and the durable preference datasets."""

from __future__ import annotations

import io
import os
import struct
import warnings
import zlib

import numpy as np
import pytest

from sb3_lemur.preferences import (
    PRESETS,
    CorruptTailWarning,
    PreferenceDataset,
    ScriptedTeacher,
    SegmentBatch,
    Teacher,
    TeacherPanel,
    WeightSchedule,
)
from sb3_lemur.preferences.datasets import frame_record

OBS_DIM, ACTION_DIM = 3, 2


def make_batch(native: np.ndarray | None, seed: int = 0, horizon: int | None = None, n: int | None = None) -> SegmentBatch:
    """Segments with random states and actions and the given (B, H, d) native rewards."""
    if native is not None:
        n, horizon = native.shape[:2]
    rng = np.random.default_rng(seed)
    return SegmentBatch(
        observations=rng.normal(size=(n, horizon, OBS_DIM)).astype(np.float32),
        actions=rng.uniform(-1, 1, size=(n, horizon, ACTION_DIM)).astype(np.float32),
        next_observations=rng.normal(size=(n, horizon, OBS_DIM)).astype(np.float32),
        native_rewards=None if native is None else np.asarray(native, dtype=np.float32),
    )


def constant_rewards(per_step: list[list[float]], horizon: int = 3) -> np.ndarray:
    """(B, H, d) rewards, the same vector at every step of a segment."""
    return np.repeat(np.asarray(per_step, dtype=np.float32)[:, None, :], horizon, axis=1)


# Weights (0.7, 0.3), H = 3: utilities U0 = (2.1, 0.9, 3.45, 3.0), U1 = (0.9, 2.1, 3.45, 4.2).
FIRST = constant_rewards([[1, 0], [0, 1], [1, 1.5], [1, 1]])
SECOND = constant_rewards([[0, 1], [1, 0], [1, 1.5], [2, 0]])
WEIGHTS = [0.7, 0.3]


# ---------------------------------------------------------------------- scripted teacher


def test_oracle_labels_follow_hand_computed_utilities() -> None:
    teacher = ScriptedTeacher("a", WEIGHTS)
    labels = teacher.label(make_batch(FIRST), make_batch(SECOND, seed=1), step=0)
    np.testing.assert_array_equal(labels, [0.0, 1.0, 0.5, 1.0])
    assert labels.dtype == np.float32
    np.testing.assert_allclose(teacher.utilities(make_batch(FIRST), 0).sum(axis=1), [2.1, 0.9, 3.45, 3.0], rtol=1e-6)


def test_mistakes_flip_every_decided_label_when_eps_is_one() -> None:
    teacher = ScriptedTeacher("a", WEIGHTS, eps=1.0, seed=0)
    labels = teacher.label(make_batch(FIRST), make_batch(SECOND), step=0)
    np.testing.assert_array_equal(labels, [1.0, 0.0, 0.5, 0.0])  # the tie stays 0.5


def test_large_equal_threshold_answers_equal_everywhere() -> None:
    teacher = ScriptedTeacher("a", WEIGHTS, equal_threshold=100.0, eps=1.0, seed=0)
    np.testing.assert_array_equal(teacher.label(make_batch(FIRST), make_batch(SECOND), step=0), [0.5] * 4)


def test_equal_threshold_only_covers_close_pairs() -> None:
    teacher = ScriptedTeacher("a", WEIGHTS, equal_threshold=1.3)  # |U0 - U1| = 1.2, 1.2, 0, 1.2
    np.testing.assert_array_equal(teacher.label(make_batch(FIRST), make_batch(SECOND), step=0), [0.5] * 4)
    teacher = ScriptedTeacher("a", WEIGHTS, equal_threshold=1.1)
    np.testing.assert_array_equal(teacher.label(make_batch(FIRST), make_batch(SECOND), step=0), [0.0, 1.0, 0.5, 1.0])


def test_skip_threshold_skips_the_low_utility_pairs() -> None:
    low_first = constant_rewards([[0.1, 0.0], [1, 0]])  # U0 = 0.21, 2.1
    low_second = constant_rewards([[0.0, 0.2], [0, 1]])  # U1 = 0.18, 0.9
    teacher = ScriptedTeacher("a", WEIGHTS, skip_threshold=1.0)
    labels = teacher.label(make_batch(low_first), make_batch(low_second), step=0)
    assert np.isnan(labels[0]) and labels[1] == 0.0
    # Without a threshold, the same low-utility pair gets an answer.
    assert ScriptedTeacher("a", WEIGHTS).label(make_batch(low_first), make_batch(low_second), step=0)[0] == 0.0


def test_myopic_teacher_prefers_the_segment_that_ends_well() -> None:
    first = np.asarray([[3.0], [0.0], [0.0], [0.0]])[None]  # U0 = 3, all early
    second = np.asarray([[0.0], [0.0], [0.0], [2.0]])[None]  # U1 = 2, all late
    assert ScriptedTeacher("a", [1.0]).label(make_batch(first), make_batch(second), step=0)[0] == 0.0
    myopic = ScriptedTeacher("a", [1.0], gamma=0.5)  # D0 = 3 * 0.5**3 = 0.375 < D1 = 2
    assert myopic.label(make_batch(first), make_batch(second), step=0)[0] == 1.0


def test_stochastic_teacher_follows_bradley_terry() -> None:
    n = 20_000
    first = np.zeros((n, 2, 1), dtype=np.float32)
    second = np.full((n, 2, 1), 0.25, dtype=np.float32)  # U1 - U0 = 0.5
    teacher = ScriptedTeacher("a", [1.0], beta=2.0, seed=0)
    frequency = teacher.label(make_batch(first), make_batch(second), step=0).mean()
    assert abs(frequency - 1 / (1 + np.exp(-1.0))) < 0.02
    nearly_random = ScriptedTeacher("a", [1.0], beta=1e-6, seed=0)
    assert abs(nearly_random.label(make_batch(first), make_batch(second), step=0).mean() - 0.5) < 0.02


def test_seeded_teachers_are_reproducible() -> None:
    n = 200
    first = make_batch(np.random.default_rng(1).normal(size=(n, 4, 2)))
    second = make_batch(np.random.default_rng(2).normal(size=(n, 4, 2)))
    a = ScriptedTeacher("a", WEIGHTS, beta=1.0, eps=0.2, seed=7)
    b = ScriptedTeacher("a", WEIGHTS, beta=1.0, eps=0.2, seed=7)
    labels = a.label(first, second, 0)
    np.testing.assert_array_equal(labels, b.label(first, second, 0))
    assert not np.array_equal(labels, a.label(first, second, 0))  # the generator moves on
    a.reseed(7)
    np.testing.assert_array_equal(labels, a.label(first, second, 0))
    assert not np.array_equal(labels, ScriptedTeacher("a", WEIGHTS, beta=1.0, eps=0.2, seed=8).label(first, second, 0))


def test_weight_schedule_switches_at_its_step() -> None:
    schedule = WeightSchedule([(0, [1.0, 0.0]), (100, [0.0, 1.0])])
    np.testing.assert_array_equal(schedule.weights_at(0), [1, 0])
    np.testing.assert_array_equal(schedule.weights_at(99), [1, 0])
    np.testing.assert_array_equal(schedule.weights_at(100), [0, 1])
    np.testing.assert_array_equal(schedule.weights_at(10**9), [0, 1])
    teacher = ScriptedTeacher("drifting", schedule)
    first, second = make_batch(constant_rewards([[1, 0]])), make_batch(constant_rewards([[0, 1]]))
    assert teacher.label(first, second, step=99)[0] == 0.0
    assert teacher.label(first, second, step=100)[0] == 1.0
    np.testing.assert_array_equal(teacher.anchor, [1, 0])  # the declared anchor does not follow the change


@pytest.mark.parametrize(
    "changes, message",
    [
        ([(0, [1.0, 0.0]), (0, [0.0, 1.0])], "strictly increasing"),
        ([(0, [1.0, 0.0]), (50, [0.5, 0.6])], "simplex"),
        ([(10, [1.0, 0.0])], "must be 0"),
        ([(0, [1.0, 0.0]), (50, [0.2, 0.3, 0.5])], "expected 2"),
        ([], "at least one"),
    ],
)
def test_weight_schedule_rejects_bad_changes(changes: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        WeightSchedule(changes)


def test_teacher_errors_name_the_fix() -> None:
    teacher = ScriptedTeacher("a", [0.2, 0.3, 0.5])
    with pytest.raises(ValueError, match="length 3, expected 2"):
        teacher.label(make_batch(FIRST), make_batch(SECOND), step=0)
    no_truth = make_batch(None, horizon=3, n=4)
    with pytest.raises(ValueError, match="scripted teachers need native rewards"):
        ScriptedTeacher("a", WEIGHTS).label(no_truth, no_truth, step=0)
    with pytest.raises(ValueError, match="simplex"):
        ScriptedTeacher("a", [0.5, 0.6])
    with pytest.raises(ValueError, match="gamma"):
        ScriptedTeacher("a", WEIGHTS, gamma=0.0)
    with pytest.raises(ValueError, match="beta"):
        ScriptedTeacher("a", WEIGHTS, beta=0.0)


def test_presets_follow_b_pref() -> None:
    assert set(PRESETS) == {"oracle", "stoc", "mistake", "skip", "myopic", "equal"}
    assert ScriptedTeacher.from_preset("stoc", "a", WEIGHTS).beta == 1.0
    assert ScriptedTeacher.from_preset("mistake", "a", WEIGHTS).eps == 0.1
    assert ScriptedTeacher.from_preset("myopic", "a", WEIGHTS).gamma == 0.9
    assert ScriptedTeacher.from_preset("skip", "a", WEIGHTS, scale=20.0).skip_threshold == pytest.approx(2.0)
    assert ScriptedTeacher.from_preset("equal", "a", WEIGHTS, scale=20.0).equal_threshold == pytest.approx(2.0)
    oracle = ScriptedTeacher.from_preset("oracle", "a", WEIGHTS, scale=20.0)
    assert np.isinf(oracle.beta) and oracle.skip_threshold == 0.0 and oracle.equal_threshold == 0.0
    with pytest.raises(ValueError, match="oracle, stoc, mistake, skip, myopic, equal"):
        ScriptedTeacher.from_preset("lazy", "a", WEIGHTS)


# ---------------------------------------------------------------------- panel


class ClickTeacher:
    """A stand-in for a human labelling UI: answers without reading native rewards."""

    def __init__(self, name: str, anchor: list[float]) -> None:
        self.name = name
        self.anchor = np.asarray(anchor, dtype=np.float32)

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int) -> np.ndarray:
        return np.ones(len(first), dtype=np.float32)


def test_teacher_panel_grows_and_rejects_inconsistent_teachers() -> None:
    panel = TeacherPanel([ScriptedTeacher("speed", [1.0, 0.0]), ScriptedTeacher("energy", [0.0, 1.0])])
    assert len(panel) == 2 and panel.names == ["speed", "energy"]
    np.testing.assert_array_equal(panel.anchors, [[1, 0], [0, 1]])
    human = ClickTeacher("alice", [0.5, 0.5])
    assert isinstance(human, Teacher) and isinstance(panel[0], Teacher)
    assert panel.add(human) == 2
    assert panel["alice"] is human and panel[2] is human and "alice" in panel
    assert [teacher.name for teacher in panel] == ["speed", "energy", "alice"]
    assert panel.anchors.shape == (3, 2)
    assert human.label(make_batch(None, horizon=3, n=2), make_batch(None, horizon=3, n=2), 0).tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match="already in the panel"):
        panel.add(ScriptedTeacher("speed", [0.5, 0.5]))
    with pytest.raises(ValueError, match="length 3, expected 2"):
        panel.add(ScriptedTeacher("third", [0.2, 0.3, 0.5]))
    with pytest.raises(ValueError, match="simplex"):
        panel.add(ClickTeacher("bob", [0.9, 0.9]))
    with pytest.raises(ValueError, match="not a Teacher"):
        panel.add(object())  # type: ignore[arg-type]
    with pytest.raises(KeyError, match="speed, energy, alice"):
        panel["carol"]
    assert len(panel) == 3
    assert TeacherPanel().anchors.shape == (0, 0)


# ---------------------------------------------------------------------- datasets


def labelled_batches(n: int, seed: int, horizon: int = 3, native_value: float = 1.0) -> tuple[SegmentBatch, SegmentBatch]:
    native = np.full((n, horizon, 2), native_value, dtype=np.float32)
    return make_batch(native, seed=seed), make_batch(native, seed=seed + 100)


def assert_same_content(a: PreferenceDataset, b: PreferenceDataset) -> None:
    assert len(a) == len(b)
    for name in (
        "observations0",
        "actions0",
        "next_observations0",
        "observations1",
        "actions1",
        "next_observations1",
        "labels",
        "steps",
        "query_ids",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert getattr(a, name).dtype == getattr(b, name).dtype


def test_dataset_round_trip(tmp_path) -> None:
    directory = tmp_path / "speed"
    dataset = PreferenceDataset.create(directory, "speed", OBS_DIM, ACTION_DIM, segment_length=3)
    first, second = labelled_batches(4, seed=0)
    assert dataset.append(first, second, np.array([1.0, np.nan, 0.5, 0.0]), step=10) == 3
    more_first, more_second = labelled_batches(100, seed=1)  # grows the in-memory arrays past their first capacity
    assert dataset.append(more_first, more_second, np.ones(100), step=20) == 100
    assert len(dataset) == 103
    np.testing.assert_array_equal(dataset.labels[:4], [1.0, 0.5, 0.0, 1.0])
    np.testing.assert_array_equal(dataset.steps[:4], [10, 10, 10, 20])
    np.testing.assert_array_equal(dataset.query_ids[:4], [0, 2, 3, 4])  # the skipped query 1 leaves a gap
    np.testing.assert_array_equal(dataset.observations0[:3], first.observations[[0, 2, 3]])
    np.testing.assert_array_equal(dataset.actions1[3:], more_second.actions)
    assert dataset.observations0.shape == (103, 3, OBS_DIM) and dataset.actions0.dtype == np.float32
    with pytest.raises(ValueError):
        dataset.labels[0] = 0.0  # the views are read-only

    reopened = PreferenceDataset.open(directory)
    assert reopened.teacher_name == "speed" and reopened.segment_length == 3
    assert_same_content(dataset, reopened)
    assert reopened.append(first, second, np.array([0.0, 0.0, 1.0, 1.0]), step=30) == 4
    assert reopened.query_ids[-1] == 107
    assert_same_content(reopened, PreferenceDataset.open_or_create(directory, "speed", OBS_DIM, ACTION_DIM, 3))


def test_records_follow_the_documented_format(tmp_path) -> None:
    dataset = PreferenceDataset.create(tmp_path, "speed", OBS_DIM, ACTION_DIM, segment_length=3)
    first, second = labelled_batches(2, seed=0)
    dataset.append(first, second, np.array([1.0, 0.0]), step=5)
    data = (tmp_path / "labels.bin").read_bytes()
    offset, records = 0, []
    while offset < len(data):
        magic, length, crc = struct.unpack_from("<4sQI", data, offset)
        payload = data[offset + 16 : offset + 16 + length]
        assert magic == b"LPR1" and zlib.crc32(payload) == crc
        records.append(np.load(io.BytesIO(payload), allow_pickle=False))
        offset += 16 + length
    assert offset == len(data) and len(records) == 2
    np.testing.assert_array_equal(records[1]["next_observations0"], first.next_observations[1])
    assert records[1]["label"] == 0.0 and records[1]["step"] == 5 and records[1]["query_id"] == 1
    assert records[0]["label"].dtype == np.float32 and records[0]["step"].dtype == np.int64
    assert records[0].shape == () and records[0].dtype.names == (
        "observations0",
        "actions0",
        "next_observations0",
        "absorbing0",
        "observations1",
        "actions1",
        "next_observations1",
        "absorbing1",
        "label",
        "step",
        "query_id",
    )


def test_append_fsyncs_before_returning(tmp_path, monkeypatch) -> None:
    dataset = PreferenceDataset.create(tmp_path, "speed", OBS_DIM, ACTION_DIM, segment_length=3)
    first, second = labelled_batches(2, seed=0)
    synced_lengths = []
    real_fsync = os.fsync

    def spy(fd: int) -> None:
        synced_lengths.append(os.fstat(fd).st_size)
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", spy)
    dataset.append(first, second, np.array([1.0, 0.0]), step=5)
    assert synced_lengths and synced_lengths[-1] == (tmp_path / "labels.bin").stat().st_size > 0


@pytest.mark.parametrize(
    "tail",
    [
        lambda record: record[: len(record) // 2],  # short payload
        lambda record: record[:5],  # short header
        lambda record: record[:-1] + bytes([record[-1] ^ 0xFF]),  # full length, CRC mismatch
    ],
    ids=["short-payload", "short-header", "crc-mismatch"],
)
def test_crash_mid_write_keeps_the_previous_labels(tmp_path, tail) -> None:
    dataset = PreferenceDataset.create(tmp_path, "speed", OBS_DIM, ACTION_DIM, segment_length=3)
    first, second = labelled_batches(3, seed=0)
    dataset.append(first, second, np.array([1.0, 0.0, 0.5]), step=7)
    labels_path = tmp_path / "labels.bin"
    intact_length = labels_path.stat().st_size
    record = frame_record(bytes(range(200)))
    torn = tail(record)
    with open(labels_path, "ab") as file:
        file.write(torn)

    with pytest.warns(CorruptTailWarning, match=f"dropped {len(torn)} bytes"):
        recovered = PreferenceDataset.open(tmp_path)
    assert labels_path.stat().st_size == intact_length
    assert_same_content(dataset, recovered)

    assert recovered.append(first, second, np.array([0.0, np.nan, 1.0]), step=8) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = PreferenceDataset.open(tmp_path)
    assert len(again) == 5
    np.testing.assert_array_equal(again.labels, [1.0, 0.0, 0.5, 0.0, 1.0])
    np.testing.assert_array_equal(again.observations1[3:], second.observations[[0, 2]])


def test_native_rewards_never_reach_the_disk(tmp_path) -> None:
    distinctive = 12345.678
    dataset = PreferenceDataset.create(tmp_path, "speed", OBS_DIM, ACTION_DIM, segment_length=3)
    first, second = labelled_batches(5, seed=0, native_value=distinctive)
    dataset.append(first, second, np.ones(5), step=1)
    content = b"".join(path.read_bytes() for path in tmp_path.iterdir())
    assert len(content) > 0
    for encoded in (np.float32(distinctive).tobytes(), np.float64(distinctive).tobytes(), b"12345.6", b"native"):
        assert encoded not in content
    # The check can fail: the same value stored as an observation is found.
    first.observations[0, 0, 0] = distinctive
    dataset.append(first, second, np.ones(5), step=2)
    assert np.float32(distinctive).tobytes() in (tmp_path / "labels.bin").read_bytes()


def test_dataset_rejects_bad_shapes_and_labels(tmp_path) -> None:
    dataset = PreferenceDataset.create(tmp_path, "speed", OBS_DIM, ACTION_DIM, segment_length=3)
    first, second = labelled_batches(2, seed=0)
    wrong_obs = SegmentBatch(first.observations[..., :2], first.actions, first.next_observations)
    with pytest.raises(ValueError, match=r"first\.observations .* obs_dim differs"):
        dataset.append(wrong_obs, second, np.ones(2), step=0)
    long_first, long_second = labelled_batches(2, seed=0, horizon=4)
    with pytest.raises(ValueError, match=r"H \(segment_length\) differs"):
        dataset.append(long_first, long_second, np.ones(2), step=0)
    wrong_action = SegmentBatch(second.observations, second.actions[..., :1], second.next_observations)
    with pytest.raises(ValueError, match=r"second\.actions .* action_dim differs"):
        dataset.append(first, wrong_action, np.ones(2), step=0)
    with pytest.raises(ValueError, match="number of labels"):
        dataset.append(first, second, np.ones(3), step=0)
    with pytest.raises(ValueError, match=r"0, 0\.5, 1 or nan"):
        dataset.append(first, second, np.array([1.0, 0.3]), step=0)
    assert len(dataset) == 0 and (tmp_path / "labels.bin").stat().st_size == 0


def test_dataset_directory_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match="PreferenceDataset.create"):
        PreferenceDataset.open(tmp_path / "missing")
    PreferenceDataset.create(tmp_path / "a", "speed", OBS_DIM, ACTION_DIM, 3)
    with pytest.raises(ValueError, match="already holds a preference dataset"):
        PreferenceDataset.create(tmp_path / "a", "speed", OBS_DIM, ACTION_DIM, 3)
    with pytest.raises(ValueError, match="segment_length=3, got 5"):
        PreferenceDataset.open_or_create(tmp_path / "a", "speed", OBS_DIM, ACTION_DIM, 5)
    assert len(PreferenceDataset.open_or_create(tmp_path / "b", "energy", OBS_DIM, ACTION_DIM, 3)) == 0
    assert (tmp_path / "b" / "meta.json").exists() and not (tmp_path / "b" / "meta.json.tmp").exists()
