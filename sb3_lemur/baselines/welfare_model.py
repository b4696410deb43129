"""FPbRL's K-dim welfare reward model, its trainer, and the vector reward the shared buffer relabels with.

The model r_hat(s, a, s') in R^K is fitted to welfare preferences with
``P(second preferred) = sigmoid(GGF(R_hat(sigma1)) - GGF(R_hat(sigma0)))``, R_hat the segment's summed K-dim reward
(Siddique et al., 2023). GGF is symmetric in its arguments, so the components are identified only up to a
permutation: component j need not be teacher j's utility (reports match them, see ``FPbRL.alignment``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_lemur.atomic_io import torch_save_atomically
from sb3_lemur.baselines.ggf import ggf, ggf_weights
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import StandardizedTransitionInputs, build_mlp, space_dims
from sb3_lemur.reward_models.training import PreferenceTrainer

MODEL_FORMAT = "sb3-lemur-welfare-model"
WELFARE_TEACHER = "welfare"


class WelfareRewardModel(StandardizedTransitionInputs):
    """r_hat(s, a, s') in R^K: one MLP with K outputs over the standardised inputs every reward model here shares.

    :param obs_dim: observation features
    :param action_dim: continuous action dimension, or 1 for a discrete action
    :param n_objectives: K
    :param omega: (K,) GGF weights (a buffer: the welfare of the model's returns)
    :param config: its hidden sizes, optimiser settings, epochs, ``normalize_inputs`` and ``use_next_obs`` are used
        (``kind``, ``kappa``, ``ensemble_size`` and ``conditioning`` describe LEMUR's per-teacher models and do not apply)
    :param n_actions: number of discrete actions, None for continuous actions
    """

    omega: th.Tensor
    teacher_name = WELFARE_TEACHER  # how the shared trainer's messages name it
    is_weight_conditioned = False

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        n_objectives: int,
        omega: Sequence[float] | np.ndarray,
        config: RewardModelConfig | None = None,
        n_actions: int | None = None,
    ):
        super().__init__(obs_dim, action_dim, config, n_actions)
        self.n_objectives = int(n_objectives)
        self.register_buffer("omega", th.as_tensor(ggf_weights(self.n_objectives, omega), dtype=th.float32))
        self.net = build_mlp(self.input_dim, self.config.hidden_sizes, self.n_objectives)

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
        obs_dim, action_dim, n_actions = space_dims(observation_space, action_space)
        return cls(obs_dim, action_dim, n_objectives, omega, config, n_actions=n_actions)

    def forward(self, observations: th.Tensor, actions: th.Tensor, next_observations: th.Tensor | None = None) -> th.Tensor:
        """The K-dim reward of transitions, (..., K) from (..., obs_dim) inputs."""
        return self.net(self.features(observations, actions, next_observations))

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
        first, second = first[:3], second[:3]  # no absorbing steps in FPbRL's unpadded segments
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


class WelfareTrainer(PreferenceTrainer):
    """Fits a :class:`WelfareRewardModel` on welfare labels with :class:`PreferenceTrainer`'s loop (its Adam optimiser
    continues across online updates); a segment's score is the GGF welfare of its summed K-dim reward.

    :param model: the welfare model
    :param rng: generator for minibatch order (seeded from the run seed)
    """

    model: WelfareRewardModel  # type: ignore[assignment]  # the trainer's model is the welfare model, not a TeacherRewardModel

    def _pair_scores(
        self,
        first: tuple[th.Tensor, ...],
        second: tuple[th.Tensor, ...],
        anchors: th.Tensor | None,
        query_weights: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        model = self.model
        # Welfare segments are never padded (FPbRL keeps unpadded segments): the absorbing masks are not used.
        first, second = first[:3], second[:3]
        return model.welfare(model.segment_returns(*first))[None], model.welfare(model.segment_returns(*second))[None]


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
