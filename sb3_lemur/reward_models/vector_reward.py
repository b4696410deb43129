"""VectorRewardModel: the m teachers' learned utilities stacked into the vector reward the policies optimise."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch as th

from sb3_lemur.atomic_io import torch_save_atomically, write_atomically
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel
from sb3_lemur.safe_paths import path_under

MODEL_FORMAT_VERSION = 1


class VectorRewardModel(TransitionReward):
    """Learned vector reward r_hat(s, a) in R^m, component j = teacher j's learned utility.

    Evaluated in batches on torch tensors (one forward pass per teacher, none per sample). With anchor conditioning
    (the default) the output depends on the transition and the model version only, so the relabelling buffer caches it;
    if any teacher's model is conditioned on the member's weight, the buffer passes the weight and does not cache.
    Call :meth:`bump_version` (done by the trainers' callers) after every update.

    Shift: component j is ``r_hat_j(s, a, s') - r_hat_j(absorbing)``, so the absorbing state after a termination is worth
    zero, as SB3's bootstrap-free target at a terminal transition assumes; a step that keeps the episode alive is worth
    what the teacher's preferences say it is worth relative to ending it. The shift is evaluated with the current
    weights in every call, so cached values (keyed by :attr:`version`, bumped after every update) always carry the
    shift of the model version that produced them. A model built with ``absorbing=False`` is not shifted.

    :param models: the teachers' reward models, in teacher order
    """

    def __init__(self, models: list[TeacherRewardModel]):
        super().__init__()
        self.models: list[TeacherRewardModel] = []
        self.muted: set[str] = set()  # teachers whose component is 0 (a human teacher before their first fit)
        for model in models:
            self.add_teacher(model)

    @property
    def reward_dim(self) -> int:
        return len(self.models)

    @property
    def obs_dim(self) -> int | None:
        """Observation size the models were built for (None before the first teacher)."""
        return self.models[0].obs_dim if self.models else None

    @property
    def action_dim(self) -> int | None:
        """Action size the models were built for (1 for a discrete action; None before the first teacher)."""
        return self.models[0].action_dim if self.models else None

    @property
    def teacher_names(self) -> list[str]:
        """Teacher names in component order."""
        return [model.teacher_name for model in self.models]

    @property
    def anchors(self) -> th.Tensor:
        """(m, d) anchors of the teachers."""
        return th.stack([model.anchor for model in self.models])

    @property
    def depends_on_weight(self) -> bool:  # type: ignore[override]  # a property over the models where the base has a class attribute
        return any(model.config.conditioning == "member_weight" for model in self.models)

    @property
    def cacheable(self) -> bool:  # type: ignore[override]  # a property over the models where the base has a class attribute
        return not self.depends_on_weight

    def add_teacher(self, model: TeacherRewardModel) -> None:
        """Append a teacher's model: the vector reward gains a component (cached values become stale).

        :param model: the new teacher's reward model
        """
        if model.teacher_name in self.teacher_names:
            raise ValueError(f"a teacher named {model.teacher_name!r} already has a reward model")
        if self.models:
            first = self.models[0]
            if (model.obs_dim, model.action_dim, model.native_dim) != (first.obs_dim, first.action_dim, first.native_dim):
                raise ValueError(
                    f"teacher {model.teacher_name!r}: model shapes (obs {model.obs_dim}, action {model.action_dim}, "
                    f"objectives {model.native_dim}) differ from the others' ({first.obs_dim}, {first.action_dim}, "
                    f"{first.native_dim})"
                )
        self.models.append(model)
        self.bump_version()

    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        device = self.models[0].device
        obs, act, nxt = (x.to(device, th.float32) for x in (observations, actions, next_observations))
        native_weight = None
        if member_weights is not None:
            # A member's weight over teachers maps to native objectives as the mixture of the teachers' anchors.
            native_weight = member_weights.to(device, th.float32) @ self.anchors
        columns = []
        with th.no_grad():
            for model in self.models:
                if model.teacher_name in self.muted:
                    columns.append(th.zeros(obs.shape[:-1], device=device))
                    continue
                cond = native_weight if model.config.conditioning == "member_weight" else None
                shift = model.absorbing_utility(cond)
                columns.append(model(obs, act, nxt, cond) - shift)
        return th.stack(columns, dim=-1).to(observations.device)

    def set_muted(self, name: str, muted: bool) -> None:
        """Make a teacher's component 0 (``muted``) or its model's output again; cached values become stale.

        :param name: the teacher
        :param muted: True for a zero component
        """
        if muted != (name in self.muted):
            (self.muted.add if muted else self.muted.discard)(name)
            self.bump_version()

    # ------------------------------------------------------------------ persistence
    def save(self, directory: str | os.PathLike) -> None:
        """Write one ``<teacher>.pt`` per teacher (weights, normaliser statistics, config) and ``vector_reward.json``.

        :param directory: target folder (created if needed); files are replaced atomically
        """
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        for model in self.models:
            save_teacher_model(model, path_under(path, f"{model.teacher_name}.pt"))
        index = {"format": MODEL_FORMAT_VERSION, "teachers": self.teacher_names, "version": self.version}
        write_atomically(path / "vector_reward.json", json.dumps(index, indent=2))

    @classmethod
    def load(
        cls, directory: str | os.PathLike, obs_dim: int | None = None, action_dim: int | None = None, device: str = "cpu"
    ) -> VectorRewardModel:
        """Load what :meth:`save` wrote, checking shapes against the env when given.

        :param directory: the folder
        :param obs_dim: the env's observation size, to check against
        :param action_dim: the env's action size, to check against
        :param device: where to put the models
        """
        path = Path(directory)
        index_file = path / "vector_reward.json"
        if not index_file.exists():
            raise FileNotFoundError(f"{index_file} not found: {path} does not hold a saved VectorRewardModel")
        index = json.loads(index_file.read_text())
        models = [
            load_teacher_model(path_under(path, f"{name}.pt"), obs_dim, action_dim, device) for name in index["teachers"]
        ]
        vector_reward = cls(models)
        vector_reward.version = int(index.get("version", 0)) + 1
        return vector_reward


def save_teacher_model(model: TeacherRewardModel, path: str | os.PathLike) -> None:
    """Save one teacher's model with everything needed to rebuild it (atomic replace).

    :param model: the model
    :param path: a ``.pt`` file
    """
    payload = {
        "format": MODEL_FORMAT_VERSION,
        "teacher_name": model.teacher_name,
        "obs_dim": model.obs_dim,
        "action_dim": model.action_dim,
        "n_actions": model.n_actions,
        "anchor": model.anchor.cpu().tolist(),
        "config": model.config.to_dict(),
        "state_dict": {k: v.cpu() for k, v in model.state_dict().items()},
    }
    torch_save_atomically(payload, path)


def load_teacher_model(
    path: str | os.PathLike, obs_dim: int | None = None, action_dim: int | None = None, device: str = "cpu"
) -> TeacherRewardModel:
    """Rebuild a saved teacher model; says which shape does not match the env.

    :param path: the ``.pt`` file
    :param obs_dim: expected observation size, or None to skip the check
    :param action_dim: expected action size (1 for discrete), or None
    :param device: target device
    """
    payload = th.load(path, map_location=device, weights_only=False)
    name = payload["teacher_name"]
    for label, saved, expected in (
        ("observation", payload["obs_dim"], obs_dim),
        ("action", payload["action_dim"], action_dim),
    ):
        if expected is not None and saved != expected:
            raise ValueError(
                f"reward model of teacher {name!r} in {path} was trained on {label} size {saved}, "
                f"but the env has {expected}: load it with the env it was trained on"
            )
    # Files written before the absorbing state existed hold a model without one; those written before its
    # parametrisation and learning rate could be chosen hold the input embedding, learning at the model's rate.
    config = {"absorbing": False, "absorbing_reward": "embedding", "absorbing_learning_rate_scale": 1.0, **payload["config"]}
    model = TeacherRewardModel(
        payload["obs_dim"],
        payload["action_dim"],
        np.asarray(payload["anchor"]),
        RewardModelConfig.from_dict(config),
        n_actions=payload["n_actions"],
        teacher_name=name,
    )
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as error:
        raise ValueError(f"reward model file {path} does not match its own config: {error}") from None
    return model.to(device)
