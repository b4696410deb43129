"""Landing success for MO-Gymnasium's MO-LunarLander: ``info["success"]`` from the env's own landing reward."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

#: MO-LunarLander's objective of the landing outcome: +100 when the lander comes to rest, -100 on a crash or on
#: leaving the screen, 0 on every other step (MO-Gymnasium's ``MOLunarLander``)
LANDING_OBJECTIVE = 0
LANDING_REWARD = 100.0


class LandingSuccess(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds ``info["success"]`` (the lander landed on this step) and ``info["crashed"]`` to MO-LunarLander's steps.

    MO-LunarLander encodes the outcome in its vector reward only: component 0 is +100 on the step the lander comes to
    rest (Gymnasium's "not awake": both legs down and still, anywhere on the ground, the pad or beside it) and -100 on
    the step it crashes (its body touches the ground) or flies off screen; both steps terminate the episode. An
    episode that runs out of time (1000 steps) neither lands nor crashes. Rewards, observations and terminations are
    unchanged; only evaluation reads the flags (a learner never reads ``info["success"]``).

    :param env: an MO-LunarLander env (``mo_gymnasium.make("mo-lunar-lander-v3")``), discrete or continuous
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        space = getattr(env.unwrapped, "reward_space", None)
        if not isinstance(space, gym.spaces.Box) or space.shape != (4,) or space.high[LANDING_OBJECTIVE] != LANDING_REWARD:
            raise ValueError(f"{env} is not MO-LunarLander: its reward_space must be MO-LunarLander's 4 objectives")

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step the env and flag the landing outcome.

        :param action: the env's action
        :return: the env's step, its info with ``success`` and ``crashed`` added
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        outcome = float(np.asarray(reward, dtype=np.float64).reshape(-1)[LANDING_OBJECTIVE])
        landed, crashed = terminated and outcome >= LANDING_REWARD, terminated and outcome <= -LANDING_REWARD
        return obs, reward, terminated, truncated, {**info, "success": bool(landed), "crashed": bool(crashed)}


#: MO-Gymnasium's MO-LunarLander ids: :func:`sb3_lemur.env_util.make_mo_env` wraps them in :class:`LandingSuccess`
LUNAR_LANDER_IDS = ("mo-lunar-lander-v3", "mo-lunar-lander-continuous-v3")

__all__ = ["LANDING_OBJECTIVE", "LANDING_REWARD", "LUNAR_LANDER_IDS", "LandingSuccess"]
