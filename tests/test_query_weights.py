"""Labels at Dirichlet-sampled weights (the paper's Appendix E): teachers, datasets (format version 2), Bradley-Terry
logit on the query weight, old (version 1) datasets."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import torch as th
from scipy.stats import spearmanr

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_vec_env
from sb3_lemur.preferences import PreferenceDataset, ScriptedTeacher, SegmentBatch, TeacherPanel
from sb3_lemur.preferences.datasets import frame_record, record_dtype
from sb3_lemur.preferences.teachers import answers_at_weight, ask_teacher
from sb3_lemur.reward_learner import PreferenceRewardLearner
from sb3_lemur.reward_models import RewardModelConfig

ENV_ID = "mo-two-goal-point-v0"
SMALL = dict(hidden_sizes=[64, 64], learning_rate=1e-3)


def batch(native: list[list[float]], horizon: int = 2) -> SegmentBatch:
    rewards = np.repeat(np.asarray(native, dtype=np.float32)[:, None, :], horizon, axis=1)
    n = len(native)
    return SegmentBatch(
        observations=np.zeros((n, horizon, 3), np.float32),
        actions=np.zeros((n, horizon, 2), np.float32),
        next_observations=np.zeros((n, horizon, 3), np.float32),
        native_rewards=rewards,
    )


class AnchorOnlyTeacher:
    """A teacher written against the old protocol: label(first, second, step), no weight."""

    def __init__(self, name: str, anchor: list[float]) -> None:
        self.name = name
        self.anchor = np.asarray(anchor, dtype=np.float32)
        self.calls = 0

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int) -> np.ndarray:
        self.calls += 1
        u0 = (first.native_rewards @ self.anchor).sum(1)
        u1 = (second.native_rewards @ self.anchor).sum(1)
        return (u1 > u0).astype(np.float32)


@pytest.fixture(scope="module")
def point_buffer() -> RelabelingReplayBuffer:
    env = make_vec_env(ENV_ID, 1, seed=0)
    buffer = RelabelingReplayBuffer(6000, env.observation_space, env.action_space, device="cpu")
    collect_random(buffer, env, 6000, seed=0)
    return buffer


def test_scripted_teacher_answers_at_the_query_weight() -> None:
    teacher = ScriptedTeacher("a", [0.7, 0.3])
    first, second = batch([[1, 0], [1, 0]]), batch([[0, 1], [0, 1]])
    # At its anchor the teacher prefers the first segment of both pairs; asked at (0.2, 0.8) it prefers the second.
    np.testing.assert_array_equal(teacher.label(first, second, 0), [0.0, 0.0])
    np.testing.assert_array_equal(teacher.label(first, second, 0, weight=np.array([[0.7, 0.3], [0.2, 0.8]])), [0.0, 1.0])


def test_non_stationary_teacher_keeps_its_drift_around_the_query_weight() -> None:
    from sb3_lemur.preferences import WeightSchedule

    teacher = ScriptedTeacher("a", WeightSchedule([(0, [0.7, 0.3]), (10, [0.3, 0.7])]))
    asked = np.array([[0.6, 0.4]])
    np.testing.assert_allclose(teacher.query_weights(asked, 0), asked)
    np.testing.assert_allclose(teacher.query_weights(asked, 10), [[0.2, 0.8]], atol=1e-6)


def test_a_teacher_without_the_weight_parameter_answers_at_its_anchor_and_is_recorded_so() -> None:
    old = AnchorOnlyTeacher("old", [0.7, 0.3])
    assert not answers_at_weight(old) and answers_at_weight(ScriptedTeacher("new", [0.7, 0.3]))
    labels, used = ask_teacher(old, batch([[1, 0]]), batch([[0, 1]]), 0, np.array([[0.2, 0.8]], np.float32))
    np.testing.assert_array_equal(labels, [0.0])
    np.testing.assert_allclose(used, [[0.7, 0.3]])
    scripted = ScriptedTeacher("s", [0.7, 0.3])
    scripted.answers_at_weight = False  # e.g. a person behind a UI that cannot show a weight
    _, used = ask_teacher(scripted, batch([[1, 0]]), batch([[0, 1]]), 0, np.array([[0.2, 0.8]], np.float32))
    np.testing.assert_allclose(used, [[0.7, 0.3]])


def test_collect_asks_each_query_at_a_dirichlet_draw_and_records_it(point_buffer, tmp_path) -> None:
    anchors = np.array([[0.8, 0.2], [0.2, 0.8]], dtype=np.float32)
    teachers = [ScriptedTeacher("A", anchors[0]), AnchorOnlyTeacher("B", list(anchors[1]))]
    learner = PreferenceRewardLearner(
        TeacherPanel(teachers), point_buffer.observation_space, point_buffer.action_space, tmp_path,
        RewardModelConfig(**SMALL), segment_length=10, seed=3,
    )  # fmt: skip
    learner.collect(point_buffer, 200, step=0)
    weights_a = learner.datasets["A"].weights
    assert weights_a.shape == (200, 2)
    np.testing.assert_allclose(weights_a.sum(1), 1.0, atol=1e-5)
    assert weights_a.std(0).min() > 0.03  # draws, not the anchor
    np.testing.assert_allclose(weights_a.mean(0), anchors[0], atol=0.03)  # centred on it (kappa = 30)
    np.testing.assert_allclose(learner.datasets["B"].weights, np.repeat(anchors[1:], 200, axis=0))
    reopened = PreferenceDataset.open(tmp_path / "A")
    np.testing.assert_array_equal(reopened.weights, weights_a)
    assert json.loads((tmp_path / "A" / "meta.json").read_text())["version"] == 3


def test_labels_answer_at_the_stored_weight(point_buffer, tmp_path) -> None:
    teacher = ScriptedTeacher("A", [0.5, 0.5])
    learner = PreferenceRewardLearner(
        TeacherPanel([teacher]), point_buffer.observation_space, point_buffer.action_space, tmp_path,
        RewardModelConfig(kappa=2.0, **SMALL), segment_length=10, seed=0,
    )  # fmt: skip
    sampler_rng_state = learner.query_rng.bit_generator.state
    learner.collect(point_buffer, 100, step=0)
    learner.query_rng.bit_generator.state = sampler_rng_state
    first, second = learner.query_sampler.sample_pairs(point_buffer, 100, 10, learner.query_rng, None)
    w = learner.datasets["A"].weights
    u0 = np.einsum("bhd,bd->b", first.native_rewards, w)
    u1 = np.einsum("bhd,bd->b", second.native_rewards, w)
    decided = np.abs(u1 - u0) > 1e-6
    np.testing.assert_array_equal(learner.datasets["A"].labels[decided], (u1 > u0)[decided].astype(np.float32))


def native_spearman(learner: PreferenceRewardLearner, buffer: RelabelingReplayBuffer) -> list[float]:
    n = buffer.size()
    obs, act, nxt = (th.as_tensor(a[:n, 0]) for a in (buffer.observations, buffer.actions, buffer.next_observations))
    with th.no_grad():
        predicted = learner.model("A").native_objectives(obs, act, nxt).numpy()
    return [spearmanr(predicted[:, k], buffer.native_rewards[:n, 0, k]).statistic for k in range(2)]


def test_logit_on_the_query_weight_identifies_each_native_objective(point_buffer, tmp_path) -> None:
    """Labels at varied weights carry information about each objective; labels at the anchor only about their sum."""
    scores = {}
    for mode in ("dirichlet", "anchor"):
        th.manual_seed(0)
        learner = PreferenceRewardLearner(
            TeacherPanel([ScriptedTeacher("A", [0.5, 0.5])]), point_buffer.observation_space, point_buffer.action_space,
            tmp_path / mode, RewardModelConfig(kappa=2.0, label_weights=mode, **SMALL), segment_length=10, seed=0,
        )  # fmt: skip
        learner.collect(point_buffer, 400, step=0)
        learner.update(epochs=30)
        scores[mode] = native_spearman(learner, point_buffer)
    assert min(scores["dirichlet"]) > 0.9, scores
    assert min(scores["dirichlet"]) > min(scores["anchor"]) + 0.2, scores


def write_old_dataset(
    directory, n: int = 3, obs_dim: int = 3, action_dim: int = 2, horizon: int = 4, version: int = 1
) -> np.ndarray:
    """A dataset exactly as an older release wrote it: meta without weight_dim, records without a weight field
    (version 1: without absorbing masks either)."""
    directory.mkdir(parents=True)
    meta = {"format": "sb3-lemur-preferences", "version": version, "teacher_name": "A", "obs_dim": obs_dim,
            "action_dim": action_dim, "segment_length": horizon}  # fmt: skip
    (directory / "meta.json").write_text(json.dumps(meta))
    dtype = record_dtype(obs_dim, action_dim, horizon, version=version)
    assert "weight" not in dtype.names and ("absorbing0" in dtype.names) == (version >= 2)
    labels = np.array([0.0, 1.0, 0.5][:n], np.float32)
    payloads = []
    for i in range(n):
        record = np.zeros((), dtype=dtype)
        record["observations0"] = i
        record["label"], record["step"], record["query_id"] = labels[i], 7, i
        buffer = io.BytesIO()
        np.save(buffer, record, allow_pickle=False)
        payloads.append(frame_record(buffer.getvalue()))
    (directory / "labels.bin").write_bytes(b"".join(payloads))
    return labels


@pytest.mark.parametrize("version", [1, 2])
def test_older_datasets_still_open_and_are_appended_in_their_version(tmp_path, version) -> None:
    labels = write_old_dataset(tmp_path / "old", version=version)
    dataset = PreferenceDataset.open(tmp_path / "old")
    assert dataset.version == version and dataset.weight_dim == 0 and dataset.weights.shape == (3, 0)
    assert not dataset.absorbing0.any()
    np.testing.assert_array_equal(dataset.labels, labels)
    np.testing.assert_array_equal(dataset.observations0[:, 0, 0], [0, 1, 2])
    with pytest.raises(ValueError, match="label_weights: anchor"):
        PreferenceDataset.open_or_create(tmp_path / "old", "A", 3, 2, 4, weight_dim=2)
    # Appends continue in version 1, without weights.
    first = SegmentBatch(np.ones((1, 4, 3), np.float32), np.ones((1, 4, 2), np.float32), np.ones((1, 4, 3), np.float32))
    assert dataset.append(first, first, np.array([1.0]), step=9) == 1
    again = PreferenceDataset.open(tmp_path / "old")
    assert len(again) == 4 and again.version == version
    assert json.loads((tmp_path / "old" / "meta.json").read_text())["version"] == version


def test_learner_continues_an_older_run_only_when_asking_at_the_anchor(tmp_path, point_buffer) -> None:
    env = make_vec_env(ENV_ID, 1, seed=0)
    write_old_dataset(tmp_path / "prefs" / "A", 3, env.observation_space.shape[0], env.action_space.shape[0], 10, version=2)
    panel = TeacherPanel([ScriptedTeacher("A", [0.5, 0.5])])
    with pytest.raises(ValueError, match="label_weights: anchor"):
        PreferenceRewardLearner(panel, env.observation_space, env.action_space, tmp_path / "prefs", RewardModelConfig(), 10)
    learner = PreferenceRewardLearner(
        TeacherPanel([ScriptedTeacher("A", [0.5, 0.5])]), env.observation_space, env.action_space, tmp_path / "prefs",
        RewardModelConfig(label_weights="anchor", **SMALL), 10,
    )  # fmt: skip
    learner.collect(point_buffer, 5, step=0)
    assert len(learner.datasets["A"]) == 8 and learner.datasets["A"].weight_dim == 0
    learner.update(epochs=1)


def test_a_version_3_dataset_requires_one_weight_per_label(tmp_path) -> None:
    dataset = PreferenceDataset.create(tmp_path, "A", 3, 2, 4, weight_dim=2)
    first = SegmentBatch(np.ones((2, 4, 3), np.float32), np.ones((2, 4, 2), np.float32), np.ones((2, 4, 3), np.float32))
    with pytest.raises(ValueError, match="weights"):
        dataset.append(first, first, np.array([1.0, 0.0]), step=0)
    dataset.append(first, first, np.array([1.0, np.nan]), step=0, weights=np.array([[0.3, 0.7], [0.5, 0.5]]))
    np.testing.assert_allclose(PreferenceDataset.open(tmp_path).weights, [[0.3, 0.7]])


# ---------------------------------------------------------------------- validation share and early stopping


def test_validation_mask_is_stable_as_the_dataset_grows() -> None:
    from sb3_lemur.reward_models.training import validation_mask

    small, large = validation_mask(200, 0.1), validation_mask(1000, 0.1)
    np.testing.assert_array_equal(small, large[:200])
    assert abs(large.mean() - 0.1) < 0.01 and not validation_mask(50, 0.0).any()


def test_held_out_labels_are_not_trained_on_and_early_stopping_keeps_the_best_epoch(point_buffer, tmp_path) -> None:
    from sb3_lemur.reward_models.training import PreferenceData, validation_mask

    config = RewardModelConfig(validation_fraction=0.2, early_stopping_patience=3, **SMALL)
    learner = PreferenceRewardLearner(
        TeacherPanel([ScriptedTeacher("A", [0.8, 0.2])]), point_buffer.observation_space, point_buffer.action_space,
        tmp_path, config, segment_length=10, seed=0,
    )  # fmt: skip
    learner.collect(point_buffer, 300, step=0)
    data = PreferenceData.from_dataset(learner.datasets["A"])
    held_out = validation_mask(len(data), 0.2)
    # Flip the held-out answers: a model that never sees them ranks them wrongly, one that trained on them would not.
    data.labels = np.where(held_out, 1.0 - data.labels, data.labels).astype(np.float32)
    trainer = learner.trainers["A"]
    fit = trainer.fit(data, epochs=200)
    assert fit.n_validation == held_out.sum() and fit.accuracy > 0.9
    assert fit.validation_accuracy < 0.2
    # The flipped validation loss grows as the model learns: early stopping stops long before 200 epochs and keeps
    # the best epoch's parameters, whose validation loss is the reported one.
    assert fit.epochs < 200 and fit.best_epoch == fit.epochs - 3
    again = trainer._validation_scores(
        tuple(trainer._tensors(data)), th.as_tensor(np.flatnonzero(held_out)), None, trainer._query_weights(data, None)
    )
    assert again[0] == pytest.approx(fit.validation_loss)
