"""Trajectory segments: fixed-length pieces of one stored episode, the unit that teachers compare.

An episode that ends in **termination** (the env's ``terminated``: a fall, a crash) may end a segment early: the
segment's remaining steps are padded with the *absorbing state* (Kostrikov et al., 2019, "Discriminator-Actor-Critic"),
marked per step in :attr:`SegmentBatch.absorbing`, so that teachers compare "fell after k steps" with "kept going".
Padded steps hold zeros in ``observations``, ``actions``, ``next_observations`` and ``native_rewards`` (the native
reward of the absorbing state is zero: nothing happens after the episode ended). Truncation (a time limit, a member
switch that closes an episode) is not termination: it is never padded, and no segment ever crosses into the next
episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class EpisodeStore(Protocol):
    """What a segment sampler needs from a replay buffer (``RelabelingReplayBuffer`` provides it)."""

    observations: np.ndarray  # (buffer_size, n_envs, *obs_shape)
    next_observations: np.ndarray  # (buffer_size, n_envs, *obs_shape)
    actions: np.ndarray  # (buffer_size, n_envs, action_dim)
    native_rewards: np.ndarray  # (buffer_size, n_envs, native_dim)
    episode_ids: np.ndarray  # (buffer_size, n_envs)
    dones: np.ndarray  # (buffer_size, n_envs) 1 where the episode ended (terminated or truncated), as SB3 stores it
    timeouts: np.ndarray  # (buffer_size, n_envs) 1 where it ended by truncation (SB3's handle_timeout_termination)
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
    :param absorbing: (B, H) bool, True for the padded steps after a termination (the absorbing state; their arrays
        hold zeros), or None when no step is padded. A labelling UI shows these steps as "episode over".
    """

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    native_rewards: np.ndarray | None = None
    episode_ids: np.ndarray | None = None
    starts: np.ndarray | None = None
    env_indices: np.ndarray | None = None
    absorbing: np.ndarray | None = None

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
            take(self.absorbing),
        )

    @property
    def absorbing_mask(self) -> np.ndarray:
        """(B, H) bool mask of the padded (absorbing) steps, all False when none is padded."""
        if self.absorbing is None:
            return np.zeros(self.observations.shape[:2], dtype=bool)
        return np.asarray(self.absorbing, dtype=bool)


def chronological_positions(store: EpisodeStore) -> np.ndarray:
    """Buffer positions of the stored transitions, oldest first (handles the circular wrap-around)."""
    if store.full:
        return np.concatenate([np.arange(store.pos, store.buffer_size), np.arange(0, store.pos)])
    return np.arange(store.pos)


def episode_ends(store: EpisodeStore) -> tuple[np.ndarray, np.ndarray]:
    """For every stored transition, where its (stored part of the) episode ends and whether it ended in termination.

    :param store: the replay buffer
    :return: ``(ends, terminated)``, (n_stored, n_envs): the chronological index of the episode's last stored transition,
        and True where that transition is a termination (done and not a timeout). The episode still running at the end of
        the buffer is not terminated.
    """
    positions = chronological_positions(store)
    n_stored = len(positions)
    episode_ids = store.episode_ids[positions]
    last = np.ones((n_stored, store.n_envs), dtype=bool)
    last[:-1] = episode_ids[1:] != episode_ids[:-1]
    index = np.where(last, np.arange(n_stored)[:, None], n_stored)
    ends = np.minimum.accumulate(index[::-1], axis=0)[::-1]
    timeouts = getattr(store, "timeouts", None)
    done = np.asarray(store.dones[positions], dtype=bool)
    if timeouts is not None:
        done &= ~np.asarray(timeouts[positions], dtype=bool)
    terminated = np.take_along_axis(done, ends, axis=0) if n_stored else done
    return ends.astype(np.int64), terminated


def valid_segment_starts(
    store: EpisodeStore, segment_length: int, pad_terminations: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """All (chronological start, env column) pairs that begin a valid segment of H steps.

    A segment never crosses an episode boundary. Its H transitions lie inside one stored episode, or, with
    ``pad_terminations``, it starts inside an episode that ended in termination and runs past the terminal step (the
    rest is padded with the absorbing state by :func:`gather_segments`), so an episode shorter than H that terminated
    yields segments too. Episodes (or the stored part of an episode) shorter than H that were truncated or are still
    running yield none.

    :param store: the replay buffer
    :param segment_length: H
    :param pad_terminations: allow segments that end in termination (padded); False keeps only full segments
    :return: ``(starts, env_indices)``, two int arrays of equal length
    """
    if segment_length < 1:
        raise ValueError(f"segment_length must be >= 1, got {segment_length}")
    n_stored = len(chronological_positions(store))
    if n_stored == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    ends, terminated = episode_ends(store)
    full = np.arange(n_stored)[:, None] + segment_length - 1 <= ends
    valid = full | terminated if pad_terminations else full
    starts, env_indices = np.nonzero(valid)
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
    """Cut the segments that begin at the given chronological starts; steps past a termination are absorbing (zeros).

    :param store: the replay buffer
    :param starts: (B,) chronological indices from :func:`valid_segment_starts`
    :param env_indices: (B,) buffer columns
    :param segment_length: H
    :raises ValueError: when a segment would run past an episode that did not terminate
    """
    positions = chronological_positions(store)
    ends, terminated = episode_ends(store)
    offsets = starts[:, None] + np.arange(segment_length)[None, :]  # (B, H) chronological indices
    episode_end = ends[starts, env_indices][:, None]
    absorbing = offsets > episode_end
    padded = absorbing.any(axis=1)
    if np.any(padded & ~terminated[starts, env_indices]):
        raise ValueError("a segment would cross an episode boundary that is not a termination: use valid_segment_starts")
    steps = positions[np.minimum(offsets, episode_end)]  # (B, H) buffer positions, clamped inside the episode
    columns = env_indices[:, None]
    keep = (~absorbing)[..., None]

    def cut(array: np.ndarray) -> np.ndarray:
        return np.where(keep, array[steps, columns], 0).astype(np.float32)

    return SegmentBatch(
        observations=cut(store.observations),
        actions=cut(store.actions),
        next_observations=cut(store.next_observations),
        native_rewards=cut(store.native_rewards),
        episode_ids=store.episode_ids[steps[:, 0], env_indices],
        starts=starts,
        env_indices=env_indices,
        absorbing=absorbing,
    )


def _choose_rows(
    store: EpisodeStore,
    starts: np.ndarray,
    env_indices: np.ndarray,
    n_segments: int,
    segment_length: int,
    rng: np.random.Generator,
    pad_terminations: bool,
    max_padded_share: float | None,
) -> np.ndarray:
    """Indices into ``starts`` of ``n_segments`` uniform draws, padded ones capped at ``max_padded_share``."""
    choice = rng.integers(0, len(starts), size=n_segments)
    if pad_terminations and max_padded_share is not None:
        ends, _ = episode_ends(store)
        padded = starts + segment_length - 1 > ends[starts, env_indices]
        share = float(padded.mean())
        if 0.0 < share < 1.0 and share > max_padded_share:
            padded_rows, full_rows = np.flatnonzero(padded), np.flatnonzero(~padded)
            from_padded = rng.random(n_segments) < max_padded_share
            choice = np.where(
                from_padded,
                padded_rows[rng.integers(0, len(padded_rows), n_segments)],
                full_rows[rng.integers(0, len(full_rows), n_segments)],
            )
    return choice


def sample_segments(
    store: EpisodeStore,
    n_segments: int,
    segment_length: int,
    rng: np.random.Generator,
    pad_terminations: bool = True,
    max_padded_share: float | None = None,
    recent_window: int | None = None,
    recent_share: float = 1.0,
) -> SegmentBatch:
    """Draw ``n_segments`` segments uniformly over all valid starts of the buffer, or partly over its most recent part.

    With ``max_padded_share`` q, each segment is padded (ends in a termination) with probability min(p, q), p the
    share of padded segments among all valid ones, and is drawn uniformly within its kind: the uniform draw when
    p <= q, fewer padded segments otherwise.

    With ``recent_window`` N, each segment starts within the N most recently stored transitions with probability
    ``recent_share`` (the data of the current policies: policy-aligned queries) and anywhere in the buffer otherwise.
    N counts transitions over all env columns: with n_envs columns (the batched engine's buffer) the window is the last
    ``ceil(N / n_envs)`` rows of every column;
    the two kinds are shuffled together, so a pair may mix them. When no valid segment starts in the window (a window
    shorter than H at the end of an episode), the whole buffer is used.

    :param store: the replay buffer
    :param n_segments: B
    :param segment_length: H
    :param rng: the run's numpy generator
    :param pad_terminations: allow segments that end in termination, padded with the absorbing state
    :param max_padded_share: at most this expected share of the segments is padded (None: no cap)
    :param recent_window: N, the most recent transitions (over all env columns) that recent segments start in (None: none)
    :param recent_share: the expected share of segments drawn from the window (with ``recent_window``)
    :raises ValueError: when no valid segment exists (no stored episode holds H transitions or terminated)
    """
    starts, env_indices = valid_segment_starts(store, segment_length, pad_terminations)
    if len(starts) == 0:
        raise ValueError(
            f"segment_length={segment_length} is longer than every stored episode (longest: "
            f"{longest_stored_episode(store)} transitions) and none ended in termination; lower segment_length or "
            "collect longer episodes first"
        )
    if recent_window is not None and recent_window < 1:
        raise ValueError(f"recent_window is a number of transitions >= 1 (or None), got {recent_window}")
    if not 0.0 <= recent_share <= 1.0:
        raise ValueError(f"recent_share is a share in [0, 1], got {recent_share}")
    draw = (segment_length, rng, pad_terminations, max_padded_share)
    window_rows = None if recent_window is None else -(-recent_window // store.n_envs)  # rows hold n_envs transitions
    recent = None if window_rows is None else starts >= len(chronological_positions(store)) - window_rows
    if recent is None or recent_share == 0.0 or not recent.any():
        choice = _choose_rows(store, starts, env_indices, n_segments, *draw)
    else:
        n_recent = n_segments if recent_share == 1.0 else int(rng.binomial(n_segments, recent_share))
        rows = np.flatnonzero(recent)
        from_recent = rows[_choose_rows(store, starts[rows], env_indices[rows], n_recent, *draw)]
        from_all = _choose_rows(store, starts, env_indices, n_segments - n_recent, *draw)
        choice = rng.permutation(np.concatenate([from_recent, from_all]))
    return gather_segments(store, starts[choice], env_indices[choice], segment_length)
