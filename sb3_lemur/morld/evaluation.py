"""Evaluation of population members: deterministic episodes on a separate env, learned and ground-truth returns."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy

from sb3_lemur.metrics.front import cardinality, discounted_return, expected_utility, hypervolume, sparsity
from sb3_lemur.reward_models.base import TransitionReward


@dataclass
class Episode:
    """One evaluation episode's arrays.

    :param observations: (T, obs_dim)
    :param actions: (T, action_dim)
    :param next_observations: (T, obs_dim)
    :param native_rewards: (T, d) ground truth
    :param success: whether ``info["success"]`` was ever true (None if the env reports none)
    """

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    native_rewards: np.ndarray
    success: bool | None = None


@dataclass
class MemberEvaluation:
    """Mean returns of one member over its evaluation episodes.

    :param learned_return: (m,) undiscounted return of the learned vector reward (what the learner may use)
    :param learned_discounted: (m,) the same, discounted with gamma
    :param teacher_return: (m,) undiscounted ground-truth teacher-utility return (reporting only), or None
    :param teacher_discounted: (m,) the same, discounted, or None
    :param native_return: (d,) undiscounted native vector return (reporting only)
    :param native_discounted: (d,) the same, discounted with gamma (reporting only)
    :param success_rate: fraction of successful episodes, or None
    :param episodes: the raw episodes (for reward-alignment metrics)
    """

    learned_return: np.ndarray
    learned_discounted: np.ndarray
    teacher_return: np.ndarray | None
    teacher_discounted: np.ndarray | None
    native_return: np.ndarray
    native_discounted: np.ndarray
    success_rate: float | None
    episodes: list[Episode] = field(default_factory=list, repr=False)


def greedy_action(policy: BasePolicy, obs: np.ndarray) -> np.ndarray:
    """``policy.predict(obs, deterministic=True)`` for one observation, without its per-call mode switching.

    The caller puts the policy in eval mode once (``set_training_mode(False)``); this saves about half of the cost of
    an evaluation step for small networks.

    :param policy: an SB3 policy in eval mode
    :param obs: one observation
    """
    with th.no_grad():
        obs_tensor, _ = policy.obs_to_tensor(obs)
        action = policy._predict(obs_tensor, deterministic=True).cpu().numpy()
    space = policy.action_space
    if isinstance(space, spaces.Box):
        action = action.reshape((-1, *space.shape))
        action = policy.unscale_action(action) if policy.squash_output else np.clip(action, space.low, space.high)
        return action[0]
    return action.reshape(-1)[0]


def run_episodes(model: BaseAlgorithm, env: gym.Env, n_episodes: int, seed: int | None = None) -> list[Episode]:
    """Roll out deterministic episodes of an SB3 model on a (non-vectorised) MO env.

    :param model: SB3 algorithm
    :param env: an MO-Gymnasium env returning vector rewards (no LinearReward)
    :param n_episodes: how many
    :param seed: seed of the first reset (then consecutive)
    """
    policy = model.policy
    policy.set_training_mode(False)
    return play_episodes(lambda obs: greedy_action(policy, obs), env, n_episodes, seed)


def play_episodes(
    act: Callable[[np.ndarray], np.ndarray], env: gym.Env, n_episodes: int, seed: int | None = None
) -> list[Episode]:
    """Roll out episodes of any policy (an observation-to-action function) on a (non-vectorised) MO env.

    :param act: the policy, one observation to one action
    :param env: an MO-Gymnasium env returning vector rewards (no LinearReward)
    :param n_episodes: how many
    :param seed: seed of the first reset (then consecutive)
    """
    episodes = []
    for index in range(n_episodes):
        obs, _ = env.reset(seed=None if seed is None else seed + index)
        observations, actions, next_observations, natives = [], [], [], []
        success: bool | None = None
        done = False
        while not done:
            action = act(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            observations.append(np.asarray(obs, dtype=np.float32))
            actions.append(np.asarray(action, dtype=np.float32).reshape(-1))
            next_observations.append(np.asarray(next_obs, dtype=np.float32))
            natives.append(np.asarray(info.get("native_vector_reward", reward), dtype=np.float32).reshape(-1))
            if "success" in info:
                success = bool(success) or bool(info["success"])
            obs = next_obs
            done = terminated or truncated
        arrays = [np.stack(x) for x in (observations, actions, next_observations, natives)]
        episodes.append(Episode(arrays[0], arrays[1], arrays[2], arrays[3], success))
    return episodes


def learned_rewards(
    reward_function: TransitionReward, episode: Episode, member_weight: np.ndarray | None = None
) -> np.ndarray:
    """The learned vector reward along an episode, (T, m), in one batched call.

    :param reward_function: the population's vector reward
    :param episode: the episode
    :param member_weight: the member's weight (for weight-conditioned relabelling)
    """
    tensors = [th.as_tensor(a) for a in (episode.observations, episode.actions, episode.next_observations)]
    native = th.as_tensor(episode.native_rewards) if reward_function.uses_ground_truth else None
    weights = th.as_tensor(member_weight, dtype=th.float32) if reward_function.depends_on_weight else None
    with th.no_grad():
        return reward_function(tensors[0], tensors[1], tensors[2], native_rewards=native, member_weights=weights).cpu().numpy()


def evaluate_member(
    model: BaseAlgorithm,
    env: gym.Env,
    reward_function: TransitionReward,
    n_episodes: int = 1,
    gamma: float = 0.99,
    teacher_weights: np.ndarray | None = None,
    member_weight: np.ndarray | None = None,
    seed: int | None = None,
) -> MemberEvaluation:
    """Evaluate one member: learned returns for the algorithm, ground-truth teacher utilities for the report.

    :param model: the member
    :param env: evaluation env (separate from the training env)
    :param reward_function: the learned vector reward (or the Oracle's)
    :param n_episodes: deterministic episodes
    :param gamma: discount for the discounted figures
    :param teacher_weights: (m, d) ground-truth teacher weights, for reporting only
    :param member_weight: the member's weight
    :param seed: seed of the first evaluation reset
    """
    episodes = run_episodes(model, env, n_episodes, seed)
    learned = [learned_rewards(reward_function, episode, member_weight) for episode in episodes]
    teacher_return = teacher_discounted = None
    if teacher_weights is not None:
        utilities = [episode.native_rewards @ np.asarray(teacher_weights, dtype=np.float32).T for episode in episodes]
        teacher_return = np.mean([u.sum(0) for u in utilities], axis=0)
        teacher_discounted = np.mean([np.asarray(discounted_return(u, gamma)) for u in utilities], axis=0)
    successes = [e.success for e in episodes if e.success is not None]
    return MemberEvaluation(
        learned_return=np.mean([r.sum(0) for r in learned], axis=0),
        learned_discounted=np.mean([np.asarray(discounted_return(r, gamma)) for r in learned], axis=0),
        teacher_return=teacher_return,
        teacher_discounted=teacher_discounted,
        native_return=np.mean([e.native_rewards.sum(0) for e in episodes], axis=0),
        native_discounted=np.mean([np.asarray(discounted_return(e.native_rewards, gamma)) for e in episodes], axis=0),
        success_rate=float(np.mean(successes)) if successes else None,
        episodes=episodes,
    )


def front_metrics(points: np.ndarray, ref_point: np.ndarray | None, n_weights: int = 100) -> dict[str, float]:
    """Hypervolume (if a reference point is given), sparsity, EUM and cardinality of a set of return vectors.

    :param points: (N, m) members' returns
    :param ref_point: (m,) hypervolume reference point, or None
    :param n_weights: evenly spread weights for EUM
    """
    metrics = {
        "sparsity": sparsity(points),
        "eum": expected_utility(points, n_weights=n_weights),
        "cardinality": float(cardinality(points)),
    }
    if ref_point is not None:
        metrics["hypervolume"] = hypervolume(points, ref_point)
    return metrics


__all__ = [
    "Episode",
    "MemberEvaluation",
    "evaluate_member",
    "front_metrics",
    "learned_rewards",
    "play_episodes",
    "run_episodes",
]
