"""MORLDPopulation: N SB3 SAC members over one relabelling buffer, trained in turns, with PSA and weight transfer."""

from __future__ import annotations

import copy
import json
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.vec_env import VecEnv

from sb3_lemur.atomic_io import torch_save_atomically, write_atomically
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.morld.archive import ParetoArchive
from sb3_lemur.morld.members import learner_state, load_learner_state, make_member
from sb3_lemur.morld.reporting import FrontReporter
from sb3_lemur.morld.weights import initial_weights, neighborhoods, psa_weight
from sb3_lemur.populations import PopulationBase, PopulationProgress
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import check_weight

WEIGHT_ADAPTATIONS = ("psa", None)


TRANSFER_RULES = ("morld", "dominated_full_state")


class MORLDPopulation(PopulationBase):
    """MORL/D (Felten et al., 2024) on Stable-Baselines3: a population of SAC members, one per scalarisation weight.

    Members are genuine SB3 algorithms (``SAC`` for Box actions, :class:`SACDiscrete` for Discrete ones) whose
    ``replay_buffer`` is a :class:`MemberBufferView` of one shared :class:`RelabelingReplayBuffer`: every member samples
    the same transitions, relabelled with the current vector reward and scalarised with its own weight. Training goes
    in turns: the selected member collects and trains for ``exchange_every`` steps (``learn(..., reset_num_timesteps=
    False)``), then every other member takes ``update_passes`` gradient steps on the shared buffer. After each turn all
    members are evaluated on a separate env; a Pareto archive keeps the non-dominated ones (policy parameters only),
    weight transfer follows ``transfer_rule`` (by default MORL/D's: during the first iteration, a member's actor is
    copied into its untrained neighbours; ``"dominated_full_state"`` gives a dominated member the full learner state
    of a dominating neighbour instead), and PSA moves each weight away from its nearest archive point.

    The algorithm's decisions (archive, transfer, PSA) use returns of the *learned* vector reward; ground-truth teacher
    utilities (``teacher_weights``) are computed for reporting only.

    :param env: training VecEnv of an MO env wrapped in ``LinearReward`` (``sb3_lemur.env_util.make_vec_env``)
    :param reward_function: the m-dim vector reward (learned models, or the Oracle's ground truth)
    :param eval_env: a separate, non-vectorised MO env for evaluation (vector rewards)
    :param pop_size: N
    :param buffer_size: capacity of the shared buffer (of each member's buffer when ``shared_buffer=False``)
    :param storage: an existing buffer to share (e.g. the pre-training explorer's); created if None
    :param exchange_every: environment steps per member turn
    :param update_passes: gradient steps each non-selected member takes after a turn
    :param neighborhood_size: neighbours (by weight distance) considered for transfer
    :param weight_adaptation: ``"psa"`` or None
    :param delta: PSA step
    :param transfer: transfer weights between neighbours as ``transfer_rule`` says (False: no transfer)
    :param shared_buffer: False gives each member its own storage (the ablation; pre-filled with a copy of
        ``storage``'s transitions when one is given)
    :param relabel: False computes rewards once at insertion (the ablation)
    :param transfer_rule: ``"morld"`` (default: MORL/D's, the trained member's actor to its untrained neighbours during
        the first iteration) or ``"dominated_full_state"`` (a dominating neighbour's full learner state to each
        dominated member after every turn), see :meth:`transfer_weights`
    :param scalarization: ``"ws"`` or ``"tchebycheff"``
    :param eval_episodes: deterministic episodes per member evaluation
    :param gamma: discount of the members and of the discounted figures
    :param teacher_weights: (m, d) ground-truth teacher weights, for reporting only
    :param teacher_names: names of the m objectives, for log keys
    :param ref_point: hypervolume reference point of the ground-truth teacher returns (one entry per teacher), for
        reporting
    :param objective_names: names of the m learned reward components (default: the teacher names)
    :param weight_init: ``"spread"`` (evenly over the simplex) or ``"mean"`` (every member at its centre: the
        Utilitarian baseline's arithmetic mean)
    :param member_kwargs: keyword arguments of every member (SB3 SAC hyperparameters); ``learning_starts`` counts
        transitions in the member's buffer (the shared one), not the member's own steps as in SB3
    :param seed: run seed; member i is seeded with seed + i
    :param log_dir: folder of the SB3 loggers (population and ``member_<i>/``); None logs to stdout only if verbose
    :param log_formats: SB3 logger formats, e.g. ``["stdout", "csv", "tensorboard"]``
    :param verbose: 0 or 1
    """

    def __init__(
        self,
        env: VecEnv,
        reward_function: TransitionReward,
        eval_env: gym.Env,
        pop_size: int = 6,
        buffer_size: int = 1_000_000,
        storage: RelabelingReplayBuffer | None = None,
        exchange_every: int = 10_000,
        update_passes: int = 10,
        neighborhood_size: int = 2,
        weight_adaptation: str | None = "psa",
        delta: float = 0.1,
        transfer: bool = True,
        shared_buffer: bool = True,
        relabel: bool = True,
        transfer_rule: str = "morld",
        scalarization: str = "ws",
        eval_episodes: int = 1,
        gamma: float = 0.99,
        teacher_weights: np.ndarray | None = None,
        teacher_names: list[str] | None = None,
        ref_point: np.ndarray | None = None,
        objective_names: list[str] | None = None,
        weight_init: str = "spread",
        member_kwargs: dict[str, Any] | None = None,
        seed: int = 0,
        log_dir: str | os.PathLike | None = None,
        log_formats: list[str] | None = None,
        verbose: int = 0,
    ):
        if weight_adaptation not in WEIGHT_ADAPTATIONS:
            raise ValueError(f"weight_adaptation {weight_adaptation!r} is unknown: use 'psa' or None")
        if transfer_rule not in TRANSFER_RULES:
            raise ValueError(f"transfer_rule {transfer_rule!r} is unknown: use one of {', '.join(TRANSFER_RULES)}")
        if weight_init not in ("spread", "mean"):
            raise ValueError(f"weight_init {weight_init!r} is unknown: use 'spread' or 'mean'")
        front = FrontReporter(
            reward_function.reward_dim, eval_env, eval_episodes, gamma, seed, teacher_weights, teacher_names, ref_point,
            objective_names, log_dir, log_formats, verbose,
        )  # fmt: skip
        super().__init__(env, reward_function, front, pop_size, exchange_every, seed, verbose)
        self.update_passes = update_passes
        self.neighborhood_size = neighborhood_size
        self.weight_adaptation = weight_adaptation
        self.delta = delta
        self.transfer = transfer
        self.transfer_rule = transfer_rule
        self.shared_buffer = shared_buffer
        self.weight_init = weight_init
        self.weights = self._initial_weights()

        if storage is None:
            storage = RelabelingReplayBuffer(
                buffer_size, env.observation_space, env.action_space, "cpu", env.num_envs,
                relabel=relabel, scalarization=scalarization,
            )  # fmt: skip
        storage.set_reward_function(reward_function)
        self.storages = [storage] if shared_buffer else [self._copy_storage(storage) for _ in range(pop_size)]
        # Without sharing, ``storage`` keeps the pre-training data and the members' copies grow apart from it.
        self.source_storage = storage
        self.copied_size = storage.size()
        kwargs = dict(member_kwargs or {})
        kwargs.setdefault("gamma", gamma)
        # SB3 counts learning_starts in a member's own steps; here it counts transitions in the shared buffer.
        self.learning_starts = int(kwargs.pop("learning_starts", 0))
        if kwargs.get("vector_critic"):
            kwargs["reward_dim"] = self.m
        self.members: list[Any] = []  # SB3 SAC or SACDiscrete (OffPolicyAlgorithm)
        for index in range(pop_size):
            member = make_member(
                env, buffer_size=1, seed=seed + index, verbose=0, learning_starts=self.learning_starts, **kwargs
            )
            member.replay_buffer = self.storage_of(index).view(self.weights[index])
            member.set_logger(self._make_logger(f"member_{index}"))
            self.members.append(member)

    # ------------------------------------------------------------------ structure
    def _initial_weights(self) -> np.ndarray:
        if self.weight_init == "mean":
            return np.full((self.pop_size, self.m), 1.0 / self.m, dtype=np.float32)
        return initial_weights(self.m, self.pop_size, seed=self.seed)

    def _copy_storage(self, storage: RelabelingReplayBuffer) -> RelabelingReplayBuffer:
        clone = copy.deepcopy(storage)  # __getstate__ drops the reward function
        clone.set_reward_function(self.reward_function)
        return clone

    def storage_of(self, index: int) -> RelabelingReplayBuffer:
        """The buffer storage member ``index`` samples from."""
        return self.storages[0] if self.shared_buffer else self.storages[index]

    def collected_store(self) -> Any:
        """What queries are cut from: the shared storage, or without sharing the pre-training data once plus what each
        member collected in its own storage (a :class:`~sb3_lemur.morld.collected.UnionEpisodeStore` snapshot)."""
        if self.shared_buffer:
            return self.storages[0]
        from sb3_lemur.morld.collected import UnionEpisodeStore, added_positions
        from sb3_lemur.preferences.segments import chronological_positions

        source = self.source_storage
        parts = [(source, chronological_positions(source)[: self.copied_size])]
        parts += [(storage, added_positions(storage, self.copied_size)) for storage in self.storages]
        return UnionEpisodeStore(parts)

    def set_weight(self, index: int, weight: np.ndarray) -> None:
        """Give member ``index`` a new weight (its buffer view's weight too; no cache is invalidated).

        :param index: member
        :param weight: (m,) on the simplex
        """
        weight = check_weight(weight, self.m, name=f"weight of member {index}")
        self.weights[index] = weight
        self.members[index].replay_buffer.weight = weight

    def set_reward_function(self, reward_function: TransitionReward, weights: np.ndarray | None = None) -> None:
        """Switch the vector reward (e.g. after a teacher was added and m grew), keeping the members as they are.

        :param reward_function: the new vector reward
        :param weights: (N, m_new) new member weights; default: evenly spread for the new m
        """
        self.reward_function = reward_function
        self.m = reward_function.reward_dim
        if len(self.objective_names) != self.m:
            self.objective_names = [str(j) for j in range(self.m)]
        new_weights = self._initial_weights() if weights is None else np.asarray(weights)
        for storage in self.storages:
            storage.set_reward_function(reward_function)
        self.weights = np.zeros((self.pop_size, self.m), dtype=np.float32)
        for member in self.members:
            if hasattr(member, "set_reward_dim"):
                member.set_reward_dim(self.m)  # vector critics grow an output per new objective
        for index in range(self.pop_size):
            self.set_weight(index, new_weights[index])
        self.archive = ParetoArchive(self.archive.max_size)

    # ------------------------------------------------------------------ training
    def train_turn(self, steps: int, callback: BaseCallback | None = None) -> bool:
        """One MORL/D iteration: the selected member trains, the others update, then evaluate, transfer and adapt.

        :param steps: environment steps of the selected member
        :param callback: SB3 callback for the member's ``learn``
        :return: False if a callback asked to stop (the turn is then left unfinished: no evaluation, no transfer or
            PSA, the same member next; a call with the remaining steps finishes it)
        """
        index = self.current_member
        start = time.perf_counter()
        collected = self._collect_and_train(index, steps, callback)
        self.num_timesteps += collected
        self.train_seconds += time.perf_counter() - start
        if collected < steps:  # a callback stopped the turn: the next call finishes it with the same member
            return False
        self.evaluate()
        if self.transfer:
            self.transfer_weights(index)
        if self.weight_adaptation == "psa":
            self.adapt_weights()
        self.current_member = (index + 1) % self.pop_size
        if self.current_member == 0:
            self.iteration += 1
        self.log()
        return collected >= steps

    def _collect_and_train(self, index: int, steps: int, callback: BaseCallback | None) -> int:
        """The training part of a turn (the engine): member ``index`` collects and trains for ``steps`` env steps, then
        every other member takes ``update_passes`` gradient steps on the shared buffer.

        :param index: the selected member
        :param steps: environment steps
        :param callback: SB3 callback for the member's ``learn``
        :return: environment steps collected
        """
        member = self.members[index]
        # The shared env is reset for the new member: close the stored episodes so no segment spans the switch.
        self.storage_of(index).start_new_episodes()
        member._last_obs = None
        before = member.num_timesteps
        member.learning_starts = max(0, before + self.learning_starts - self.storage_of(index).size())
        member.learn(steps, callback=callback, reset_num_timesteps=False, progress_bar=False)
        if member.num_timesteps - before < steps:
            return member.num_timesteps - before  # stopped early: the others update when the turn is finished
        self._update_waiting_members(index)
        return member.num_timesteps - before

    def _update_waiting_members(self, index: int) -> None:
        """After member ``index``'s turn, every other member takes ``update_passes`` gradient steps on its storage,
        once that storage holds ``learning_starts`` transitions.

        :param index: the member whose turn just ended
        """
        for other_index, other in enumerate(self.members):
            storage = self.storage_of(other_index)
            ready = storage.size() * storage.n_envs >= max(1, self.learning_starts)
            if other_index != index and self.update_passes > 0 and ready:
                other.train(gradient_steps=self.update_passes, batch_size=other.batch_size)

    def refresh_archive(self) -> int:
        """Rescore the Pareto archive under the current vector reward (call it after every reward-model update), so
        that PSA compares members with archived policies under the same rewards.

        :return: the entries kept
        """
        return self.front.refresh_archive(self.reward_function)

    def rewards_updated(self, relabel_all: bool) -> None:
        """The reward models were refitted: PSA's archive is rescored under the new rewards (so it compares members with
        archived policies under the same rewards), and every storage is relabelled now if ``relabel_all``.

        :param relabel_all: recompute every stale cached reward now instead of at sample time
        """
        if self.weight_adaptation == "psa":
            self.refresh_archive()
        if relabel_all:
            self.relabel_all()

    def transfer_weights(self, last_trained: int | None = None) -> list[tuple[int, int]]:
        """Weight transfer between neighbours, by ``transfer_rule``.

        ``"morld"`` (MORL/D as published, morl-baselines' ``MORLD``): during the first iteration only, after member i's
        turn, its actor (policy network) is copied into each neighbour not trained yet (index > i), whose actor
        optimiser restarts; critics, targets and entropy coefficients stay. ``"dominated_full_state"``: after every
        turn, each member dominated by a neighbour (on learned returns) receives the full learner state of the
        dominating neighbour that is best under its own weight.

        :param last_trained: the member whose turn just ended (``"morld"``; default: the current member)
        :return: the (source, target) pairs
        """
        if self.transfer_rule == "morld":
            return self._transfer_actor_to_untrained_neighbours(self.current_member if last_trained is None else last_trained)
        return self._transfer_full_state_to_dominated()

    def _transfer_actor_to_untrained_neighbours(self, source: int) -> list[tuple[int, int]]:
        if self.iteration > 0:
            return []
        groups = neighborhoods(self.weights, self.neighborhood_size)
        pairs = [(source, int(target)) for target in groups[source] if target > source]
        actor = self.members[source].actor
        for _, target in pairs:
            member = self.members[target]
            member.actor.load_state_dict(actor.state_dict())
            optimizer = member.actor.optimizer
            member.actor.optimizer = type(optimizer)(member.actor.parameters(), **optimizer.defaults)
        return pairs

    def _transfer_full_state_to_dominated(self) -> list[tuple[int, int]]:
        """Sources are snapshotted before any copy, so one round never chains transfers."""
        points = self.learned_front()
        groups = neighborhoods(self.weights, self.neighborhood_size)
        pairs = []
        for target, neighbours in enumerate(groups):
            dominating = [j for j in neighbours if np.all(points[j] >= points[target]) and np.any(points[j] > points[target])]
            if dominating:
                # The neighbour that is best under the target's own weight.
                best = max(dominating, key=lambda j: float(points[j] @ self.weights[target]))
                pairs.append((int(best), target))
        snapshots = {source: learner_state(self.members[source]) for source, _ in pairs}
        for source, target in pairs:
            load_learner_state(self.members[target], snapshots[source])
        return pairs

    def adapt_weights(self) -> None:
        """PSA: move each member's weight away from its nearest archive point."""
        archive_points = self.archive.evaluations
        for index, evaluation in enumerate(self.evaluations):
            self.set_weight(index, psa_weight(self.weights[index], evaluation.learned_discounted, archive_points, self.delta))

    # ------------------------------------------------------------------ persistence
    def save(self, directory: str | os.PathLike) -> None:
        """Write the members as SB3 zips (``member_<i>.zip``, no buffer) and ``population.json`` / ``archive.pt``.

        The shared buffer is saved separately (``save_buffer``): it is large and changes every step.

        :param directory: target folder
        """
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        for index, member in enumerate(self.members):
            member.save(path / f"member_{index}.zip")
        state = {
            "num_timesteps": self.num_timesteps,
            "current_member": self.current_member,
            "iteration": self.iteration,
            "weights": self.weights.tolist(),
            "member_timesteps": [int(m.num_timesteps) for m in self.members],
            "copied_size": self.copied_size,
        }
        write_atomically(path / "population.json", json.dumps(state, indent=2))
        if not self.shared_buffer:  # the members' own storages (the shared one is saved by its owner)
            for index, storage in enumerate(self.storages):
                save_to_pkl(path / f"storage_{index}.pkl", storage)
        torch_save_atomically(self.archive.entries, path / "archive.pt")

    def load_members(self, directory: str | os.PathLike) -> None:
        """Restore what :meth:`save` wrote into this (identically configured) population.

        :param directory: the folder
        """
        path = Path(directory)
        state = json.loads((path / "population.json").read_text())
        self.copied_size = int(state.get("copied_size", self.copied_size))
        saved = all((path / f"storage_{i}.pkl").exists() for i in range(self.pop_size))
        if not self.shared_buffer and saved:
            for index in range(self.pop_size):
                storage: RelabelingReplayBuffer = load_from_pkl(path / f"storage_{index}.pkl")
                storage.device = self.storages[index].device
                storage.set_reward_function(self.reward_function)
                self.storages[index] = storage
                self.members[index].replay_buffer = storage.view(self.weights[index])
        for index, member in enumerate(self.members):
            # SB3's load restores what set_parameters would miss (log_ent_coef, counters); the buffer view is ours.
            loaded = type(member).load(path / f"member_{index}.zip", env=self.env, device=member.device)
            loaded.replay_buffer = member.replay_buffer
            loaded.set_logger(member.logger)
            self.members[index] = loaded
        self.num_timesteps = state["num_timesteps"]
        self.current_member = state["current_member"]
        self.iteration = state["iteration"]
        for index, weight in enumerate(state["weights"]):
            self.set_weight(index, np.asarray(weight))
        if (path / "archive.pt").exists():
            self.archive.entries = th.load(path / "archive.pt", weights_only=False)


__all__ = ["TRANSFER_RULES", "WEIGHT_ADAPTATIONS", "MORLDPopulation", "PopulationProgress"]
