"""The component ablations measure what they name: no shared buffer (queries, relabelling and checkpoints follow the
members' own storages) and no relabelling (the MORL stage's learned rewards frozen, pre-training untouched)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import load_zoo_config
from sb3_lemur.env_util import collect_random, make_mo_env, make_vec_env
from sb3_lemur.lemur import LEMUR
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.preferences import PreferenceDataset
from sb3_lemur.preferences.segments import valid_segment_starts
from sb3_lemur.reward_models import GroundTruthTeacherReward

ENV_ID = "mo-two-goal-point-v0"
TEACHERS = np.array([[0.8, 0.2], [0.2, 0.8]])
TINY = [
    "n_timesteps:800", "explorer_steps:300", "population.exchange_every:400", "feedback_interval:400",
    "population.pop_size:2", "population.update_passes:2", "queries_per_session:20", "total_queries:40",
    "checkpoint_freq:0", "reward_model.epochs_first:2", "reward_model.epochs_update:2", "reward_model.hidden_sizes:[16]",
    "explorer.learning_starts:100", "explorer.net_arch:[16]", "member.net_arch:[16]", "member.batch_size:32",
    "segment_length:10",
]  # fmt: skip


@pytest.fixture(autouse=True)
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def test_an_unshared_population_queries_relabels_and_saves_what_its_members_collect(tmp_path) -> None:
    env = make_vec_env(ENV_ID, 1, seed=0)
    storage = RelabelingReplayBuffer(5000, env.observation_space, env.action_space, device="cpu")
    collect_random(storage, env, 300, seed=0)
    options = dict(
        pop_size=2, exchange_every=200, update_passes=2, teacher_weights=TEACHERS, ref_point=[-200.0, -200.0],
        member_kwargs=dict(batch_size=32, policy_kwargs=dict(net_arch=[16, 16]), learning_starts=100), seed=0,
        shared_buffer=False, storage=storage, transfer=False, weight_adaptation=None,
    )  # fmt: skip
    population = MORLDPopulation(env, GroundTruthTeacherReward(TEACHERS), make_mo_env(ENV_ID), **options)
    population.learn(400)
    assert storage.size() == 300  # nobody appends to the pre-training buffer
    sizes = [s.size() for s in population.storages]
    assert sizes == [500, 500]
    collected = population.collected_store()
    assert collected.size() == 300 + 200 + 200  # the pre-training data once, then each member's own
    assert len(valid_segment_starts(collected, 20)[0]) > len(valid_segment_starts(storage, 20)[0])
    np.testing.assert_array_equal(collected.observations[300:500], population.storages[0].observations[300:500])
    # No segment joins two storages: episode ids never repeat across parts.
    ids = collected.episode_ids[:, 0]
    assert np.all(np.diff(ids) >= 0) and ids[299] < ids[300] and ids[499] < ids[500]
    # relabel_all fills every member's storage.
    population.relabel_all()
    assert all((s.cache_versions[: s.size()] >= 0).all() for s in population.storages)
    population.save(tmp_path / "pop")
    fresh_storage = RelabelingReplayBuffer(5000, env.observation_space, env.action_space, device="cpu")
    collect_random(fresh_storage, env, 300, seed=0)
    fresh = MORLDPopulation(
        env, GroundTruthTeacherReward(TEACHERS), make_mo_env(ENV_ID), **{**options, "storage": fresh_storage}
    )
    fresh.load_members(tmp_path / "pop")
    assert [s.size() for s in fresh.storages] == sizes
    assert all(m.replay_buffer.storage is s for m, s in zip(fresh.members, fresh.storages))


def test_lemur_without_shared_buffer_or_relabelling(tmp_path) -> None:
    overrides = [*TINY, "population.shared_buffer:false", "population.relabel:false", "population.engine:sequential"]
    config = load_zoo_config("lemur", ENV_ID, overrides=overrides)
    lemur = LEMUR(ENV_ID, config, tmp_path / "run", seed=0, verbose=0)
    # relabel: false leaves pre-training alone: its k-NN reward is still recomputed at sample time.
    assert lemur.buffer.relabel is True
    lemur.learn()
    assert lemur.buffer.relabel is False and all(not s.relabel for s in lemur.population.storages)
    explorer_states = {tuple(row) for row in lemur.buffer.observations[: lemur.buffer.size(), 0].round(5)}
    dataset = PreferenceDataset.open(tmp_path / "run" / "preferences" / "A")
    later = dataset.steps > 0
    assert later.any()
    first_states = dataset.observations0[later][:, 0].round(5)
    assert any(tuple(row) not in explorer_states for row in first_states)  # queries cut from the members' data
    resumed = LEMUR.load(tmp_path / "run", verbose=0)
    assert [s.size() for s in resumed.population.storages] == [s.size() for s in lemur.population.storages]
