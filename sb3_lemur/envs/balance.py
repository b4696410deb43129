"""BalanceEnv: a tiny unstable system whose episodes end early, where staying alive is all that matters."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

GROWTH = 1.2  # x <- GROWTH * x + GAIN * a: left alone, |x| doubles in about 4 steps
GAIN = 0.1
LIMIT = 1.0  # |x| > LIMIT terminates the episode (a fall)
START_NOISE = 0.05
HORIZON = 100


class BalanceEnv(gym.Env):
    """Keep an unstable scalar ``x`` inside [-1, 1]: ``x <- 1.2 x + 0.1 a``, ``a`` in [-1, 1].

    The episode **terminates** when ``|x| > 1`` (a fall) and is truncated after 100 steps (the registered time limit).
    A random policy falls after about 20 steps; ``a = -clip(12 x, -1, 1)`` never falls. The native reward (MO-Gymnasium style,
    float32) is ``[1, 1 - x'^2]`` while alive: both objectives pay for every step survived (the second a little more
    near the centre), and nothing is earned after a fall. It is the smallest env on which a learned reward with the
    wrong per-step offset makes a policy end its episodes (see ``docs/termination.md``). Registered as
    ``mo-balance-v0``; about 100k steps/s.

    :param render_mode: unused (no rendering)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, render_mode: str | None = None):
        self.observation_space = spaces.Box(-2 * LIMIT, 2 * LIMIT, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        low, high = np.array([0.0, -3.0], dtype=np.float32), np.array([1.0, 1.0], dtype=np.float32)
        self.reward_space = spaces.Box(low, high, dtype=np.float32)
        self.reward_dim = 2
        self.render_mode = render_mode
        self.x = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-START_NOISE, START_NOISE))
        return np.array([self.x], dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, bool, dict]:
        a = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        self.x = GROWTH * self.x + GAIN * a
        terminated = abs(self.x) > LIMIT
        x = min(abs(self.x), 2 * LIMIT)
        reward = np.zeros(2, dtype=np.float32) if terminated else np.array([1.0, 1.0 - x**2], dtype=np.float32)
        obs = np.array([np.clip(self.x, -2 * LIMIT, 2 * LIMIT)], dtype=np.float32)
        return obs, reward, terminated, False, {}
