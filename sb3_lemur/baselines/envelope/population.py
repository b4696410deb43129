"""The Envelope population: one weight-conditioned :class:`~sb3_lemur.baselines.envelope.algorithm.EnvelopeQ` that
LEMUR's loop drives like a MORL/D population, its evaluation points reported through the shared front reporter."""

from __future__ import annotations

import json
import os
from dataclasses import fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecEnv

from sb3_lemur.atomic_io import torch_save_atomically, write_atomically
from sb3_lemur.baselines.envelope.algorithm import EnvelopeQ
from sb3_lemur.baselines.envelope.policies import check_discrete
from sb3_lemur.baselines.settings import EnvelopeConfig
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.reporting import FrontReporter
from sb3_lemur.morld.weights import initial_weights
from sb3_lemur.populations import PopulationBase
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import check_weight


class EnvelopeMember:
    """One evaluation point of an Envelope population: the shared network acting with a fixed weight.

    It offers what evaluation and LEMUR use of a member: ``policy`` (for ``evaluate_member`` / ``greedy_action``) and
    ``predict``.

    :param model: the Envelope algorithm
    :param weight: (d,) the evaluation weight
    """

    def __init__(self, model: EnvelopeQ, weight: np.ndarray):
        self.model = model
        self.policy = model.policy.with_weight(weight)

    @property
    def weight(self) -> np.ndarray:
        """The evaluation weight."""
        return self.policy.weight

    @property
    def num_timesteps(self) -> int:
        """Env steps of the shared algorithm."""
        return self.model.num_timesteps

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The greedy action under the member's weight (the policy is deterministic: ``deterministic`` is ignored)."""
        return self.policy.predict(observation, state, episode_start, deterministic=True)


class EnvelopePopulation(PopulationBase):
    """PbMORL's MORL stage on discrete actions: one :class:`EnvelopeQ` stands in for a MORL/D population.

    LEMUR's loop drives it like a :class:`MORLDPopulation`: ``train_turn`` lets the Envelope algorithm collect and train
    ``steps`` env steps on the shared buffer, then evaluates every *member* (the network acting with one of the
    ``pop_size`` fixed, evenly spread weights) and logs; ``report``, ``log``, ``evaluate`` and ``learn`` are the
    shared :class:`~sb3_lemur.populations.PopulationBase`'s. There is no PSA and no transfer: the weights never move,
    and one weight-conditioned network learns them all.

    :param env: training VecEnv (Discrete actions) of an MO env wrapped in ``LinearReward``
    :param reward_function: the d-dim vector reward (learned, or the Oracle's)
    :param eval_env: a separate, non-vectorised MO env for evaluation
    :param pop_size: number of evaluation weights (front points)
    :param storage: the shared buffer (e.g. the pre-training explorer's); created if None
    :param exchange_every: env steps per turn
    :param eval_episodes: deterministic episodes per member evaluation
    :param gamma: discount of the algorithm and of the discounted figures
    :param teacher_weights: (n_teachers, d) ground-truth teacher weights, for reporting only
    :param teacher_names: names of the teachers, for log keys
    :param ref_point: hypervolume reference point of the ground-truth teacher returns (one entry per teacher)
    :param objective_names: names of the d reward components
    :param envelope_kwargs: :class:`EnvelopeConfig` fields as a dict (``dataclasses.asdict(config.envelope)``)
    :param seed: run seed
    :param log_dir: folder of the SB3 loggers (population, and ``envelope/`` for the algorithm's own keys)
    :param log_formats: SB3 logger formats
    :param verbose: 0 or 1
    :param buffer_size: capacity of the buffer created when ``storage`` is None
    :param total_timesteps: the MORL budget, over which the exploration schedule runs (None: SB3's progress of each
        turn's ``learn`` call)
    :param device: torch device of the Envelope network
    """

    def __init__(
        self,
        env: VecEnv,
        reward_function: TransitionReward,
        eval_env: gym.Env,
        pop_size: int = 6,
        storage: RelabelingReplayBuffer | None = None,
        exchange_every: int = 10_000,
        eval_episodes: int = 1,
        gamma: float = 0.99,
        teacher_weights: np.ndarray | None = None,
        teacher_names: list[str] | None = None,
        ref_point: np.ndarray | None = None,
        objective_names: list[str] | None = None,
        envelope_kwargs: dict[str, Any] | None = None,
        seed: int = 0,
        log_dir: str | os.PathLike | None = None,
        log_formats: list[str] | None = None,
        verbose: int = 0,
        buffer_size: int = 1_000_000,
        total_timesteps: int | None = None,
        device: th.device | str = "auto",
    ):
        check_discrete(env)
        kwargs = dict(envelope_kwargs or {})
        valid = {f.name for f in fields(EnvelopeConfig)}
        unknown = sorted(set(kwargs) - valid)
        if unknown:
            raise ValueError(f"unknown envelope setting {unknown[0]!r}: valid keys are {', '.join(sorted(valid))}")
        front = FrontReporter(
            reward_function.reward_dim, eval_env, eval_episodes, gamma, seed, teacher_weights, teacher_names, ref_point,
            objective_names, log_dir, log_formats, verbose,
        )  # fmt: skip
        super().__init__(env, reward_function, front, pop_size, exchange_every, seed, verbose)
        # One network, fixed evaluation weights: no PSA, no transfer.
        self.weights = initial_weights(self.m, pop_size, seed=seed)

        if storage is None:
            storage = RelabelingReplayBuffer(buffer_size, env.observation_space, env.action_space, "cpu", env.num_envs)
        storage.set_reward_function(reward_function)
        self.storages = [storage]
        self.learning_starts = int(kwargs.get("learning_starts", 0))
        net_arch = kwargs.pop("net_arch", None)
        self.model = EnvelopeQ(
            "MlpPolicy", env, reward_dim=self.m, buffer_size=1, gamma=gamma, exploration_timesteps=total_timesteps,
            policy_kwargs={} if net_arch is None else dict(net_arch=list(net_arch)), seed=seed, device=device,
            verbose=0, **kwargs,
        )  # fmt: skip
        self.model.replay_buffer = storage
        self.model.set_logger(self._make_logger("envelope"))
        self.members: list[EnvelopeMember] = []
        self._build_members()

    def _build_members(self) -> None:
        self.members = [EnvelopeMember(self.model, weight) for weight in self.weights]

    # ------------------------------------------------------------------ structure
    def set_weight(self, index: int, weight: np.ndarray) -> None:
        """Move evaluation point ``index`` to a new weight (nothing is retrained: the network is weight-conditioned).

        :param index: member
        :param weight: (d,) on the simplex
        """
        weight = check_weight(weight, self.m, name=f"weight of member {index}")
        self.weights[index] = weight
        self.members[index].policy.weight = weight

    def set_reward_function(self, reward_function: TransitionReward, weights: np.ndarray | None = None) -> None:
        """Switch the vector reward (same dimension: the Q-network's outputs are sized for it).

        :param reward_function: the new d-dim vector reward
        :param weights: (pop_size, d) new evaluation weights; default: keep them
        """
        if reward_function.reward_dim != self.model.policy.reward_dim:
            raise ValueError(
                f"the Envelope network is built for {self.model.policy.reward_dim} objectives, the new reward has "
                f"{reward_function.reward_dim}: keep the reward's dimension (PbMORL's has one component per native objective)"
            )
        self.reward_function = reward_function
        for storage in self.storages:
            storage.set_reward_function(reward_function)
        if weights is not None:
            for index, weight in enumerate(np.asarray(weights)):
                self.set_weight(index, weight)
        self.archive = ParetoArchive(self.archive.max_size)

    # ------------------------------------------------------------------ training
    def train_turn(self, steps: int, callback: BaseCallback | None = None) -> bool:
        """The Envelope algorithm collects and trains for ``steps`` env steps, then every member is evaluated and logged.

        :param steps: env steps
        :param callback: SB3 callback for the algorithm's ``learn``
        :return: False if a callback asked to stop
        """
        if self.model._last_obs is None:
            # The env is about to be reset: close the stored episodes so that no segment spans the reset.
            self.storage.start_new_episodes()
        return self._single_learner_turn(self.model, steps, callback)

    # ------------------------------------------------------------------ persistence
    def save(self, directory: str | os.PathLike) -> None:
        """Write the algorithm as an SB3 zip (``envelope.zip``, no buffer), ``population.json`` and ``archive.pt``.

        :param directory: target folder
        """
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        self.model.save(path / "envelope.zip")
        state = {
            "num_timesteps": self.num_timesteps,
            "iteration": self.iteration,
            "weights": self.weights.tolist(),
            "envelope_timesteps": int(self.model.num_timesteps),
        }
        write_atomically(path / "population.json", json.dumps(state, indent=2))
        torch_save_atomically(self.archive.entries, path / "archive.pt")

    def load_members(self, directory: str | os.PathLike) -> None:
        """Restore what :meth:`save` wrote into this (identically configured) population.

        :param directory: the folder
        """
        path = Path(directory)
        state = json.loads((path / "population.json").read_text())
        logger: Logger = self.model.logger
        loaded = EnvelopeQ.load(path / "envelope.zip", env=self.env, device=self.model.device)
        loaded.replay_buffer = self.storage
        loaded.set_logger(logger)
        loaded._last_obs = None  # the env restarts: the next turn resets it
        self.model = loaded
        self.num_timesteps = state["num_timesteps"]
        self.iteration = state["iteration"]
        self.weights = np.asarray(state["weights"], dtype=np.float32)
        self._build_members()
        if (path / "archive.pt").exists():
            self.archive.entries = th.load(path / "archive.pt", weights_only=False)
