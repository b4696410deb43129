"""Building SB3-ready envs from MO-Gymnasium ids, and filling a buffer with a random policy."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import mo_gymnasium as mo_gym
import numpy as np
from gymnasium import error as gym_error
from mo_gymnasium.wrappers import LinearReward
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from sb3_lemur.buffers import RelabelingReplayBuffer


def reward_space_of(env: gym.Env) -> gym.spaces.Box:
    """The MO-Gymnasium ``reward_space`` of an env (searched through its wrappers).

    :param env: any Gymnasium env
    :raises ValueError: if it is not a multi-objective env
    """
    try:
        space = env.get_wrapper_attr("reward_space")
    except AttributeError:
        space = getattr(env.unwrapped, "reward_space", None)
    if not isinstance(space, gym.spaces.Box):
        name = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        raise ValueError(
            f"{name} is not a multi-objective env: it has no reward_space; use an MO-Gymnasium env "
            "(mo_gymnasium.make(...)) or one that declares reward_space and returns vector rewards"
        )
    return space


def make_mo_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``mo_gymnasium.make`` with a one-line error for unknown ids; MO-LunarLander gets ``info["success"]`` (its
    landing, :class:`~sb3_lemur.envs.lunar_lander.LandingSuccess`), as Meta-World reports its own.

    :param env_id: a registered MO env id (MO-Gymnasium's, or this package's, e.g. ``mo-two-goal-point-v0``)
    :param kwargs: passed to the env constructor
    """
    import sb3_lemur.envs  # noqa: F401  (registers the shipped envs)
    from sb3_lemur.envs.lunar_lander import LUNAR_LANDER_IDS, LandingSuccess

    try:
        env = mo_gym.make(env_id, **kwargs)
    except gym_error.Error as error:
        raise ValueError(f"unknown env id {env_id!r}: {error}") from None
    reward_space_of(env)
    return LandingSuccess(env) if env_id in LUNAR_LANDER_IDS else env


def make_scalarized_env(env_id: str, **kwargs: Any) -> gym.Env:
    """An MO env wrapped in ``LinearReward``: scalar reward for SB3 (which no learner reads), the native vector in
    ``info["vector_reward"]`` for the relabelling buffer.

    :param env_id: MO env id
    :param kwargs: passed to the env constructor
    """
    env = make_mo_env(env_id, **kwargs)
    return LinearReward(env, weight=np.ones(reward_space_of(env).shape[0], dtype=np.float32))


def make_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None, env_kwargs: dict | None = None) -> VecEnv:
    """SB3 ``make_vec_env`` over :func:`make_scalarized_env` (with ``Monitor``).

    :param env_id: MO env id
    :param n_envs: parallel envs
    :param seed: seed of the first env (SB3 offsets the others)
    :param env_kwargs: constructor arguments
    """
    make: Callable[..., gym.Env] = lambda **kw: make_scalarized_env(env_id, **kw)  # noqa: E731
    return sb3_make_vec_env(make, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs or {})


def collect_random(buffer: RelabelingReplayBuffer, env: VecEnv, n_steps: int, seed: int | None = None) -> None:
    """Fill ``buffer`` with ``n_steps`` transitions per env of a uniformly random policy.

    :param buffer: the buffer (with ``n_envs == env.num_envs``)
    :param env: an SB3 VecEnv from :func:`make_vec_env`
    :param n_steps: steps per env
    :param seed: seed of the action space sampler
    """
    env.action_space.seed(seed)
    obs = env.reset()
    for _ in range(n_steps):
        assert isinstance(obs, np.ndarray), "the relabelling buffer stores array observations (a Box space)"
        actions = np.stack([env.action_space.sample() for _ in range(env.num_envs)])
        next_obs, rewards, dones, infos = env.step(actions)
        assert isinstance(next_obs, np.ndarray)
        real_next = next_obs.copy()
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                real_next[i] = infos[i]["terminal_observation"]
        buffer.add(obs, real_next, actions, rewards, dones, infos)
        obs = next_obs
