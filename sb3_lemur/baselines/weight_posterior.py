"""MORAL's active Bradley-Terry posterior over the scalarisation weight, and volume-removal query selection.

The posterior is a fixed set of particles on the m-simplex with log-weights (importance weights of the prior draws).
A label ``y`` on a pair of segments with feature vectors ``phi0``, ``phi1`` (their summed m-dim vector rewards) has the
likelihood ``P(second | w) ** y * P(first | w) ** (1 - y)`` with ``P(second | w) = sigmoid(beta * w . (phi1 - phi0))``:
``y = 1`` (second preferred) and ``y = 0`` give the Bradley-Terry likelihood, ``y = 0.5`` (a tie) the average of both
log-likelihoods.
"""

from __future__ import annotations

import numpy as np

VALID_LABELS = (0.0, 0.5, 1.0)


def _log_sigmoid(x: np.ndarray) -> np.ndarray:
    # log(1 / (1 + exp(-x))) = -log(1 + exp(-x)), stable for either sign
    return -np.logaddexp(0.0, -x)


def _as_features(phi: np.ndarray, dim: int, name: str) -> np.ndarray:
    array = np.atleast_2d(np.asarray(phi, dtype=np.float64))
    if array.ndim != 2 or array.shape[1] != dim:
        raise ValueError(f"{name} must have shape (B, {dim}) (one summed vector reward per segment), got {array.shape}")
    return array


class BradleyTerryWeightPosterior:
    """Particle posterior over a scalarisation weight ``w`` on the m-simplex, with a Bradley-Terry likelihood.

    Choice (the MORAL paper keeps a posterior over ``w`` but not its representation): a particle approximation, exact
    Bayesian updates of the particles' log-weights, no resampling, so replaying the stored labels in any order rebuilds
    the same posterior (a resumed run loses nothing). The particles are drawn once from the uniform Dirichlet(1) prior.

    :param particles: (K, m) points on the simplex
    :param beta: Bradley-Terry rationality (inverse temperature) of the likelihood
    :param log_weights: (K,) initial log-weights; None is the uniform prior over the particles
    """

    def __init__(self, particles: np.ndarray, beta: float = 1.0, log_weights: np.ndarray | None = None):
        particles = np.asarray(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[0] < 1 or particles.shape[1] < 1:
            raise ValueError(f"particles must have shape (K, m) with K, m >= 1, got {particles.shape}")
        if np.any(particles < 0) or not np.allclose(particles.sum(axis=1), 1.0, atol=1e-6):
            raise ValueError("every particle must lie on the simplex (non-negative entries summing to 1)")
        if not (np.isfinite(beta) and beta > 0):
            raise ValueError(f"beta must be a positive finite rationality, got {beta}")
        self.particles = particles
        self.beta = float(beta)
        self.log_weights = np.zeros(len(particles)) if log_weights is None else np.asarray(log_weights, dtype=np.float64)
        if self.log_weights.shape != (len(particles),):
            raise ValueError(f"log_weights must have shape ({len(particles)},), got {self.log_weights.shape}")
        self._normalize()

    @classmethod
    def from_dirichlet(cls, dim: int, n_particles: int, beta: float = 1.0, seed: int = 0) -> BradleyTerryWeightPosterior:
        """The uniform prior on the simplex, as ``n_particles`` Dirichlet(1) draws (the same for the same seed).

        :param dim: m
        :param n_particles: K
        :param beta: Bradley-Terry rationality
        :param seed: seed of the draws
        """
        if dim < 1 or n_particles < 1:
            raise ValueError(f"need dim >= 1 and n_particles >= 1, got {dim} and {n_particles}")
        rng = np.random.default_rng(np.random.SeedSequence([seed, 7919]))
        return cls(rng.dirichlet(np.ones(dim), size=n_particles), beta)

    @property
    def dim(self) -> int:
        """m, the length of a weight."""
        return self.particles.shape[1]

    @property
    def weights(self) -> np.ndarray:
        """(K,) posterior probabilities of the particles."""
        return np.exp(self.log_weights)

    def _normalize(self) -> None:
        self.log_weights = self.log_weights - np.logaddexp.reduce(self.log_weights)

    def mean(self) -> np.ndarray:
        """(m,) posterior mean of ``w`` (a point on the simplex)."""
        mean = self.weights @ self.particles
        return mean / mean.sum()

    def effective_sample_size(self) -> float:
        """``1 / sum_k p_k^2``: K under the prior, 1 once the posterior sits on one particle."""
        return float(1.0 / np.sum(self.weights**2))

    def preference_probabilities(self, phi0: np.ndarray, phi1: np.ndarray) -> np.ndarray:
        """``P(second | w_k)`` for every particle and pair.

        :param phi0: (B, m) features of the first segments
        :param phi1: (B, m) features of the second segments
        :return: (K, B)
        """
        return np.exp(_log_sigmoid(self._logits(phi0, phi1)))

    def _logits(self, phi0: np.ndarray, phi1: np.ndarray) -> np.ndarray:
        first, second = _as_features(phi0, self.dim, "phi0"), _as_features(phi1, self.dim, "phi1")
        if first.shape != second.shape:
            raise ValueError(f"phi0 and phi1 must pair one to one, got {first.shape} and {second.shape}")
        return self.beta * self.particles @ (second - first).T

    def expected_preference(self, phi0: np.ndarray, phi1: np.ndarray) -> np.ndarray:
        """(B,) ``E_w[P(second | w)]`` under the posterior."""
        return self.weights @ self.preference_probabilities(phi0, phi1)

    def log_likelihood(self, phi0: np.ndarray, phi1: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """(K,) log-likelihood of the labels under each particle (summed over pairs).

        :param phi0: (B, m) features of the first segments
        :param phi1: (B, m) features of the second segments
        :param labels: (B,) 1 = second preferred, 0 = first, 0.5 = tie
        """
        logits = self._logits(phi0, phi1)
        y = np.asarray(labels, dtype=np.float64).reshape(-1)
        if y.shape != (logits.shape[1],):
            raise ValueError(f"got {y.size} labels for {logits.shape[1]} pairs: give one label per pair")
        if not np.all(np.isin(y, VALID_LABELS)):
            raise ValueError(f"labels must be 0, 0.5 or 1 (drop skipped queries first), got {np.unique(y).tolist()}")
        return (y * _log_sigmoid(logits) + (1.0 - y) * _log_sigmoid(-logits)).sum(axis=1)

    def update(self, phi0: np.ndarray, phi1: np.ndarray, labels: np.ndarray) -> None:
        """Bayes' rule: add the labels' log-likelihood to the particles' log-weights.

        :param phi0: (B, m) features of the first segments
        :param phi1: (B, m) features of the second segments
        :param labels: (B,) 1 = second preferred, 0 = first, 0.5 = tie
        """
        self.log_weights = self.log_weights + self.log_likelihood(phi0, phi1, labels)
        self._normalize()


def volume_removal_scores(posterior: BradleyTerryWeightPosterior, phi0: np.ndarray, phi1: np.ndarray) -> np.ndarray:
    """Volume removal (Sadigh et al., 2017): ``min(E_w[P], E_w[1 - P])`` per candidate pair.

    The expected posterior volume a label removes is largest when the posterior is split evenly over the two answers.

    :param posterior: the current weight posterior
    :param phi0: (B, m) features of the first segments
    :param phi1: (B, m) features of the second segments
    :return: (B,) scores in [0, 0.5]
    """
    expected = posterior.expected_preference(phi0, phi1)
    return np.minimum(expected, 1.0 - expected)


def select_volume_removal_query(posterior: BradleyTerryWeightPosterior, phi0: np.ndarray, phi1: np.ndarray) -> int:
    """Index of the candidate pair with the highest volume-removal score (the first one on a tie).

    :param posterior: the current weight posterior
    :param phi0: (B, m) features of the first segments
    :param phi1: (B, m) features of the second segments
    """
    return int(np.argmax(volume_removal_scores(posterior, phi0, phi1)))


__all__ = ["BradleyTerryWeightPosterior", "select_volume_removal_query", "volume_removal_scores"]
