"""Bradley-Terry training of a teacher's reward model on its preference dataset (the paper's Eq. 1)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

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
    :param weights: (N, d) the weight each label was given at (NaN rows, an (N, 0) array or None: at the anchor of the
        teacher who gave it)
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
    weights: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.labels)

    @classmethod
    def from_dataset(cls, dataset: object) -> PreferenceData:
        """Take the arrays of a ``PreferenceDataset`` (or anything with the same attributes; ``weights`` optional)."""
        arrays: dict[str, Any] = {name: getattr(dataset, name, None) for name in cls.__dataclass_fields__}
        return cls(**arrays)

    def absorbing_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, H) bool masks of both sides' absorbing steps (all False where none were given)."""
        empty = np.zeros(self.observations0.shape[:2], dtype=bool)
        first = empty if self.absorbing0 is None else np.asarray(self.absorbing0, dtype=bool)
        second = empty if self.absorbing1 is None else np.asarray(self.absorbing1, dtype=bool)
        return first, second

    def label_weights(self, dim: int) -> np.ndarray:
        """(N, dim) float32 weights of the labels, NaN where a label carries none (given at its teacher's anchor).

        :param dim: d, the number of native objectives
        """
        weights = np.full((len(self), dim), np.nan, dtype=np.float32)
        if self.weights is not None and np.asarray(self.weights).shape == (len(self), dim):
            weights[:] = self.weights
        return weights

    @classmethod
    def concatenate(cls, parts: list[PreferenceData], dim: int) -> PreferenceData:
        """The union of several teachers' labelled pairs, in order, absorbing masks and weights included.

        :param parts: the pieces
        :param dim: d, the number of native objectives (for the weights)
        """
        arrays = {f: np.concatenate([getattr(p, f) for p in parts]) for f in list(cls.__dataclass_fields__)[:7]}
        masks = {f"absorbing{side}": np.concatenate([p.absorbing_masks()[side] for p in parts]) for side in (0, 1)}
        return cls(**arrays, **masks, weights=np.concatenate([p.label_weights(dim) for p in parts]))


@dataclass
class FitResult:
    """What one fit did.

    :param loss: mean cross-entropy of the last epoch
    :param accuracy: fraction of non-tie labels whose preferred segment the model ranks higher (last epoch, training data)
    :param epochs: epochs run
    :param n_queries: labelled pairs (training and validation)
    :param seconds: wall time
    :param validation_loss: cross-entropy on the held-out labels after the fit (nan without a validation share)
    :param validation_accuracy: accuracy on the held-out non-tie labels after the fit
    :param n_validation: held-out labels
    :param best_epoch: the epoch whose parameters the model keeps (the last one without early stopping)
    """

    loss: float
    accuracy: float
    epochs: int
    n_queries: int
    seconds: float
    validation_loss: float = float("nan")
    validation_accuracy: float = float("nan")
    n_validation: int = 0
    best_epoch: int = 0


GOLDEN_RATIO_CONJUGATE = 0.6180339887498949


def validation_mask(n: int, fraction: float) -> np.ndarray:
    """Which of a dataset's first ``n`` labels are held out for validation: label i when
    ``frac((i + 1) * 0.618...) < fraction`` (a low-discrepancy sequence; labels are in the order they were asked, so
    the split is as random as the queries).

    The split of a label never changes as the dataset grows (online fits never train on an earlier fit's validation
    labels) and every prefix holds out about ``fraction`` of its labels.

    :param n: labels
    :param fraction: share held out, in [0, 1)
    """
    if fraction <= 0 or n < 2:
        return np.zeros(n, dtype=bool)
    return np.mod(np.arange(1, n + 1) * GOLDEN_RATIO_CONJUGATE, 1.0) < fraction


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
        # The absorbing reward gets a parameter group of its own only when it learns at its own rate (so optimiser
        # states saved with one group still load).
        own_rate = config.absorbing_learning_rate_scale != 1.0
        named = list(model.named_parameters())
        groups: list[dict[str, Any]] = [{"params": [p for n, p in named if not (own_rate and n.startswith("absorbing_"))]}]
        absorbing = [p for n, p in named if own_rate and n.startswith("absorbing_")]
        if absorbing:
            groups.append({"params": absorbing, "lr": config.learning_rate * config.absorbing_learning_rate_scale})
        self.optimizer = th.optim.Adam(groups, lr=config.learning_rate, weight_decay=config.weight_decay)

    def _pair_scores(
        self,
        first: tuple[th.Tensor, ...],
        second: tuple[th.Tensor, ...],
        anchors: th.Tensor | None,
        query_weights: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """(K, B) scores of a minibatch's first and second segments, whose difference is the Bradley-Terry logit: the
        summed utilities. With query weights (``label_weights: dirichlet``) both segments are conditioned on and
        projected with each label's own weight, ``w . sum_t f(s_t, a_t, w)``; otherwise the weight-conditioned model is
        conditioned on one fresh Dirichlet draw per pair and projected on the anchor.

        :param first: (obs, actions, next_obs, absorbing) of the first segments, (B, H, ...)
        :param second: the same for the second segments
        :param anchors: (B, d) the labels' teachers' weights, or None for the model's anchor
        :param query_weights: (B, d) the weights the labels were given at, or None
        """
        model = self.model
        cond: th.Tensor | None
        projection: th.Tensor | None
        if query_weights is not None:
            cond = projection = query_weights
        else:
            cond = model.sample_conditionings(len(first[0]), self.rng, anchors) if model.is_weight_conditioned else None
            projection = anchors
        return (
            model.segment_returns(first[0], first[1], first[2], cond, projection, absorbing=first[3]),
            model.segment_returns(second[0], second[1], second[2], cond, projection, absorbing=second[3]),
        )

    def _query_weights(self, data: PreferenceData, anchors: np.ndarray | None) -> th.Tensor | None:
        """(N, d) the weight of each label's logit for ``label_weights: dirichlet`` (labels recorded without one were
        given at their teacher's anchor), or None."""
        model = self.model
        if not getattr(model, "learns_from_query_weights", False):
            return None
        weights = data.label_weights(model.native_dim)
        fallback = np.broadcast_to(model.anchor.cpu().numpy() if anchors is None else anchors, weights.shape)
        missing = np.isnan(weights).any(axis=1)
        weights[missing] = fallback[missing]
        return th.as_tensor(weights, dtype=th.float32, device=model.device)

    def _tensors(self, data: PreferenceData) -> list[th.Tensor]:
        device = self.model.device
        absorbing0, absorbing1 = data.absorbing_masks()
        arrays = [data.observations0, data.actions0, data.next_observations0]
        arrays += [data.observations1, data.actions1, data.next_observations1, data.labels]
        tensors = [th.as_tensor(np.array(a, dtype=np.float32), device=device) for a in arrays]
        masks = [th.as_tensor(np.array(m, dtype=bool), device=device) for m in (absorbing0, absorbing1)]
        return tensors + masks

    def fit(self, data: PreferenceData, epochs: int, anchors: np.ndarray | None = None) -> FitResult:
        """Train for up to ``epochs`` passes over the training share of the labelled pairs, minibatches of
        ``config.batch_size``.

        With ``config.validation_fraction > 0`` a fixed share of the labels (see :func:`validation_mask`) is held out
        and scored after every epoch; with ``config.early_stopping_patience > 0`` training stops once the validation
        loss has not improved for that many epochs and the best epoch's parameters are restored.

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
        fraction = float(getattr(model.config, "validation_fraction", 0.0))
        patience = int(getattr(model.config, "early_stopping_patience", 0) or 0)
        held_out = validation_mask(n, fraction)
        train_idx = np.flatnonzero(~held_out)
        val_idx = th.as_tensor(np.flatnonzero(held_out), device=model.device)
        absorbing0, absorbing1 = data.absorbing_masks()
        # The absorbing steps' zeros are not states: keep them out of the statistics (and the validation labels too).
        real = ~np.concatenate([absorbing0[train_idx], absorbing1[train_idx]])
        observations = np.concatenate([data.observations0[train_idx], data.observations1[train_idx]])[real]
        model.fit_normalizer(observations, np.concatenate([data.actions0[train_idx], data.actions1[train_idx]])[real])
        tensors = tuple(self._tensors(data))
        obs0, act0, next0, obs1, act1, next1, labels, abs0, abs1 = tensors
        label_anchors = None
        if anchors is not None:
            if not model.is_weight_conditioned or len(anchors) != n:
                raise ValueError("per-label anchors need a weight-conditioned model and one anchor row per label")
            label_anchors = th.as_tensor(np.asarray(anchors, dtype=np.float32), device=model.device)
        query_weights = self._query_weights(data, None if anchors is None else np.asarray(anchors, dtype=np.float32))
        batch_size = model.config.batch_size
        n_train = len(train_idx)
        train_positions = th.as_tensor(train_idx, device=model.device)
        best: tuple[float, int, dict[str, th.Tensor]] | None = None
        validation = (float("nan"), float("nan"))
        history: list[float] = []
        loss_sum, correct, counted, epochs_run = 0.0, 0, 0, 0
        for epoch in range(epochs):
            model.train()
            order = train_positions[th.as_tensor(self.rng.permutation(n_train), device=model.device)]
            loss_sum, correct, counted = 0.0, 0, 0
            for begin in range(0, n_train, batch_size):
                idx = order[begin : begin + batch_size]
                rows = None if label_anchors is None else label_anchors[idx]
                weights = None if query_weights is None else query_weights[idx]
                r0, r1 = self._pair_scores(
                    (obs0[idx], act0[idx], next0[idx], abs0[idx]), (obs1[idx], act1[idx], next1[idx], abs1[idx]), rows, weights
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
            epochs_run = epoch + 1
            if len(val_idx) == 0:
                continue
            validation = self._validation_scores(tensors, val_idx, label_anchors, query_weights)
            history.append(validation[0])
            if best is None or validation[0] < best[0]:
                best = (validation[0], epochs_run, {k: v.detach().clone() for k, v in model.state_dict().items()})
            elif patience > 0 and epochs_run - best[1] >= patience:
                break
        best_epoch = epochs_run
        if patience > 0 and best is not None:
            model.load_state_dict(best[2])
            best_epoch = best[1]
            validation = self._validation_scores(tensors, val_idx, label_anchors, query_weights)
        model.eval()
        return FitResult(
            loss=loss_sum / max(n_train, 1),
            accuracy=correct / counted if counted else float("nan"),
            epochs=epochs_run,
            n_queries=n,
            seconds=time.perf_counter() - start,
            validation_loss=validation[0],
            validation_accuracy=validation[1],
            n_validation=len(val_idx),
            best_epoch=best_epoch,
        )

    @th.no_grad()
    def _validation_scores(
        self,
        tensors: tuple[th.Tensor, ...],
        idx: th.Tensor,
        label_anchors: th.Tensor | None,
        query_weights: th.Tensor | None,
    ) -> tuple[float, float]:
        """(loss, accuracy) on held-out pairs; deterministic: the anchor conditions a model without query weights."""
        model = self.model
        model.eval()
        obs0, act0, next0, obs1, act1, next1, labels, abs0, abs1 = tensors
        rows = None if label_anchors is None else label_anchors[idx]
        weights = None if query_weights is None else query_weights[idx]
        first, second = (obs0[idx], act0[idx], next0[idx], abs0[idx]), (obs1[idx], act1[idx], next1[idx], abs1[idx])
        if weights is not None or not model.is_weight_conditioned:
            r0, r1 = self._pair_scores(first, second, rows, weights)
        else:
            r0 = model.segment_returns(*first[:3], rows, rows, absorbing=first[3])
            r1 = model.segment_returns(*second[:3], rows, rows, absorbing=second[3])
        y = labels[idx]
        loss = float(bradley_terry_loss(r0, r1, y))
        decided = y != 0.5
        prefers_second = r1.mean(0) > r0.mean(0)
        accuracy = float((prefers_second[decided] == (y[decided] > 0.5)).float().mean()) if decided.any() else float("nan")
        return loss, accuracy
