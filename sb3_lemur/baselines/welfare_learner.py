"""FPbRL's welfare teacher and reward learner: welfare preferences over all teachers, one durable dataset, one model.

FPbRL (Siddique et al., 2023) asks for *welfare* preferences: of two segments, which gives the teachers the higher
Generalized Gini welfare. The learner has :class:`PreferenceRewardLearner`'s interface, so LEMUR's pipeline drives it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_lemur.atomic_io import torch_save_atomically
from sb3_lemur.baselines.ggf import ggf, ggf_weights
from sb3_lemur.baselines.welfare_model import WELFARE_TEACHER, WelfareRewardModel, WelfareTrainer, WelfareVectorReward
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.segments import EpisodeStore, SegmentBatch
from sb3_lemur.preferences.teachers import EQUAL, PREFERS_FIRST, PREFERS_SECOND, Teacher
from sb3_lemur.reward_learner import FeedbackReport, PreferenceRewardLearner, asked_on_disk
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.training import FitResult, PreferenceData

WELFARE = WELFARE_TEACHER


class WelfareTeacher:
    """Answers a query by comparing the GGF of the teachers' ground-truth segment utilities (a :class:`Teacher`).

    Each teacher's segment utility is its undiscounted sum of ``teacher.utilities(segment, step)`` (the scripted
    teachers' ground truth). Choice: the comparison is exact (1 if the second segment's welfare is higher, 0 if lower,
    0.5 on an exact tie) rather than routed through each teacher's label-noise model: the welfare of a pair depends
    on every teacher's cardinal utility, which no single teacher's B-Pref noise defines, and exact labels favour the
    baseline, as the paper's adaptations do. One welfare query costs each teacher one judgement.

    :param teachers: the K teachers, each with ``utilities(segments, step) -> (B, H)``
    :param omega: (K,) GGF weights
    :param name: the dataset name of its labels
    """

    def __init__(self, teachers: Sequence[Teacher], omega: Sequence[float] | np.ndarray, name: str = WELFARE):
        for teacher in teachers:
            check_has_utilities(teacher)
        self.teachers = list(teachers)
        self.omega = ggf_weights(len(self.teachers), omega)
        self.name = name
        self.anchor = np.mean([np.asarray(t.anchor, dtype=np.float64) for t in self.teachers], axis=0).astype(np.float32)

    def segment_utilities(self, segments: SegmentBatch, step: int) -> np.ndarray:
        """(B, K) each teacher's undiscounted utility of each segment.

        :param segments: B segments with native rewards
        :param step: environment step (selects each teacher's current weights)
        """
        return np.stack([t.utilities(segments, step).sum(axis=1) for t in self.teachers], axis=-1)  # type: ignore[attr-defined]  # welfare teachers are scripted teachers (check_has_utilities)

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int) -> np.ndarray:
        """:param first: the B first segments
        :param second: the B second segments
        :param step: the environment step of the query
        :return: (B,) float32 labels (1 = second segment has the higher welfare)
        """
        welfare0 = ggf(self.segment_utilities(first, step), self.omega)
        welfare1 = ggf(self.segment_utilities(second, step), self.omega)
        labels = np.where(welfare1 > welfare0, PREFERS_SECOND, np.where(welfare1 < welfare0, PREFERS_FIRST, EQUAL))
        return labels.astype(np.float32)


def check_has_utilities(teacher: Teacher) -> None:
    """Raise unless a teacher exposes ground-truth utilities (welfare labels need every teacher's cardinal utility)."""
    if not callable(getattr(teacher, "utilities", None)):
        raise ValueError(
            f"FPbRL compares the GGF of every teacher's segment utilities, but teacher {teacher.name!r} has no "
            "utilities(segments, step): use scripted teachers (ScriptedTeacher) for FPbRL"
        )


class WelfareRewardLearner(PreferenceRewardLearner):
    """FPbRL's learner with :class:`PreferenceRewardLearner`'s interface: one welfare teacher over all teachers, one
    durable dataset (``data_dir/welfare/``), one K-dim welfare model.

    ``collect`` asks welfare queries (the ``teachers`` argument only names who is asked: all of them always judge
    every welfare query); ``update`` fits the welfare model on all welfare labels; ``queries_used`` reports, per
    teacher, the welfare queries answered since it joined (each costs it one judgement). ``datasets``, ``trainers``
    and ``fitted`` hold one entry, ``"welfare"``. A teacher joining mid-run rebuilds the model with K + 1 outputs
    (choice: the earlier labels, which compared the welfare of the teachers present then, are kept and refitted with
    the new K: they still rank segments by fairness).

    :param ggf_weights: one GGF weight per teacher as configured (positive, strictly decreasing; the first K are used
        while K teachers are active); None for omega_i proportional to 1 / 2^i
    :param kwargs: as :class:`PreferenceRewardLearner`
    """

    def __init__(self, *args: Any, ggf_weights: Sequence[float] | None = None, **kwargs: Any):
        self.ggf_config = None if ggf_weights is None else [float(w) for w in ggf_weights]
        self.join_offsets: dict[str, int] = {}
        self.welfare_teacher: WelfareTeacher | None = None
        self._constructing = True
        super().__init__(*args, **kwargs)
        self._constructing = False
        if not isinstance(self.vector_reward, WelfareVectorReward):
            self.vector_reward = WelfareVectorReward()  # type: ignore[assignment]  # no teacher yet; one K-dim welfare reward stands where the base keeps per-teacher models

    def omega_for(self, k: int) -> np.ndarray:
        """(k,) the GGF weights while k teachers are active.

        :param k: number of active teachers
        """
        if self.ggf_config is None:
            return ggf_weights(k)
        if len(self.ggf_config) < k:
            raise ValueError(
                f"fpbrl.ggf_weights {self.ggf_config} has {len(self.ggf_config)} entries but {k} teachers are active: "
                "give one GGF weight per teacher"
            )
        return ggf_weights(k, self.ggf_config[:k])

    @property
    def omega(self) -> np.ndarray:
        """(K,) the current GGF weights."""
        return self.omega_for(len(self.panel))

    @property
    def welfare_model(self) -> WelfareRewardModel:
        """The current welfare reward model."""
        return self.trainers[WELFARE].model  # type: ignore[return-value]  # the welfare trainer's model is a WelfareRewardModel

    def add_teacher(self, teacher: Teacher, config: RewardModelConfig | None = None) -> WelfareRewardModel:  # type: ignore[override]  # returns the one welfare model, not a per-teacher model
        """Add a teacher: K grows by one, the welfare model is rebuilt with K outputs (refit at the next ``update``).

        :param teacher: a teacher with ground-truth ``utilities`` (a :class:`ScriptedTeacher`)
        :param config: the welfare model's hyperparameters (defaults to the learner's)
        :return: the new welfare model
        """
        if teacher.name == WELFARE:
            raise ValueError(f"the name {WELFARE!r} is FPbRL's welfare teacher: give the teacher another name")
        check_has_utilities(teacher)
        self.panel.add(teacher)
        k = len(self.panel)
        omega = self.omega_for(k)
        if not isinstance(self.vector_reward, WelfareVectorReward):
            self.vector_reward = WelfareVectorReward()  # type: ignore[assignment]  # one K-dim welfare reward stands where the base keeps per-teacher models
        # Generators from the run seed and K, independent of the wall-clock order of earlier events.
        model_seed, trainer_seed = np.random.SeedSequence([self.seed, 2, k]).generate_state(2)
        with th.random.fork_rng(devices=[]):
            th.manual_seed(int(model_seed))
            model = WelfareRewardModel.from_spaces(
                self.observation_space, self.action_space, k, omega, config or self.config
            ).to(self.device)
        model.eval()
        self.welfare_teacher = WelfareTeacher(list(self.panel), omega)
        if WELFARE not in self.datasets:
            self.datasets[WELFARE] = PreferenceDataset.open_or_create(
                self.data_dir / WELFARE, WELFARE, model.obs_dim, model.action_dim, self.segment_length
            )
            self.asked_on_disk[WELFARE] = asked_on_disk(self.datasets[WELFARE])
        trainer = WelfareTrainer(model, np.random.default_rng(int(trainer_seed)))  # type: ignore[arg-type]  # PreferenceTrainer's loop over a welfare model's own score
        self.trainers[WELFARE] = trainer
        self.fitted[WELFARE] = False
        reward = self.vector_reward
        assert isinstance(reward, WelfareVectorReward)  # made above
        reward.set_model(model)
        self.join_offsets[teacher.name] = 0 if self._constructing else len(self.datasets[WELFARE])
        return model

    def model(self, name: str) -> WelfareRewardModel:  # type: ignore[override]  # one welfare model stands for every teacher's
        return self.welfare_model

    def fitted_model(self, name: str) -> WelfareRewardModel | None:  # type: ignore[override]  # one welfare model stands for every teacher's
        return self.welfare_model if self.fitted.get(WELFARE, False) else None

    def welfare_queries_used(self, before_step: int | None = None) -> int:
        """Welfare labels stored (over the whole run, or at env steps before ``before_step``).

        :param before_step: count only the labels of earlier sessions (a resumed run finishing the session at this step
            must not count that session's labels already on disk against it)
        """
        if WELFARE not in self.datasets:
            return 0
        dataset = self.datasets[WELFARE]
        return len(dataset) if before_step is None else int(np.sum(dataset.steps < before_step))

    def queries_used(self, up_to_step: int | None = None) -> dict[str, int]:
        """Per teacher, the welfare queries it judged: those answered since it joined.

        :param up_to_step: accepted for the interface, not applied (FPbRL's welfare sessions are its own)
        """
        total = self.welfare_queries_used()
        return {name: total - self.join_offsets.get(name, 0) for name in self.teacher_names}

    def collect(
        self, store: EpisodeStore, n_queries: int, step: int, teachers: list[str] | None = None
    ) -> dict[str, FeedbackReport]:
        """One feedback session: ``n_queries`` welfare queries, each judged by every teacher, stored as they arrive.

        :param store: the replay buffer to cut segments from
        :param n_queries: welfare queries
        :param step: the current environment step
        :param teachers: accepted for the base interface; must name known teachers (all judge anyway)

        Welfare queries a previous process already asked at this ``step`` (labels and skips on disk from a session a
        crash interrupted) are not asked again: the pairs are drawn as before and only those past them are asked.
        """
        unknown = [name for name in teachers or [] if name not in self.panel and name != WELFARE]
        if unknown:
            raise ValueError(f"unknown teacher(s) {unknown}: the teachers are {self.teacher_names}")
        if self.welfare_teacher is None:
            raise RuntimeError("the welfare learner has no teacher yet: add_teacher first")
        dataset = self.datasets[WELFARE]
        model: Any = self.fitted_model(WELFARE)  # the samplers' model interface: preference_probabilities
        on_disk = self.asked_on_disk.setdefault(WELFARE, {})
        reused = min(n_queries, on_disk.get(int(step), 0))
        if reused:
            on_disk[int(step)] -= reused
        first, second = self.query_sampler.sample_pairs(store, n_queries, self.segment_length, self.query_rng, model)
        chunk = self.max_queries_per_call or n_queries
        answered = 0
        for begin in range(reused, n_queries, chunk):
            part = np.arange(begin, min(begin + chunk, n_queries))
            labels = self.welfare_teacher.label(first[part], second[part], step)
            answered += dataset.append(first[part], second[part], labels, step)
        return {WELFARE: FeedbackReport(asked=n_queries - reused, answered=answered, total=len(dataset))}

    def update(
        self, epochs: int | None = None, teachers: list[str] | None = None, up_to_step: int | None = None
    ) -> dict[str, FitResult]:
        """Fit the welfare model on every welfare label; the vector reward's version is bumped.

        :param epochs: default ``config.epochs_first`` for the model's first fit, else ``config.epochs_update``
        :param teachers: unused (one model learns from every teacher)
        :param up_to_step: unused (the welfare source fits on every welfare label, see ``WelfareRewardSource``)
        """
        if self.welfare_queries_used() == 0:
            return {}
        trainer = self.trainers[WELFARE]
        config = trainer.model.config
        n_epochs = epochs or (config.epochs_update if self.fitted[WELFARE] else config.epochs_first)
        result = trainer.fit(PreferenceData.from_dataset(self.datasets[WELFARE]), n_epochs)
        self.fitted[WELFARE] = True
        self.vector_reward.bump_version()
        return {WELFARE: result}

    def save_models(self, directory: str | os.PathLike) -> None:
        """Save the welfare model and its optimiser state (``welfare.pt``, ``welfare.optim.pt``).

        :param directory: target folder
        """
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        trainer = self.trainers[WELFARE]
        self.welfare_model.save(path / f"{WELFARE}.pt")
        state = {"optimizer": trainer.optimizer.state_dict(), "fitted": self.fitted[WELFARE]}
        torch_save_atomically(state, path / f"{WELFARE}.optim.pt")

    def load_models(self, directory: str | os.PathLike) -> None:
        """Restore what :meth:`save_models` wrote (the model must have the current K).

        :param directory: the folder
        """
        path = Path(directory)
        if not (path / f"{WELFARE}.pt").exists():
            return
        self.welfare_model.load(path / f"{WELFARE}.pt")
        state = th.load(path / f"{WELFARE}.optim.pt", map_location=self.device, weights_only=False)
        self.trainers[WELFARE].optimizer.load_state_dict(state["optimizer"])
        self.fitted[WELFARE] = bool(state["fitted"])
        self.vector_reward.bump_version()


__all__ = ["WELFARE", "WelfareRewardLearner", "WelfareTeacher", "check_has_utilities"]
