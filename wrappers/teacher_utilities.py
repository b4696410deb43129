"""TeacherUtilities: maps an MO env's native d-dim reward to the m teachers' ground-truth utilities ``W r``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_lemur.scalarization import check_weight
from wrappers.learned_reward import NATIVE_REWARD_KEY, native_reward_space

TeacherWeights = Mapping[str, Sequence[float] | np.ndarray] | Sequence[Sequence[float]] | np.ndarray


class TeacherUtilities(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Makes an MO env return the m teachers' ground-truth utilities ``u = W r`` as its vector reward.

    Row j of W is teacher j's anchor on the d-simplex. The native reward stays in ``info["vector_reward"]`` (and in
    ``info["native_vector_reward"]``, which a ``LinearReward`` put on top does not overwrite). For the Oracle and for
    evaluation: learners in LEMUR never see it.

    :param env: a multi-objective env (with a ``reward_space`` of d objectives) that returns its native vector reward
    :param teacher_weights: the (m, d) matrix W, or a dict teacher name -> d weights (in the dict's order)
    """

    #: marks the wrappers that replace the native reward, so that a second one is refused
    replaces_native_reward: ClassVar[bool] = True

    def __init__(self, env: gym.Env, teacher_weights: TeacherWeights) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, teacher_weights=teacher_weights)
        self.native_reward_space = native_reward_space(env, type(self).__name__)
        gym.Wrapper.__init__(self, env)
        n_objectives = self.native_reward_space.shape[0]
        if isinstance(teacher_weights, Mapping):
            names = [str(name) for name in teacher_weights]
            rows = list(teacher_weights.values())
        else:
            rows = list(teacher_weights)
            if any(np.ndim(row) != 1 for row in rows):
                raise ValueError(
                    f"teacher_weights {teacher_weights!r} is not a matrix: give an (m, d={n_objectives}) matrix, "
                    "one row per teacher, or a dict name -> weights"
                )
            names = [f"teacher_{j}" for j in range(len(rows))]
        if not rows:
            raise ValueError("teacher_weights is empty: give at least one teacher")
        checked = []
        for name, row in zip(names, rows):
            row = np.asarray(row, dtype=np.float64).reshape(-1)
            if len(row) != n_objectives:
                raise ValueError(
                    f"teacher {name!r} has {len(row)} weights, expected d={n_objectives}: the env has {n_objectives} "
                    f"objectives (reward_space shape {self.native_reward_space.shape})"
                )
            checked.append(check_weight(row, expected_dim=n_objectives, name=f"teacher {name!r} weight"))
        self.teacher_names: list[str] = names
        self.teacher_weights = np.stack(checked).astype(np.float32)  # (m, d)
        self.reward_dim = len(names)
        low, high = self._utility_bounds()
        self.reward_space = spaces.Box(low=low, high=high, shape=(self.reward_dim,), dtype=np.float32)

    def _utility_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        # Convex combinations of the native bounds bound the utilities (infinite native bounds stay infinite).
        low = np.asarray(self.native_reward_space.low, dtype=np.float64)
        high = np.asarray(self.native_reward_space.high, dtype=np.float64)
        weights = self.teacher_weights.astype(np.float64)
        with np.errstate(invalid="ignore"):
            bounds_low = np.where(weights > 0, weights * low, 0.0).sum(axis=1)
            bounds_high = np.where(weights > 0, weights * high, 0.0).sum(axis=1)
        return bounds_low.astype(np.float32), bounds_high.astype(np.float32)

    def utilities(self, native: np.ndarray) -> np.ndarray:
        """Teacher utilities of native vector rewards.

        :param native: (d,) or (N, d) native rewards
        :return: (m,) or (N, m) float32 utilities
        """
        return (np.asarray(native, dtype=np.float32) @ self.teacher_weights.T).astype(np.float32)

    def step(self, action: Any) -> tuple[Any, np.ndarray, bool, bool, dict[str, Any]]:
        """Step the env and return the teachers' utilities of its native reward.

        :param action: action to perform
        :return: observation, utilities (m,) float32, terminated, truncated, info with the native vector
        """
        obs, native, terminated, truncated, info = self.env.step(action)
        native_vector = np.array(native, dtype=np.float32).reshape(-1)
        info["vector_reward"] = native_vector
        info[NATIVE_REWARD_KEY] = native_vector
        return obs, self.utilities(native_vector), terminated, truncated, info
