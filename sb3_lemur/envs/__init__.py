"""The small shipped env, registered with Gymnasium as ``mo-two-goal-point-v0``."""

import gymnasium as gym

from sb3_lemur.envs.two_goal_point import TwoGoalPointEnv

TWO_GOAL_POINT_ID = "mo-two-goal-point-v0"

# Guarded so that a re-import (or a reload) does not re-register and warn.
if TWO_GOAL_POINT_ID not in gym.registry:
    gym.register(id=TWO_GOAL_POINT_ID, entry_point="sb3_lemur.envs.two_goal_point:TwoGoalPointEnv", max_episode_steps=100)

__all__ = ["TWO_GOAL_POINT_ID", "TwoGoalPointEnv"]
