"""LearnedReward: a finished run's learned vector reward, loaded from the folder ``python -m sb3_lemur.export RUN_DIR
--reward -o DIR`` wrote, for any SB3 algorithm (and rl-zoo3's ``env_wrapper``).

``info["vector_reward"]`` holds the m learned utilities; the reward is that vector (an MO env, as MO-Gymnasium's), or
with a ``weight`` its weighted sum (a scalar, for any single-objective learner). The native reward stays in
``info["native_vector_reward"]``.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from gymnasium import spaces
from stable_baselines3.common.monitor import Monitor

from sb3_lemur.reward_models.vector_reward import VectorRewardModel
from sb3_lemur.scalarization import check_weight
from wrappers.learned_reward import LearnedVectorReward

Weight = Sequence[float] | np.ndarray | str


def parse_weight(weight: Weight | None, reward_dim: int) -> np.ndarray | None:
    """A weight given as numbers or as the text ``"0.3,0.7"`` (a YAML or CLI value), checked against the simplex.

    :param weight: the weight, or None
    :param reward_dim: m, the number of learned utilities
    """
    if weight is None:
        return None
    if isinstance(weight, str):
        try:
            weight = [float(part) for part in weight.replace("[", "").replace("]", "").split(",")]
        except ValueError:
            raise ValueError(f"weight {weight!r} must be {reward_dim} comma-separated numbers that sum to 1") from None
    return check_weight(weight, expected_dim=reward_dim, name="weight")


def _space_size(space: gym.Space) -> int | None:
    if isinstance(space, spaces.Discrete):
        return 1
    return int(np.prod(space.shape)) if isinstance(space, spaces.Box) else None


class LearnedReward(gym.Wrapper):
    """The learned vector reward saved in ``reward_dir``, on an MO env (optionally scalarised by ``weight``).

    SB3's ``make_vec_env(wrapper_class=...)`` and rl-zoo3's ``env_wrapper`` put a wrapper above SB3's ``Monitor``,
    which needs a scalar reward: when the env it is given is a ``Monitor`` over an MO env, the learned reward goes
    beneath the Monitor (so the Monitor records the reward the agent learns from) and this wrapper passes steps
    through.

    :param env: an MO-Gymnasium env (or SB3's ``Monitor`` around one) that returns its native vector reward
    :param reward_dir: the folder ``python -m sb3_lemur.export RUN_DIR --reward -o DIR`` wrote
    :param weight: m weights on the simplex (numbers, or the text ``"0.3,0.7"``): the reward is their weighted sum of
        the learned utilities; None: the vector itself
    :param device: torch device of the reward models
    """

    def __init__(self, env: gym.Env, reward_dir: str | os.PathLike, weight: Weight | None = None, device: str = "cpu"):
        monitor = env if isinstance(env, Monitor) else None
        target = monitor.env if monitor is not None else env
        model = VectorRewardModel.load(
            reward_dir, _space_size(target.observation_space), _space_size(target.action_space), device=device
        )
        self.weight = parse_weight(weight, model.reward_dim)
        if monitor is not None:
            if self.weight is None:
                raise ValueError(
                    "SB3's Monitor below LearnedReward needs a scalar reward: give a weight (m entries on the simplex)"
                )
            monitor.env = LearnedReward(target, reward_dir, self.weight, device)
            self.relabels = False
        else:
            target = LearnedVectorReward(target, model, member_weight=self.weight if model.depends_on_weight else None,
                                         device=device)  # fmt: skip
            self.relabels = True
        super().__init__(monitor if monitor is not None else target)
        self.reward_dim = model.reward_dim
        self.teacher_names = model.teacher_names
        self.reward_space = spaces.Box(low=-np.inf, high=np.inf, shape=(self.reward_dim,), dtype=np.float32)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step the env; the reward is the learned vector, or its weighted sum.

        :param action: the action
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        if not self.relabels:
            return obs, reward, terminated, truncated, info
        info["vector_reward"] = reward
        if self.weight is not None:
            reward = float(np.dot(np.asarray(reward), self.weight))
        return obs, reward, terminated, truncated, info


def wrapper_from_yaml(text: str) -> tuple[type[gym.Wrapper], dict[str, Any]]:
    """The wrapper class and keyword arguments named by a YAML string in rl-zoo3's ``env_wrapper`` form, e.g.
    ``{wrappers.LearnedReward: {reward_dir: reward/, weight: [0.3, 0.7]}}`` (a one-item list of it, or a bare
    ``module.Class``, too).

    :param text: the YAML
    :raises ValueError: for anything else
    """
    value = yaml.safe_load(text)
    if isinstance(value, list) and len(value) == 1:
        value = value[0]
    if isinstance(value, str):
        value = {value: {}}
    if not isinstance(value, dict) or len(value) != 1:
        raise ValueError(f"env_wrapper {text!r} must be one 'module.Class: {{keyword: value}}' mapping")
    ((name, kwargs),) = value.items()
    if not isinstance(name, str) or "." not in name or not isinstance(kwargs or {}, dict):
        raise ValueError(f"env_wrapper {text!r} must be one 'module.Class: {{keyword: value}}' mapping")
    module, _, cls = name.rpartition(".")
    return getattr(importlib.import_module(module), cls), dict(kwargs or {})


__all__ = ["LearnedReward", "parse_weight", "wrapper_from_yaml"]
