"""Success rates (MO-LunarLander's landing, Meta-World's task success) and the native-objective hypervolume at the
config's ``native_ref_point``, from the env wrapper to results.json and the report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium.envs.box2d.lunar_lander import heuristic

from sb3_lemur.config import ConfigError, load_zoo_config
from sb3_lemur.env_util import make_mo_env
from sb3_lemur.lemur import LEMUR
from sb3_lemur.metrics.front import hypervolume
from sb3_lemur.morld.evaluation import play_episodes
from sb3_lemur.report import find_runs, render
from sb3_lemur.train import main as train_main

LUNAR = "mo-lunar-lander-v3"
DRAWER = "mo-metaworld-drawer-close-v3"
# A few hundred env steps on the paper's MO-LunarLander block: discrete SAC members, the shipped reference points.
TINY_LUNAR = ["n_timesteps:200", "explorer_steps:200", "explorer.learning_starts:100", "population.exchange_every:100",
              "population.pop_size:2", "queries_per_session:10", "total_queries:20", "feedback_interval:100",
              "segment_length:10", "eval_episodes:2", "population.archive_episodes:1", "checkpoint_freq:0",
              "member.batch_size:64", "reward_model.epochs_first:5", "reward_model.epochs_update:2"]  # fmt: skip


def test_lunar_lander_flags_a_landing_and_a_crash() -> None:
    env = make_mo_env(LUNAR)
    env.action_space.seed(0)
    landed = play_episodes(lambda obs: heuristic(env.unwrapped, obs), env, 2, seed=0)  # Gymnasium's scripted lander
    assert [episode.success for episode in landed] == [True, True]
    assert all(episode.native_rewards[-1, 0] == 100.0 for episode in landed)
    engine_off = play_episodes(lambda obs: 0, env, 2, seed=0)  # falls and crashes
    assert [episode.success for episode in engine_off] == [False, False]
    assert all(episode.native_rewards[-1, 0] == -100.0 for episode in engine_off)
    obs, _ = env.reset(seed=0)
    _, reward, terminated, _, info = env.step(0)
    assert not terminated and info["success"] is False and info["crashed"] is False and reward.shape == (4,)
    env.close()


def test_metaworld_success_is_metaworlds_own() -> None:
    from metaworld.policies import SawyerDrawerCloseV3Policy

    env = make_mo_env(DRAWER)
    expert = SawyerDrawerCloseV3Policy()
    closed = play_episodes(lambda obs: expert.get_action(obs), env, 1, seed=0)
    still = play_episodes(lambda obs: np.zeros(4, dtype=np.float32), env, 1, seed=0)  # the drawer stays open
    assert closed[0].success is True and still[0].success is False
    env.close()


def test_native_ref_point_of_the_wrong_length_is_refused_before_any_step(tmp_path: Path) -> None:
    config = load_zoo_config("lemur", LUNAR, overrides=["native_ref_point:[-101.0, -1001.0]"])
    with pytest.raises(ConfigError, match="native_ref_point has 2 entries but mo-lunar-lander-v3 has 4 native"):
        LEMUR(LUNAR, config, run_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.fixture(scope="module")
def lunar_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """LEMUR and the Oracle on MO-LunarLander at a few hundred steps, in one log tree."""
    log_dir = tmp_path_factory.mktemp("lunar")
    previous = th.get_num_threads()
    th.set_num_threads(1)
    try:
        for algo in ("lemur", "oracle"):
            train_main(["--algo", algo, "--env", LUNAR, "-f", str(log_dir), "--verbose", "0", "--no-plots", "-params",
                        *TINY_LUNAR])  # fmt: skip
    finally:
        th.set_num_threads(previous)
    return log_dir


@pytest.mark.parametrize("algo", ["lemur", "oracle"])
def test_lunar_lander_results_carry_the_landing_rate_and_the_benchmarks_hypervolume(lunar_runs: Path, algo: str) -> None:
    (results_file,) = lunar_runs.glob(f"{algo}/{LUNAR}_1/results.json")
    results = json.loads(results_file.read_text())
    assert results["native_ref_point"] == [-101.0, -1001.0, -101.0, -101.0]  # MORL-Generalization's, from the zoo
    assert results["ref_point"] == [-190.0, -100.0]  # the project's rule, in teacher utilities
    for section in (results, results["final_members"]):
        native = np.asarray(section["native_front"])
        assert native.shape == (len(section["front"]), 4)
        # The teacher front is the teachers' weights applied to the native returns: the two fronts are one set.
        weights = np.array([[0.6, 0.3, 0.05, 0.05], [0.6, 0.05, 0.3, 0.05]])
        np.testing.assert_allclose(native @ weights.T, section["front"], rtol=1e-4, atol=1e-3)
        expected = hypervolume(native, np.asarray(results["native_ref_point"]))
        assert section["native_hypervolume"] == pytest.approx(expected)
        # Discounted with the members' gamma, the same: the teacher weights give the discounted teacher front, and
        # the benchmark's point bounds discounted returns (a cost of at most 1 per step sums to more than -101).
        discounted = np.asarray(section["native_front_discounted"])
        np.testing.assert_allclose(discounted @ weights.T, section["front_discounted"], rtol=1e-4, atol=1e-3)
        assert np.all(discounted[:, 2:] > -101.0)
        expected = hypervolume(discounted, np.asarray(results["native_ref_point"]))
        assert expected > 0 and section["native_hypervolume_discounted"] == pytest.approx(expected)
    for rate in (results["success_rate"], results["final_members"]["success_rate"], results["policy_set_success_rate"]):
        assert rate is not None and 0.0 <= rate <= 1.0  # the landing flag reached the evaluation


def test_the_report_sets_native_hypervolumes_against_the_oracles(lunar_runs: Path) -> None:
    runs = find_runs(lunar_runs)
    markdown = render(runs, lunar_runs)
    assert "success rate" in markdown and "[-101.0, -1001.0, -101.0, -101.0]" in markdown
    native = {run.algo: run.results["final_members"]["native_hypervolume"] for run in runs}
    native_section = markdown.split("## Native objectives", 1)[1]
    row = next(line for line in native_section.splitlines() if line.startswith(f"| {LUNAR} | lemur |"))
    assert f"| {native['lemur'] / native['oracle']:.2f} |" in row  # final members' native HV / the Oracle's
    header = next(line for line in native_section.splitlines() if line.startswith("| env |"))
    assert "final members native HV, discounted" in header and "policy set native HV, discounted / Oracle" in header


def test_the_report_sets_discounted_hypervolumes_against_the_oracles(lunar_runs: Path) -> None:
    runs = find_runs(lunar_runs)
    section = render(runs, lunar_runs).split("## Discounted returns", 1)[1].split("## ", 1)[0]
    final = {run.algo: run.results["final_members"]["hypervolume_discounted"] for run in runs}
    policy_set = {run.algo: run.results["hypervolume_discounted"] for run in runs}  # the headline is the archive's
    assert all(run.results["front_set"] == "archive" for run in runs)
    row = next(line for line in section.splitlines() if line.startswith(f"| {LUNAR} | lemur |"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells[4] == f"{final['lemur'] / final['oracle']:.2f}"  # final members' discounted HV / the Oracle's
    assert cells[6] == f"{policy_set['lemur'] / policy_set['oracle']:.2f}"


def test_envs_without_a_native_point_or_success_keep_those_figures_null(tmp_path: Path, one_torch_thread) -> None:
    train_main(["--algo", "oracle", "--env", "mo-two-goal-point-v0", "-f", str(tmp_path), "--verbose", "0", "--no-plots",
                "-params", *TINY_LUNAR])  # fmt: skip
    (results_file,) = tmp_path.glob("oracle/mo-two-goal-point-v0_1/results.json")
    results = json.loads(results_file.read_text())
    assert results["native_ref_point"] is None and results["native_hypervolume"] is None
    assert results["success_rate"] is None and results["policy_set_success_rate"] is None
    assert len(results["native_front"][0]) == 2
    assert "native HV" not in render(find_runs(tmp_path), tmp_path)
