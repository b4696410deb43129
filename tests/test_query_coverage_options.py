"""Where queries come from and when they are asked: recent-window and mixture sources, disagreement selection, listed
feedback steps, and their config keys."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch as th

from sb3_lemur.config import QUERY_SAMPLER_NAMES, LemurConfig, load_zoo_config, parse_config
from sb3_lemur.preferences.query_sampling import (
    QUERY_SAMPLERS,
    DisagreementQuerySampler,
    EntropyQuerySampler,
    make_query_sampler,
    query_source_kwargs,
)
from sb3_lemur.preferences.schedule import FeedbackSchedule, feedback_schedule, labels_spent
from sb3_lemur.preferences.segments import sample_segments
from sb3_lemur.sections import ConfigError

EPISODE = 100


def store_of(n_episodes: int) -> SimpleNamespace:
    """A one-column buffer of ``n_episodes`` truncated episodes; observation [episode index, step index]."""
    n = n_episodes * EPISODE
    episode = np.repeat(np.arange(n_episodes), EPISODE)
    obs = np.stack([episode, np.tile(np.arange(EPISODE), n_episodes)], axis=1).astype(np.float32)[:, None]
    ends = (np.arange(n) % EPISODE == EPISODE - 1).astype(np.float32)[:, None]
    return SimpleNamespace(
        observations=obs, next_observations=obs + 1, actions=np.zeros((n, 1, 1), np.float32),
        native_rewards=np.zeros((n, 1, 2), np.float32), episode_ids=episode[:, None], dones=ends, timeouts=ends,
        buffer_size=n, n_envs=1, pos=n, full=False,
    )  # fmt: skip


def test_recent_segments_start_in_the_window_and_a_mixture_takes_its_share() -> None:
    store = store_of(10)  # 1000 transitions; the window is the last 2 episodes
    rng = np.random.default_rng(0)
    recent = sample_segments(store, 400, 10, rng, recent_window=200, recent_share=1.0)
    assert (recent.observations[:, 0, 0] >= 8).all()
    mixed = sample_segments(store, 4000, 10, rng, recent_window=200, recent_share=0.5)
    in_window = mixed.observations[:, 0, 0] >= 8
    # half from the window, plus the uniform half's 2 in 10 (segments that start in the window)
    assert 0.55 < in_window.mean() < 0.65
    assert len(np.unique(np.flatnonzero(in_window) % 2)) == 2  # shuffled: not all in one half of the batch
    uniform = sample_segments(store, 4000, 10, rng)
    assert 0.15 < (uniform.observations[:, 0, 0] >= 8).mean() < 0.25


def test_the_window_counts_transitions_over_all_env_columns() -> None:
    # The batched engine's buffer: one column per member's env, each row one transition of every column.
    one = store_of(10)
    store = SimpleNamespace(**{**vars(one), "n_envs": 4})
    for key in ("observations", "next_observations", "actions", "native_rewards", "episode_ids", "dones", "timeouts"):
        setattr(store, key, np.repeat(getattr(one, key), 4, axis=1))
    batch = sample_segments(store, 400, 10, np.random.default_rng(0), recent_window=800, recent_share=1.0)
    # 800 transitions over 4 columns: the last 200 rows of each, its last 2 episodes, and every column is used.
    assert (batch.observations[:, 0, 0] >= 8).all() and len(np.unique(batch.env_indices)) == 4


def test_the_uniform_draw_is_unchanged_by_the_recent_options() -> None:
    store = store_of(5)
    a = sample_segments(store, 50, 10, np.random.default_rng(3))
    b = sample_segments(store, 50, 10, np.random.default_rng(3), recent_window=None, recent_share=0.7)
    c = sample_segments(store, 50, 10, np.random.default_rng(3), recent_window=100, recent_share=0.0)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.starts, c.starts)


def test_a_window_without_a_whole_segment_falls_back_to_the_whole_buffer() -> None:
    store = store_of(3)
    batch = sample_segments(store, 20, 10, np.random.default_rng(0), recent_window=5, recent_share=1.0)
    assert len(batch) == 20


@pytest.mark.parametrize("kwargs", [{"recent_window": 0}, {"recent_window": 10, "recent_share": 1.5}])
def test_bad_recent_options_are_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError, match="recent_"):
        make_query_sampler("uniform", **kwargs)


class SpreadModel:
    """A stand-in reward model: per pair, K = 4 preference probabilities, mean 0.5, with a spread set per pair."""

    device = th.device("cpu")

    def preference_probabilities(self, first, second, n_conditionings, rng) -> th.Tensor:
        episode = first[0][:, 0, 0]  # the first segment's episode index sets the pair's spread
        spread = (episode / 10.0)[None, :] * th.tensor([-1.0, 1.0, -1.0, 1.0])[:, None]
        return 0.5 + spread * 0.4


def test_disagreement_keeps_the_pairs_the_uncertainty_sources_disagree_on_most() -> None:
    store = store_of(10)
    sampler = DisagreementQuerySampler(pool_multiplier=10)
    first, _ = sampler.sample_pairs(store, 20, 10, np.random.default_rng(0), SpreadModel())
    assert first.observations[:, 0, 0].min() >= 8  # the 20 highest spreads of 200 candidates: the last episodes
    # the entropy of the mean ignores the spread (every mean is 0.5): no such preference
    entropy_first, _ = EntropyQuerySampler(pool_multiplier=10).sample_pairs(
        store, 20, 10, np.random.default_rng(0), SpreadModel()
    )
    assert entropy_first.observations[:, 0, 0].min() < 8
    # before the first fit there is no model: uniform pairs
    assert len(sampler.sample_pairs(store, 5, 10, np.random.default_rng(0), None)[0]) == 5


def test_the_config_names_every_sampler_and_maps_query_sources_to_sampler_arguments() -> None:
    assert set(QUERY_SAMPLER_NAMES) == set(QUERY_SAMPLERS)
    config = LemurConfig(query_source="mixture", query_recent_steps=7000, query_recent_share=0.25)
    assert query_source_kwargs(config) == {"recent_window": 7000, "recent_share": 0.25}
    assert query_source_kwargs(LemurConfig(query_source="recent")) == {"recent_window": 10_000, "recent_share": 1.0}
    assert query_source_kwargs(LemurConfig()) == {}


@pytest.mark.parametrize(
    "override, message",
    [
        ({"query_source": "latest"}, "query_source 'latest' is unknown"),
        ({"query_sampler": "variance"}, "query_sampler 'variance' is unknown"),
        ({"query_recent_share": 1.5}, "query_recent_share must be in"),
        ({"query_recent_steps": 0}, "query_recent_steps must be >= 1"),
        ({"feedback_steps": [0, 10_000, 5000]}, "feedback_steps .* increasing order"),
        ({"feedback_steps": []}, "feedback_steps .* non-empty"),
        ({"feedback_steps": [-5, 0]}, "feedback_steps"),
    ],
)
def test_bad_query_options_stop_the_run_in_one_line_naming_the_key(override: dict, message: str) -> None:
    values = load_zoo_config("lemur", "mo-halfcheetah-v5").to_dict()
    with pytest.raises(ConfigError, match=message):
        parse_config({**values, **override})


def test_listed_feedback_steps_ask_more_of_the_budget_early() -> None:
    values = load_zoo_config("lemur", "mo-halfcheetah-v5").to_dict()
    budget = {"n_timesteps": 60_000, "total_queries": 1200, "population": {**values["population"], "exchange_every": 5000}}
    early = parse_config({**values, **budget, "queries_per_session": 240, "feedback_steps": [0, 5000, 10_000, 20_000, 40_000]})
    assert [(s.step, s.queries) for s in feedback_schedule(early)] == [(0, 240), (5000, 240), (10_000, 240),
                                                                       (20_000, 240), (40_000, 240)]  # fmt: skip
    assert labels_spent(early) == 1200
    # steps between turn boundaries: the first boundary at or after each one; two in one turn give one session
    odd = parse_config({**values, **budget, "queries_per_session": 300, "feedback_steps": [0, 3000, 4000, 12_000]})
    assert [s.step for s in feedback_schedule(odd)] == [0, 5000, 15_000]
    uniform = parse_config({**values, **budget, "queries_per_session": 300, "feedback_interval": 15_000})
    assert [s.step for s in feedback_schedule(uniform)] == [0, 15_000, 30_000, 45_000]


def test_the_running_schedule_follows_the_listed_steps_and_resumes_from_the_last_session() -> None:
    schedule = FeedbackSchedule([], {}, interval=60_000, steps=[0, 5000, 20_000])
    due = []
    for step in range(0, 30_001, 5000):
        if schedule.session_due(step):
            schedule.record_session(step)
            due.append(step)
    assert due == [0, 5000, 20_000]
    resumed = FeedbackSchedule([], {}, interval=60_000, steps=[0, 5000, 20_000])
    resumed.last_feedback_step = 5000  # what a checkpoint restores
    assert not resumed.session_due(15_000) and resumed.session_due(20_000)


def test_a_run_asks_at_its_listed_feedback_steps_from_its_recent_data(tmp_path) -> None:
    from sb3_lemur.preferences import PreferenceDataset
    from sb3_lemur.train import main as train_main

    params = [
        "n_timesteps:800", "explorer_steps:0", "buffer_size:3000", "segment_length:10", "queries_per_session:10",
        "total_queries:30", "feedback_steps:[0, 150, 600]", "query_source:recent", "query_recent_steps:200",
        "checkpoint_freq:0", "population.pop_size:2", "population.exchange_every:200", "member.batch_size:32",
        "member.net_arch:[16]", "reward_model.hidden_sizes:[16]", "reward_model.epochs_first:2",
        "reward_model.epochs_update:1", "eval_episodes:1",
    ]  # fmt: skip
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        train_main(["--env", "mo-two-goal-point-v0", "-f", str(tmp_path), "--verbose", "0", "--no-plots", "-params", *params])
    finally:
        th.set_num_threads(threads)
    dataset = PreferenceDataset.open(tmp_path / "lemur" / "mo-two-goal-point-v0_1" / "preferences" / "A")
    # without pre-training the first session waits for the first turn boundary (200), where 0 and 150 are both due;
    # 600 is the next listed step; the budget's third session never comes
    assert sorted(set(dataset.steps.tolist())) == [200, 600]
    assert len(dataset) == 20
    from sb3_lemur.algorithms import load_run

    sampler = load_run(tmp_path / "lemur" / "mo-two-goal-point-v0_1", verbose=0).source.learner.query_sampler
    assert (sampler.recent_window, sampler.recent_share) == (200, 1.0)
