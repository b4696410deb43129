"""Segments: H consecutive transitions of one stored episode, drawn uniformly, wrap-around of the buffer included."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_vec_env
from sb3_lemur.envs import TWO_GOAL_POINT_ID
from sb3_lemur.preferences.segments import (
    chronological_positions,
    longest_stored_episode,
    sample_segments,
    valid_segment_starts,
)


def brute_force_starts(buffer, segment_length: int) -> set[tuple[int, int]]:
    """Valid (chronological start, column) pairs, read from the episode uid written in the observations."""
    positions = chronological_positions(buffer)
    valid = set()
    for env in range(buffer.n_envs):
        uids = buffer.observations[positions, env, 0]
        steps = buffer.observations[positions, env, 1]
        for start in range(len(positions) - segment_length + 1):
            window_uids = uids[start : start + segment_length]
            window_steps = steps[start : start + segment_length]
            if np.all(window_uids == window_uids[0]) and np.all(np.diff(window_steps) == 1):
                valid.add((start, env))
    return valid


def assert_segments_are_whole(buffer, batch, segment_length: int) -> None:
    """Each segment: one episode (uid in the obs and the buffer's episode id), consecutive steps, matching rewards."""
    assert batch.observations.shape == (len(batch), segment_length, 2)
    uids, steps = batch.observations[..., 0], batch.observations[..., 1]
    np.testing.assert_array_equal(uids, uids[:, :1].repeat(segment_length, axis=1))
    np.testing.assert_array_equal(np.diff(steps, axis=1), np.ones((len(batch), segment_length - 1)))
    np.testing.assert_array_equal(batch.next_observations[:, :-1], batch.observations[:, 1:])
    np.testing.assert_array_equal(batch.native_rewards, batch.observations)
    np.testing.assert_array_equal(batch.actions[..., 0], steps)
    np.testing.assert_array_equal(batch.actions[..., 1], batch.env_indices[:, None].repeat(segment_length, axis=1))
    positions = chronological_positions(buffer)
    steps_positions = positions[batch.starts[:, None] + np.arange(segment_length)]
    ids = buffer.episode_ids[steps_positions, batch.env_indices[:, None]]
    np.testing.assert_array_equal(ids, ids[:, :1].repeat(segment_length, axis=1))
    np.testing.assert_array_equal(batch.episode_ids, ids[:, 0])


@pytest.mark.parametrize(
    "buffer_size, n_envs, lengths, n_steps, segment_length",
    [
        (200, 1, [3, 8, 2, 5, 12, 4], None, 4),  # not full, short episodes mixed in
        (10, 1, [6, 5, 3], None, 3),  # wrapped: the first episode's head was overwritten
        (10, 1, [4, 8], 12, 4),  # wrapped: the second episode straddles the physical end of the arrays
        (40, 2, [[5, 3, 9], [7, 2]], 20, 3),  # two columns, not full
        (24, 2, [[5, 3, 9], [7, 2, 11]], 37, 4),  # two columns (12 rows each), wrapped
    ],
)
def test_segments_lie_inside_one_episode(make_buffer, fill, buffer_size, n_envs, lengths, n_steps, segment_length):
    buffer = make_buffer(buffer_size, n_envs=n_envs)
    fill(buffer, lengths, n_steps)
    expected = brute_force_starts(buffer, segment_length)
    assert expected, "the case must have at least one valid segment"
    starts, env_indices = valid_segment_starts(buffer, segment_length)
    assert set(zip(starts.tolist(), env_indices.tolist())) == expected
    assert len(starts) == len(expected)
    batch = sample_segments(buffer, 500, segment_length, np.random.default_rng(0))
    assert_segments_are_whole(buffer, batch, segment_length)


def test_episodes_shorter_than_the_segment_yield_nothing(make_buffer, fill):
    buffer = make_buffer(100)
    fill(buffer, [3, 8, 2, 5])
    starts, _ = valid_segment_starts(buffer, 4)
    # 8 - 4 + 1 starts in the second episode, 5 - 4 + 1 in the fourth, none in the episodes of 3 and 2 steps.
    assert len(starts) == 5 + 2
    batch = sample_segments(buffer, 300, 4, np.random.default_rng(1))
    assert set(np.unique(batch.observations[:, 0, 0]).tolist()) == {1.0, 3.0}


def test_stored_tail_of_an_overwritten_episode(make_buffer, fill):
    buffer = make_buffer(10)
    fill(buffer, [6, 5, 3])  # 14 steps in 10 rows: episode 0 keeps only its steps 4, 5
    assert buffer.full and buffer.pos == 4
    # Episode 0 is 6 steps long but only 2 of them remain, fewer than H = 3: it must not give a segment.
    tail_rows = buffer.observations[:, 0, 0] == 0
    np.testing.assert_array_equal(buffer.observations[tail_rows, 0, 1], [4, 5])
    starts, _ = valid_segment_starts(buffer, 3)
    batch = sample_segments(buffer, 200, 3, np.random.default_rng(2))
    assert_segments_are_whole(buffer, batch, 3)
    assert 0.0 not in batch.observations[:, 0, 0]
    assert len(starts) == (5 - 3 + 1) + (3 - 3 + 1)
    # With H = 2 the tail is long enough, and exactly one segment comes from it: steps 4 and 5.
    batch = sample_segments(buffer, 400, 2, np.random.default_rng(3))
    assert_segments_are_whole(buffer, batch, 2)
    tail_segments = batch.observations[batch.observations[:, 0, 0] == 0]
    assert len(tail_segments) > 0
    np.testing.assert_array_equal(np.unique(tail_segments[:, :, 1], axis=0), [[4, 5]])


def test_segment_across_the_physical_end_of_the_arrays(make_buffer, fill):
    buffer = make_buffer(10)
    fill(buffer, [4, 8], n_steps=12)  # episode 1 occupies rows 4..9 then 0, 1
    batch = sample_segments(buffer, 400, 6, np.random.default_rng(4))
    assert_segments_are_whole(buffer, batch, 6)
    np.testing.assert_array_equal(np.unique(batch.observations[:, 0, 1]), [0, 1, 2])
    assert np.all(batch.observations[:, 0, 0] == 1)


def test_segment_longer_than_every_episode_is_a_value_error(make_buffer, fill):
    buffer = make_buffer(50)
    fill(buffer, [3, 7, 5])
    assert longest_stored_episode(buffer) == 7
    assert len(sample_segments(buffer, 5, 7, np.random.default_rng(0))) == 5
    with pytest.raises(ValueError, match=r"segment_length=8.*longest: 7"):
        sample_segments(buffer, 5, 8, np.random.default_rng(0))


def test_longest_episode_counts_only_the_stored_part(make_buffer, fill):
    buffer = make_buffer(10)
    fill(buffer, [9, 3, 2], n_steps=14)  # episode 0 keeps 5 of its 9 steps
    assert longest_stored_episode(buffer) == 5
    with pytest.raises(ValueError, match=r"segment_length=6.*longest: 5"):
        sample_segments(buffer, 1, 6, np.random.default_rng(0))


def test_empty_or_too_small_buffer_and_bad_length(make_buffer, fill):
    buffer = make_buffer(20)
    with pytest.raises(ValueError, match="segment_length"):
        sample_segments(buffer, 1, 3, np.random.default_rng(0))
    fill(buffer, [2])
    assert len(valid_segment_starts(buffer, 3)[0]) == 0
    with pytest.raises(ValueError, match=r"segment_length must be >= 1"):
        valid_segment_starts(buffer, 0)


def test_every_valid_start_is_drawn_uniformly(make_buffer, fill):
    buffer = make_buffer(24, n_envs=2)
    fill(buffer, [[5, 3, 9], [7, 2, 11]], n_steps=37)
    starts, env_indices = valid_segment_starts(buffer, 3)
    n_valid = len(starts)
    n_draws = 400 * n_valid
    batch = sample_segments(buffer, n_draws, 3, np.random.default_rng(5))
    keys = batch.starts * buffer.n_envs + batch.env_indices
    valid_keys = starts * buffer.n_envs + env_indices
    drawn, counts = np.unique(keys, return_counts=True)
    np.testing.assert_array_equal(drawn, np.sort(valid_keys))
    # Uniform: each of the n_valid starts ~ Binomial(n_draws, 1 / n_valid), i.e. 400 +- 20; allow 5 sigma.
    assert np.all(np.abs(counts - 400) < 100), counts


def test_segments_from_a_real_vec_env():
    env = make_vec_env(TWO_GOAL_POINT_ID, n_envs=2, seed=0)
    buffer = RelabelingReplayBuffer(2 * 170, env.observation_space, env.action_space, device="cpu", n_envs=2)
    collect_random(buffer, env, 250, seed=0)  # 250 steps in 170 rows: wrapped, episodes of 100 steps
    assert buffer.full
    batch = sample_segments(buffer, 300, 25, np.random.default_rng(0))
    np.testing.assert_allclose(batch.next_observations[:, :-1], batch.observations[:, 1:])
    positions = chronological_positions(buffer)
    rows = positions[batch.starts[:, None] + np.arange(25)]
    ids = buffer.episode_ids[rows, batch.env_indices[:, None]]
    assert np.all(ids == ids[:, :1])
    # Steps 80..249 are stored per column: the first episode's last 20 steps (< H), the second whole, the third's first 50.
    assert longest_stored_episode(buffer) == 100
    assert len(valid_segment_starts(buffer, 25)[0]) == 2 * ((100 - 24) + (50 - 24))
    env.close()
