"""MORLDPopulation: shared storage, turns, transfer, PSA, evaluation, learning, save / load."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from sb3_lemur.env_util import make_mo_env, make_vec_env
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.reward_models import GroundTruthTeacherReward
from sb3_lemur.reward_models.base import TransitionReward

ENV_ID = "mo-two-goal-point-v0"
TEACHERS = np.array([[0.8, 0.2], [0.2, 0.8]])
SMALL_MEMBER = dict(batch_size=64, policy_kwargs=dict(net_arch=[32, 32]), learning_starts=100)


@pytest.fixture(autouse=True)
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)  # tiny nets: SB3 is several times faster on one thread here
    yield
    th.set_num_threads(threads)


def make_population(**kwargs) -> MORLDPopulation:
    options = dict(
        pop_size=2, buffer_size=20_000, exchange_every=500, update_passes=5, teacher_weights=TEACHERS,
        ref_point=[-200.0, -200.0], member_kwargs=SMALL_MEMBER, seed=0,
    )  # fmt: skip
    options.update(kwargs)
    reward = options.pop("reward", GroundTruthTeacherReward(TEACHERS))
    return MORLDPopulation(make_vec_env(ENV_ID, 1, seed=0), reward, make_mo_env(ENV_ID), **options)


def test_members_are_sb3_sac_sharing_one_storage() -> None:
    population = make_population(pop_size=3)
    storage = population.storage
    assert all(isinstance(member, SAC) for member in population.members)
    views = [member.replay_buffer for member in population.members]
    assert all(view.storage is storage for view in views)
    assert all(view.observations is storage.observations for view in views)
    # Each member's own SB3 buffer was never allocated at full size.
    assert population.members[0].buffer_size == 1
    np.testing.assert_allclose([view.weight for view in views], population.weights)
    np.testing.assert_allclose(population.weights[:, 0], [0.0, 0.5, 1.0], atol=1e-6)


def test_unshared_storage_gives_each_member_its_own() -> None:
    population = make_population(shared_buffer=False)
    first, second = (member.replay_buffer.storage for member in population.members)
    assert first is not second and not np.shares_memory(first.observations, second.observations)


def test_a_turn_trains_the_selected_member_and_updates_the_others() -> None:
    population = make_population(transfer=False, weight_adaptation=None)
    before = [member.num_timesteps for member in population.members]
    updates_before = population.members[1]._n_updates
    population.learn(500)
    assert population.num_timesteps == 500 and population.storage.size() == 500
    assert population.members[0].num_timesteps == before[0] + 500 and population.members[1].num_timesteps == before[1]
    assert population.members[1]._n_updates == updates_before + 5  # update_passes gradient steps, no env steps
    assert population.current_member == 1
    population.learn(500)
    assert population.members[1].num_timesteps == 500
    # The switch closed the first member's episode: no episode id spans both turns.
    ids = population.storage.episode_ids[:1000, 0]
    assert not set(ids[:500]) & set(ids[500:])


def test_transfer_copies_the_dominating_neighbours_full_state() -> None:
    population = make_population(transfer=True, transfer_rule="dominated_full_state", weight_adaptation=None)
    population.learn(500)
    source, target = population.members
    # Make member 0 dominate member 1 on the learned front.
    front = population.learned_front()
    population.evaluations[1].learned_discounted = front[0] - 1.0
    weights_before = population.weights.copy()
    pairs = population.transfer_weights()
    assert pairs == [(0, 1)]
    for name in ("actor", "critic", "critic_target"):
        for a, b in zip(getattr(source, name).parameters(), getattr(target, name).parameters()):
            assert th.equal(a, b) and a.data_ptr() != b.data_ptr()
    assert th.equal(source.log_ent_coef, target.log_ent_coef)
    np.testing.assert_array_equal(population.weights, weights_before)  # weights stay with their members
    # The copy is independent: training the source does not move the target.
    snapshot = [p.clone() for p in target.actor.parameters()]
    source.train(gradient_steps=3, batch_size=64)
    assert all(th.equal(a, b) for a, b in zip(snapshot, target.actor.parameters()))


def test_psa_keeps_weights_on_the_simplex_and_views_follow() -> None:
    population = make_population(pop_size=3, transfer=False)
    population.learn(1500)
    np.testing.assert_allclose(population.weights.sum(1), 1.0, atol=1e-5)
    assert np.all(population.weights >= 0)
    for member, weight in zip(population.members, population.weights):
        np.testing.assert_allclose(member.replay_buffer.weight, weight)


def test_archive_holds_parameters_not_buffers() -> None:
    population = make_population()
    population.learn(500)
    assert len(population.archive) >= 1
    for entry in population.archive.entries:
        assert all(isinstance(v, th.Tensor) for v in entry.policy_state.values())
        size = sum(v.numel() for v in entry.policy_state.values())
        assert size < population.storage.observations.size  # a policy, not a copy of the shared buffer


def test_evaluation_uses_learned_rewards_and_reports_ground_truth() -> None:
    class Constant(TransitionReward):
        @property
        def reward_dim(self) -> int:
            return 2

        def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
            assert native_rewards is None  # learned rewards never receive the ground truth
            return th.tensor([1.0, -1.0]).expand(len(observations), 2)

    population = make_population(reward=Constant())
    population.evaluate()
    evaluation = population.evaluations[0]
    np.testing.assert_allclose(evaluation.learned_return, [100.0, -100.0])  # horizon 100
    assert evaluation.teacher_return is not None and evaluation.teacher_return[0] < 0  # the true utilities
    report = population.report()
    assert set(report) >= {"front", "hypervolume", "sparsity", "eum", "cardinality", "learned_front"}


def test_two_member_population_learns_a_better_front_than_at_start() -> None:
    population = make_population(exchange_every=1000)
    population.evaluate()
    start = population.report()
    population.learn(4000)
    end = population.report()
    assert end["hypervolume"] > start["hypervolume"] + 5000
    # The member weighted towards teacher A ends better for A than the one weighted towards B, and vice versa.
    front = np.asarray(end["front"])
    towards_a = int(np.argmax(population.weights[:, 0]))
    assert front[towards_a, 0] > front[1 - towards_a, 0] and front[towards_a, 1] < front[1 - towards_a, 1]


def test_save_and_load_members(tmp_path) -> None:
    population = make_population()
    population.learn(500)
    population.save(tmp_path / "pop")
    obs = np.array([0.1, -0.2], dtype=np.float32)
    expected = [member.predict(obs, deterministic=True)[0] for member in population.members]
    fresh = make_population()
    fresh.load_members(tmp_path / "pop")
    assert fresh.num_timesteps == 500 and fresh.current_member == population.current_member
    np.testing.assert_allclose(fresh.weights, population.weights)
    for member, action in zip(fresh.members, expected):
        np.testing.assert_allclose(member.predict(obs, deterministic=True)[0], action, atol=1e-6)
        assert member.replay_buffer.storage is fresh.storage
    assert th.equal(fresh.members[0].log_ent_coef, population.members[0].log_ent_coef)


def test_bad_configuration_errors() -> None:
    with pytest.raises(ValueError, match="ref_point has 3 entries, expected 2"):
        make_population(ref_point=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="weight_adaptation"):
        make_population(weight_adaptation="moead")
    population = make_population()
    with pytest.raises(ValueError, match="has length 3, expected 2"):
        population.set_weight(0, [0.2, 0.3, 0.5])


def test_learning_starts_counts_shared_buffer_transitions() -> None:
    population = make_population(pop_size=2, exchange_every=150, member_kwargs=dict(SMALL_MEMBER, learning_starts=200))
    population.learn(150)  # member 0: 150 transitions, below 200: random actions, no gradient step
    assert population.members[0]._n_updates == 0
    population.learn(150)  # member 1 starts at 150 transitions: it trains for its last 100 steps, as one SAC would
    assert population.members[1]._n_updates == 100  # transitions 201..300, exactly as one SAC with learning_starts=200


def test_greedy_action_matches_sb3_predict() -> None:
    from sb3_lemur.morld.evaluation import greedy_action

    population = make_population()
    member = population.members[0]
    member.policy.set_training_mode(False)
    for obs in np.random.default_rng(0).uniform(-1, 1, (5, 2)).astype(np.float32):
        np.testing.assert_allclose(greedy_action(member.policy, obs), member.predict(obs, deterministic=True)[0], atol=1e-6)
