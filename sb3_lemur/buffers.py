"""RelabelingReplayBuffer: an SB3 replay buffer whose rewards come from reward models at sample time, and member views."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import VecNormalize

from sb3_lemur.delegation import Delegated
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import check_weight, scalarize

VECTOR_REWARD_KEY = "vector_reward"


class RelabelingReplayBuffer(ReplayBuffer):
    """Replay buffer that stores transitions and the native vector reward, and never hands a stored reward to a learner.

    ``sample()`` returns rewards computed by ``reward_function`` (learned reward models, or the Oracle's ground-truth
    teacher utilities) and scalarised with the sampling member's weight. Values are cached per transition with the
    reward version that produced them; only stale entries are recomputed, so a batch drawn after a reward-model update
    always reflects it. The native vector reward is read from ``info["vector_reward"]`` (MO-Gymnasium's
    ``LinearReward`` convention, since SB3 VecEnvs carry scalar rewards only) and is kept for teachers and evaluation:
    it reaches ``sample()`` only through a reward function that declares ``uses_ground_truth`` (the Oracle).

    The constructor keeps ``ReplayBuffer``'s signature, so any SB3 off-policy algorithm builds it from
    ``replay_buffer_class=RelabelingReplayBuffer`` and ``replay_buffer_kwargs``.

    :param buffer_size: Max number of transitions (over all envs)
    :param observation_space: Observation space
    :param action_space: Action space
    :param device: PyTorch device of the sampled tensors
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported (segments need ``next_observations``); must be False
    :param handle_timeout_termination: Handle timeout termination separately (as SB3)
    :param reward_function: the vector reward used at sample time; may be set later with ``set_reward_function``
    :param weight: the scalarisation weight of whoever samples through this object (m-dim, on the simplex);
        members of a population sample through ``view(weight)`` instead
    :param relabel: if False (the ablation), rewards are computed once at insertion with the model of that moment
    :param scalarization: ``"ws"`` (weighted sum) or ``"tchebycheff"``
    :param vector_reward_key: the ``info`` key holding the native vector reward
    """

    native_rewards: np.ndarray  # (buffer_size, n_envs, d) ground truth, for teachers and evaluation only
    episode_ids: np.ndarray  # (buffer_size, n_envs) int64, increasing along each column
    reward_cache: np.ndarray  # (buffer_size, n_envs, m) float32 learned vector rewards
    cache_versions: np.ndarray  # (buffer_size, n_envs) int64 reward version of each cache entry, -1 = none

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        reward_function: TransitionReward | None = None,
        weight: Sequence[float] | np.ndarray | None = None,
        relabel: bool = True,
        scalarization: str = "ws",
        vector_reward_key: str = VECTOR_REWARD_KEY,
    ):
        if optimize_memory_usage:
            raise ValueError("RelabelingReplayBuffer needs next_observations for segments: set optimize_memory_usage=False")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination)
        self.relabel = relabel
        self.scalarization = scalarization
        self.vector_reward_key = vector_reward_key
        self.native_rewards = np.zeros((self.buffer_size, self.n_envs, 0), dtype=np.float32)
        self.episode_ids = np.zeros((self.buffer_size, self.n_envs), dtype=np.int64)
        self.reward_cache = np.zeros((self.buffer_size, self.n_envs, 0), dtype=np.float32)
        self.cache_versions = np.full((self.buffer_size, self.n_envs), -1, dtype=np.int64)
        self._current_episode = np.arange(self.n_envs, dtype=np.int64)
        self._next_episode_id = self.n_envs
        self.reward_function: TransitionReward | None = None
        if reward_function is not None:
            self.set_reward_function(reward_function)
        self._weight: np.ndarray | None = None
        if weight is not None:
            self.weight = weight

    # ------------------------------------------------------------------ configuration
    @property
    def weight(self) -> np.ndarray | None:
        """The scalarisation weight used by ``sample()`` on this object."""
        return self._weight

    @weight.setter
    def weight(self, value: Sequence[float] | np.ndarray | None) -> None:
        if value is None:  # sampling from the storage itself needs a one-dimensional reward (members use views)
            self._weight = None
            return
        self._weight = check_weight(value, self.reward_dim_expected(), name="weight")

    def reward_dim_expected(self) -> int | None:
        """m, the length a sampling weight must have (None until a reward function is attached)."""
        return None if self.reward_function is None else self.reward_function.reward_dim

    @property
    def native_dim(self) -> int:
        """d, the length of the native vector reward (0 until the first ``add``)."""
        return self.native_rewards.shape[-1]

    def set_reward_function(self, reward_function: TransitionReward) -> None:
        """Attach (or replace) the reward used at sample time; cached values of another function are dropped.

        :param reward_function: the new vector reward
        """
        if not isinstance(reward_function, TransitionReward):
            raise TypeError(f"reward_function must be a TransitionReward, got {type(reward_function).__name__}")
        if reward_function is not self.reward_function and self.relabel:
            self.cache_versions.fill(-1)
        self.reward_function = reward_function
        self._resize_cache(reward_function.reward_dim)

    def view(self, weight: Sequence[float] | np.ndarray) -> MemberBufferView:
        """A member's window onto this storage: it holds a weight and shares every array.

        :param weight: the member's scalarisation weight (m-dim, on the simplex)
        """
        return MemberBufferView(self, weight)

    # ------------------------------------------------------------------ storage
    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        native = self._native_from_infos(infos)
        if self.native_dim == 0:
            self.native_rewards = np.zeros((self.buffer_size, self.n_envs, native.shape[1]), dtype=np.float32)
        elif native.shape[1] != self.native_dim:
            raise ValueError(f"info['{self.vector_reward_key}'] has length {native.shape[1]}, expected {self.native_dim}")
        pos = self.pos
        self.native_rewards[pos] = native
        self.episode_ids[pos] = self._current_episode
        self.cache_versions[pos] = -1
        # The env's scalar reward is never stored: a learner must not be able to read it.
        super().add(obs, next_obs, action, np.zeros(self.n_envs, dtype=np.float32), done, infos)
        if not self.relabel and self.reward_function is not None:
            self._fill_cache(np.full(self.n_envs, pos), np.arange(self.n_envs))
        finished = np.flatnonzero(np.asarray(done, dtype=bool).reshape(self.n_envs))
        if len(finished):
            self._current_episode[finished] = self._next_episode_id + np.arange(len(finished))
            self._next_episode_id += len(finished)

    def start_new_episodes(self) -> None:
        """Close every env column's current episode: the next transitions start new ones.

        Call it when the env is reset mid-episode (a population switching members), so that no segment joins two
        unrelated pieces of experience.
        """
        self._current_episode = self._next_episode_id + np.arange(self.n_envs, dtype=np.int64)
        self._next_episode_id += self.n_envs

    def reset(self) -> None:
        super().reset()
        self.episode_ids.fill(0)
        self.cache_versions.fill(-1)
        self._current_episode = np.arange(self.n_envs, dtype=np.int64)
        self._next_episode_id = self.n_envs

    def _native_from_infos(self, infos: list[dict[str, Any]]) -> np.ndarray:
        try:
            rows = [np.asarray(info[self.vector_reward_key], dtype=np.float32).reshape(-1) for info in infos]
        except KeyError:
            raise ValueError(
                f"the env reports no info['{self.vector_reward_key}']: wrap a MO-Gymnasium env with "
                "mo_gymnasium.wrappers.LinearReward (or sb3_lemur.make_vec_env) so that SB3 sees a scalar reward and "
                "the buffer sees the native vector"
            ) from None
        return np.stack(rows)

    # ------------------------------------------------------------------ relabelling
    def _resize_cache(self, reward_dim: int) -> None:
        if self.reward_cache.shape[-1] != reward_dim:
            self.reward_cache = np.zeros((self.buffer_size, self.n_envs, reward_dim), dtype=np.float32)
            self.cache_versions.fill(-1)

    def _evaluate(self, batch_inds: np.ndarray, env_inds: np.ndarray, member_weight: np.ndarray | None = None) -> th.Tensor:
        reward_function = self.reward_function
        assert reward_function is not None
        native = None
        if reward_function.uses_ground_truth:
            native = self.to_torch(self.native_rewards[batch_inds, env_inds])
        weights = None
        if reward_function.depends_on_weight:
            if member_weight is None:
                raise ValueError("this reward is conditioned on the member's weight: sample through a weighted view")
            weights = th.as_tensor(member_weight, dtype=th.float32, device=self.device)
        with th.no_grad():
            return reward_function(
                self.to_torch(self.observations[batch_inds, env_inds]),
                self.to_torch(self.actions[batch_inds, env_inds]),
                self.to_torch(self.next_observations[batch_inds, env_inds]),
                native_rewards=native,
                member_weights=weights,
            )

    def _fill_cache(self, batch_inds: np.ndarray, env_inds: np.ndarray) -> None:
        assert self.reward_function is not None
        self._resize_cache(self.reward_function.reward_dim)
        values = self._evaluate(batch_inds, env_inds)
        self.reward_cache[batch_inds, env_inds] = values.detach().cpu().numpy()
        self.cache_versions[batch_inds, env_inds] = self.reward_function.version

    def vector_rewards(
        self, batch_inds: np.ndarray, env_inds: np.ndarray, member_weight: np.ndarray | None = None
    ) -> th.Tensor:
        """Current m-dim vector rewards of the given transitions, recomputing only stale cache entries.

        :param batch_inds: buffer positions
        :param env_inds: buffer columns
        :param member_weight: needed only by a reward that is conditioned on the member's weight
        :return: (B, m) tensor on the buffer's device
        """
        reward_function = self.reward_function
        if reward_function is None:
            raise RuntimeError("RelabelingReplayBuffer has no reward function: call set_reward_function() first")
        if not self.relabel:
            # Fixed once computed; transitions stored before any reward function (or before a change of reward_dim
            # wiped the cache) have no value yet and get the current model's, instead of a silent 0.
            missing = self.cache_versions[batch_inds, env_inds] < 0
            if missing.any():
                self._fill_cache(batch_inds[missing], env_inds[missing])
            return self.to_torch(self.reward_cache[batch_inds, env_inds])
        if reward_function.depends_on_weight or not reward_function.cacheable:
            return self._evaluate(batch_inds, env_inds, member_weight)
        self._resize_cache(reward_function.reward_dim)
        stale = self.cache_versions[batch_inds, env_inds] != reward_function.version
        if stale.any():
            self._fill_cache(batch_inds[stale], env_inds[stale])
        return self.to_torch(self.reward_cache[batch_inds, env_inds])

    def relabel_all(self, chunk_size: int = 65536) -> None:
        """Recompute every stale cache entry now, in large batches (cheaper than doing it batch by batch later)."""
        reward_function = self.reward_function
        if reward_function is None or not self.relabel or not reward_function.cacheable or reward_function.depends_on_weight:
            return
        self._resize_cache(reward_function.reward_dim)
        upper = self.buffer_size if self.full else self.pos
        rows, cols = np.nonzero(self.cache_versions[:upper] != reward_function.version)
        for start in range(0, len(rows), chunk_size):
            self._fill_cache(rows[start : start + chunk_size], cols[start : start + chunk_size])

    # ------------------------------------------------------------------ sampling
    # SB3's ``sample`` draws the batch's rows and calls ``_get_samples``; the rewards are filled in there.
    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002  (as SB3)
        return self.samples_at(batch_inds, env_inds, self._weight, env)

    def sample_positions(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows and env columns of a uniform batch, drawn as SB3 draws them (from the global numpy generator, which
        ``set_random_seed`` seeds).

        :param batch_size: number of transitions
        :return: (batch_size,) rows, (batch_size,) columns
        """
        upper_bound = self.buffer_size if self.full else self.pos
        batch_inds = np.random.randint(0, upper_bound, size=batch_size)  # noqa: NPY002
        env_inds = np.random.randint(0, high=self.n_envs, size=(batch_size,))  # noqa: NPY002
        return batch_inds, env_inds

    def transitions_at(
        self, batch_inds: np.ndarray, env_inds: np.ndarray, env: VecNormalize | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """Observations, actions, next observations and dones (timeouts removed, (B, 1)) at the given positions, as
        tensors on the buffer's device.

        :param batch_inds: rows
        :param env_inds: env columns
        :param env: VecNormalize env whose observation statistics apply
        """
        dones = self.dones[batch_inds, env_inds] * (1 - self.timeouts[batch_inds, env_inds])
        observations = cast(np.ndarray, self._normalize_obs(self.observations[batch_inds, env_inds, :], env))
        next_observations = cast(np.ndarray, self._normalize_obs(self.next_observations[batch_inds, env_inds, :], env))
        return (
            self.to_torch(observations),
            self.to_torch(self.actions[batch_inds, env_inds, :]),
            self.to_torch(next_observations),
            self.to_torch(dones.reshape(-1, 1)),
        )

    def samples_at(
        self, batch_inds: np.ndarray, env_inds: np.ndarray, weight: np.ndarray | None, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        """The batch at the given positions, its rewards the current vector rewards scalarised with ``weight`` (then
        normalised by ``env``'s reward statistics, as SB3 does).

        :param batch_inds: rows
        :param env_inds: env columns
        :param weight: the member's weight (m,); None is allowed only for a one-dimensional reward
        :param env: VecNormalize env whose statistics apply
        """
        vector = self.vector_rewards(batch_inds, env_inds, weight)
        if weight is None:
            if vector.shape[1] != 1:
                raise ValueError(f"the reward has {vector.shape[1]} components: give the buffer (or its view) a weight")
            rewards = vector
        else:
            rewards = scalarize(vector, th.as_tensor(weight, dtype=th.float32, device=vector.device), self.scalarization)
        rewards = rewards.reshape(-1, 1).to(self.device, dtype=th.float32)
        if env is not None:
            rewards = self.to_torch(self._normalize_reward(rewards.cpu().numpy(), env)).float()
        observations, actions, next_observations, dones = self.transitions_at(batch_inds, env_inds, env)
        return ReplayBufferSamples(
            observations=observations, actions=actions, next_observations=next_observations, dones=dones, rewards=rewards
        )

    # ------------------------------------------------------------------ pickling (SB3 save/load_replay_buffer)
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # As HER drops its env: reward models are saved with the algorithm, not inside the buffer.
        state["reward_function"] = None
        if self.relabel:
            state["cache_versions"] = np.full_like(self.cache_versions, -1)
        return state


class MemberBufferView(ReplayBuffer):
    """One population member's view of a shared :class:`RelabelingReplayBuffer`: it holds a weight and nothing else.

    It is a ``ReplayBuffer`` (SB3 checks that): SB3's ``BaseBuffer`` initialiser records the storage's spaces, shapes,
    capacity and column count (no array is allocated), and everything that changes as the storage fills (its arrays,
    ``pos``, ``full``, the device) is read from the storage through the properties below, so no array is copied and
    every member sees every transition. ``add`` writes into the storage; ``sample`` is SB3's, drawing rows as SB3
    does, with :meth:`_get_samples` scalarising the storage's current vector rewards with this view's weight.

    :param storage: the shared buffer
    :param weight: the member's scalarisation weight
    """

    _bound = False  # True once the view is tied to its storage: from then on its counters cannot be written

    def __init__(self, storage: RelabelingReplayBuffer, weight: Sequence[float] | np.ndarray):
        self.storage = storage
        # ReplayBuffer's own initialiser would allocate a second storage: only BaseBuffer's is run.
        BaseBuffer.__init__(
            self, storage.buffer_size, storage.observation_space, storage.action_space, storage.device, storage.n_envs
        )
        self._bound = True
        self.weight = weight

    # ------------------------------------------------------------------ the member's weight
    @property
    def weight(self) -> np.ndarray:
        """The member's scalarisation weight; PSA moves it, the storage's cache stays valid."""
        return self._weight

    @weight.setter
    def weight(self, value: Sequence[float] | np.ndarray) -> None:
        self._weight = check_weight(value, self.storage.reward_dim_expected(), name="member weight")

    # ------------------------------------------------------------------ the storage's counters and device
    def _refuse(self, name: str) -> None:
        # BaseBuffer's initialiser writes the counters of an empty buffer; a view's are its storage's (which may hold
        # data already), so those writes are dropped, and any later one is a mistake.
        if self._bound:
            raise AttributeError(f"a member's buffer view cannot set the shared storage's {name!r}: set it on the storage")

    @property
    def pos(self) -> int:
        """The storage's next write position."""
        return self.storage.pos

    @pos.setter
    def pos(self, value: int) -> None:
        self._refuse("pos")

    @property
    def full(self) -> bool:
        """Whether the storage has wrapped around."""
        return self.storage.full

    @full.setter
    def full(self, value: bool) -> None:
        self._refuse("full")

    @property
    def device(self) -> th.device:
        """The storage's device (where sampled tensors are made)."""
        return self.storage.device

    @device.setter
    def device(self, value: th.device | str) -> None:
        # SB3's load_replay_buffer moves a loaded buffer to the algorithm's device: the storage is what samples.
        self.storage.device = get_device(value)

    # Read-only: the storage's settings and its arrays (shared, never copied).
    optimize_memory_usage = Delegated[bool]("storage", "Always False (segments need ``next_observations``).")
    handle_timeout_termination = Delegated[bool]("storage", "Whether timeouts are stored apart from terminations.")
    scalarization = Delegated[str]("storage", "The scalarisation of the vector reward (``ws`` or ``tchebycheff``).")
    reward_function = Delegated[TransitionReward | None]("storage", "The storage's vector reward.")
    observations = Delegated[np.ndarray]("storage", "``(buffer_size, n_envs, *obs_shape)`` observations.")
    next_observations = Delegated[np.ndarray]("storage", "``(buffer_size, n_envs, *obs_shape)`` next observations.")
    actions = Delegated[np.ndarray]("storage", "(buffer_size, n_envs, action_dim) actions.")
    rewards = Delegated[np.ndarray]("storage", "(buffer_size, n_envs) zeros: the env's scalar reward is never stored.")
    dones = Delegated[np.ndarray]("storage", "(buffer_size, n_envs) episode ends.")
    timeouts = Delegated[np.ndarray]("storage", "(buffer_size, n_envs) episode ends by truncation.")
    native_rewards = Delegated[np.ndarray]("storage", "(buffer_size, n_envs, d) ground truth, for teachers and evaluation.")
    episode_ids = Delegated[np.ndarray]("storage", "(buffer_size, n_envs) episode ids.")
    reward_cache = Delegated[np.ndarray]("storage", "(buffer_size, n_envs, m) cached learned vector rewards.")
    cache_versions = Delegated[np.ndarray]("storage", "(buffer_size, n_envs) reward version of each cache entry.")

    # ------------------------------------------------------------------ storage and sampling, through the storage
    def add(self, *args: Any, **kwargs: Any) -> None:
        self.storage.add(*args, **kwargs)

    def extend(self, *args: Any, **kwargs: Any) -> None:
        self.storage.extend(*args, **kwargs)

    def reset(self) -> None:
        self.storage.reset()

    def size(self) -> int:
        return self.storage.size()

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002  (as SB3)
        return self.storage.samples_at(batch_inds, env_inds, self._weight, env)

    def vector_rewards(
        self, batch_inds: np.ndarray, env_inds: np.ndarray, member_weight: np.ndarray | None = None
    ) -> th.Tensor:
        """The storage's :meth:`RelabelingReplayBuffer.vector_rewards`."""
        return self.storage.vector_rewards(batch_inds, env_inds, member_weight)

    def sample_positions(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """The storage's :meth:`RelabelingReplayBuffer.sample_positions`."""
        return self.storage.sample_positions(batch_size)

    def transitions_at(
        self, batch_inds: np.ndarray, env_inds: np.ndarray, env: VecNormalize | None = None
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """The storage's :meth:`RelabelingReplayBuffer.transitions_at`."""
        return self.storage.transitions_at(batch_inds, env_inds, env)
