"""MORL/D as published (Felten et al., 2024; morl-baselines' MORLD): weight transfer, and PSA's archive rescored under
the current learned reward."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_lemur.env_util import make_mo_env, make_vec_env
from sb3_lemur.metrics.front import discounted_return
from sb3_lemur.morld.evaluation import learned_rewards
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.reward_models.base import TransitionReward

ENV_ID = "mo-two-goal-point-v0"
TEACHERS = np.array([[0.8, 0.2], [0.2, 0.8]])


class ScaledObservation(TransitionReward):
    """A learned-like reward ``scale * obs`` whose "model" changes when ``scale`` does."""

    def __init__(self) -> None:
        super().__init__()
        self.scale = 1.0

    @property
    def reward_dim(self) -> int:
        return 2

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        return self.scale * observations.to(th.float32)


@pytest.fixture(autouse=True)
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def make_population(reward: TransitionReward, **kwargs) -> MORLDPopulation:
    options = dict(
        pop_size=3, buffer_size=5000, exchange_every=300, update_passes=2, teacher_weights=TEACHERS,
        member_kwargs=dict(batch_size=32, policy_kwargs=dict(net_arch=[16, 16]), learning_starts=100), seed=0,
        weight_adaptation=None, neighborhood_size=2,
    )  # fmt: skip
    options.update(kwargs)
    return MORLDPopulation(make_vec_env(ENV_ID, 1, seed=0), reward, make_mo_env(ENV_ID), **options)


def same(a: th.nn.Module, b: th.nn.Module) -> bool:
    return all(th.equal(x, y) for x, y in zip(a.parameters(), b.parameters()))


def test_morld_transfers_the_trained_actor_to_untrained_neighbours_in_the_first_iteration_only() -> None:
    population = make_population(ScaledObservation(), transfer=True)
    assert population.transfer_rule == "morld"
    population.learn(300)  # member 0's turn, then the transfer
    first, second, third = population.members
    assert same(first.actor, second.actor) and same(first.actor, third.actor)  # 0's neighbours are 1 and 2
    assert not same(first.critic, second.critic)  # only the policy network is copied
    assert second.actor.optimizer.state == {}  # its actor optimiser restarted on its own parameters
    assert all(p is q for p, q in zip(second.actor.optimizer.param_groups[0]["params"], second.actor.parameters()))
    # Later turns of the first iteration never copy back into a member already trained.
    assert population.transfer_weights(2) == []
    population.learn(900)  # the rest of iteration 0, then iteration 1
    assert population.iteration >= 1 and population.transfer_weights(0) == []


def test_psa_archive_is_rescored_after_a_reward_update() -> None:
    reward = ScaledObservation()
    population = make_population(reward, transfer=False)
    population.learn(300)
    assert len(population.archive) >= 1
    before = population.archive.evaluations.copy()
    reward.scale = -2.0
    reward.bump_version()
    kept = population.refresh_archive()
    assert kept == len(population.archive) >= 1
    for entry in population.archive.entries:
        expected = np.mean(
            [discounted_return(learned_rewards(reward, e, entry.weight), population.gamma) for e in entry.episodes], axis=0
        )
        np.testing.assert_allclose(entry.evaluation, expected, rtol=1e-6)
    assert not np.allclose(population.archive.evaluations[:1], before[:1])
