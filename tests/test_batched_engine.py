"""population.engine: batched: the fused update equals SB3's SAC.train member by member; the population and LEMUR run."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.utils import set_random_seed

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import collect_random, make_mo_env, make_vec_env
from sb3_lemur.morld.batched import BatchedMORLDPopulation, regroup_columns, sample_members
from sb3_lemur.morld.members import make_member
from sb3_lemur.morld.stacked import StackedSAC
from sb3_lemur.preferences.segments import valid_segment_starts
from sb3_lemur.reward_models import GroundTruthTeacherReward

ENV_ID = "mo-two-goal-point-v0"
TEACHERS = np.array([[0.8, 0.2], [0.2, 0.8]])
TINY = dict(
    batch_size=32, policy_kwargs=dict(net_arch=[16, 16])
)  # B * action_dim: a multiple of 16, so torch draws normals in the same blocks


@pytest.fixture(autouse=True)
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def filled_storage(n_envs: int = 1, steps: int = 600) -> RelabelingReplayBuffer:
    env = make_vec_env(ENV_ID, n_envs, seed=3)
    storage = RelabelingReplayBuffer(5000, env.observation_space, env.action_space, "cpu", n_envs)
    storage.set_reward_function(GroundTruthTeacherReward(TEACHERS))
    collect_random(storage, env, steps, seed=3)
    return storage


def members(storage: RelabelingReplayBuffer, weights: np.ndarray, **kwargs) -> list[SAC]:
    env = make_vec_env(ENV_ID, 1, seed=0)
    out = []
    for i, weight in enumerate(weights):
        member = make_member(env, buffer_size=1, seed=10 + i, **copy.deepcopy({**TINY, **kwargs}))
        member.replay_buffer = storage.view(weight)
        member._setup_learn(1)  # a logger, as learn() would make
        out.append(member)
    return out


def parameters(member: SAC) -> list[th.Tensor]:
    tensors = [p.detach().clone() for p in member.policy.parameters()]
    return tensors + [member.log_ent_coef.detach().clone()]


def assert_same_state(fused: SAC, reference: SAC, atol: float = 1e-5) -> None:
    for a, b in zip(parameters(fused), parameters(reference), strict=True):
        assert th.allclose(a, b, atol=atol), (a - b).abs().max()
    if atol == 0.0:
        return
    for name in ("actor", "critic"):
        opt_a, opt_b = getattr(fused, name).optimizer, getattr(reference, name).optimizer
        for p_a, p_b in zip(opt_a.param_groups[0]["params"], opt_b.param_groups[0]["params"]):
            state_a, state_b = opt_a.state[p_a], opt_b.state[p_b]
            assert float(state_a["step"]) == float(state_b["step"])
            assert th.allclose(state_a["exp_avg"], state_b["exp_avg"], atol=1e-6)


@pytest.mark.parametrize(
    "kwargs", [{}, dict(critic_learning_rate=1e-4), dict(critic_learning_rate=1e-3, ent_coef_learning_rate=2e-3)]
)
def test_one_member_fused_update_equals_sb3_train(kwargs) -> None:
    storage = filled_storage()
    weight = np.array([[0.3, 0.7]], dtype=np.float32)
    (reference,) = members(storage, weight, **kwargs)
    (fused,) = members(storage, weight, **kwargs)
    assert_same_state(fused, reference, atol=0.0)  # same seed, same initial networks
    set_random_seed(5)
    reference.train(gradient_steps=10, batch_size=32)
    stacked = StackedSAC([fused])
    set_random_seed(5)
    for _ in range(10):
        stacked.train_step(sample_members(storage, weight, 32))
    stacked.push()
    assert_same_state(fused, reference)
    assert not th.allclose(parameters(fused)[0], parameters(members(storage, weight, **kwargs)[0])[0])  # it trained


def test_each_member_of_a_fused_update_equals_its_own_sb3_update() -> None:
    storage = filled_storage()
    weights = np.array([[1.0, 0.0], [0.5, 0.5], [0.1, 0.9]], dtype=np.float32)
    fused = members(storage, weights, ent_coef="auto_0.3")
    stacked = StackedSAC(fused)
    set_random_seed(7)
    stacked.train_step(sample_members(storage, weights, 32))
    stacked.push()
    action_dim = 2
    for i in range(len(weights)):
        reference = members(storage, weights, ent_coef="auto_0.3")[i]
        set_random_seed(7)
        for _ in range(i):  # the indices drawn for the members before i
            np.random.randint(0, storage.pos, size=32)  # noqa: NPY002
            np.random.randint(0, 1, size=32)  # noqa: NPY002
        th.randn(i * 2 * 32 * action_dim)  # their action noise (SB3's order: s, then s')
        reference.train(gradient_steps=1, batch_size=32)
        assert_same_state(fused[i], reference)
    # Different weights give different updates.
    assert not th.allclose(fused[0].critic.q_networks[0][0].weight, fused[1].critic.q_networks[0][0].weight)


def test_fixed_entropy_coefficient_and_shared_minibatch() -> None:
    storage = filled_storage()
    weights = np.array([[1.0, 0.0], [0.0, 1.0]], dtype=np.float32)
    fused = members(storage, weights, ent_coef=0.05)
    stacked = StackedSAC(fused)
    set_random_seed(1)
    batch = sample_members(storage, weights, 32, shared=True)
    assert batch.observations.shape[0] == 1 and batch.rewards.shape == (2, 32)
    expected = storage.vector_rewards(*_indices_of(storage, 1, 32)) @ th.as_tensor(weights.T)
    assert th.allclose(batch.rewards.T, expected)
    stacked.train_step(batch)
    stacked.push()
    assert float(fused[0].ent_coef_tensor) == pytest.approx(0.05)


def _indices_of(storage: RelabelingReplayBuffer, seed: int, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    set_random_seed(seed)
    rows = np.random.randint(0, storage.pos, size=batch_size)  # noqa: NPY002
    cols = np.random.randint(0, storage.n_envs, size=batch_size)  # noqa: NPY002
    return rows, cols


def test_unsupported_members_are_refused_in_one_line() -> None:
    storage = filled_storage()
    weights = np.array([[0.5, 0.5]], dtype=np.float32)
    with pytest.raises(ValueError, match="member.use_sde"):
        StackedSAC(members(storage, weights, use_sde=True))
    with pytest.raises(ValueError, match="target_update_interval"):
        StackedSAC(members(storage, weights, target_update_interval=2))
    from gymnasium import spaces

    from sb3_lemur.morld.batched import check_batched_engine

    with pytest.raises(ValueError, match="continuous actions only"):
        check_batched_engine(spaces.Discrete(3), {})
    with pytest.raises(ValueError, match="member.actor_update_freq is not supported"):
        check_batched_engine(spaces.Box(-1, 1, (2,)), {"actor_update_freq": 2})


def test_regrouped_storage_keeps_transitions_and_segments() -> None:
    storage = filled_storage(steps=600)
    before = {tuple(row) for row in storage.observations[:600, 0].round(5)}
    regrouped = regroup_columns(storage, 4)
    assert regrouped.n_envs == 4 and regrouped.pos == 150 and regrouped.buffer_size == 1250
    after = {tuple(row) for row in regrouped.observations[:150].reshape(-1, 2).round(5)}
    assert after == before
    # Each column is one contiguous stretch: consecutive transitions chain (next obs = obs) inside an episode.
    same_episode = regrouped.episode_ids[1:150] == regrouped.episode_ids[:149]
    np.testing.assert_allclose(regrouped.next_observations[:149][same_episode], regrouped.observations[1:150][same_episode])
    assert len(valid_segment_starts(regrouped, 20)[0]) > 0


def make_batched(**kwargs) -> BatchedMORLDPopulation:
    options = dict(
        pop_size=2, buffer_size=20_000, exchange_every=200, teacher_weights=TEACHERS, ref_point=[-200.0, -200.0],
        member_kwargs=copy.deepcopy(dict(TINY, learning_starts=100)), seed=0,
    )  # fmt: skip
    options.update(kwargs)
    env = make_vec_env(ENV_ID, options["pop_size"], seed=0)
    return BatchedMORLDPopulation(env, GroundTruthTeacherReward(TEACHERS), make_mo_env(ENV_ID), **options)


def test_batched_population_turns_count_env_steps_over_members(tmp_path) -> None:
    population = make_batched()
    population.learn(400)
    assert population.num_timesteps == 400 and population.storage.pos == 200 and population.storage.n_envs == 2
    assert all(m.num_timesteps == 200 for m in population.members)
    assert all(m._n_updates == 150 for m in population.members)  # once the buffer holds more than 100 transitions
    assert len(population.evaluations) == 2 and population.report()["env_steps"] == 400
    population.save(tmp_path / "pop")
    obs = np.array([0.1, -0.2], dtype=np.float32)
    for index, member in enumerate(population.members):
        loaded = SAC.load(tmp_path / "pop" / f"member_{index}.zip")
        np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], member.predict(obs, deterministic=True)[0])
        assert float(loaded.log_ent_coef.detach()) == pytest.approx(float(member.log_ent_coef.detach()))
    resumed = make_batched(storage=population.storage)  # LEMUR restores the buffer from its own file
    resumed.load_members(tmp_path / "pop")
    resumed.learn(200)
    assert resumed.num_timesteps == 600 and resumed.members[0]._n_updates == 250
    state = resumed.members[0].actor.optimizer.state
    assert float(next(iter(state.values()))["step"]) == 250


def test_batched_population_needs_one_env_per_member() -> None:
    with pytest.raises(ValueError, match="one env per member"):
        BatchedMORLDPopulation(
            make_vec_env(ENV_ID, 1, seed=0), GroundTruthTeacherReward(TEACHERS), make_mo_env(ENV_ID), pop_size=2
        )


def test_lemur_with_the_batched_engine_checkpoints_and_resumes(tmp_path) -> None:
    from sb3_lemur.config import load_zoo_config
    from sb3_lemur.lemur import LEMUR

    overrides = ["n_timesteps:1200", "explorer_steps:400", "population.exchange_every:300", "population.pop_size:3",
                 "population.engine:batched", "queries_per_session:30", "total_queries:60", "feedback_interval:600",
                 "checkpoint_freq:300", "member.batch_size:32", "member.net_arch:[16, 16]"]  # fmt: skip
    config = load_zoo_config("lemur", ENV_ID, overrides=overrides)
    lemur = LEMUR(ENV_ID, config, tmp_path / "run", seed=0, verbose=0)
    lemur.learn(600)
    assert isinstance(lemur.population, BatchedMORLDPopulation)
    assert lemur.buffer is lemur.population.storage and lemur.buffer.n_envs == 3  # the explorer's buffer, regrouped
    assert lemur.buffer.size() * 3 >= 400 + 600 - 3
    resumed = LEMUR.load(tmp_path / "run", verbose=0)
    assert resumed.num_timesteps == 600 and resumed.buffer.n_envs == 3
    resumed.learn()
    assert resumed.num_timesteps == 1200 and len(resumed.results()["final_members"]["front"]) == 3
    checkpoint = LEMUR.checkpoint_dir(tmp_path / "run") / "population"
    member = SAC.load(checkpoint / "member_0.zip")
    action, _ = member.predict(np.zeros(2, dtype=np.float32), deterministic=True)
    assert action.shape == (2,) and member.num_timesteps == 400  # its own steps: 1200 / 3


def test_batched_engine_config_errors() -> None:
    from sb3_lemur.config import ConfigError, load_zoo_config

    with pytest.raises(ConfigError, match="population.engine 'fused' is unknown"):
        load_zoo_config("lemur", ENV_ID, overrides=["population.engine:fused"])
    with pytest.raises(ConfigError, match="shared_buffer: false needs population.engine: sequential"):
        load_zoo_config("lemur", ENV_ID, overrides=["population.engine:batched", "population.shared_buffer:false"])
    # Every sequential turn is a solo turn, so warm-up turns change nothing there: the key is accepted, and a zoo block
    # that selects the batched engine with a warm-up can be switched back with population.engine alone.
    shipped = load_zoo_config("lemur", "mo-two-goal-point-v0", overrides=["population.engine:sequential"])
    assert (shipped.population.engine, shipped.population.warmup_turns) == ("sequential", 3)
    with pytest.raises(ConfigError, match="population.warmup_turns must be >= 0, got -1"):
        load_zoo_config("lemur", ENV_ID, overrides=["population.engine:batched", "population.warmup_turns:-1"])
    with pytest.raises(ConfigError, match="population.warmup_engine 'serial' is unknown: use 'batched' or 'sequential'"):
        load_zoo_config("lemur", ENV_ID, overrides=["population.engine:batched", "population.warmup_engine:serial"])


def test_warmup_turns_train_one_member_at_a_time_and_hand_its_actor_on(tmp_path) -> None:
    population = make_batched(pop_size=2, warmup_turns=2, neighborhood_size=2, log_dir=str(tmp_path), log_formats=["csv"])
    population.learn(200)  # the first solo turn: member 0 alone, in both envs
    assert [m.num_timesteps for m in population.members] == [200, 0]
    assert population.members[0]._n_updates == 100  # one gradient step per env step once the buffer holds > 100
    assert population.members[1]._n_updates == population.update_passes  # the waiting member's passes after the turn
    # MORL/D's transfer of the first iteration: the trained actor is now member 1's.
    for a, b in zip(population.members[0].actor.parameters(), population.members[1].actor.parameters(), strict=True):
        assert th.equal(a, b)
    population.learn(200)  # the second solo turn: member 1
    assert [m.num_timesteps for m in population.members] == [200, 200]
    population.learn(200)  # warm-up over: both act at once, one gradient step per own env step each
    assert [m.num_timesteps for m in population.members] == [300, 300]
    assert population.members[0]._n_updates == 100 + population.update_passes + 100
    assert population.storage.pos == 300 and population.storage.n_envs == 2
    progress = (tmp_path / "progress.csv").read_text().splitlines()
    header = progress[0].split(",")
    last = dict(zip(header, progress[-1].split(","), strict=True))
    assert float(last["train/member_1/own_env_steps"]) == 300
    assert float(last["train/member_0/gradient_steps"]) == 100 + population.update_passes + 100
    assert "validation/member_0/gt_teacher_0_return" in header  # its true return per teacher, for reporting
    assert 0 < float(last["time/train_seconds"]) and 0 < float(last["time/eval_seconds"])  # time to front, per turn


def test_sequential_warmup_is_the_sequential_engines_turns_then_regroups_in_place(tmp_path) -> None:
    from sb3_lemur.morld.population import MORLDPopulation

    options = dict(
        pop_size=2, buffer_size=20_000, exchange_every=200, teacher_weights=TEACHERS, ref_point=[-200.0, -200.0],
        member_kwargs=copy.deepcopy(dict(TINY, learning_starts=100)), seed=0, neighborhood_size=2,
    )  # fmt: skip
    reward = GroundTruthTeacherReward(TEACHERS)
    sequential = MORLDPopulation(make_vec_env(ENV_ID, 1, seed=5), reward, make_mo_env(ENV_ID), **options)
    sequential.learn(400)  # MORL/D's first iteration: two turns of 200 steps
    batched = BatchedMORLDPopulation(
        make_vec_env(ENV_ID, 2, seed=0), reward, make_mo_env(ENV_ID), warmup_turns=2, warmup_engine="sequential",
        solo_env=make_vec_env(ENV_ID, 1, seed=5), **options,
    )  # fmt: skip
    storage = batched.storage
    batched.learn(400)
    # The warm-up is the sequential engine's, step for step: the same transitions and the same learner states.
    assert storage.n_envs == 1 and storage.pos == 400
    np.testing.assert_array_equal(storage.observations[:400], sequential.storage.observations[:400])
    for fused, reference in zip(batched.members, sequential.members, strict=True):
        assert_same_state(fused, reference, atol=0.0)
        assert fused._n_updates == reference._n_updates
    batched.save(tmp_path / "warm")
    kept = copy.deepcopy(storage)  # the run's buffer file at this checkpoint
    batched.learn(200)  # all members act at once: the storage, the same object, now has one column per member
    assert batched.storage is storage and storage.n_envs == 2 and storage.pos == 200 + 100
    assert all(m.replay_buffer.n_envs == 2 and m.replay_buffer.storage is storage for m in batched.members)
    assert [m.num_timesteps for m in batched.members] == [300, 300] and batched.env.num_envs == 2
    # A run resumed at the end of the warm-up regroups the restored buffer when it loads the population.
    kept.set_reward_function(reward)
    resumed = BatchedMORLDPopulation(
        make_vec_env(ENV_ID, 2, seed=0), reward, make_mo_env(ENV_ID), storage=kept, warmup_turns=2,
        warmup_engine="sequential", solo_env=make_vec_env(ENV_ID, 1, seed=5), **options,
    )  # fmt: skip
    assert resumed.storage.n_envs == 1
    resumed.load_members(tmp_path / "warm")
    assert resumed.storage is kept and kept.n_envs == 2 and kept.pos == 200 and resumed.env.num_envs == 2
    resumed.learn(200)
    assert resumed.num_timesteps == 600 and kept.pos == 300


def test_sequential_warmup_needs_the_one_env() -> None:
    with pytest.raises(ValueError, match="warmup_engine: sequential needs solo_env"):
        make_batched(warmup_turns=2, warmup_engine="sequential")
    with pytest.raises(ValueError, match="warmup_engine 'serial' is unknown"):
        make_batched(warmup_turns=2, warmup_engine="serial")


def test_lemur_with_a_sequential_warmup_is_the_sequential_run_until_all_members_act(tmp_path) -> None:
    from sb3_lemur.config import load_zoo_config
    from sb3_lemur.lemur import LEMUR

    overrides = ["n_timesteps:1200", "explorer_steps:400", "population.exchange_every:300", "population.pop_size:3",
                 "queries_per_session:30", "total_queries:60", "feedback_interval:600", "checkpoint_freq:300",
                 "member.batch_size:32", "member.net_arch:[16, 16]"]  # fmt: skip
    engines = {
        "sequential": ["population.engine:sequential"],
        "warmup": ["population.engine:batched", "population.warmup_turns:3", "population.warmup_engine:sequential"],
    }
    runs = {}
    for name, engine in engines.items():
        config = load_zoo_config("lemur", ENV_ID, overrides=overrides + engine)
        runs[name] = LEMUR(ENV_ID, config, tmp_path / name, seed=0, verbose=0)
        runs[name].learn(600)
    assert runs["warmup"].buffer.n_envs == 1
    for reference, member in zip(runs["sequential"].population.members, runs["warmup"].population.members, strict=True):
        assert_same_state(member, reference, atol=0.0)
    resumed = LEMUR.load(tmp_path / "warmup", verbose=0)  # a checkpoint inside the warm-up
    resumed.learn()
    assert resumed.num_timesteps == 1200 and resumed.buffer is resumed.population.storage and resumed.buffer.n_envs == 3
    assert [m.num_timesteps for m in resumed.population.members] == [400, 400, 400]  # 300 alone, then 100 at once
