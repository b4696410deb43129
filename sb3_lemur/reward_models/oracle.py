"""GroundTruthTeacherReward: the Oracle's vector reward, the teachers' true utilities W @ r_native."""

from __future__ import annotations

import numpy as np
import torch as th

from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import check_weight


class GroundTruthTeacherReward(TransitionReward):
    """The teachers' ground-truth utilities as a vector reward: component j is ``w_j . r_native(s, a)``.

    This is the only reward that declares ``uses_ground_truth``: it is the Oracle's (the paper's upper bound) and goes
    through exactly the same relabelling path as the learned models.

    :param teacher_weights: (m, d) one row per teacher, each on the simplex
    """

    uses_ground_truth = True

    def __init__(self, teacher_weights: np.ndarray | list[list[float]]):
        super().__init__()
        self._set_matrix(teacher_weights)

    def _set_matrix(self, teacher_weights: np.ndarray | list[list[float]]) -> None:
        rows = np.atleast_2d(np.asarray(teacher_weights, dtype=np.float64))
        self.teacher_weights = np.stack(
            [check_weight(row, rows.shape[1], name=f"teacher weight {i}") for i, row in enumerate(rows)]
        )
        self._matrix = th.as_tensor(self.teacher_weights, dtype=th.float32)

    @property
    def reward_dim(self) -> int:
        return self.teacher_weights.shape[0]

    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        if native_rewards is None:
            raise ValueError(
                "GroundTruthTeacherReward needs the native rewards (the buffer passes them to ground-truth rewards)"
            )
        if native_rewards.shape[-1] != self.teacher_weights.shape[1]:
            raise ValueError(
                f"native rewards have {native_rewards.shape[-1]} objectives, "
                f"the teacher weights {self.teacher_weights.shape[1]}"
            )
        return native_rewards.to(th.float32) @ self._matrix.to(native_rewards.device).T

    def set_teacher_weights(self, teacher_weights: np.ndarray | list[list[float]]) -> None:
        """Follow the teachers' current ground truth (a non-stationary teacher, a teacher that joined); cached values
        become stale.

        :param teacher_weights: (m, d)
        """
        self._set_matrix(teacher_weights)
        self.bump_version()
