"""TeacherRewardModel: one teacher's learned utility, weight-conditioned (LEMUR) or an unconditioned ensemble (ablation)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.scalarization import check_weight

MIN_STD = 1e-6
DIRICHLET_FLOOR = 1e-3  # Dirichlet parameters must be positive; an anchor entry of 0 gets this concentration instead


def build_mlp(input_dim: int, hidden_sizes: list[int], output_dim: int) -> nn.Sequential:
    """A LeakyReLU MLP with a linear output layer.

    :param input_dim: input features
    :param hidden_sizes: hidden widths
    :param output_dim: outputs
    """
    layers: list[nn.Module] = []
    width = input_dim
    for hidden in hidden_sizes:
        layers += [nn.Linear(width, hidden), nn.LeakyReLU()]
        width = hidden
    layers.append(nn.Linear(width, output_dim))
    return nn.Sequential(*layers)


def space_dims(observation_space: spaces.Space, action_space: spaces.Space) -> tuple[int, int, int | None]:
    """(obs_dim, action_dim, n_actions) of an env's spaces for a reward model; ``n_actions`` is None for Box actions.

    :param observation_space: a flat Box
    :param action_space: a flat Box or a Discrete
    :raises ValueError: for any other space, naming it
    """
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise ValueError(f"reward models need a flat Box observation space, got {observation_space}; flatten it first")
    if isinstance(action_space, spaces.Discrete):
        return observation_space.shape[0], 1, int(action_space.n)
    if isinstance(action_space, spaces.Box) and len(action_space.shape) == 1:
        return observation_space.shape[0], action_space.shape[0], None
    raise ValueError(f"reward models support flat Box or Discrete action spaces, got {action_space}")


class StandardizedTransitionInputs(nn.Module):
    """The inputs every learned reward model here shares: (s, [s'], a) standardised with statistics that are module
    buffers (``obs_mean`` ...: saved with the model, refitted on the labelled segments before each fit); discrete actions
    are one-hot encoded.

    :param obs_dim: observation features
    :param action_dim: continuous action dimension, or 1 for a discrete action
    :param config: ``normalize_inputs`` and ``use_next_obs`` are read
    :param n_actions: number of discrete actions, None for continuous actions
    """

    obs_mean: th.Tensor
    obs_std: th.Tensor
    action_mean: th.Tensor
    action_std: th.Tensor

    def __init__(
        self, obs_dim: int, action_dim: int, config: RewardModelConfig | None = None, n_actions: int | None = None
    ) -> None:
        super().__init__()
        self.config = config or RewardModelConfig()
        self.obs_dim = int(obs_dim)
        self.action_dim = int(action_dim)
        self.n_actions = None if n_actions is None else int(n_actions)
        action_features = self.n_actions if self.n_actions is not None else self.action_dim
        self.register_buffer("obs_mean", th.zeros(self.obs_dim))
        self.register_buffer("obs_std", th.ones(self.obs_dim))
        self.register_buffer("action_mean", th.zeros(action_features))
        self.register_buffer("action_std", th.ones(action_features))
        self.input_dim = self.obs_dim * (2 if self.config.use_next_obs else 1) + action_features

    @property
    def device(self) -> th.device:
        """Where the parameters live."""
        return self.obs_mean.device

    def _action_features(self, actions: th.Tensor) -> th.Tensor:
        if self.n_actions is None:
            return actions
        indices = actions.reshape(actions.shape[:-1]).long() if actions.shape[-1] == 1 else actions.long()
        return nn.functional.one_hot(indices, self.n_actions).to(th.float32)

    @th.no_grad()
    def fit_normalizer(self, observations: np.ndarray, actions: np.ndarray) -> None:
        """Set the input statistics from data (called before each fit on the labelled segments).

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

    def features(self, observations: th.Tensor, actions: th.Tensor, next_observations: th.Tensor | None = None) -> th.Tensor:
        """Normalised model inputs for any leading shape.

        :param observations: (..., obs_dim)
        :param actions: (..., action_dim)
        :param next_observations: (..., obs_dim), used only with ``use_next_obs``
        """
        observations = observations.to(th.float32)
        parts = [(observations - self.obs_mean) / self.obs_std]
        if self.config.use_next_obs:
            if next_observations is None:
                raise ValueError("this reward model was built with use_next_obs=True: pass next_observations")
            parts.append((next_observations.to(th.float32) - self.obs_mean) / self.obs_std)
        parts.append((self._action_features(actions.to(th.float32)) - self.action_mean) / self.action_std)
        return th.cat(parts, dim=-1)


class TeacherRewardModel(StandardizedTransitionInputs):
    """Teacher j's reward model.

    ``"weight_conditioned"``: an MLP f_j(s, a, s', w) -> R^d predicting the native objective vector (over (s, a, w) with
    ``use_next_obs: false``); the teacher's utility is ``anchor . f_j(s, a, s', w)``. Each query is asked at
    w ~ Dirichlet(kappa * anchor) and its Bradley-Terry logit is ``w . sum_t f_j(s_t, a_t, s'_t, w)``
    (``label_weights: anchor``: asked at the anchor, conditioned on a fresh draw and projected on the anchor); when
    relabelling, w is the anchor (default) or the sampling member's weight mapped to native objectives.
    ``"ensemble"``: ``ensemble_size`` MLPs over (s, a, s'), each predicting the utility; the utility is their mean.

    Inputs are standardised with statistics (``obs_mean`` ...) that are buffers of the module, so they are saved with it.
    Discrete actions are one-hot encoded.

    Absorbing state (``config.absorbing``): steps padded after a termination (``absorbing`` masks) get a learned reward
    of their own. With ``absorbing_reward: constant`` (the default) it is a learned output ``absorbing_output`` that no
    real step shares: the d native objectives of the weight-conditioned kind (projected like every step's) or one
    scalar per ensemble head, trained at ``absorbing_learning_rate_scale`` times the model's learning rate. With
    ``absorbing_reward: embedding`` padded steps take a learned input vector ``absorbing_embedding`` in place of their
    standardised (s, a, s') features, so the network predicts the absorbing state's reward as for any step (a point of
    the input space, starting at the mean state) and real steps' inputs stay unchanged. :meth:`absorbing_utility` is
    the value the vector reward subtracts, so that the absorbing state is worth zero.

    :param obs_dim: observation features
    :param action_dim: continuous action dimension, or 1 for a discrete action
    :param anchor: the teacher's anchor on the d-simplex of native objectives
    :param config: the model's hyperparameters
    :param n_actions: number of discrete actions, None for continuous actions
    :param teacher_name: for messages and files
    """

    anchor: th.Tensor

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        anchor: np.ndarray | list[float],
        config: RewardModelConfig | None = None,
        n_actions: int | None = None,
        teacher_name: str = "teacher",
    ):
        super().__init__(obs_dim, action_dim, config, n_actions)
        self.teacher_name = teacher_name
        anchor_array = check_weight(anchor, None, name=f"anchor of teacher {teacher_name!r}")
        self.native_dim = len(anchor_array)
        self.register_buffer("anchor", th.as_tensor(anchor_array))
        features = self.input_dim
        if self.config.absorbing and self.config.absorbing_reward == "embedding":
            self.absorbing_embedding = nn.Parameter(th.zeros(features))
        if self.config.absorbing and self.config.absorbing_reward == "constant":
            outputs = self.native_dim if self.config.kind == "weight_conditioned" else self.config.ensemble_size
            self.absorbing_output = nn.Parameter(th.zeros(outputs))
        if self.config.kind == "weight_conditioned":
            self.heads = nn.ModuleList([build_mlp(features + self.native_dim, self.config.hidden_sizes, self.native_dim)])
        else:
            self.heads = nn.ModuleList(
                [build_mlp(features, self.config.hidden_sizes, 1) for _ in range(self.config.ensemble_size)]
            )

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any, **kwargs: Any) -> None:
        # Models saved before the heads were named so (ensemble heads were ``members``) load as they are.
        old = prefix + "members."
        for key in [k for k in state_dict if k.startswith(old)]:
            state_dict[prefix + "heads." + key[len(old) :]] = state_dict.pop(key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @classmethod
    def from_spaces(
        cls,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        anchor: np.ndarray | list[float],
        config: RewardModelConfig | None = None,
        teacher_name: str = "teacher",
    ) -> TeacherRewardModel:
        """Size the model for an env's spaces.

        :param observation_space: a flat Box
        :param action_space: a Box or a Discrete
        :param anchor: the teacher's anchor on the native-objective simplex
        :param config: hyperparameters
        :param teacher_name: the teacher's name
        """
        obs_dim, action_dim, n_actions = space_dims(observation_space, action_space)
        return cls(obs_dim, action_dim, anchor, config, n_actions=n_actions, teacher_name=teacher_name)

    @property
    def is_weight_conditioned(self) -> bool:
        """True for LEMUR's weight-conditioned model."""
        return self.config.kind == "weight_conditioned"

    @property
    def learns_from_query_weights(self) -> bool:
        """True when each label is asked, conditioned and projected at its own Dirichlet-drawn weight (the paper's
        Appendix E, ``label_weights: dirichlet``); False asks at the anchor (``label_weights: anchor``, or an ensemble)."""
        return self.is_weight_conditioned and self.config.label_weights == "dirichlet"

    # ------------------------------------------------------------------ outputs
    def member_utilities(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor | None = None,
        conditioning: th.Tensor | None = None,
        projection: th.Tensor | None = None,
        absorbing: th.Tensor | None = None,
    ) -> th.Tensor:
        """Per-member utilities, shape (K, ...) with K = 1 for the weight-conditioned model.

        :param observations: (..., obs_dim)
        :param actions: (..., action_dim)
        :param next_observations: (..., obs_dim) or None
        :param conditioning: native-objective weights broadcastable to (..., d); defaults to the anchor
        :param projection: the weights that turn the predicted objectives into a utility, broadcastable to (..., d);
            defaults to the anchor (a model shared by several teachers projects each label on its own teacher's weight)
        :param absorbing: (...) bool, True for steps padded with the absorbing state after a termination; without
            ``config.absorbing`` those steps are worth exactly zero
        """
        x = self.features(observations, actions, next_observations)
        if absorbing is not None and self._absorbing_as_input:
            x = th.where(absorbing.to(th.bool)[..., None], self.absorbing_embedding.to(x.dtype), x)
        utilities = self._utilities(x, conditioning, projection)
        if absorbing is not None and not self.config.absorbing:
            utilities = utilities.masked_fill(absorbing.to(th.bool), 0.0)
        if absorbing is not None and self.config.absorbing and not self._absorbing_as_input:
            constant = self._constant_absorbing_utilities(projection, utilities.dim(), utilities.dtype)
            utilities = th.where(absorbing.to(th.bool), constant, utilities)
        return utilities

    @property
    def _absorbing_as_input(self) -> bool:
        return self.config.absorbing and self.config.absorbing_reward == "embedding"

    def _constant_absorbing_utilities(self, projection: th.Tensor | None, dims: int, dtype: th.dtype) -> th.Tensor:
        """The ``"constant"`` absorbing reward as per-member utilities broadcastable to (K, ...) of ``dims`` dims."""
        output = self.absorbing_output.to(dtype)
        if not self.is_weight_conditioned:
            return output.reshape(-1, *([1] * (dims - 1)))
        if projection is None:
            return (output @ self.anchor.to(dtype)).reshape(1)
        return (projection.to(dtype) * output).sum(-1).unsqueeze(0)

    def _utilities(self, x: th.Tensor, conditioning: th.Tensor | None, projection: th.Tensor | None) -> th.Tensor:
        if not self.is_weight_conditioned:
            return th.stack([head(x).squeeze(-1) for head in self.heads])
        if projection is None:
            return (self._objectives(x, conditioning) @ self.anchor).unsqueeze(0)
        return (self._objectives(x, conditioning) * projection.to(x.dtype)).sum(-1).unsqueeze(0)

    def absorbing_utility(self, conditioning: th.Tensor | None = None) -> th.Tensor:
        """The learned utility of the absorbing state: shape (...) for a conditioning of shape (..., d), () for None.

        Zero without ``config.absorbing`` (no absorbing reward is learned and none is subtracted).

        :param conditioning: native-objective weights, (..., d); defaults to the anchor
        """
        shape = () if conditioning is None else conditioning.shape[:-1]
        if not self.config.absorbing:
            return th.zeros(shape, device=self.device)
        if not self._absorbing_as_input:
            constant = self._constant_absorbing_utilities(None, 1, self.anchor.dtype).mean(0)
            return th.broadcast_to(constant, shape)
        x: th.Tensor = self.absorbing_embedding
        if conditioning is not None:
            x = th.broadcast_to(x, (*conditioning.shape[:-1], x.shape[-1]))
        return self._utilities(x, conditioning, None).mean(0)

    def _objectives(self, x: th.Tensor, conditioning: th.Tensor | None) -> th.Tensor:
        w = self.anchor if conditioning is None else conditioning
        w = th.broadcast_to(w.to(x.dtype), (*x.shape[:-1], self.native_dim))
        return self.heads[0](th.cat([x, w], dim=-1))

    def forward(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor | None = None,
        conditioning: th.Tensor | None = None,
        absorbing: th.Tensor | None = None,
    ) -> th.Tensor:
        """The teacher's learned utility, shape (...) (not shifted: see :meth:`absorbing_utility`)."""
        return self.member_utilities(observations, actions, next_observations, conditioning, absorbing=absorbing).mean(0)

    def native_objectives(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor | None = None,
        conditioning: th.Tensor | None = None,
    ) -> th.Tensor:
        """The weight-conditioned model's prediction of the native objective vector, (..., d).

        :param observations: (..., obs_dim)
        :param actions: (..., action_dim)
        :param next_observations: (..., obs_dim), where the model reads them
        :param conditioning: the weight it is conditioned on, (..., d) or (d,); default: the anchor
        """
        if not self.is_weight_conditioned:
            raise ValueError("an ensemble reward model predicts utilities only, not native objectives")
        return self._objectives(self.features(observations, actions, next_observations), conditioning)

    def sample_conditionings(self, n: int, rng: np.random.Generator, anchors: th.Tensor | None = None) -> th.Tensor:
        """Training-time conditioning weights w ~ Dirichlet(kappa * anchor), shape (n, d).

        :param n: how many
        :param rng: the run's generator
        :param anchors: (n, d) one anchor per draw (a model shared by several teachers); default: the model's anchor
        """
        if anchors is None:
            alpha = np.maximum(self.config.kappa * self.anchor.cpu().numpy().astype(np.float64), DIRICHLET_FLOOR)
            return th.as_tensor(rng.dirichlet(alpha, size=n), dtype=th.float32, device=self.device)
        alphas = np.maximum(self.config.kappa * anchors.cpu().numpy().astype(np.float64), DIRICHLET_FLOOR)
        return th.as_tensor(np.stack([rng.dirichlet(a) for a in alphas]), dtype=th.float32, device=self.device)

    def segment_returns(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor | None = None,
        conditioning: th.Tensor | None = None,
        projection: th.Tensor | None = None,
        absorbing: th.Tensor | None = None,
    ) -> th.Tensor:
        """Summed per-member utilities of segments: (K, B) from (B, H, ...) inputs.

        :param conditioning: (B, d) per-segment weights (broadcast over H) or None for the anchor
        :param projection: (B, d) per-segment utility weights or None for the anchor
        :param absorbing: (B, H) bool mask of the padded (absorbing) steps, or None
        """
        if conditioning is not None:
            conditioning = conditioning[:, None, :]
        if projection is not None:
            projection = projection[:, None, :]
        return self.member_utilities(observations, actions, next_observations, conditioning, projection, absorbing).sum(-1)

    @th.no_grad()
    def preference_probabilities(
        self,
        first: tuple[th.Tensor, ...],
        second: tuple[th.Tensor, ...],
        n_conditionings: int,
        rng: np.random.Generator,
    ) -> th.Tensor:
        """P[second preferred] under each source of model uncertainty: (K, B).

        For the ensemble, K is its heads; for the weight-conditioned model, K conditionings drawn from
        Dirichlet(kappa * anchor) (one shared draw per row, so the spread measures how much the preference depends on
        the weight neighbourhood the model was trained on).

        :param first: (obs, actions, next_obs[, absorbing]) of the first segments, (B, H, ...)
        :param second: the same for the second segments
        :param n_conditionings: K for the weight-conditioned model
        :param rng: the run's generator
        """

        def returns(segments: tuple[th.Tensor, ...], cond: th.Tensor | None) -> th.Tensor:
            mask = segments[3] if len(segments) > 3 else None
            observations, actions, next_observations = segments[0], segments[1], segments[2]
            return self.segment_returns(observations, actions, next_observations, cond, absorbing=mask)

        if not self.is_weight_conditioned:
            return th.sigmoid(returns(second, None) - returns(first, None))
        batch = first[0].shape[0]
        rows = []
        for w in self.sample_conditionings(n_conditionings, rng):
            cond = w.expand(batch, -1)
            rows.append(th.sigmoid(returns(second, cond)[0] - returns(first, cond)[0]))
        return th.stack(rows)
