"""Bradley-Terry training of a teacher's reward model on its preference dataset (the paper's Eq. 1)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch as th
from torch.nn import functional as F

from sb3_lemur.reward_models.teacher_model import TeacherRewardModel


@dataclass
class PreferenceData:
    """Labelled segment pairs as arrays: what a :class:`PreferenceDataset` holds in memory.

    :param observations0: (N, H, obs_dim)
    :param actions0: (N, H, action_dim)
    :param next_observations0: (N, H, obs_dim)
    :param observations1: (N, H, obs_dim)
    :param actions1: (N, H, action_dim)
    :param next_observations1: (N, H, obs_dim)
    :param labels: (N,) in {0, 0.5, 1}; 1 means the second segment is preferred
    :param absorbing0: (N, H) bool, the first segments' steps padded with the absorbing state (None: no padding)
    :param absorbing1: (N, H) bool, the same for the second segments
    """

    observations0: np.ndarray
    actions0: np.ndarray
    next_observations0: np.ndarray
    observations1: np.ndarray
    actions1: np.ndarray
    next_observations1: np.ndarray
    labels: np.ndarray
    absorbing0: np.ndarray | None = None
    absorbing1: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.labels)

    @classmethod
    def from_dataset(cls, dataset: object) -> PreferenceData:
        """Take the arrays of a ``PreferenceDataset`` (or anything with the same attributes)."""
        return cls(*(getattr(dataset, name, None) for name in cls.__dataclass_fields__))

    def absorbing_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, H) bool masks of both sides' absorbing steps (all False where none were given)."""
        empty = np.zeros(self.observations0.shape[:2], dtype=bool)
        first = empty if self.absorbing0 is None else np.asarray(self.absorbing0, dtype=bool)
        second = empty if self.absorbing1 is None else np.asarray(self.absorbing1, dtype=bool)
        return first, second


@dataclass
class FitResult:
    """What one fit did.

    :param loss: mean cross-entropy of the last epoch
    :param accuracy: fraction of non-tie labels whose preferred segment the model ranks higher (last epoch, training data)
    :param epochs: epochs run
    :param n_queries: labelled pairs used
    :param seconds: wall time
    """

    loss: float
    accuracy: float
    epochs: int
    n_queries: int
    seconds: float


def bradley_terry_loss(first_returns: th.Tensor, second_returns: th.Tensor, labels: th.Tensor) -> th.Tensor:
    """Cross-entropy of Eq. 1 with P[second > first] = sigmoid(R1 - R0); ties are 0.5 targets.

    :param first_returns: (..., B) summed learned utilities of the first segments
    :param second_returns: (..., B) the same for the second segments
    :param labels: (B,) targets
    """
    logits = second_returns - first_returns
    return F.binary_cross_entropy_with_logits(logits, labels.expand_as(logits))


class PreferenceTrainer:
    """Fits one teacher's reward model; owns its Adam optimiser so that online updates continue the same optimiser state.

    :param model: the teacher's reward model
    :param rng: generator for minibatch order and Dirichlet conditionings (seeded from the run seed)
    """

    def __init__(self, model: TeacherRewardModel, rng: np.random.Generator):
        self.model = model
        self.rng = rng
        config = model.config
        self.optimizer = th.optim.Adam(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)

    def _pair_scores(
        self, first: tuple[th.Tensor, ...], second: tuple[th.Tensor, ...], anchors: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor]:
        """(K, B) scores of a minibatch's first and second segments, whose difference is the Bradley-Terry logit: the
        summed utilities, under one Dirichlet conditioning per pair for the weight-conditioned model.

        :param first: (obs, actions, next_obs, absorbing) of the first segments, (B, H, ...)
        :param second: the same for the second segments
        :param anchors: (B, d) the labels' teachers' weights, or None for the model's anchor
        """
        model = self.model
        cond = model.sample_conditionings(len(first[0]), self.rng, anchors) if model.is_weight_conditioned else None
        return (
            model.segment_returns(*first[:3], cond, anchors, absorbing=first[3]),
            model.segment_returns(*second[:3], cond, anchors, absorbing=second[3]),
        )

    def _tensors(self, data: PreferenceData) -> list[th.Tensor]:
        device = self.model.device
        absorbing0, absorbing1 = data.absorbing_masks()
        arrays = [data.observations0, data.actions0, data.next_observations0]
        arrays += [data.observations1, data.actions1, data.next_observations1, data.labels]
        tensors = [th.as_tensor(np.array(a, dtype=np.float32), device=device) for a in arrays]
        masks = [th.as_tensor(np.array(m, dtype=bool), device=device) for m in (absorbing0, absorbing1)]
        return tensors + masks

    def fit(self, data: PreferenceData, epochs: int, anchors: np.ndarray | None = None) -> FitResult:
        """Train for ``epochs`` passes over all labelled pairs, minibatches of ``config.batch_size``.

        :param data: the teacher's labelled pairs
        :param epochs: number of epochs (100 for the first fit, 30 for online updates in the paper)
        :param anchors: (N, d) the weight of the teacher who gave each label, for one weight-conditioned model fitted on
            several teachers' labels (PbMORL-naive): each label is conditioned on, and projected with, its own teacher's
            weight; None uses the model's anchor for every label
        """
        start = time.perf_counter()
        n = len(data)
        if n == 0:
            raise ValueError(f"teacher {self.model.teacher_name!r} has no labelled pairs yet: collect feedback before fitting")
        model = self.model
        real = ~np.concatenate(data.absorbing_masks())  # the absorbing steps' zeros are not states: keep them out
        observations = np.concatenate([data.observations0, data.observations1])[real]
        model.fit_normalizer(observations, np.concatenate([data.actions0, data.actions1])[real])
        obs0, act0, next0, obs1, act1, next1, labels, abs0, abs1 = self._tensors(data)
        label_anchors = None
        if anchors is not None:
            if not model.is_weight_conditioned or len(anchors) != n:
                raise ValueError("per-label anchors need a weight-conditioned model and one anchor row per label")
            label_anchors = th.as_tensor(np.asarray(anchors, dtype=np.float32), device=model.device)
        batch_size = model.config.batch_size
        model.train()
        loss_sum, correct, counted = 0.0, 0, 0
        for _ in range(epochs):
            order = th.as_tensor(self.rng.permutation(n), device=model.device)
            loss_sum, correct, counted = 0.0, 0, 0
            for begin in range(0, n, batch_size):
                idx = order[begin : begin + batch_size]
                rows = None if label_anchors is None else label_anchors[idx]
                r0, r1 = self._pair_scores(
                    (obs0[idx], act0[idx], next0[idx], abs0[idx]), (obs1[idx], act1[idx], next1[idx], abs1[idx]), rows
                )
                loss = bradley_terry_loss(r0, r1, labels[idx])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                with th.no_grad():
                    loss_sum += loss.item() * len(idx)
                    y = labels[idx]
                    decided = y != 0.5
                    prefers_second = r1.mean(0) > r0.mean(0)
                    correct += int((prefers_second[decided] == (y[decided] > 0.5)).sum())
                    counted += int(decided.sum())
        model.eval()
        return FitResult(
            loss=loss_sum / n,
            accuracy=correct / counted if counted else float("nan"),
            epochs=epochs,
            n_queries=n,
            seconds=time.perf_counter() - start,
        )
