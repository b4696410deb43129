"""Query samplers: which pairs of segments a teacher is asked about."""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch as th

from sb3_lemur.preferences.segments import EpisodeStore, SegmentBatch, sample_segments
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel


class QuerySampler(Protocol):
    """Chooses ``n_pairs`` segment pairs from the buffer for one teacher."""

    def sample_pairs(
        self,
        store: EpisodeStore,
        n_pairs: int,
        segment_length: int,
        rng: np.random.Generator,
        model: TeacherRewardModel | None = None,
    ) -> tuple[SegmentBatch, SegmentBatch]: ...


class UniformQuerySampler:
    """Pairs drawn uniformly over all valid segments of the buffer (the paper's default), or partly over its most
    recent transitions (policy-aligned queries, as QPA: the segments of the current policies).

    :param pad_terminations: segments may end in termination, padded with the absorbing state (see
        :mod:`sb3_lemur.preferences.segments`); False keeps only segments of H real steps
    :param max_padded_share: at most this expected share of the queried segments ends in a termination (None: as
        the uniform draw gives them), see :func:`~sb3_lemur.preferences.segments.sample_segments`
    :param recent_window: segments drawn from "recent" data start within this many most recently stored transitions
        (None: every segment is drawn over the whole buffer)
    :param recent_share: expected share of the segments drawn from the recent window (1: all of them)
    """

    def __init__(
        self,
        pad_terminations: bool = True,
        max_padded_share: float | None = None,
        recent_window: int | None = None,
        recent_share: float = 1.0,
    ):
        self.pad_terminations = bool(pad_terminations)
        if max_padded_share is not None and not 0.0 <= max_padded_share <= 1.0:
            raise ValueError(f"max_padded_share is a share in [0, 1] or None, got {max_padded_share}")
        if recent_window is not None and recent_window < 1:
            raise ValueError(f"recent_window is a number of transitions >= 1 or None, got {recent_window}")
        if not 0.0 <= recent_share <= 1.0:
            raise ValueError(f"recent_share is a share in [0, 1], got {recent_share}")
        self.max_padded_share = max_padded_share
        self.recent_window = recent_window
        self.recent_share = float(recent_share)

    def sample_pairs(
        self,
        store: EpisodeStore,
        n_pairs: int,
        segment_length: int,
        rng: np.random.Generator,
        model: TeacherRewardModel | None = None,
    ) -> tuple[SegmentBatch, SegmentBatch]:
        """:param store: the replay buffer
        :param n_pairs: number of queries
        :param segment_length: H
        :param rng: the run's generator
        :param model: unused
        """
        both = sample_segments(
            store, 2 * n_pairs, segment_length, rng, self.pad_terminations, self.max_padded_share,
            self.recent_window, self.recent_share,
        )  # fmt: skip
        return both[np.arange(n_pairs)], both[np.arange(n_pairs, 2 * n_pairs)]


def _model_inputs(batch: SegmentBatch, device: th.device) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    arrays = (batch.observations, batch.actions, batch.next_observations)
    tensors = tuple(th.as_tensor(a, dtype=th.float32, device=device) for a in arrays)
    return (*tensors, th.as_tensor(batch.absorbing_mask, device=device))  # type: ignore[return-value]  # three tensors and the mask: the four-tuple the models take


def binary_entropy(p: th.Tensor) -> th.Tensor:
    """Entropy in nats of a Bernoulli(p)."""
    p = p.clamp(1e-6, 1 - 1e-6)
    return -(p * p.log() + (1 - p) * (1 - p).log())


class EntropyQuerySampler:
    """Draws ``pool_multiplier`` x more uniform pairs and keeps the ones the teacher's model is least sure about.

    The score is the entropy of the mean predicted preference probability. Its uncertainty comes from the ensemble's
    members for the ensemble model, and for the weight-conditioned model from ``n_conditionings`` weights drawn from
    Dirichlet(kappa * anchor): pairs whose preference is close to even, or flips across the anchor's neighbourhood,
    score highest. Before the first fit (no model) it falls back to uniform pairs.

    :param pool_multiplier: candidate pool size as a multiple of the number of queries (10 in the paper)
    :param n_conditionings: Dirichlet draws for the weight-conditioned model
    :param chunk_size: candidate pairs scored per forward pass (bounds memory)
    :param pad_terminations: as for :class:`UniformQuerySampler`
    :param max_padded_share: as for :class:`UniformQuerySampler` (the candidate pool is drawn with it)
    :param recent_window: as for :class:`UniformQuerySampler` (the candidate pool is drawn with it)
    :param recent_share: as for :class:`UniformQuerySampler`
    """

    def __init__(
        self,
        pool_multiplier: int = 10,
        n_conditionings: int = 8,
        chunk_size: int = 1024,
        pad_terminations: bool = True,
        max_padded_share: float | None = None,
        recent_window: int | None = None,
        recent_share: float = 1.0,
    ):
        if pool_multiplier < 1:
            raise ValueError(f"pool_multiplier must be >= 1, got {pool_multiplier}")
        self.pool_multiplier = pool_multiplier
        self.n_conditionings = n_conditionings
        self.chunk_size = chunk_size
        self._uniform = UniformQuerySampler(pad_terminations, max_padded_share, recent_window, recent_share)

    def scores(
        self, model: TeacherRewardModel, first: SegmentBatch, second: SegmentBatch, rng: np.random.Generator
    ) -> np.ndarray:
        """Uncertainty score of each pair (higher = asked first).

        :param model: the teacher's reward model
        :param first: first segments
        :param second: second segments
        :param rng: generator for the Dirichlet conditionings
        """
        out = []
        for begin in range(0, len(first), self.chunk_size):
            part = np.arange(begin, min(begin + self.chunk_size, len(first)))
            probs = model.preference_probabilities(
                _model_inputs(first[part], model.device), _model_inputs(second[part], model.device), self.n_conditionings, rng
            )
            out.append(self.uncertainty(probs).cpu().numpy())
        return np.concatenate(out)

    def uncertainty(self, probabilities: th.Tensor) -> th.Tensor:
        """A pair's score from its (K, B) preference probabilities: the entropy of their mean.

        :param probabilities: P[second preferred] under each source of model uncertainty
        """
        return binary_entropy(probabilities.mean(0))

    def sample_pairs(
        self,
        store: EpisodeStore,
        n_pairs: int,
        segment_length: int,
        rng: np.random.Generator,
        model: TeacherRewardModel | None = None,
    ) -> tuple[SegmentBatch, SegmentBatch]:
        """:param store: the replay buffer
        :param n_pairs: number of queries
        :param segment_length: H
        :param rng: the run's generator
        :param model: the teacher's current reward model (None before the first fit: uniform)
        """
        if model is None:
            return self._uniform.sample_pairs(store, n_pairs, segment_length, rng)
        first, second = self._uniform.sample_pairs(store, n_pairs * self.pool_multiplier, segment_length, rng)
        keep = np.argsort(-self.scores(model, first, second, rng), kind="stable")[:n_pairs]
        return first[keep], second[keep]


class DisagreementQuerySampler(EntropyQuerySampler):
    """As :class:`EntropyQuerySampler`, scoring a pair by the spread (standard deviation) of its predicted preference
    probability across the model's uncertainty (PEBBLE's and B-Pref's disagreement sampling): the ensemble's members
    for the ensemble model, the Dirichlet conditionings around the anchor for the weight-conditioned model. A pair
    whose preference every source agrees on scores 0, however close to even it is.
    """

    def uncertainty(self, probabilities: th.Tensor) -> th.Tensor:
        """The standard deviation over the K sources of each pair's preference probability.

        :param probabilities: (K, B) P[second preferred] under each source of model uncertainty
        """
        if probabilities.shape[0] < 2:
            return th.zeros(probabilities.shape[1], device=probabilities.device)
        return probabilities.std(0)


QUERY_SAMPLERS = {"uniform": UniformQuerySampler, "entropy": EntropyQuerySampler, "disagreement": DisagreementQuerySampler}


def make_query_sampler(name: str, **kwargs: object) -> QuerySampler:
    """Build a sampler by its config name.

    :param name: ``"uniform"``, ``"entropy"`` or ``"disagreement"``
    """
    if name not in QUERY_SAMPLERS:
        raise ValueError(f"unknown query sampler {name!r}: use one of {sorted(QUERY_SAMPLERS)}")
    return QUERY_SAMPLERS[name](**kwargs)


def query_source_kwargs(config: object) -> dict[str, object]:
    """The sampler arguments of a run's ``query_source``: ``uniform`` (none), ``recent`` (every segment from the
    ``query_recent_steps`` most recent transitions) or ``mixture`` (a ``query_recent_share`` of them).

    :param config: the run's :class:`~sb3_lemur.config.LemurConfig`
    """
    source = getattr(config, "query_source", "uniform")
    if source == "uniform":
        return {}
    share = 1.0 if source == "recent" else float(config.query_recent_share)  # type: ignore[attr-defined]  # a LemurConfig (typed object: this module sits below the config)
    return {"recent_window": int(config.query_recent_steps), "recent_share": share}  # type: ignore[attr-defined]  # a LemurConfig (typed object: this module sits below the config)
