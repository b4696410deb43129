"""LearnedVectorReward: replaces an MO env's native vector reward with the teachers' learned utilities."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from mo_gymnasium.wrappers import LinearReward

from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import check_weight

#: info key that holds the native vector too, and that survives a LinearReward put on top (it overwrites "vector_reward")
NATIVE_REWARD_KEY = "native_vector_reward"


def native_reward_space(env: gym.Env, wrapper_name: str) -> spaces.Box:
    """The ``reward_space`` of a multi-objective env that still returns its native vector reward.

    :param env: the env about to be wrapped
    :param wrapper_name: the wrapper asking, for the error message
    :return: the env's reward space, a 1-D Box of d objectives
    :raises ValueError: when the env is not an MO env, or is already scalarised or relabelled
    """
    layer: gym.Env = env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, LinearReward):
            raise ValueError(
                f"{env} is already scalarised by mo_gymnasium LinearReward: apply {wrapper_name} to the MO env first and "
                "LinearReward on top of it"
            )
        if getattr(layer, "replaces_native_reward", False):
            raise ValueError(
                f"{env} is already wrapped in {type(layer).__name__}: apply {wrapper_name} to the MO env itself "
                "(one vector-reward wrapper per env)"
            )
        layer = layer.env
    try:
        reward_space = env.get_wrapper_attr("reward_space")
    except AttributeError:
        reward_space = None
    if not isinstance(reward_space, spaces.Box) or len(reward_space.shape) != 1:
        raise ValueError(
            f"{env} is not a multi-objective env: it has no reward_space (a 1-D Box of objectives); "
            "use mo_gymnasium.make(...) with an MO env id"
        )
    return reward_space


def _as_batch(value: Any, space: gym.Space, what: str) -> np.ndarray:
    """One observation or action as a (1, dim) float32 row, as SB3 buffers store it (a Discrete action is (1,))."""
    if not isinstance(space, (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)):
        raise ValueError(
            f"{what} space {space} is not supported: flatten it first (gymnasium.wrappers.FlattenObservation for observations)"
        )
    return np.asarray(value, dtype=np.float32).reshape(1, -1)


class LearnedVectorReward(gym.Wrapper):
    """Makes an MO env return the m teachers' learned utilities ``r_hat(s, a, s')`` as its vector reward.

    The native d-dim reward reaches the reward function only if it ``uses_ground_truth``; it is kept in
    ``info["vector_reward"]`` (and in
    ``info["native_vector_reward"]``, which a ``LinearReward`` put on top does not overwrite), for teachers and
    evaluation only. The reward function is evaluated on one transition at a time, shaped as the relabelling buffer
    would pass it: ``(1, obs_dim)``, ``(1, action_dim)`` float32 tensors (a Discrete action becomes ``[[a]]``).

    :param env: a multi-objective env (with a ``reward_space``) that returns its native vector reward
    :param reward_function: the learned vector reward, m = ``reward_function.reward_dim``
    :param member_weight: the member's weight on the m-simplex; required when the reward function depends on it
    :param device: torch device the reward function runs on
    """

    #: marks the wrappers that replace the native reward, so that a second one is refused
    replaces_native_reward: ClassVar[bool] = True

    def __init__(
        self,
        env: gym.Env,
        reward_function: TransitionReward,
        member_weight: Sequence[float] | np.ndarray | None = None,
        device: th.device | str = "cpu",
    ) -> None:
        self.native_reward_space = native_reward_space(env, type(self).__name__)
        super().__init__(env)
        if not isinstance(reward_function, TransitionReward):
            raise ValueError(
                f"reward_function must be a sb3_lemur TransitionReward, got {type(reward_function).__name__}: "
                "subclass sb3_lemur.reward_models.base.TransitionReward"
            )
        self.reward_function = reward_function
        self._check_sizes(env)
        self.device = th.device(device)
        self.reward_dim = int(reward_function.reward_dim)
        if self.reward_dim < 1:
            raise ValueError(f"reward_function.reward_dim is {self.reward_dim}: it must be the number of teachers m >= 1")
        self.reward_space = spaces.Box(low=-np.inf, high=np.inf, shape=(self.reward_dim,), dtype=np.float32)
        self.member_weight: np.ndarray | None = None
        if member_weight is not None:
            self.set_member_weight(member_weight)
        elif reward_function.depends_on_weight:
            raise ValueError(
                f"{type(reward_function).__name__} depends on the member's weight: pass member_weight "
                f"({self.reward_dim} entries on the simplex)"
            )
        self._last_obs: np.ndarray | None = None

    def _check_sizes(self, env: gym.Env) -> None:
        """Refuse a reward function built for observations or actions of another size than the env's."""
        spaces_of = {"obs_dim": self.observation_space, "action_dim": self.action_space}
        for attribute, space in spaces_of.items():
            expected = getattr(self.reward_function, attribute, None)
            if expected is None or not isinstance(space, (spaces.Box, spaces.Discrete)):
                continue
            actual = 1 if isinstance(space, spaces.Discrete) else int(np.prod(space.shape))
            if int(expected) != actual:
                what = "observations" if attribute == "obs_dim" else "actions"
                raise ValueError(
                    f"reward_function was built for {what} of size {expected} but {env} has {actual}: use a reward "
                    "model trained on this env"
                )

    def set_member_weight(self, member_weight: Sequence[float] | np.ndarray) -> None:
        """Change the member's weight (passed to the reward function only when it depends on it).

        :param member_weight: m entries on the simplex
        """
        self.member_weight = check_weight(member_weight, expected_dim=self.reward_dim, name="member_weight")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env and remember the first observation.

        :param seed: forwarded to the env
        :param options: forwarded to the env
        :return: observation and info
        """
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, np.ndarray, bool, bool, dict[str, Any]]:
        """Step the env and return the learned vector reward of the transition.

        :param action: action to perform
        :return: observation, learned reward (m,) float32, terminated, truncated, info with the native vector
        """
        if self._last_obs is None:
            raise ResetNeeded("call reset() before step() on LearnedVectorReward")
        next_obs, native, terminated, truncated, info = self.env.step(action)
        native_vector = np.array(native, dtype=np.float32).reshape(-1)
        reward = self.learned_reward(self._last_obs, action, next_obs, native_vector)
        self._last_obs = next_obs
        info["vector_reward"] = native_vector
        info[NATIVE_REWARD_KEY] = native_vector
        return next_obs, reward, terminated, truncated, info

    def learned_reward(self, obs: Any, action: Any, next_obs: Any, native: np.ndarray | None = None) -> np.ndarray:
        """Evaluate the reward function on one transition.

        :param obs: observation before the action
        :param action: the action
        :param next_obs: observation after it
        :param native: the native vector reward, used only when the reward function ``uses_ground_truth``
        :return: (m,) float32 learned reward
        """
        native_rewards = None
        if self.reward_function.uses_ground_truth:
            if native is None:
                raise ValueError(f"{type(self.reward_function).__name__} uses ground truth: pass the native vector reward")
            native_rewards = self._to_torch(np.asarray(native, dtype=np.float32).reshape(1, -1))
        member_weights = None
        if self.reward_function.depends_on_weight:
            member_weights = self._to_torch(self.member_weight)
        with th.no_grad():
            value = self.reward_function(
                self._to_torch(_as_batch(obs, self.observation_space, "observation")),
                self._to_torch(_as_batch(action, self.action_space, "action")),
                self._to_torch(_as_batch(next_obs, self.observation_space, "observation")),
                native_rewards=native_rewards,
                member_weights=member_weights,
            )
        if tuple(value.shape) != (1, self.reward_dim):
            raise ValueError(
                f"{type(self.reward_function).__name__} returned shape {tuple(value.shape)} for one transition: "
                f"it must return (N, reward_dim) = (1, {self.reward_dim})"
            )
        return value.detach().cpu().numpy().reshape(self.reward_dim).astype(np.float32)

    def _to_torch(self, array: np.ndarray | None) -> th.Tensor:
        return th.as_tensor(array, device=self.device)
