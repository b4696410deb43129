"""MOMetaWorld: a Meta-World task as a two-objective env, ``[task reward, -lambda ||a||^2]`` (the paper's MO-MetaWorld)."""

from __future__ import annotations

import math
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: the bounds Meta-World documents for its (v2) task rewards
TASK_REWARD_BOUNDS = (0.0, 10.0)


class MOMetaWorld(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Turns a single-task Meta-World env into a two-objective env, MO-Gymnasium style.

    The vector reward is the float32 ``[r_task, -control_cost_weight * ||a||^2]``: Meta-World's own reward and the
    control cost of the action actually applied, which is the action clipped to the action box (Meta-World clips the
    arm's part itself; the gripper's part is clipped here too, so that the cost is bounded and is the cost of what ran).
    Observations are cast to float32. The info dict, ``info["success"]`` included, is Meta-World's. Episodes never
    terminate (Meta-World does not end on success unless asked to); they are truncated by the env's ``TimeLimit``.

    ``reset(seed=...)`` reseeds Meta-World's generator, which draws the task (e.g. the drawer's position) of each
    episode; Meta-World's own ``reset`` ignores the seed.

    :param env: a Meta-World env (e.g. from ``metaworld.make_mt_envs``) whose task is set, or that sets one on reset
    :param control_cost_weight: lambda, the weight of the squared action norm in the second objective
    """

    def __init__(self, env: gym.Env, control_cost_weight: float = 0.1) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, control_cost_weight=control_cost_weight)
        gym.Wrapper.__init__(self, env)
        if not (math.isfinite(control_cost_weight) and control_cost_weight >= 0):
            raise ValueError(f"control_cost_weight {control_cost_weight!r} must be a finite number >= 0 (the paper uses 0.1)")
        base: Any = env.unwrapped  # Meta-World's env: its attributes are not typed
        if not hasattr(base, "sawyer_observation_space"):
            raise ValueError(f"{env} is not a Meta-World env: build it with make_mo_metaworld or metaworld.make_mt_envs")
        if not isinstance(env.action_space, spaces.Box) or env.action_space.shape != (4,):
            raise ValueError(f"{env} has action space {env.action_space}, expected Meta-World's Box of shape (4,)")
        if not getattr(base, "_set_task_called", True):
            # The observation bounds depend on the task (a hidden goal is bounded at 0): set the first one now, as the
            # task-select wrapper will on reset, so that the declared space is the one the observations live in.
            try:
                tasks = env.get_wrapper_attr("tasks")
            except AttributeError:
                tasks = []
            if not tasks:
                raise ValueError(f"{env} has no task: call env.unwrapped.set_task(task) first, or use make_mo_metaworld")
            base.set_task(tasks[0])
        self.control_cost_weight = float(control_cost_weight)
        self.reward_dim = 2

        native_space = base.sawyer_observation_space
        self.observation_space = spaces.Box(
            low=native_space.low.astype(np.float32), high=native_space.high.astype(np.float32), dtype=np.float32
        )
        action_low, action_high = env.action_space.low, env.action_space.high
        max_cost = self.control_cost_weight * float(np.sum(np.maximum(np.square(action_low), np.square(action_high))))
        # Meta-World bounds its v2 rewards (its default); the legacy v1 ones are unbounded.
        bounded = getattr(base, "reward_function_version", "v2") == "v2"
        task_low, task_high = TASK_REWARD_BOUNDS if bounded else (-np.inf, np.inf)
        self.reward_space = spaces.Box(
            low=np.array([task_low, -max_cost], dtype=np.float32),
            high=np.array([task_high, 0.0], dtype=np.float32),
            shape=(2,),
            dtype=np.float32,
        )
        # MO-Gymnasium's wrappers (LinearReward, MORecordEpisodeStatistics) read env.unwrapped.reward_space.
        base.reward_space = self.reward_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset to a task drawn from Meta-World's generator, reseeded first when a seed is given.

        :param seed: seed for the generator that draws tasks (and for the action space)
        :param options: passed on to the env
        :return: float32 observation and Meta-World's info
        """
        if seed is not None:
            base: Any = self.env.unwrapped
            base.seed(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        return np.asarray(obs, dtype=np.float32), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, bool, dict[str, Any]]:
        """Apply the clipped action and return the two-objective reward.

        :param action: a (4,) action; it is clipped to the action box
        :return: float32 observation, ``[r_task, -lambda ||a||^2]`` float32, terminated, truncated, Meta-World's info
        """
        applied = np.asarray(action, dtype=np.float32)
        if applied.shape != self.action_space.shape:
            raise ValueError(f"action has shape {applied.shape}, expected {self.action_space.shape}")
        box = cast(spaces.Box, self.action_space)
        applied = np.clip(applied, box.low, box.high)
        obs, task_reward, terminated, truncated, info = self.env.step(applied)
        control_cost = self.control_cost_weight * float(np.sum(np.square(applied, dtype=np.float64)))
        reward = np.array([task_reward, -control_cost], dtype=np.float32)
        return np.asarray(obs, dtype=np.float32), reward, terminated, truncated, info


def make_mo_metaworld(
    task: str = "drawer-close-v3",
    control_cost_weight: float = 0.1,
    max_episode_steps: int = 500,
    render_mode: str | None = None,
    seed: int | None = None,
) -> MOMetaWorld:
    """Build the MO-MetaWorld version of a Meta-World (MT1) task: Drawer-Close by default.

    The env is Meta-World's own MT1 stack (``metaworld.make_mt_envs``): each reset draws one of the task's 50
    variations (for Drawer-Close, the drawer's position), Meta-World does not terminate on success, and both its
    ``TimeLimit`` and its own ``max_path_length`` are set to ``max_episode_steps``, so the two truncations agree.

    :param task: a Meta-World v3 task name
    :param control_cost_weight: lambda, the weight of the control cost ``-lambda ||a||^2`` (the second objective)
    :param max_episode_steps: the horizon: episodes are truncated after this many steps
    :param render_mode: Meta-World's render mode (None builds no renderer context)
    :param seed: seeds the 50 task variations and the generator that draws them; None uses numpy's global generator
        for the variations, as Meta-World does (``reset(seed=...)`` still makes the draws reproducible)
    :return: the wrapped env
    """
    import metaworld  # deferred: importing it costs half a second, and `import wrappers` should not pay it

    if task not in metaworld.ALL_V3_ENVIRONMENTS:
        raise ValueError(f"task {task!r} is not a Meta-World v3 task: pick one of {sorted(metaworld.ALL_V3_ENVIRONMENTS)}")
    if int(max_episode_steps) != max_episode_steps or max_episode_steps < 1:
        raise ValueError(f"max_episode_steps {max_episode_steps!r} must be a positive integer (the paper uses 500)")
    env = metaworld.make_mt_envs(task, seed=seed, max_episode_steps=int(max_episode_steps), render_mode=render_mode)
    # Meta-World truncates at max_path_length by itself and raises when stepped past it: make it the same horizon.
    base: Any = env.unwrapped
    base.max_path_length = int(max_episode_steps)
    return MOMetaWorld(cast(gym.Env, env), control_cost_weight=control_cost_weight)
