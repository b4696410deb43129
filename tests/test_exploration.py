"""k-NN state-entropy reward (exact and capped searches, normalisation, sample-time relabelling) and the SAC explorer."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_vec_env
from sb3_lemur.envs import TWO_GOAL_POINT_ID
from sb3_lemur.exploration import KNNStateEntropyReward, knn_distances, make_explorer, pretrain

# States on the x-axis, so that every distance is a difference of two of these numbers.
AXIS = [0.0, 1.0, 3.0, 7.0, 15.0, 31.0, 63.0]
# 5th nearest neighbour of each, itself excluded (worked out by hand from the sorted differences).
KNN5_AXIS = [31.0, 30.0, 28.0, 24.0, 16.0, 31.0, 62.0]
# 2nd nearest neighbour within the first five states only.
KNN2_FIRST_FIVE = [3.0, 2.0, 3.0, 6.0, 12.0]


def add_states(buffer: RelabelingReplayBuffer, states) -> None:
    """Store one transition per state, with that state as next observation and a native reward of 0."""
    for state in np.asarray(states, dtype=np.float32).reshape(-1, 1, buffer.obs_shape[0]):
        infos = [{"vector_reward": np.zeros(2, dtype=np.float32)}]
        buffer.add(state, state, np.zeros((1, 2), dtype=np.float32), np.zeros(1), np.array([False]), infos)


def on_axis(xs) -> np.ndarray:
    return np.stack([np.asarray(xs, dtype=np.float32), np.zeros(len(xs), dtype=np.float32)], axis=1)


def score(reward: KNNStateEntropyReward, states) -> np.ndarray:
    """The reward of transitions whose next observations are ``states``."""
    next_obs = th.as_tensor(np.asarray(states, dtype=np.float32))
    return reward(next_obs, th.zeros(len(next_obs), 2), next_obs)[:, 0].numpy()


def grid_cells(positions: np.ndarray, n: int = 10) -> int:
    """Number of cells of an n x n grid over [-1, 1]^2 that hold at least one position."""
    cells = np.clip(((positions + 1.0) / 2.0 * n).astype(int), 0, n - 1)
    return len(np.unique(cells[:, 0] * n + cells[:, 1]))


# ---------------------------------------------------------------------------------------------- exact search by hand
def test_exact_knn_distances_by_hand(make_buffer):
    buffer = make_buffer(buffer_size=20)
    add_states(buffer, on_axis(AXIS))
    reward = KNNStateEntropyReward(buffer, normalize=False)
    assert reward.reward_dim == 1 and not reward.cacheable and not reward.uses_ground_truth
    np.testing.assert_allclose(score(reward, on_axis(AXIS)), KNN5_AXIS)
    assert reward.last_reference_size == len(AXIS)  # exact: the whole buffer

    small = make_buffer(buffer_size=20)
    add_states(small, on_axis(AXIS[:5]))
    for chunk_size in (1, 2, 1000):  # the chunked scan merges its running top-k correctly
        reward = KNNStateEntropyReward(small, k=2, normalize=False, chunk_size=chunk_size)
        np.testing.assert_allclose(score(reward, on_axis(AXIS[:5])), KNN2_FIRST_FIVE)
    # A state that is not stored has no self-match: its own 2nd neighbour (distances 2, 1, 1, 5, 13).
    np.testing.assert_allclose(score(reward, on_axis([2.0])), [1.0])
    # A duplicate state is a genuine neighbour at distance 0: only one zero (the query itself) is skipped.
    add_states(small, on_axis([3.0]))
    np.testing.assert_allclose(score(reward, on_axis([3.0])), [2.0])


def test_normalization_divides_by_running_std(make_buffer):
    buffer = make_buffer(buffer_size=20)
    add_states(buffer, on_axis(AXIS[:5]))
    reward = KNNStateEntropyReward(buffer, k=2, normalize=True)
    first = np.array(KNN2_FIRST_FIVE)
    np.testing.assert_allclose(score(reward, on_axis(AXIS[:5])), first / np.sqrt(13.36), rtol=1e-4)  # np.var = 13.36
    # The std is a running one: the second batch is divided by the std of all distances seen so far.
    seen = np.concatenate([first, first[:2]])
    np.testing.assert_allclose(score(reward, on_axis(AXIS[:2])), first[:2] / seen.std(), rtol=1e-3)
    assert reward.stats.count == pytest.approx(7, abs=1e-3)


def test_log_distance(make_buffer):
    buffer = make_buffer(buffer_size=20)
    add_states(buffer, on_axis(AXIS[:5]))
    first = np.array(KNN2_FIRST_FIVE)
    plain_log = KNNStateEntropyReward(buffer, k=2, normalize=False, log_distance=True)
    np.testing.assert_allclose(score(plain_log, on_axis(AXIS[:5])), np.log(1.0 + first), rtol=1e-6)
    normalised_log = KNNStateEntropyReward(buffer, k=2, normalize=True, log_distance=True, log_offset=0.5)
    np.testing.assert_allclose(score(normalised_log, on_axis(AXIS[:5])), np.log(0.5 + first / np.sqrt(13.36)), atol=1e-5)
    with pytest.raises(ValueError, match="log_offset"):
        KNNStateEntropyReward(buffer, log_distance=True, log_offset=0.0)


def test_knn_distances_match_brute_force():
    generator = th.Generator().manual_seed(0)
    reference = th.randn(3000, 17, generator=generator) * 5.0 + 3.0  # far from the origin: float32 cancellation
    queries = reference[:200]
    expected = th.cdist(queries.double(), reference.double()).kthvalue(6, dim=1).values
    got = knn_distances(queries, reference, k=5, chunk_size=700)
    np.testing.assert_allclose(got.numpy(), expected.numpy(), rtol=1e-5)


# ------------------------------------------------------------------------------------------------ capped subset search
def gaussian_buffer(n_states: int, dim: int, seed: int) -> RelabelingReplayBuffer:
    space = spaces.Box(-1e3, 1e3, (dim,), np.float32)
    buffer = RelabelingReplayBuffer(n_states, space, space, device="cpu")
    buffer.next_observations[:, 0] = np.random.default_rng(seed).normal(size=(n_states, dim)).astype(np.float32)
    buffer.full = True  # written directly: these tests need states, not transitions
    return buffer


def test_capped_subset_matches_exact_statistically(one_torch_thread):
    n_states, max_reference, dim = 8000, 4000, 3
    buffer = gaussian_buffer(n_states, dim, seed=0)
    queries = th.as_tensor(buffer.next_observations[:512, 0])
    exact = KNNStateEntropyReward(buffer, max_reference=None)
    capped = KNNStateEntropyReward(buffer, max_reference=max_reference, seed=0)
    raw_exact, raw_capped = exact.distances(queries).numpy(), capped.distances(queries).numpy()
    assert exact.last_reference_size == n_states and capped.last_reference_size == max_reference
    assert np.corrcoef(raw_exact, raw_capped)[0, 1] > 0.9
    # The k-th neighbour among M of N states sits about (N / M) ** (1 / D) farther away ...
    assert raw_capped.mean() / raw_exact.mean() == pytest.approx((n_states / max_reference) ** (1 / dim), rel=0.1)
    # ... a common scale that the running-std normalisation removes.
    normalised_exact, normalised_capped = score(exact, queries), score(capped, queries)
    assert normalised_capped.mean() / normalised_exact.mean() == pytest.approx(1.0, abs=0.15)
    # A cap at or above the buffer size is the exact search.
    np.testing.assert_array_equal(KNNStateEntropyReward(buffer, max_reference=n_states).distances(queries), raw_exact)


def test_capped_subset_cost_does_not_grow_with_the_buffer(make_buffer):
    max_reference, batch = 50, 16
    buffer = make_buffer(buffer_size=1000)
    reward = KNNStateEntropyReward(buffer, max_reference=max_reference, seed=0)
    rng = np.random.default_rng(0)
    sizes, evaluations = [], []
    for n_states in (20, 50, 100, 400, 1000):
        add_states(buffer, rng.normal(size=(n_states - buffer.size(), 2)))
        before = reward.distance_evaluations
        score(reward, buffer.next_observations[:batch, 0])
        sizes.append(reward.last_reference_size)
        evaluations.append(reward.distance_evaluations - before)
    assert sizes == [20, 50, 50, 50, 50]
    assert evaluations == [batch * size for size in sizes]
    # Every call draws a fresh subset of distinct states, from a seeded generator.
    first = reward.reference_states().numpy()
    assert len(np.unique(first, axis=0)) == max_reference
    assert not np.array_equal(reward.reference_states().numpy(), first)
    twin_a = KNNStateEntropyReward(buffer, max_reference=max_reference, seed=7)
    twin_b = KNNStateEntropyReward(buffer, max_reference=max_reference, seed=7)
    np.testing.assert_array_equal(twin_a.reference_states().numpy(), twin_b.reference_states().numpy())


# ------------------------------------------------------------------------------------------- through the relabelling
def test_reward_is_computed_at_sample_time(make_buffer):
    buffer = make_buffer(buffer_size=500, weight=[1.0])
    rng = np.random.default_rng(0)
    add_states(buffer, rng.uniform(-1, 1, size=(100, 2)))
    reward = KNNStateEntropyReward(buffer, normalize=False)
    buffer.set_reward_function(reward)
    batch_inds, env_inds = np.arange(0, 100, 7), np.zeros(15, dtype=np.int64)
    before = buffer.vector_rewards(batch_inds, env_inds)[:, 0].numpy()
    reference = th.as_tensor(buffer.next_observations[:100, 0])
    np.testing.assert_allclose(before, knn_distances(reference[batch_inds], reference).numpy())

    np.random.seed(1)
    samples = buffer.sample(32)
    current = th.as_tensor(buffer.next_observations[: buffer.size(), 0])
    np.testing.assert_allclose(samples.rewards[:, 0].numpy(), knn_distances(samples.next_observations, current).numpy())

    add_states(buffer, rng.uniform(-1, 1, size=(300, 2)))  # denser buffer: every k-NN distance shrinks
    after = buffer.vector_rewards(batch_inds, env_inds)[:, 0].numpy()
    assert np.all(after < before)
    np.random.seed(1)
    samples = buffer.sample(32)
    current = th.as_tensor(buffer.next_observations[: buffer.size(), 0])
    np.testing.assert_allclose(samples.rewards[:, 0].numpy(), knn_distances(samples.next_observations, current).numpy())
    assert np.all(buffer.cache_versions == -1)  # not cacheable: nothing is ever stored


class SpyKNN(KNNStateEntropyReward):
    """Records what the buffer hands the reward."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.native_args: list = []

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        self.native_args.append(native_rewards)
        return super().__call__(observations, actions, next_observations, native_rewards, member_weights)


def test_explorer_never_sees_native_rewards(one_torch_thread):
    explorer, buffer = make_explorer(
        TWO_GOAL_POINT_ID, buffer_size=1000, seed=0, policy_kwargs=dict(net_arch=[16, 16]), learning_starts=100
    )
    spy = SpyKNN(buffer, normalize=False, seed=0)
    buffer.set_reward_function(spy)
    pretrain(explorer, 150)
    assert len(spy.native_args) > 0 and all(arg is None for arg in spy.native_args)
    assert np.any(buffer.native_rewards[:150] != 0)  # the native vector is stored, for teachers later
    np.random.seed(3)
    clean = buffer.sample(64)
    buffer.native_rewards[:] = np.nan
    np.random.seed(3)
    poisoned = buffer.sample(64)
    np.testing.assert_array_equal(poisoned.rewards.numpy(), clean.rewards.numpy())
    assert np.all(np.isfinite(poisoned.rewards.numpy()))


# ------------------------------------------------------------------------------------------------------- the explorer
def test_make_explorer_wiring():
    explorer, buffer = make_explorer(TWO_GOAL_POINT_ID, buffer_size=500, seed=0, entropy_kwargs=dict(k=3, log_distance=True))
    assert explorer.replay_buffer is buffer and isinstance(buffer, RelabelingReplayBuffer)
    assert explorer.batch_size == 128 and explorer.learning_rate == pytest.approx(3e-4)
    reward = buffer.reward_function
    assert isinstance(reward, KNNStateEntropyReward) and reward.buffer is buffer
    assert reward.k == 3 and reward.log_distance
    np.testing.assert_array_equal(buffer.weight, [1.0])
    with pytest.raises(ValueError, match="replay_buffer_class"):
        make_explorer(TWO_GOAL_POINT_ID, replay_buffer_class=RelabelingReplayBuffer)
    with pytest.raises(ValueError, match="reward_function"):
        make_explorer(TWO_GOAL_POINT_ID, replay_buffer_kwargs=dict(reward_function=reward))
    buffer.reward_function = None
    with pytest.raises(ValueError, match="make_explorer"):
        pretrain(explorer, 10)


def test_explorer_covers_more_than_a_random_policy(one_torch_thread):
    steps = 2000
    # Small nets, an update every second step and a higher learning rate keep this test to a few seconds.
    explorer, buffer = make_explorer(
        TWO_GOAL_POINT_ID,
        buffer_size=steps,
        seed=0,
        policy_kwargs=dict(net_arch=[32, 32]),
        learning_starts=200,
        train_freq=2,
        batch_size=64,
        learning_rate=1e-3,
    )
    pretrain(explorer, steps)
    random_buffer = RelabelingReplayBuffer(steps, buffer.observation_space, buffer.action_space, device="cpu")
    collect_random(random_buffer, make_vec_env(TWO_GOAL_POINT_ID, 1, seed=100), steps, seed=0)
    # The second half of each run: the explorer has been trained on the intrinsic reward by then.
    explored = grid_cells(buffer.next_observations[steps // 2 :, 0])
    random = grid_cells(random_buffer.next_observations[steps // 2 :, 0])
    # Over 14 seeds the explorer visited 1.18x to 1.9x as many cells as the uniform random policy.
    assert explored >= 1.1 * random, (explored, random)
