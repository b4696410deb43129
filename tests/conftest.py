"""Shared fixtures: hand-made reward functions that count their work, and a buffer filler with readable transitions."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.reward_models.base import TransitionReward

OBS_SPACE = spaces.Box(low=-1e6, high=1e6, shape=(2,), dtype=np.float32)
ACTION_SPACE = spaces.Box(low=-1e6, high=1e6, shape=(2,), dtype=np.float32)
EPISODE_STRIDE = 1000  # episode uid = EPISODE_STRIDE * env column + episode number in that column


class CountingReward(TransitionReward):
    """A learned-like vector reward ``[scale * obs_0, scale * obs_1 + action_0]`` that counts its calls and rows.

    ``scale`` is the mutable "model parameter"; it never reads the native rewards.
    """

    def __init__(self, scale: float = 1.0):
        super().__init__()
        self.scale = scale
        self.calls = 0
        self.rows = 0

    @property
    def reward_dim(self) -> int:
        return 2

    def expected(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The same formula on numpy arrays, for assertions."""
        obs = np.asarray(observations, dtype=np.float32)
        act = np.asarray(actions, dtype=np.float32)
        return np.stack([self.scale * obs[:, 0], self.scale * obs[:, 1] + act[:, 0]], axis=-1)

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        assert native_rewards is None, "a learned reward must not be handed the native rewards"
        self.calls += 1
        self.rows += observations.shape[0]
        return th.stack([self.scale * observations[:, 0], self.scale * observations[:, 1] + actions[:, 0]], dim=-1)


class OracleReward(TransitionReward):
    """Ground-truth teacher utilities ``native @ anchors.T`` (the Oracle's path to the native rewards)."""

    uses_ground_truth = True

    def __init__(self, anchors: np.ndarray):
        super().__init__()
        self.anchors = th.as_tensor(np.asarray(anchors, dtype=np.float32))
        self.rows = 0

    @property
    def reward_dim(self) -> int:
        return self.anchors.shape[0]

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        assert native_rewards is not None, "the buffer must pass native rewards to a uses_ground_truth reward"
        self.rows += observations.shape[0]
        return native_rewards @ self.anchors.T


def add_episodes(
    buffer: RelabelingReplayBuffer,
    lengths: Sequence[int] | Sequence[Sequence[int]],
    n_steps: int | None = None,
    scalar_reward: float = 0.0,
    first_episode: int = 0,
    truncated: bool = True,
) -> None:
    """Add transitions whose contents say where they come from.

    Column ``e`` plays the episode lengths ``lengths[e]`` in a loop (a flat list is column 0's, for ``n_envs == 1``).
    Each transition has ``obs = [uid, t]``, ``next_obs = [uid, t + 1]``, ``action = [t, e]`` and native reward
    ``[uid, t]``, where ``uid = EPISODE_STRIDE * e + k`` for the column's k-th episode and ``t`` the time step.

    :param buffer: the buffer to fill
    :param lengths: episode lengths per column
    :param n_steps: number of ``add`` calls (default: the first column's total length)
    :param scalar_reward: the env's scalar reward handed to ``add`` (the buffer must ignore it)
    :param first_episode: episode number of each column's first episode (to continue an earlier fill)
    :param truncated: episodes end by truncation (a time limit: ``info["TimeLimit.truncated"]``, never padded); False
        makes every episode end in termination (segments may then be padded with the absorbing state)
    """
    per_env = [list(lengths)] if np.isscalar(lengths[0]) else [list(column) for column in lengths]
    assert len(per_env) == buffer.n_envs
    n_steps = sum(per_env[0]) if n_steps is None else n_steps
    state = [[first_episode, 0] for _ in per_env]  # (episode number, t) per column
    for _ in range(n_steps):
        obs, next_obs, actions, native, dones = [], [], [], [], []
        for env, column in enumerate(per_env):
            episode, t = state[env]
            uid = EPISODE_STRIDE * env + episode
            obs.append([uid, t])
            next_obs.append([uid, t + 1])
            actions.append([t, env])
            native.append([uid, t])
            done = t + 1 == column[(episode - first_episode) % len(column)]
            dones.append(done)
            state[env] = [episode + 1, 0] if done else [episode, t + 1]
        infos = [
            {"vector_reward": np.asarray(row, dtype=np.float32), "TimeLimit.truncated": bool(done and truncated)}
            for row, done in zip(native, dones)
        ]
        buffer.add(
            np.asarray(obs, dtype=np.float32),
            np.asarray(next_obs, dtype=np.float32),
            np.asarray(actions, dtype=np.float32),
            np.full(buffer.n_envs, scalar_reward, dtype=np.float32),
            np.asarray(dones),
            infos,
        )


def load_module(path: Path, register: bool = False) -> ModuleType:
    """Import a script that is not part of the package (``experiments/``, ``bench/``, ``docs/_ext/``) from its path.

    :param path: the ``.py`` file
    :param register: also put the module in ``sys.modules`` under its stem (scripts whose dataclasses or pickles need it)
    """
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    if register:
        sys.modules.setdefault(path.stem, module)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def load_script() -> Callable[..., ModuleType]:
    """:func:`load_module`, for tests that run a script outside the package."""
    return load_module


@pytest.fixture
def one_torch_thread():
    """Run torch on one thread for the test (tiny networks: extra threads only contend), then restore the count."""
    previous = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(previous)


@pytest.fixture
def make_buffer() -> Callable[..., RelabelingReplayBuffer]:
    """Factory of CPU buffers over 2-dim observations and actions."""

    def make(buffer_size: int = 100, n_envs: int = 1, **kwargs) -> RelabelingReplayBuffer:
        return RelabelingReplayBuffer(buffer_size, OBS_SPACE, ACTION_SPACE, device="cpu", n_envs=n_envs, **kwargs)

    return make


@pytest.fixture
def fill() -> Callable[..., None]:
    """:func:`add_episodes`."""
    return add_episodes


@pytest.fixture
def counting_reward() -> Callable[..., CountingReward]:
    """Factory of :class:`CountingReward`."""
    return CountingReward


@pytest.fixture
def oracle_reward() -> Callable[..., OracleReward]:
    """Factory of :class:`OracleReward`."""
    return OracleReward
