"""TwoGoalPointEnv: a fast two-objective point-mass task whose Pareto front is known."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_lemur.scalarization import check_weight

GOAL_A = np.array([-0.6, 0.4], dtype=np.float64)
GOAL_B = np.array([0.6, 0.4], dtype=np.float64)
START = np.array([0.0, -0.6], dtype=np.float64)
STEP_SIZE = 0.1
START_NOISE = 0.05
HORIZON = 100
# The discrete variant's 9 actions: every velocity in {-1, 0, 1}^2, row-major from (-1, -1) to (1, 1).
DISCRETE_VELOCITIES = np.array([[x, y] for x in (-1.0, 0.0, 1.0) for y in (-1.0, 0.0, 1.0)], dtype=np.float64)


def _move(position: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Single-integrator step, clipped to the arena; works on one point or a batch."""
    return np.clip(position + STEP_SIZE * np.clip(action, -1.0, 1.0), -1.0, 1.0)


def _native_reward(position: np.ndarray) -> np.ndarray:
    """[-||p - gA||^2, -||p - gB||^2] for one point (2,) or a batch (N, 2)."""
    return -np.stack([((position - GOAL_A) ** 2).sum(axis=-1), ((position - GOAL_B) ** 2).sum(axis=-1)], axis=-1)


class TwoGoalPointEnv(gym.Env):
    """A point in the plane pulled towards two goals: one objective per goal.

    The observation is the position ``p`` in [-1, 1]^2, the action a velocity ``a`` in [-1, 1]^2, and
    ``p <- clip(p + 0.1 a)``. Episodes start at (0, -0.6) plus uniform noise of +-0.05 and are truncated after
    100 steps (they never terminate). The native reward, MO-Gymnasium style, is the float32 vector
    ``[-||p' - gA||^2, -||p' - gB||^2]`` with gA = (-0.6, 0.4), gB = (0.6, 0.4) and p' the new position.

    Known front: under a weight (l, 1 - l) the scalarised reward is ``-||p' - c||^2`` plus a constant, with
    ``c = l gA + (1 - l) gB``, so every linear weight has its own optimal resting point and the front is
    convex-supported (every point is the optimum of some weighted sum). Since the dynamics and the reward are separable
    per coordinate, moving each coordinate towards ``c`` as fast as the action box allows is optimal for any discount
    (``optimal_action``); ``pareto_front`` simulates that policy.

    ``discrete=True`` (registered as ``mo-two-goal-point-discrete-v0``) replaces the velocity box by 9 actions, every
    velocity in {-1, 0, 1}^2: a fast discrete-action env for SAC-discrete and Envelope Q-learning.

    :param render_mode: None or ``"rgb_array"`` (a small numpy-drawn image)
    :param discrete: Discrete(9) actions instead of the velocity box
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 30}
    goal_a: ClassVar[np.ndarray] = GOAL_A
    goal_b: ClassVar[np.ndarray] = GOAL_B
    horizon: ClassVar[int] = HORIZON
    image_size: ClassVar[int] = 64

    def __init__(self, render_mode: str | None = None, discrete: bool = False) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported: use None or 'rgb_array'")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(low=-1.0, high=1.0, shape=(2,), dtype=np.float32)
        self.discrete = bool(discrete)
        self.action_space: spaces.Space = (
            spaces.Discrete(len(DISCRETE_VELOCITIES))
            if self.discrete
            else spaces.Box(low=-1.0, high=1.0, shape=(2,), dtype=np.float32)
        )
        self.reward_space = spaces.Box(low=-8.0, high=0.0, shape=(2,), dtype=np.float32)
        self.reward_dim = 2
        self._position = START.copy()
        self._steps = 0

    def set_position(self, position: np.ndarray) -> None:
        """Put the point at ``position`` (the clip renderer replays a stored observation this way).

        :param position: (2,) the point's coordinates
        """
        self._position = np.asarray(position, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start near (0, -0.6), with uniform noise of +-0.05 per coordinate drawn from the env's ``np_random``.

        :param seed: seed for the env's random number generator
        :param options: unused
        :return: observation and an empty info dict
        """
        super().reset(seed=seed)
        self._position = START + self.np_random.uniform(-START_NOISE, START_NOISE, size=2)
        self._steps = 0
        return self._position.astype(np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, bool, dict[str, Any]]:
        """Move the point and return the two-objective reward of the new position.

        :param action: velocity in [-1, 1]^2 (clipped), or an index into ``DISCRETE_VELOCITIES`` when discrete
        :return: observation, vector reward (2,) float32, terminated (always False), truncated, info
        """
        if self.discrete:
            velocity = DISCRETE_VELOCITIES[int(np.asarray(action).reshape(-1)[0])]
        else:
            velocity = np.asarray(action, dtype=np.float64).reshape(2)
        self._position = _move(self._position, velocity)
        self._steps += 1
        reward = _native_reward(self._position).astype(np.float32)
        return self._position.astype(np.float32), reward, False, self._steps >= self.horizon, {}

    def render(self) -> np.ndarray | None:
        """Draw the goals (red: A, blue: B) and the point (black) on a white square.

        :return: (64, 64, 3) uint8 image in ``"rgb_array"`` mode, else None
        """
        if self.render_mode != "rgb_array":
            return None
        size = self.image_size
        image = np.full((size, size, 3), 255, dtype=np.uint8)
        for centre, colour in ((GOAL_A, (220, 40, 40)), (GOAL_B, (40, 40, 220)), (self._position, (0, 0, 0))):
            col = int(round((centre[0] + 1.0) / 2.0 * (size - 1)))
            row = int(round((1.0 - centre[1]) / 2.0 * (size - 1)))  # y points up
            image[max(row - 2, 0) : row + 3, max(col - 2, 0) : col + 3] = colour
        return image

    @staticmethod
    def optimal_action(obs: np.ndarray, weight: Sequence[float] | np.ndarray) -> np.ndarray:
        """The optimal action under the linear weight ``(l, 1 - l)``: head for ``l gA + (1 - l) gB`` at full speed.

        Each coordinate moves towards the target by at most 0.1 per step and stops on it, which is optimal because the
        scalarised reward is a sum of one term per coordinate and the coordinates move independently.

        :param obs: position (2,) or a batch (N, 2)
        :param weight: weight on the 2-simplex over (objective A, objective B)
        :return: action(s) in [-1, 1]^2, float32, same leading shape as ``obs``
        """
        w = check_weight(weight, expected_dim=2, name="TwoGoalPointEnv weight")
        target = w[0] * GOAL_A + w[1] * GOAL_B
        return np.clip((target - np.asarray(obs, dtype=np.float64)) / STEP_SIZE, -1.0, 1.0).astype(np.float32)

    @classmethod
    def pareto_front(cls, n_points: int = 101, gamma: float | None = None) -> np.ndarray:
        """Optimal return vectors for the weights ``(l, 1 - l)``, l on an even grid from 0 to 1.

        Simulates ``optimal_action`` from the deterministic start (0, -0.6) for the 100-step horizon.

        :param n_points: number of grid points for l (at least 2)
        :param gamma: discount of the returns; None for undiscounted returns
        :return: (n_points, 2) float64 returns, row i for l = i / (n_points - 1), so objective A's return increases
            and objective B's decreases down the rows
        """
        if n_points < 2:
            raise ValueError(f"n_points={n_points} is too small: use n_points >= 2")
        if gamma is not None and not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma={gamma} must lie in (0, 1]: use gamma=None for undiscounted returns")
        lam = np.linspace(0.0, 1.0, n_points)
        targets = lam[:, None] * GOAL_A + (1.0 - lam[:, None]) * GOAL_B
        position = np.repeat(START[None, :], n_points, axis=0)
        returns = np.zeros((n_points, 2))
        discount = 1.0
        for _ in range(cls.horizon):
            # Same rule as optimal_action, vectorised over the whole grid of weights.
            position = _move(position, np.clip((targets - position) / STEP_SIZE, -1.0, 1.0))
            returns += discount * _native_reward(position)
            discount *= 1.0 if gamma is None else gamma
        return returns
