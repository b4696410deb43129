"""RewardModelConfig: every choice that defines a teacher's reward model, saved with it."""

from __future__ import annotations

from dataclasses import asdict, field, fields
from typing import Any

from sb3_lemur.sections import section

MODEL_KINDS = ("weight_conditioned", "ensemble")
CONDITIONINGS = ("anchor", "member_weight")
LABEL_WEIGHTS = ("dirichlet", "anchor")
ABSORBING_REWARDS = ("embedding", "constant")


@section("reward_model")
class RewardModelConfig:
    """Hyperparameters of one teacher's reward model (defaults: the paper's Appendix E, MO-Cheetah learning rate).

    :param kind: ``"weight_conditioned"`` (LEMUR: one MLP over (s, a, s', w) predicting the d native objectives, projected on
        the teacher's anchor) or ``"ensemble"`` (the ablation: ``ensemble_size`` unconditioned scalar MLPs, PEBBLE-style)
    :param hidden_sizes: hidden layer widths
    :param learning_rate: Adam learning rate
    :param batch_size: queries per gradient step
    :param kappa: Dirichlet concentration of the query weights, w ~ Dir(kappa * anchor)
    :param label_weights: where the teachers' labels come from (weight-conditioned kind only). ``"dirichlet"`` (the
        paper's Appendix E, default): each query is asked at its own w ~ Dir(kappa * anchor), the dataset records w, and
        the Bradley-Terry logit is ``w . sum_t f(s_t, a_t, w)`` with that w. ``"anchor"``: every query is asked at the
        anchor; training conditions on fresh Dirichlet draws and projects on the anchor, so
        the draw carries no label information
    :param ensemble_size: members of the ``"ensemble"`` kind
    :param conditioning: what the model is conditioned on when relabelling: ``"anchor"`` (default; the output depends on
        the transition and model version only, so the buffer caches it) or ``"member_weight"`` (the sampling member's
        weight mapped to native objectives as sum_j w_j a_j; never cached)
    :param normalize_inputs: standardise observations and actions with statistics fitted on the labelled segments
    :param use_next_obs: also feed s_{t+1} to the model (on by default: MuJoCo rewards are functions of (s, a, s'), and
        it raises held-out Spearman markedly, see the benchmarks; the paper uses (s, a) only)
    :param weight_decay: Adam weight decay
    :param epochs_first: epochs of the first fit
    :param epochs_update: epochs of each online update
    :param absorbing: learn a reward for the absorbing state that pads segments after a termination (parametrised as
        ``absorbing_reward`` says: by default a learned constant) and shift the vector reward the policies optimise so
        that the absorbing state is worth zero; False learns no absorbing reward and does not shift (padded steps, if
        any, count zero in the Bradley-Terry returns)
    :param absorbing_reward: how the absorbing state's reward is parametrised (with ``absorbing``): ``"embedding"``
        (a learned input vector fed through the model in place of a step's features: the absorbing state is a point of
        the input space, starting at the mean state) or ``"constant"`` (a learned output of its own, the d native
        objectives of the weight-conditioned kind or one scalar per ensemble head, which no real step shares; the default)
    :param absorbing_learning_rate_scale: the constant absorbing reward learns at this multiple of ``learning_rate``, in
        its own Adam group (Adam moves a parameter by about its rate per step, so at the model's rate a lone constant
        cannot reach its level within one fit)
    :param validation_fraction: share of each teacher's labels held out of training and scored after every epoch
        (validation loss and accuracy are logged per fit); 0 trains on every label
    :param early_stopping_patience: with a validation share, stop a fit once the validation loss has not improved for
        this many epochs and keep the best epoch's parameters; 0 runs every epoch and keeps the last
    """

    kind: str = "weight_conditioned"
    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    learning_rate: float = 2.5e-4
    batch_size: int = 64
    kappa: float = 30.0
    label_weights: str = "dirichlet"
    ensemble_size: int = 3
    conditioning: str = "anchor"
    normalize_inputs: bool = True
    use_next_obs: bool = True
    weight_decay: float = 0.0
    epochs_first: int = 100
    epochs_update: int = 30
    absorbing: bool = True
    absorbing_reward: str = "constant"
    absorbing_learning_rate_scale: float = 1000.0
    validation_fraction: float = 0.0
    early_stopping_patience: int = 0

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"reward model kind {self.kind!r} is unknown: use one of {list(MODEL_KINDS)}")
        if self.conditioning not in CONDITIONINGS:
            raise ValueError(f"conditioning {self.conditioning!r} is unknown: use one of {list(CONDITIONINGS)}")
        if self.label_weights not in LABEL_WEIGHTS:
            raise ValueError(f"label_weights {self.label_weights!r} is unknown: use one of {list(LABEL_WEIGHTS)}")
        if self.absorbing_reward not in ABSORBING_REWARDS:
            raise ValueError(f"absorbing_reward {self.absorbing_reward!r} is unknown: use one of {list(ABSORBING_REWARDS)}")
        if self.kind == "ensemble" and self.conditioning != "anchor":
            raise ValueError("the ensemble reward model is unconditioned: set conditioning='anchor'")
        if self.kappa <= 0 or self.batch_size < 1 or self.learning_rate <= 0:
            raise ValueError("kappa, batch_size and learning_rate must be positive")
        if not 0.0 <= self.validation_fraction < 1.0:
            raise ValueError(f"validation_fraction is a share of the labels in [0, 1), got {self.validation_fraction}")
        if self.early_stopping_patience < 0:
            raise ValueError(
                f"early_stopping_patience is a number of epochs >= 0 (0: off), got {self.early_stopping_patience}"
            )
        self.hidden_sizes = [int(h) for h in self.hidden_sizes]

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (YAML/JSON)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RewardModelConfig:
        """Build from a dict, rejecting unknown keys with the list of valid ones.

        :param values: keyword values
        """
        valid = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - valid)
        if unknown:
            raise ValueError(f"unknown reward model option(s) {unknown}: valid options are {sorted(valid)}")
        return cls(**values)
