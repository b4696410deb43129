"""Trajectory segments: fixed-length pieces of one stored episode, the unit that teachers compare."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class EpisodeStore(Protocol):
    """What a segment sampler needs from a replay buffer (``RelabelingReplayBuffer`` provides it)."""

    observations: np.ndarray  # (buffer_size, n_envs, *obs_shape)
    next_observations: np.ndarray  # (buffer_size, n_envs, *obs_shape)
    actions: np.ndarray  # (buffer_size, n_envs, action_dim)
    native_rewards: np.ndarray  # (buffer_size, n_envs, reward_dim)
    episode_ids: np.ndarray  # (buffer_size, n_envs)
    buffer_size: int
    n_envs: int
    pos: int
    full: bool


@dataclass
class SegmentBatch:
    """A batch of B segments of length H.

    ``native_rewards`` is the ground truth: scripted teachers and evaluation read it, learners never do
    (the preference datasets do not store it).

    :param observations: (B, H, obs_dim) states s_t
    :param actions: (B, H, action_dim) actions a_t
    :param next_observations: (B, H, obs_dim) states s_{t+1}
    :param native_rewards: (B, H, d) native vector rewards r(s_t, a_t), or None when unknown (real teachers)
    :param episode_ids: (B,) the episode each segment was cut from
    :param starts: (B,) chronological index of each segment's first transition in its buffer column
    :param env_indices: (B,) the buffer column (vectorised env) of each segment
    """

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    native_rewards: np.ndarray | None = None
    episode_ids: np.ndarray | None = None
    starts: np.ndarray | None = None
    env_indices: np.ndarray | None = None

    def __len__(self) -> int:
        return self.observations.shape[0]

    @property
    def length(self) -> int:
        """Segment length H."""
        return self.observations.shape[1]

    def __getitem__(self, index: np.ndarray | slice) -> SegmentBatch:
        def take(array: np.ndarray | None) -> np.ndarray | None:
            return None if array is None else array[index]

        return SegmentBatch(
            self.observations[index],
            self.actions[index],
            self.next_observations[index],
            take(self.native_rewards),
            take(self.episode_ids),
            take(self.starts),
            take(self.env_indices),
        )


def chronological_positions(store: EpisodeStore) -> np.ndarray:
    """Buffer positions of the stored transitions, oldest first (handles the circular wrap-around)."""
    if store.full:
        return np.concatenate([np.arange(store.pos, store.buffer_size), np.arange(0, store.pos)])
    return np.arange(store.pos)


def valid_segment_starts(store: EpisodeStore, segment_length: int) -> tuple[np.ndarray, np.ndarray]:
    """All (chronological start, env column) pairs whose H transitions lie inside one stored episode.

    A segment never crosses an episode boundary: episodes (or the stored part of an episode, after the circular buffer
    overwrote its beginning) shorter than H yield no segment at all.

    :param store: the replay buffer
    :param segment_length: H
    :return: ``(starts, env_indices)``, two int arrays of equal length
    """
    if segment_length < 1:
        raise ValueError(f"segment_length must be >= 1, got {segment_length}")
    positions = chronological_positions(store)
    n_stored = len(positions)
    if n_stored < segment_length:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    episode_ids = store.episode_ids[positions]  # (n_stored, n_envs), non-decreasing along axis 0 per column
    first = episode_ids[: n_stored - segment_length + 1]
    last = episode_ids[segment_length - 1 :]
    # Episode ids only grow along a column, so equal end points imply one episode throughout.
    starts, env_indices = np.nonzero(first == last)
    return starts.astype(np.int64), env_indices.astype(np.int64)


def longest_stored_episode(store: EpisodeStore) -> int:
    """Length of the longest (stored part of an) episode: what an error message needs when H is too long."""
    positions = chronological_positions(store)
    if len(positions) == 0:
        return 0
    best = 0
    for env in range(store.n_envs):
        _, counts = np.unique(store.episode_ids[positions, env], return_counts=True)
        best = max(best, int(counts.max()))
    return best


def gather_segments(store: EpisodeStore, starts: np.ndarray, env_indices: np.ndarray, segment_length: int) -> SegmentBatch:
    """Cut the segments that begin at the given chronological starts.

    :param store: the replay buffer
    :param starts: (B,) chronological indices from :func:`valid_segment_starts`
    :param env_indices: (B,) buffer columns
    :param segment_length: H
    """
    positions = chronological_positions(store)
    steps = positions[starts[:, None] + np.arange(segment_length)[None, :]]  # (B, H) buffer positions
    columns = env_indices[:, None]
    return SegmentBatch(
        observations=store.observations[steps, columns].astype(np.float32),
        actions=store.actions[steps, columns].astype(np.float32),
        next_observations=store.next_observations[steps, columns].astype(np.float32),
        native_rewards=store.native_rewards[steps, columns].astype(np.float32),
        episode_ids=store.episode_ids[steps[:, 0], env_indices],
        starts=starts,
        env_indices=env_indices,
    )


def sample_segments(store: EpisodeStore, n_segments: int, segment_length: int, rng: np.random.Generator) -> SegmentBatch:
    """Draw ``n_segments`` segments uniformly over all valid starts of the buffer.

    :param store: the replay buffer
    :param n_segments: B
    :param segment_length: H
    :param rng: the run's numpy generator
    :raises ValueError: when no stored episode holds H transitions
    """
    starts, env_indices = valid_segment_starts(store, segment_length)
    if len(starts) == 0:
        raise ValueError(
            f"segment_length={segment_length} is longer than every stored episode (longest: "
            f"{longest_stored_episode(store)} transitions); lower segment_length or collect longer episodes first"
        )
    choice = rng.integers(0, len(starts), size=n_segments)
    return gather_segments(store, starts[choice], env_indices[choice], segment_length)
