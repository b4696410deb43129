"""FPbRL's K-dim welfare reward model, its trainer, and the vector reward the shared buffer relabels with.

The model r_hat(s, a, s') in R^K is fitted to welfare preferences with
``P(second preferred) = sigmoid(GGF(R_hat(sigma1)) - GGF(R_hat(sigma0)))``, R_hat the segment's summed K-dim reward
(Siddique et al., 2023). GGF is symmetric in its arguments, so the components are identified only up to a
permutation: component j need not be teacher j's utility (reports match them, see ``FPbRL.alignment``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from sb3_lemur.atomic_io import torch_save_atomically
from sb3_lemur.baselines.ggf import ggf, ggf_weights
from sb3_lemur.preferences.teachers import EQUAL
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.reward_models.config import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import MIN_STD, build_mlp
from sb3_lemur.reward_models.training import FitResult, PreferenceData

MODEL_FORMAT = "sb3-lemur-welfare-model"


class WelfareRewardModel(nn.Module):
    """r_hat(s, a, s') in R^K: one MLP with K outputs over standardised inputs (as :class:`TeacherRewardModel`).

    Discrete actions are one-hot encoded; the input statistics are module buffers, refitted on the labelled
    segments before every fit, so they are saved with the model.

    :param obs_dim: observation features
    :param action_dim: continuous action dimension, or 1 for a discrete action
    :param n_objectives: K
    :param omega: (K,) GGF weights (a buffer: the welfare of the model's returns)
    :param config: its hidden sizes, optimiser settings, epochs, ``normalize_inputs`` and ``use_next_obs`` are used
        (``kind``, ``kappa``, ``ensemble_size`` and ``conditioning`` describe LEMUR's per-teacher models and do not apply)
    :param n_actions: number of discrete actions, None for continuous actions
    """

    obs_mean: th.Tensor
    obs_std: th.Tensor
    action_mean: th.Tensor
    action_std: th.Tensor
    omega: th.Tensor

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        n_objectives: int,
        omega: Sequence[float] | np.ndarray,
        config: RewardModelConfig | None = None,
        n_actions: int | None = None,
    ):
        super().__init__()
        self.config = config or RewardModelConfig()
        self.obs_dim = int(obs_dim)
        self.action_dim = int(action_dim)
        self.n_objectives = int(n_objectives)
        self.n_actions = None if n_actions is None else int(n_actions)
        self.register_buffer("omega", th.as_tensor(ggf_weights(self.n_objectives, omega), dtype=th.float32))
        action_features = self.n_actions if self.n_actions is not None else self.action_dim
        self.register_buffer("obs_mean", th.zeros(self.obs_dim))
        self.register_buffer("obs_std", th.ones(self.obs_dim))
        self.register_buffer("action_mean", th.zeros(action_features))
        self.register_buffer("action_std", th.ones(action_features))
        features = self.obs_dim * (2 if self.config.use_next_obs else 1) + action_features
        self.net = build_mlp(features, self.config.hidden_sizes, self.n_objectives)

    @classmethod
    def from_spaces(
        cls,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        n_objectives: int,
        omega: Sequence[float] | np.ndarray,
        config: RewardModelConfig | None = None,
    ) -> WelfareRewardModel:
        """Size the model for an env's spaces (a flat Box observation, a flat Box or Discrete action).

        :param observation_space: the env's observation space
        :param action_space: the env's action space
        :param n_objectives: K
        :param omega: (K,) GGF weights
        :param config: hyperparameters
        """
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"reward models need a flat Box observation space, got {observation_space}; flatten it first")
        obs_dim = observation_space.shape[0]
        if isinstance(action_space, spaces.Discrete):
            return cls(obs_dim, 1, n_objectives, omega, config, n_actions=int(action_space.n))
        if isinstance(action_space, spaces.Box) and len(action_space.shape) == 1:
            return cls(obs_dim, action_space.shape[0], n_objectives, omega, config)
        raise ValueError(f"reward models support flat Box or Discrete action spaces, got {action_space}")

    @property
    def device(self) -> th.device:
        """Where the parameters live."""
        return self.omega.device

    def _action_features(self, actions: th.Tensor) -> th.Tensor:
        if self.n_actions is None:
            return actions
        indices = actions.reshape(actions.shape[:-1]).long() if actions.shape[-1] == 1 else actions.long()
        return F.one_hot(indices, self.n_actions).to(th.float32)

    @th.no_grad()
    def fit_normalizer(self, observations: np.ndarray, actions: np.ndarray) -> None:
        """Set the input statistics from data.

        :param observations: (..., obs_dim) states
        :param actions: (..., action_dim) actions as stored in the buffer
        """
        if not self.config.normalize_inputs:
            return
        obs = th.as_tensor(observations, dtype=th.float32, device=self.device).reshape(-1, self.obs_dim)
        self.obs_mean.copy_(obs.mean(0))
        self.obs_std.copy_(obs.std(0).clamp_min(MIN_STD) if len(obs) > 1 else th.ones_like(self.obs_std))
        if self.n_actions is None:
            act = th.as_tensor(actions, dtype=th.float32, device=self.device).reshape(-1, self.action_dim)
            self.action_mean.copy_(act.mean(0))
            self.action_std.copy_(act.std(0).clamp_min(MIN_STD) if len(act) > 1 else th.ones_like(self.action_std))

    def forward(self, observations: th.Tensor, actions: th.Tensor, next_observations: th.Tensor | None = None) -> th.Tensor:
        """The K-dim reward of transitions, (..., K) from (..., obs_dim) inputs."""
        parts = [(observations.to(th.float32) - self.obs_mean) / self.obs_std]
        if self.config.use_next_obs:
            if next_observations is None:
                raise ValueError("this reward model was built with use_next_obs=True: pass next_observations")
            parts.append((next_observations.to(th.float32) - self.obs_mean) / self.obs_std)
        parts.append((self._action_features(actions.to(th.float32)) - self.action_mean) / self.action_std)
        return self.net(th.cat(parts, dim=-1))

    def segment_returns(
        self, observations: th.Tensor, actions: th.Tensor, next_observations: th.Tensor | None = None
    ) -> th.Tensor:
        """R_hat of segments: (B, K) from (B, H, ...) inputs."""
        return self(observations, actions, next_observations).sum(dim=-2)

    def welfare(self, segment_returns: th.Tensor) -> th.Tensor:
        """GGF of (..., K) returns under the model's omega."""
        return ggf(segment_returns, self.omega)

    @th.no_grad()
    def preference_probabilities(
        self,
        first: tuple[th.Tensor, th.Tensor, th.Tensor],
        second: tuple[th.Tensor, th.Tensor, th.Tensor],
        n_conditionings: int = 1,
        rng: np.random.Generator | None = None,
    ) -> th.Tensor:
        """(1, B) P[second preferred], the interface of the entropy query sampler (one source: the model itself).

        :param first: (obs, actions, next_obs) of the first segments, (B, H, ...)
        :param second: the same for the second segments
        :param n_conditionings: unused
        :param rng: unused
        """
        logits = self.welfare(self.segment_returns(*second)) - self.welfare(self.segment_returns(*first))
        return th.sigmoid(logits).unsqueeze(0)

    def save(self, path: str | os.PathLike) -> None:
        """Write the model with everything needed to rebuild it (atomic replace).

        :param path: a ``.pt`` file
        """
        payload = {
            "format": MODEL_FORMAT,
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "n_objectives": self.n_objectives,
            "n_actions": self.n_actions,
            "omega": self.omega.cpu().tolist(),
            "config": self.config.to_dict(),
            "state_dict": {k: v.cpu() for k, v in self.state_dict().items()},
        }
        torch_save_atomically(payload, path)

    def load(self, path: str | os.PathLike) -> None:
        """Load what :meth:`save` wrote into this model, checking that the shapes agree.

        :param path: the ``.pt`` file
        """
        payload = th.load(path, map_location=self.device, weights_only=False)
        mine = (self.obs_dim, self.action_dim, self.n_objectives, self.n_actions)
        saved = (payload["obs_dim"], payload["action_dim"], payload["n_objectives"], payload["n_actions"])
        if payload.get("format") != MODEL_FORMAT or saved != mine:
            raise ValueError(
                f"{path} holds a welfare model of (obs, action, objectives, discrete actions) = {saved}, this run needs "
                f"{mine}: resume with the env and teachers it was trained with"
            )
        self.load_state_dict(payload["state_dict"])


class WelfareTrainer:
    """Fits a :class:`WelfareRewardModel` on welfare labels; owns its Adam optimiser (online updates continue it).

    :param model: the welfare model
    :param rng: generator for minibatch order (seeded from the run seed)
    """

    def __init__(self, model: WelfareRewardModel, rng: np.random.Generator):
        self.model = model
        self.rng = rng
        config = model.config
        self.optimizer = th.optim.Adam(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)

    def fit(self, data: PreferenceData, epochs: int) -> FitResult:
        """Minimise the welfare Bradley-Terry cross-entropy for ``epochs`` passes, minibatches of ``config.batch_size``.

        :param data: the welfare labels
        :param epochs: number of epochs
        """
        start = time.perf_counter()
        n = len(data)
        if n == 0:
            raise ValueError("the welfare teacher has no labelled pairs yet: collect feedback before fitting")
        model = self.model
        model.fit_normalizer(
            np.concatenate([data.observations0, data.observations1]), np.concatenate([data.actions0, data.actions1])
        )
        arrays = [data.observations0, data.actions0, data.next_observations0]
        arrays += [data.observations1, data.actions1, data.next_observations1, data.labels]
        obs0, act0, next0, obs1, act1, next1, labels = (
            th.as_tensor(np.array(a, dtype=np.float32), device=model.device) for a in arrays
        )
        model.train()
        loss_sum, correct, counted = 0.0, 0, 0
        for _ in range(epochs):
            order = th.as_tensor(self.rng.permutation(n), device=model.device)
            loss_sum, correct, counted = 0.0, 0, 0
            for begin in range(0, n, model.config.batch_size):
                idx = order[begin : begin + model.config.batch_size]
                welfare0 = model.welfare(model.segment_returns(obs0[idx], act0[idx], next0[idx]))
                welfare1 = model.welfare(model.segment_returns(obs1[idx], act1[idx], next1[idx]))
                loss = F.binary_cross_entropy_with_logits(welfare1 - welfare0, labels[idx])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                with th.no_grad():
                    loss_sum += loss.item() * len(idx)
                    decided = labels[idx] != EQUAL
                    prefers_second = welfare1 > welfare0
                    correct += int((prefers_second[decided] == (labels[idx][decided] > EQUAL)).sum())
                    counted += int(decided.sum())
        model.eval()
        return FitResult(
            loss=loss_sum / n,
            accuracy=correct / counted if counted else float("nan"),
            epochs=epochs,
            n_queries=n,
            seconds=time.perf_counter() - start,
        )


class WelfareVectorReward(TransitionReward):
    """The welfare model as the K-dim vector reward the buffer relabels with (cacheable: a function of the
    transition and the model version only). One object for the whole run: a teacher joining swaps its model.

    :param model: the current welfare model
    """

    def __init__(self, model: WelfareRewardModel | None = None):
        super().__init__()
        self.model = model

    @property
    def reward_dim(self) -> int:
        return 0 if self.model is None else self.model.n_objectives

    @property
    def omega(self) -> np.ndarray:
        """(K,) GGF weights of the current model."""
        assert self.model is not None
        return self.model.omega.cpu().numpy().astype(np.float64)

    def set_model(self, model: WelfareRewardModel) -> None:
        """Use a new model (K may change); cached values become stale.

        :param model: the new welfare model
        """
        self.model = model
        self.bump_version()

    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        if self.model is None:
            raise RuntimeError("the welfare reward has no model yet: add a teacher to the learner first")
        device = self.model.device
        with th.no_grad():
            values = self.model(*(x.to(device, th.float32) for x in (observations, actions, next_observations)))
        return values.to(observations.device)


__all__ = ["WelfareRewardModel", "WelfareTrainer", "WelfareVectorReward"]
