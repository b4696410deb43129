"""FPbRL's policy side on continuous actions: SB3 PPO on ``lambda . r_hat(s, a, s')``, lambda refreshed every rollout.

Three pieces: :class:`WelfareRewardVecEnv` (a VecEnv wrapper that writes every transition into the shared
relabelling buffer and hands PPO the scalarised *learned* reward, never the env's), :class:`RefreshWeightCallback`
(sets lambda at each rollout end, i.e. before each PPO update of the next iteration) and :class:`WelfarePPOPopulation`
(a :class:`MORLDPopulation` of one PPO member, so LEMUR's MORL loop, evaluation, reports and checkpoints drive it).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_lemur.atomic_io import torch_save_atomically, write_atomically
from sb3_lemur.baselines.ggf import RunningReturnEstimate
from sb3_lemur.baselines.settings import PPOConfig
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.reporting import FrontReporter
from sb3_lemur.populations import PopulationBase
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import check_weight

LEARNED_REWARD_KEY = "learned_vector_reward"


class WelfareRewardVecEnv(VecEnvWrapper):
    """Hands the agent ``weight . r_hat(s, a, s')`` computed with the current reward model, and stores every transition
    in the shared :class:`RelabelingReplayBuffer` (which keeps the native vector for teachers and evaluation).

    The learned vector comes from ``storage.vector_rewards`` at the transition just added: the same (cached) path every
    learner reads rewards through, so the env's reward never reaches the agent. ``next_obs`` is the true last
    observation at episode ends (``info["terminal_observation"]``). Each info gains ``info["learned_vector_reward"]``;
    finished episodes' learned returns are folded into ``estimate``.

    :param venv: the training VecEnv (``sb3_lemur.env_util.make_vec_env``: native vector in ``info["vector_reward"]``)
    :param storage: the shared buffer (its ``n_envs`` must match); the reward function is attached to it
    :param reward_function: the K-dim learned reward
    :param weight: (K,) the scalarisation weight lambda
    :param estimate: running per-objective return estimate to update at episode ends, or None
    """

    def __init__(
        self,
        venv: VecEnv,
        storage: RelabelingReplayBuffer,
        reward_function: TransitionReward,
        weight: np.ndarray,
        estimate: RunningReturnEstimate | None = None,
    ):
        super().__init__(venv)
        if storage.n_envs != venv.num_envs:
            raise ValueError(f"the buffer has {storage.n_envs} columns, the VecEnv {venv.num_envs} envs: make them equal")
        self.storage = storage
        self.estimate = estimate
        self.reward_function = reward_function
        storage.set_reward_function(reward_function)
        self._weight = check_weight(weight, reward_function.reward_dim, name="scalarisation weight")
        self._obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        self._episode_returns = np.zeros((self.num_envs, reward_function.reward_dim), dtype=np.float64)

    @property
    def weight(self) -> np.ndarray:
        """lambda, the current scalarisation weight."""
        return self._weight

    @weight.setter
    def weight(self, value: np.ndarray) -> None:
        self._weight = check_weight(value, self.reward_function.reward_dim, name="scalarisation weight")

    def set_reward_function(self, reward_function: TransitionReward, weight: np.ndarray) -> None:
        """Switch the reward (K may change); the running episode returns restart.

        :param reward_function: the new K-dim reward
        :param weight: the new (K,) lambda
        """
        self.reward_function = reward_function
        self.storage.set_reward_function(reward_function)
        self._episode_returns = np.zeros((self.num_envs, reward_function.reward_dim), dtype=np.float64)
        self.weight = weight

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self._obs = np.array(obs, copy=True)
        self._episode_returns[:] = 0.0
        self.storage.start_new_episodes()  # the reset cut every env's episode short: no segment may span it
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.array(actions, copy=True)
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._obs is None or self._actions is None:
            raise RuntimeError("WelfareRewardVecEnv.step before reset: call reset() first")
        obs, _env_reward, dones, infos = self.venv.step_wait()
        next_obs = np.array(obs, copy=True)
        for index, done in enumerate(dones):
            if done and infos[index].get("terminal_observation") is not None:
                next_obs[index] = infos[index]["terminal_observation"]
        position = self.storage.pos
        zeros = np.zeros(self.num_envs, dtype=np.float32)  # the buffer stores no scalar reward
        self.storage.add(self._obs, next_obs, self._actions, zeros, dones, infos)
        columns = np.arange(self.num_envs)
        vector = self.storage.vector_rewards(np.full(self.num_envs, position), columns, self._weight).cpu().numpy()
        rewards = (vector @ self._weight).astype(np.float32)
        self._episode_returns += vector
        for index, info in enumerate(infos):
            info[LEARNED_REWARD_KEY] = vector[index]
            if dones[index]:
                if self.estimate is not None:
                    self.estimate.update(self._episode_returns[index])
                self._episode_returns[index] = 0.0
        self._obs = np.array(obs, copy=True)
        return obs, rewards, dones, infos


class RefreshWeightCallback(BaseCallback):
    """Calls ``refresh`` at the end of every rollout: the weight of the next policy-update iteration.

    :param refresh: e.g. :meth:`WelfarePPOPopulation.refresh_weight`
    """

    def __init__(self, refresh: Callable[[], None]):
        super().__init__()
        self.refresh = refresh

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.refresh()


def ppo_batch_size(config: PPOConfig, n_envs: int) -> int:
    """SB3's minibatch size ``n_steps * n_envs // n_minibatches`` (at least 2: PPO normalises advantages per batch).

    :param config: the PPO section
    :param n_envs: parallel envs
    """
    batch_size = config.n_steps * n_envs // config.n_minibatches
    if batch_size < 2:
        raise ValueError(
            f"ppo.n_steps * n_envs = {config.n_steps * n_envs} over ppo.n_minibatches = {config.n_minibatches} gives "
            f"minibatches of {batch_size}: raise ppo.n_steps or lower ppo.n_minibatches"
        )
    return batch_size


class WelfarePPOPopulation(PopulationBase):
    """A population of one SB3 PPO member on ``lambda . r_hat`` (FPbRL on continuous actions): ``weights`` is (1, K),
    lambda; evaluation, reports and logs are the shared :class:`~sb3_lemur.morld.reporting.FrontReporter`'s, checkpoints
    have :class:`~sb3_lemur.morld.population.MORLDPopulation`'s files (no PSA, no transfer: there is one member).

    Each turn runs PPO for at least ``steps`` env steps; PPO collects whole rollouts, so a turn may overshoot by up to
    ``n_steps * n_envs - 1`` steps (and so may the MORL stage's budget).

    :param env: the training VecEnv (wrapped here in :class:`WelfareRewardVecEnv`)
    :param reward_function: the K-dim learned reward
    :param eval_env: a separate MO env for evaluation
    :param storage: the shared buffer (holds the pre-training data)
    :param ppo: PPO hyperparameters
    :param estimate: the running return estimate J that the wrapper updates
    :param weight_source: returns the current lambda (from J), called at every rollout end
    :param exchange_every: env steps per turn (evaluation period)
    :param eval_episodes: deterministic evaluation episodes
    :param gamma: PPO's discount and that of the discounted figures
    :param teacher_weights: (m, d) ground-truth teacher weights, for reporting only
    :param teacher_names: names of the teachers
    :param ref_point: hypervolume reference point, for reporting
    :param objective_names: names of the K learned components
    :param seed: PPO's seed
    :param device: torch device of PPO
    :param log_dir: SB3 log folder
    :param log_formats: SB3 logger formats
    :param verbose: 0 or 1
    """

    def __init__(
        self,
        env: VecEnv,
        reward_function: TransitionReward,
        eval_env: gym.Env,
        storage: RelabelingReplayBuffer,
        ppo: PPOConfig,
        estimate: RunningReturnEstimate,
        weight_source: Callable[[], np.ndarray],
        exchange_every: int = 10_000,
        eval_episodes: int = 1,
        gamma: float = 0.99,
        teacher_weights: np.ndarray | None = None,
        teacher_names: list[str] | None = None,
        ref_point: np.ndarray | None = None,
        objective_names: list[str] | None = None,
        seed: int = 0,
        device: str = "auto",
        log_dir: str | os.PathLike | None = None,
        log_formats: list[str] | None = None,
        verbose: int = 0,
    ):
        m = reward_function.reward_dim
        front = FrontReporter(
            m, eval_env, eval_episodes, gamma, seed, teacher_weights, teacher_names, ref_point, objective_names,
            log_dir, log_formats, verbose,
        )  # fmt: skip
        super().__init__(env, reward_function, front, 1, exchange_every, seed, verbose)
        self.storages = [storage]
        storage.set_reward_function(reward_function)
        self.estimate = estimate
        self.weight_source = weight_source
        self.weights = np.asarray(weight_source(), dtype=np.float32).reshape(1, self.m)
        self.wrapper = WelfareRewardVecEnv(env, storage, reward_function, self.weights[0], estimate)
        self.ppo_config = ppo
        self.device = device
        member = PPO(
            "MlpPolicy", self.wrapper, learning_rate=ppo.learning_rate, n_steps=ppo.n_steps,
            batch_size=ppo_batch_size(ppo, env.num_envs), n_epochs=ppo.n_epochs, gamma=gamma, gae_lambda=ppo.gae_lambda,
            clip_range=ppo.clip_range, ent_coef=ppo.ent_coef, policy_kwargs=dict(net_arch=list(ppo.net_arch)), seed=seed,
            device=device, verbose=0,
        )  # fmt: skip
        member.set_logger(self._make_logger("member_0"))
        self.members = [member]
        self.refresh_callback = RefreshWeightCallback(self.refresh_weight)

    # ------------------------------------------------------------------ weight
    def refresh_weight(self) -> None:
        """Set lambda from ``weight_source`` (the callback calls it at every rollout end)."""
        self.set_weight(0, self.weight_source())

    def set_weight(self, index: int, weight: np.ndarray) -> None:
        """Give the PPO member (``index`` 0) a new lambda: the wrapper scalarises with it from the next step on.

        :param index: 0
        :param weight: (K,) on the simplex
        """
        weight = check_weight(weight, self.m, name="FPbRL scalarisation weight")
        self.weights[index] = weight
        self.wrapper.weight = weight

    def set_reward_function(self, reward_function: TransitionReward, weights: np.ndarray | None = None) -> None:
        """Switch the K-dim reward (a teacher joined), keeping PPO as it is (its policy does not depend on K).

        :param reward_function: the new reward
        :param weights: (1, K) new lambda; default uniform
        """
        self.reward_function = reward_function
        self.m = reward_function.reward_dim
        if len(self.objective_names) != self.m:
            self.objective_names = [str(j) for j in range(self.m)]
        new = np.full((1, self.m), 1.0 / self.m, dtype=np.float32) if weights is None else np.asarray(weights)
        self.storage.set_reward_function(reward_function)
        self.weights = new.astype(np.float32).reshape(1, self.m)
        self.wrapper.set_reward_function(reward_function, self.weights[0])
        self.archive = ParetoArchive(self.archive.max_size)

    # ------------------------------------------------------------------ training
    def train_turn(self, steps: int, callback: BaseCallback | None = None) -> bool:
        """PPO for at least ``steps`` env steps (whole rollouts), lambda refreshed at each rollout end; then evaluate.

        :param steps: env steps of this turn
        :param callback: SB3 callback for PPO's ``learn``
        :return: False if a callback asked to stop
        """
        callbacks: list[BaseCallback] = [self.refresh_callback] + ([] if callback is None else [callback])
        return self._single_learner_turn(self.members[0], steps, CallbackList(callbacks))

    # ------------------------------------------------------------------ persistence
    def save(self, directory: str | os.PathLike) -> None:
        """Write the PPO member as an SB3 zip (``member_0.zip``), ``population.json`` and ``archive.pt`` (the files of
        a MORL/D population of one).

        :param directory: target folder
        """
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        self.members[0].save(path / "member_0.zip")
        state = {
            "num_timesteps": self.num_timesteps,
            "current_member": self.current_member,
            "iteration": self.iteration,
            "weights": self.weights.tolist(),
            "member_timesteps": [int(self.members[0].num_timesteps)],
            "copied_size": 0,
        }
        write_atomically(path / "population.json", json.dumps(state, indent=2))
        torch_save_atomically(self.archive.entries, path / "archive.pt")

    def load_members(self, directory: str | os.PathLike) -> None:
        """Restore what :meth:`save` wrote: the PPO member (on the wrapper), counters, lambda, archive.

        :param directory: the folder
        """
        path = Path(directory)
        state: dict[str, Any] = json.loads((path / "population.json").read_text())
        old = self.members[0]
        loaded = PPO.load(path / "member_0.zip", env=self.wrapper, device=self.device)
        loaded._last_obs = None  # the env restarts: the next learn resets it
        loaded.set_logger(old.logger)
        self.members[0] = loaded
        self.num_timesteps = state["num_timesteps"]
        self.current_member = state["current_member"]
        self.iteration = state["iteration"]
        self.set_weight(0, np.asarray(state["weights"][0]))
        if (path / "archive.pt").exists():
            self.archive.entries = th.load(path / "archive.pt", weights_only=False)


__all__ = ["LEARNED_REWARD_KEY", "RefreshWeightCallback", "WelfarePPOPopulation", "WelfareRewardVecEnv", "ppo_batch_size"]
