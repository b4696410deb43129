"""MemberSAC: MO-SAC's options on SB3 SAC (learning rates, delayed actor, vector critic), save / load, growing m."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from sb3_lemur.env_util import make_mo_env, make_vec_env
from sb3_lemur.morld.member_sac import MemberSAC, VectorContinuousCritic
from sb3_lemur.morld.members import make_member
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.reward_models import GroundTruthTeacherReward

ENV_ID = "mo-two-goal-point-v0"
TEACHERS = np.array([[0.8, 0.2], [0.2, 0.8]])
SMALL = dict(batch_size=32, policy_kwargs=dict(net_arch=[16, 16]), learning_starts=50)


@pytest.fixture(autouse=True)
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def population(pop_size: int = 2, **member) -> MORLDPopulation:
    return MORLDPopulation(
        make_vec_env(ENV_ID, 1, seed=0), GroundTruthTeacherReward(TEACHERS), make_mo_env(ENV_ID), pop_size=pop_size,
        buffer_size=5000, exchange_every=200, update_passes=3, teacher_weights=TEACHERS, ref_point=[-200.0, -200.0],
        member_kwargs={**SMALL, **member}, seed=0,
    )  # fmt: skip


def test_options_pick_member_sac_and_set_their_learning_rates() -> None:
    pop = population(critic_learning_rate=1e-3, ent_coef_learning_rate=2e-3, learning_rate=3e-4)
    member = pop.members[0]
    assert isinstance(member, MemberSAC)
    pop.train_turn(200)
    assert member.critic.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)
    assert member.ent_coef_optimizer.param_groups[0]["lr"] == pytest.approx(2e-3)
    assert member.actor.optimizer.param_groups[0]["lr"] == pytest.approx(3e-4)
    # Without any option the member is SB3's own SAC class.
    assert type(population().members[0]) is SAC


def test_delayed_actor_takes_as_many_steps_as_the_critic_in_bursts() -> None:
    pop = population(actor_update_freq=2)
    pop.train_turn(200)  # fills past learning_starts
    member = pop.members[1]

    def steps(optimizer) -> int:
        state = optimizer.state[optimizer.param_groups[0]["params"][0]]
        return int(state["step"]) if state else 0

    critic0, actor0 = steps(member.critic.optimizer), steps(member.actor.optimizer)
    member._n_updates = 0
    member.train(gradient_steps=1, batch_size=32)  # step 0: the actor takes 2 steps
    assert (steps(member.critic.optimizer) - critic0, steps(member.actor.optimizer) - actor0) == (1, 2)
    member.train(gradient_steps=1, batch_size=32)  # step 1: none
    assert (steps(member.critic.optimizer) - critic0, steps(member.actor.optimizer) - actor0) == (2, 2)
    member.train(gradient_steps=6, batch_size=32)
    assert (steps(member.critic.optimizer) - critic0, steps(member.actor.optimizer) - actor0) == (8, 8)


def test_vector_critic_scalarises_with_the_members_current_weight() -> None:
    pop = population(vector_critic=True)
    member = pop.members[0]
    assert isinstance(member.critic, VectorContinuousCritic) and member.critic.reward_dim == 2
    pop.train_turn(200)
    pop.set_weight(0, np.array([0.3, 0.7]))
    member.train(gradient_steps=1, batch_size=32)
    np.testing.assert_allclose(member.critic.scalarization_weight.numpy(), [0.3, 0.7], atol=1e-6)
    np.testing.assert_allclose(member.critic_target.scalarization_weight.numpy(), [0.3, 0.7], atol=1e-6)
    obs = th.zeros((4, *member.observation_space.shape))
    act = th.zeros((4, *member.action_space.shape))
    vectors = member.critic.vector_forward(obs, act)
    scalars = member.critic(obs, act)
    assert vectors[0].shape == (4, 2) and scalars[0].shape == (4, 1)
    th.testing.assert_close(scalars[0][:, 0], vectors[0] @ th.tensor([0.3, 0.7]))


def test_vector_critic_member_saves_and_loads_with_plain_sac(tmp_path) -> None:
    pop = population(vector_critic=True, actor_update_freq=2)
    pop.train_turn(200)
    member = pop.members[0]
    member.save(tmp_path / "member.zip")
    loaded = SAC.load(tmp_path / "member.zip")
    obs = np.random.default_rng(0).normal(size=(5, *member.observation_space.shape)).astype(np.float32)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], member.predict(obs, deterministic=True)[0])
    assert isinstance(loaded.critic, VectorContinuousCritic)


def test_a_joining_objective_grows_the_vector_critic_without_changing_old_values() -> None:
    pop = population(pop_size=3, vector_critic=True)
    pop.train_turn(200)
    member = pop.members[0]
    obs = th.zeros((3, *member.observation_space.shape))
    act = th.zeros((3, *member.action_space.shape))
    before = member.critic.vector_forward(obs, act)[0].detach()
    three = np.array([[0.8, 0.2], [0.2, 0.8], [0.5, 0.5]])
    pop.set_reward_function(GroundTruthTeacherReward(three))
    after = member.critic.vector_forward(obs, act)[0].detach()
    assert after.shape == (3, 3)
    th.testing.assert_close(after[:, :2], before)
    assert th.all(after[:, 2] == 0)
    pop.train_turn(200)  # trains with the new optimiser over the grown parameters
    assert member.critic_target.vector_forward(obs, act)[0].shape == (3, 3)


def test_member_options_are_refused_for_discrete_actions() -> None:
    env = make_vec_env("mo-two-goal-point-discrete-v0", 1, seed=0)
    with pytest.raises(ValueError, match="actor_update_freq"):
        make_member(env, actor_update_freq=2)
    with pytest.raises(ValueError, match="actor_update_freq must be >= 1"):
        make_member(make_vec_env(ENV_ID, 1, seed=0), actor_update_freq=0)


def test_mo_sac_init_is_orthogonal_with_quiet_first_policies_and_survives_load(tmp_path) -> None:
    env = make_vec_env(ENV_ID, 1, seed=0)
    member = make_member(env, network_init="mo_sac", buffer_size=10, policy_kwargs=dict(net_arch=[16, 16]))
    first = member.actor.latent_pi[0].weight.detach()
    rows = first @ first.T if first.shape[0] <= first.shape[1] else first.T @ first
    th.testing.assert_close(rows, th.eye(rows.shape[0]), atol=1e-5, rtol=0)  # orthogonal, gain 1
    assert th.all(member.actor.latent_pi[0].bias == 0)
    _, log_std, _ = member.actor.get_action_dist_params(th.zeros((1, *member.observation_space.shape)))
    th.testing.assert_close(log_std, th.full_like(log_std, -1.5))
    sb3 = make_member(env, buffer_size=10, policy_kwargs=dict(net_arch=[16, 16]), critic_learning_rate=1e-3)
    assert not th.all(sb3.actor.latent_pi[0].bias == 0)  # SB3's default init is left alone
    member.save(tmp_path / "m.zip")
    loaded = type(member).load(tmp_path / "m.zip")
    th.testing.assert_close(loaded.actor.latent_pi[0].weight, first)
    with pytest.raises(ValueError, match="network_init"):
        make_member(env, network_init="xavier", buffer_size=10)


def test_the_member_section_reaches_the_members(tmp_path) -> None:
    from sb3_lemur.config import load_zoo_config
    from sb3_lemur.lemur import LEMUR

    options = ["member.critic_learning_rate:0.001", "member.ent_coef_learning_rate:0.001", "member.network_init:mo_sac",
               "member.vector_critic:true", "member.actor_update_freq:2", "buffer_size:2000",
               "population.engine:sequential"]  # fmt: skip  # the batched engine refuses these options
    config = load_zoo_config("lemur", ENV_ID, overrides=options)
    member = LEMUR(ENV_ID, config, tmp_path / "run", seed=0, verbose=0).make_population().members[0]
    assert isinstance(member, MemberSAC) and isinstance(member.critic, VectorContinuousCritic)
    assert (member.critic_learning_rate, member.ent_coef_learning_rate) == (1e-3, 1e-3)
    assert (member.actor_update_freq, member.network_init) == (2, "mo_sac")
