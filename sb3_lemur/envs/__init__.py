"""The shipped envs, registered with Gymnasium: ``mo-two-goal-point-v0``, its discrete-action twin,
``mo-balance-v0`` (episodes that end early) and ``mo-metaworld-drawer-close-v3``."""

import gymnasium as gym

from sb3_lemur.envs.balance import BalanceEnv
from sb3_lemur.envs.two_goal_point import TwoGoalPointEnv

TWO_GOAL_POINT_ID = "mo-two-goal-point-v0"
TWO_GOAL_POINT_DISCRETE_ID = "mo-two-goal-point-discrete-v0"
MO_METAWORLD_DRAWER_CLOSE_ID = "mo-metaworld-drawer-close-v3"
BALANCE_ID = "mo-balance-v0"

# Guarded so that a re-import (or a reload) does not re-register and warn.
if TWO_GOAL_POINT_ID not in gym.registry:
    gym.register(id=TWO_GOAL_POINT_ID, entry_point="sb3_lemur.envs.two_goal_point:TwoGoalPointEnv", max_episode_steps=100)
if TWO_GOAL_POINT_DISCRETE_ID not in gym.registry:
    gym.register(
        id=TWO_GOAL_POINT_DISCRETE_ID,
        entry_point="sb3_lemur.envs.two_goal_point:TwoGoalPointEnv",
        max_episode_steps=100,
        kwargs={"discrete": True},
    )
if BALANCE_ID not in gym.registry:
    gym.register(id=BALANCE_ID, entry_point="sb3_lemur.envs.balance:BalanceEnv", max_episode_steps=100)
if MO_METAWORLD_DRAWER_CLOSE_ID not in gym.registry:
    # A string entry point, so that metaworld is imported only when the env is made.
    gym.register(
        id=MO_METAWORLD_DRAWER_CLOSE_ID,
        entry_point="sb3_lemur.envs.metaworld:make_mo_metaworld",
        max_episode_steps=500,
        kwargs={"task": "drawer-close-v3", "max_episode_steps": 500},
    )

__all__ = [
    "BALANCE_ID",
    "MO_METAWORLD_DRAWER_CLOSE_ID",
    "TWO_GOAL_POINT_DISCRETE_ID",
    "TWO_GOAL_POINT_ID",
    "BalanceEnv",
    "TwoGoalPointEnv",
]
