"""PreferenceRewardLearner: per-teacher datasets, reward models and trainers, and the vector reward they produce."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_lemur.atomic_io import torch_save_atomically
from sb3_lemur.feedback_channels import (
    FeedbackChannel,
    FeedbackReport,
    SessionQueries,
    channel_for,
)
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.query_sampling import QuerySampler, UniformQuerySampler
from sb3_lemur.preferences.segments import EpisodeStore, SegmentBatch
from sb3_lemur.preferences.teachers import Teacher, TeacherPanel
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import DIRICHLET_FLOOR, TeacherRewardModel
from sb3_lemur.reward_models.training import FitResult, PreferenceTrainer
from sb3_lemur.reward_models.vector_reward import VectorRewardModel, load_teacher_model, save_teacher_model
from sb3_lemur.safe_paths import check_name, path_under


def asked_per_step(steps: np.ndarray, query_ids: np.ndarray) -> dict[int, int]:
    """How many queries were asked at each env step, from a dataset's stored labels.

    Query ids count every query asked, skipped ones included, so a session asked ``top - previous_top`` queries where
    ``top`` is its highest stored id and ``previous_top`` the highest id of the steps before. Pass the skipped queries
    too (:attr:`PreferenceDataset.skipped <sb3_lemur.preferences.datasets.PreferenceDataset.skipped>`): without them a
    skip at the very end of a session would be counted in the next one.

    :param steps: (N,) the step of each label (and skip)
    :param query_ids: (N,) their query ids
    """
    asked: dict[int, int] = {}
    previous_top = -1
    for step in np.unique(steps):
        mask = steps == step
        top = int(query_ids[mask].max())
        asked[int(step)] = max(int(mask.sum()), top - previous_top)
        previous_top = max(previous_top, top)
    return asked


def asked_on_disk(dataset: PreferenceDataset) -> dict[int, int]:
    """How many queries were asked at each env step, from a dataset's labels and skips (see :func:`asked_per_step`).

    :param dataset: a teacher's dataset
    """
    skip_steps, skip_ids = dataset.skipped
    return asked_per_step(np.concatenate([dataset.steps, skip_steps]), np.concatenate([dataset.query_ids, skip_ids]))


class PreferenceRewardLearner:
    """Learns one reward model per teacher from that teacher's preferences; exposes them as a :class:`VectorRewardModel`.

    Each teacher has a :class:`PreferenceDataset` under ``data_dir/<teacher name>/`` (labels are on disk as soon as the
    teacher returns them), a :class:`TeacherRewardModel` and a :class:`PreferenceTrainer`. Teachers may be added at any
    time (the vector reward gains a component). Reopening a ``data_dir`` reloads the labels already collected.

    :param panel: the teachers, in component order
    :param observation_space: env observation space (flat Box)
    :param action_space: env action space (Box or Discrete)
    :param data_dir: where the preference datasets live
    :param config: reward-model hyperparameters shared by all teachers
    :param segment_length: H
    :param query_sampler: which pairs to ask about (uniform by default)
    :param seed: seeds model initialisation, minibatch order, Dirichlet draws and query sampling
    :param device: torch device of the reward models
    :param max_queries_per_call: ask a teacher at most this many pairs per ``label`` call (each answer batch is on
        disk before the next is asked); None asks all of a session's queries at once
    """

    def __init__(
        self,
        panel: TeacherPanel,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        data_dir: str | os.PathLike,
        config: RewardModelConfig | None = None,
        segment_length: int = 50,
        query_sampler: QuerySampler | None = None,
        seed: int = 0,
        device: str | th.device = "cpu",
        max_queries_per_call: int | None = None,
    ):
        self.panel = TeacherPanel()
        self.observation_space = observation_space
        self.action_space = action_space
        self.data_dir = Path(data_dir)
        self.config = config or RewardModelConfig()
        self.segment_length = int(segment_length)
        self.query_sampler = query_sampler or UniformQuerySampler()
        self.device = th.device(device)
        self.max_queries_per_call = max_queries_per_call
        self.seed = int(seed)
        self.query_rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0]))
        self.datasets: dict[str, PreferenceDataset] = {}
        self.trainers: dict[str, PreferenceTrainer] = {}
        self.fitted: dict[str, bool] = {}
        self.fit_sizes: dict[str, int] = {}  # labels in each dataset at its last fit
        self.channels: dict[str, FeedbackChannel] = {}  # how each teacher is asked (now, or later: a person)
        # Per teacher, {step: queries asked at that step} for the labels found on disk when the dataset was opened: a
        # session at such a step (a run resumed or restarted after a crash) reuses them and asks only the rest.
        self.asked_on_disk: dict[str, dict[int, int]] = {}
        self.vector_reward = VectorRewardModel([])
        for teacher in panel:
            self.add_teacher(teacher)

    @property
    def teacher_names(self) -> list[str]:
        """Teacher names in component order."""
        return self.panel.names

    @property
    def reward_dim(self) -> int:
        """m, the number of teachers."""
        return len(self.panel)

    def model(self, name: str) -> TeacherRewardModel:
        """Teacher ``name``'s reward model."""
        return self.trainers[name].model

    def fitted_model(self, name: str) -> TeacherRewardModel | None:
        """Teacher ``name``'s reward model once it has been fitted (what an uncertainty-based sampler needs), else None."""
        return self.model(name) if self.fitted[name] else None

    def add_teacher(self, teacher: Teacher, config: RewardModelConfig | None = None) -> TeacherRewardModel:
        """Add a teacher (mid-run included): a dataset, a fresh reward model, a trainer; the vector reward grows by one.

        :param teacher: the new teacher
        :param config: its model's hyperparameters (defaults to the learner's)
        :return: the teacher's new reward model
        """
        name = check_name(teacher.name, "teacher name")
        index = self.panel.add(teacher)
        # Per-teacher generators from the run seed, independent of how many teachers came before in wall-clock order.
        model_seed, trainer_seed = np.random.SeedSequence([self.seed, 1, index]).generate_state(2)
        with th.random.fork_rng(devices=[]):
            th.manual_seed(int(model_seed))
            model = TeacherRewardModel.from_spaces(
                self.observation_space, self.action_space, teacher.anchor, config or self.config, teacher_name=name
            ).to(self.device)
        model.eval()
        dataset = self.open_dataset(name, model)
        self.datasets[name] = dataset
        self.asked_on_disk[name] = asked_on_disk(dataset)
        self.trainers[name] = PreferenceTrainer(model, np.random.default_rng(int(trainer_seed)))
        self.fitted[name] = False
        self.fit_sizes[name] = 0
        self.vector_reward.add_teacher(model)
        self.channels[name] = channel_for(teacher, dataset, lambda n, muted: self.vector_reward.set_muted(n, muted))
        return model

    def asynchronous_teachers(self) -> list[str]:
        """Names of the teachers that answer later (human teachers), in component order."""
        return [t.name for t in self.panel if t.name in self.channels and self.channels[t.name].asynchronous]

    def outstanding(self, name: str) -> int:
        """Queries asked of a teacher and not answered yet (always 0 for a synchronous teacher)."""
        channel = self.channels.get(name)  # a learner of one model for every teacher (welfare) asks through its own
        return 0 if channel is None else channel.outstanding()

    def new_labels(self, name: str) -> int:
        """Labels a teacher gave since its model's last fit."""
        return len(self.datasets[name]) - self.fit_sizes[name]

    def predict_preferences(self, name: str, first: SegmentBatch, second: SegmentBatch) -> np.ndarray | None:
        """The fitted model's P[second preferred] per pair (mean over its uncertainty), or None before the first fit.

        :param name: the teacher
        :param first: B first segments
        :param second: B second segments
        """
        model = self.fitted_model(name)
        if model is None or len(first) == 0:
            return None

        def tensors(batch: SegmentBatch) -> tuple[th.Tensor, ...]:
            arrays = tuple(
                th.as_tensor(np.asarray(x), dtype=th.float32, device=model.device)
                for x in (batch.observations, batch.actions, batch.next_observations)
            )
            return (*arrays, th.as_tensor(batch.absorbing_mask, device=model.device))

        probabilities = model.preference_probabilities(tensors(first), tensors(second), 8, np.random.default_rng(0))
        return probabilities.mean(0).cpu().numpy()

    def open_dataset(self, name: str, model: TeacherRewardModel) -> PreferenceDataset:
        """Open (or create) a teacher's dataset, recording the weight of every label (format version 3).

        A dataset written without label weights (version 2, or version 1 without absorbing masks either: every label at
        the anchor) still opens, but only for a model that asks at the anchor (``label_weights: anchor``); it keeps
        being written in its own version, without weights.

        :param name: the teacher's name
        :param model: its reward model (sizes the records)
        """
        directory = path_under(self.data_dir, name)
        weight_dim = model.native_dim
        if not model.learns_from_query_weights and PreferenceDataset.exists(directory):
            weight_dim = PreferenceDataset.open(directory).weight_dim or 0
        return PreferenceDataset.open_or_create(
            directory, name, model.obs_dim, model.action_dim, self.segment_length, weight_dim=weight_dim
        )

    def query_weights(self, name: str, n_queries: int) -> np.ndarray | None:
        """The weights teacher ``name``'s next queries are asked at: (n, d) draws w ~ Dirichlet(kappa * anchor) from the
        run's query generator when its model learns from query weights, else None (asked at the anchor).

        :param name: the teacher
        :param n_queries: how many
        """
        model = self.model(name)
        if not model.learns_from_query_weights:
            return None
        anchor = np.asarray(self.panel[name].anchor, dtype=np.float64).reshape(-1)
        alpha = np.maximum(model.config.kappa * anchor, DIRICHLET_FLOOR)
        return self.query_rng.dirichlet(alpha, size=n_queries).astype(np.float32)

    def rng_states(self) -> dict[str, Any]:
        """Bit-generator states of the per-teacher trainers (for checkpoints)."""
        return {name: trainer.rng.bit_generator.state for name, trainer in self.trainers.items()}

    def queries_used(self, up_to_step: int | None = None) -> dict[str, int]:
        """Labels stored per teacher (those given at env steps up to ``up_to_step`` if it is given).

        :param up_to_step: count only labels whose step is at most this (a restarted run replaying its past)
        """
        if up_to_step is None:
            return {name: len(dataset) for name, dataset in self.datasets.items()}
        return {name: int(np.sum(dataset.steps <= up_to_step)) for name, dataset in self.datasets.items()}

    def collect(
        self, store: EpisodeStore, n_queries: int, step: int, teachers: list[str] | None = None
    ) -> dict[str, FeedbackReport]:
        """One feedback session: ask each teacher ``n_queries`` pairs and store the answers as they arrive.

        :param store: the replay buffer to cut segments from
        :param n_queries: queries per teacher (M)
        :param step: the current environment step (teachers' schedules and the datasets record it)
        :param teachers: names to ask (default: all)

        Queries a previous process already asked at this ``step`` (labels on disk from a session a crash interrupted)
        are not asked again: the pairs are drawn as before, and only those past the answered ones are asked.
        """
        if isinstance(n_queries, bool) or not isinstance(n_queries, (int, np.integer)) or n_queries < 0:
            raise ValueError(f"n_queries must be a non-negative integer number of queries per teacher, got {n_queries!r}")
        reports = {}
        for name in teachers or self.teacher_names:
            dataset = self.datasets[name]
            model = self.fitted_model(name)
            on_disk = self.asked_on_disk[name]
            reused = min(n_queries, on_disk.get(int(step), 0))
            if reused:  # two sessions at one step (a teacher joining on a feedback step) reuse their own share each
                on_disk[int(step)] -= reused
            if n_queries == 0:
                reports[name] = FeedbackReport(asked=0, answered=0, total=len(dataset))
                continue
            first, second = self.query_sampler.sample_pairs(store, n_queries, self.segment_length, self.query_rng, model)
            weights = self.query_weights(name, n_queries)
            queries = SessionQueries(first, second, step, weights, reused)
            reports[name] = self.channels[name].ask(queries, self.max_queries_per_call, self._predictor(name))
        return reports

    def update(
        self, epochs: int | None = None, teachers: list[str] | None = None, up_to_step: int | None = None
    ) -> dict[str, FitResult]:
        """Fit each teacher's model on all of its labels; the vector reward's version is bumped (buffer caches go stale).

        :param epochs: epochs per teacher; default ``config.epochs_first`` for a model's first fit, else
            ``config.epochs_update``
        :param teachers: names to fit (default: all with labels)
        :param up_to_step: fit on the labels given at steps up to this only (a restarted run must not learn from labels
            of sessions it has not replayed yet)
        """
        results = {}
        for name in teachers or self.teacher_names:
            dataset = self.datasets[name]
            if len(dataset) == 0:
                continue
            trainer = self.trainers[name]
            n_epochs = epochs or (
                trainer.model.config.epochs_update if self.fitted[name] else trainer.model.config.epochs_first
            )
            channel = self.channels[name]
            data = channel.training_data(up_to_step)
            if len(data) == 0:
                continue
            results[name] = trainer.fit(data, n_epochs)
            self.fitted[name] = True
            self.fit_sizes[name] = len(data)
            channel.model_fitted(self._predictor(name))
        if results:
            self.vector_reward.bump_version()
        return results

    def _predictor(self, name: str) -> Callable[[SegmentBatch, SegmentBatch], np.ndarray | None]:
        """Teacher ``name``'s :meth:`predict_preferences`, for its channel."""
        return lambda first, second: self.predict_preferences(name, first, second)

    # ------------------------------------------------------------------ persistence
    def save_models(self, directory: str | os.PathLike) -> None:
        """Save every teacher's model and optimiser state under ``directory`` (datasets are already on disk).

        :param directory: target folder
        """
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        for name, trainer in self.trainers.items():
            save_teacher_model(trainer.model, path_under(path, f"{name}.pt"))
            state = {"optimizer": trainer.optimizer.state_dict(), "fitted": self.fitted[name]}
            torch_save_atomically(state, path_under(path, f"{name}.optim.pt"))

    def load_models(self, directory: str | os.PathLike) -> None:
        """Restore what :meth:`save_models` wrote for the current teachers (shapes are checked against the env).

        :param directory: the folder
        """
        path = Path(directory)
        for name, trainer in self.trainers.items():
            if not path_under(path, f"{name}.pt").exists():
                continue
            saved = load_teacher_model(path / f"{name}.pt", trainer.model.obs_dim, trainer.model.action_dim, str(self.device))
            trainer.model.load_state_dict(saved.state_dict())
            state = th.load(path_under(path, f"{name}.optim.pt"), map_location=self.device, weights_only=False)
            trainer.optimizer.load_state_dict(state["optimizer"])
            self.fitted[name] = bool(state["fitted"])
            channel = self.channels.get(name)  # a pooled model has no teacher of its own
            if channel is not None and self.fitted[name]:
                channel.model_restored()
        self.vector_reward.bump_version()


__all__ = ["FeedbackReport", "PreferenceRewardLearner", "asked_on_disk", "asked_per_step"]
