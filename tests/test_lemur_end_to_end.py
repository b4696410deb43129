"""LEMUR and Oracle end to end on the shipped env, kill-and-resume, teachers added / changed mid-run, the CLIs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml

from sb3_lemur.algorithms import load_run
from sb3_lemur.config import configured_envs, load_zoo_config
from sb3_lemur.env_util import make_mo_env
from sb3_lemur.lemur import LEMUR
from sb3_lemur.metrics.front import hypervolume
from sb3_lemur.preferences import PreferenceDataset
from sb3_lemur.train import main as train_main

ENV_ID = "mo-two-goal-point-v0"
ROOT = Path(__file__).resolve().parents[1]
# Small budgets for CI (the shipped config runs 6000 MORL steps; these keep the learning assertion meaningful).
FAST = ["n_timesteps:4000", "explorer_steps:1000", "population.exchange_every:1000"]


@pytest.fixture(autouse=True)
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def random_policy_hypervolume(ref_point: list[float], teachers: np.ndarray, episodes: int = 5) -> float:
    env = make_mo_env(ENV_ID)
    env.action_space.seed(0)
    points = []
    for episode in range(episodes):
        env.reset(seed=episode)
        total, done = np.zeros(2), False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += teachers @ reward
            done = terminated or truncated
        points.append(total)
    return hypervolume(np.array(points), np.array(ref_point))


@pytest.mark.parametrize("algo", ["lemur", "oracle"])
def test_end_to_end_learns_a_front_better_than_random(tmp_path: Path, algo: str) -> None:
    verbose = "1" if algo == "oracle" else "0"  # verbose 1 logs to stdout, CSV and TensorBoard
    results = train_main(["--algo", algo, "--env", ENV_ID, "-f", str(tmp_path), "--verbose", verbose, "-params", *FAST])
    run_dir = tmp_path / algo / f"{ENV_ID}_1"
    saved = json.loads((run_dir / "results.json").read_text())
    # The batched engine (the shipped default) steps all 3 members at once: a turn ends on a whole iteration.
    assert 4000 <= saved["env_steps"] < 4000 + 3 and saved["algo"] == algo
    assert saved["eval_episodes"] == 1 and saved["gamma"] == 0.99  # the evaluation protocol is in the results
    assert saved["returns_discounted"] == {"front": False, "hypervolume": False, "front_discounted": True,
                                           "hypervolume_discounted": True}  # fmt: skip
    teachers = np.array([[0.8, 0.2], [0.2, 0.8]])
    baseline = random_policy_hypervolume(saved["ref_point"], teachers)
    assert saved["hypervolume"] > 2 * baseline, (saved["hypervolume"], baseline)
    # The headline front is the policy set (one row per archived policy); the 3 final members are beside it.
    assert len(saved["final_members"]["front"]) == 3 and len(saved["front"]) == len(saved["archive"]["steps"]) >= 1
    assert len(saved["front"][0]) == 2 and saved["final_members"]["hypervolume"] > 2 * baseline
    if algo == "oracle":
        assert list(run_dir.glob("**/events.out.tfevents.*"))
    if algo == "lemur":
        assert saved["queries_per_teacher"] == {"A": 200, "B": 200}  # M=100 at start and after 2000 steps; budget 300
        assert saved["reward_alignment"]["spearman"] > 0.5
        assert len(PreferenceDataset.open(run_dir / "preferences" / "A")) == 200
    else:
        assert saved["queries_per_teacher"] == {} and saved["reward_alignment"] is None
    assert (run_dir / "plots" / f"pareto_front_{ENV_ID}.png").exists()
    assert {"config.yml", "args.yml", "progress.csv", "checkpoint"} <= {p.name for p in run_dir.iterdir()}
    assert results["hypervolume"] == saved["hypervolume"]


def test_kill_and_resume_loses_no_label_and_respects_the_budget(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "sb3_lemur.train", "--env", ENV_ID, "-f", str(tmp_path), "--verbose", "0", "--no-plots",
               "--threads", "1", "-params", "n_timesteps:5000", "explorer_steps:1000", "population.exchange_every:500",
               "checkpoint_freq:500", "feedback_interval:1000", "queries_per_session:60", "total_queries:240"]  # fmt: skip
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    state_file = run_dir / "checkpoint" / "lemur.json"
    deadline = time.time() + 240
    try:
        # Kill -9 once the MORL stage has checkpointed at least once, after the second feedback session.
        while time.time() < deadline:
            if state_file.exists():
                try:
                    state = json.loads(state_file.read_text())
                except (json.JSONDecodeError, OSError):
                    state = {}
                if state.get("num_timesteps", 0) >= 1500:
                    break
            if process.poll() is not None:
                pytest.fail("the training process ended before it could be killed")
            time.sleep(0.2)
        else:
            pytest.fail("no MORL checkpoint within the deadline")
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    finally:
        if process.poll() is None:
            process.kill()
    labels_at_kill = len(PreferenceDataset.open(run_dir / "preferences" / "A"))
    assert labels_at_kill >= 120
    killed_at = json.loads(state_file.read_text())["num_timesteps"]
    results = train_main(["--resume", str(run_dir), "--verbose", "0", "--no-plots"])
    assert 5000 <= results["env_steps"] < 5000 + 3  # the budget of the original run, not 5000 more
    assert killed_at < 5000
    final_labels = results["queries_per_teacher"]["A"]
    assert labels_at_kill <= final_labels <= 240  # nothing lost, budget respected
    reopened = PreferenceDataset.open(run_dir / "preferences" / "A")
    assert len(reopened) == final_labels
    # The learning curve keeps the evaluations logged before the kill.
    import csv

    with open(run_dir / "progress.csv", newline="") as handle:
        steps = [int(float(row["population/env_steps"])) for row in csv.DictReader(handle)]
    assert 500 <= steps[0] < 503 and steps[-1] == results["env_steps"]
    np.testing.assert_array_equal(np.diff(reopened.query_ids) > 0, True)


def test_teacher_added_and_weights_changed_mid_run(tmp_path: Path) -> None:
    config = load_zoo_config(
        "lemur", ENV_ID,
        overrides=[*FAST, "n_timesteps:3000", "checkpoint_freq:0",
                   "teachers:[{name: A, weights: [0.8, 0.2], schedule: [[1000, [0.3, 0.7]]]}, {name: B, weights: [0.2, 0.8]},"
                   " {name: C, weights: [0.5, 0.5], start_step: 1000}]",
                   "ref_point:[-200, -200, -200]"],
    )  # fmt: skip
    lemur = LEMUR(ENV_ID, config, tmp_path / "run", seed=0, verbose=0)
    lemur.learn(1000)
    assert lemur.active == ["A", "B"] and lemur.population.m == 2
    members_before = [member.actor for member in lemur.population.members]
    lemur.learn(3000)
    assert lemur.active == ["A", "B", "C"]
    assert lemur.population.m == 3 and lemur.reward.reward_dim == 3 and lemur.population.weights.shape == (3, 3)
    # The population kept training: the same SB3 members, not re-initialised.
    assert [member.actor for member in lemur.population.members] == members_before
    assert lemur.queries_used()["C"] > 0
    # Teacher A's labels after step 1000 follow its new weights: the ground truth used for reporting changed too.
    np.testing.assert_allclose(lemur.ground_truth_weights(2000)[0], [0.3, 0.7])
    results = lemur.results()
    assert len(results["front"][0]) == 3 and results["teacher_names"] == ["A", "B", "C"]


def test_oracle_follows_the_changed_weights(tmp_path: Path) -> None:
    config = load_zoo_config(
        "lemur", ENV_ID,
        overrides=[*FAST, "n_timesteps:2000", "checkpoint_freq:0",
                   "teachers:[{name: A, weights: [0.8, 0.2], schedule: [[1000, [0.3, 0.7]]]},"
                   " {name: B, weights: [0.2, 0.8]}]"],
    )  # fmt: skip
    lemur = LEMUR(ENV_ID, config, tmp_path / "run", seed=0, oracle=True, verbose=0)
    lemur.learn(2000)
    np.testing.assert_allclose(lemur.reward.teacher_weights[0], [0.3, 0.7])


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (["populaton.pop_size:3"], "unknown key 'populaton'"),
        (["population.popsize:3"], "unknown key 'popsize' in lemur.yml"),
        (["teachers:[{name: A, weights: [0.8, 0.2, 0.0]}, {name: B, weights: [0.2, 0.8, 0.0]}]", "ref_point:null"],
         "has 3 weights but mo-two-goal-point-v0 has 2"),
        (["teachers:[{name: A, weights: [0.9, 0.2]}]", "ref_point:null"], "must lie on the simplex"),
        (["ref_point:[-200]"], "ref_point has 1 entries but there are 2 teachers"),
    ],
)  # fmt: skip
def test_config_errors_are_one_line(tmp_path: Path, capsys, params: list[str], message: str) -> None:
    with pytest.raises(SystemExit) as raised:
        train_main(["--env", ENV_ID, "-f", str(tmp_path), "--verbose", "0", "-params", *params])
    assert raised.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_cli_errors_for_env_and_resume(tmp_path: Path, capsys) -> None:
    for argv, message in (
        (["--env", "mo-nonexistent-v0", "-f", str(tmp_path)], "has no block for env 'mo-nonexistent-v0'"),
        (["--resume", str(tmp_path)], "not a run directory"),
        (["--algo", "ppo", "--env", ENV_ID], "unknown --algo 'ppo'"),
    ):
        with pytest.raises(SystemExit):
            train_main(argv)
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    with pytest.raises(ValueError, match="unknown env id"):
        config = load_zoo_config("lemur", ENV_ID)
        LEMUR("mo-nonexistent-v0", config, tmp_path / "x", verbose=0)


@pytest.mark.parametrize("env_id", configured_envs("lemur"))
def test_every_shipped_config_builds_its_env_and_algorithm(tmp_path: Path, env_id: str) -> None:
    config = load_zoo_config("lemur", env_id, overrides=["buffer_size:2000"])
    lemur = LEMUR(env_id, config, tmp_path / env_id, seed=0, verbose=0)
    assert lemur.learner is not None and lemur.learner.reward_dim == len(config.teachers)
    population = lemur.make_population()
    assert len(population.members) == config.population.pop_size
    assert type(population.members[0]).__name__ in ("SAC", "TwoRateSAC", "MemberSAC", "SACDiscrete")


def test_every_zoo_file_validates_for_every_env_and_baselines_inherit_lemur() -> None:
    lemur_envs = configured_envs("lemur")
    for file in sorted((ROOT / "zoo_configs").glob("*.yml")):
        data = yaml.safe_load(file.read_text())
        assert "default" in data or data.get("base_config") == "lemur", file
        for env_id in configured_envs(file.stem):
            config = load_zoo_config(file.stem, env_id)
            if file.stem != "lemur" and env_id in lemur_envs:
                # The baselines share LEMUR's teachers, segment length, env-step and explorer budgets (Appendix F).
                reference = load_zoo_config("lemur", env_id)
                for key in ("teachers", "segment_length", "n_timesteps", "explorer_steps", "ref_point", "member"):
                    assert getattr(config, key) == getattr(reference, key), (file.name, env_id, key)


@pytest.mark.parametrize("algo", ["utilitarian", "naive"])
def test_single_policy_baselines_share_the_pipeline(tmp_path: Path, algo: str) -> None:
    config = load_zoo_config(algo, ENV_ID, overrides=["n_timesteps:1000", "explorer_steps:500", "checkpoint_freq:0"])
    lemur = LEMUR(ENV_ID, config, tmp_path / algo, seed=0, algo=algo, verbose=0)
    lemur.learn()
    population = lemur.population
    assert len(population.members) == 1 and population.weight_adaptation is None and not population.transfer
    if algo == "utilitarian":
        # The arithmetic mean of the two teachers' learned utilities.
        assert lemur.reward.reward_dim == 2
        np.testing.assert_allclose(population.weights, [[0.5, 0.5]])
    else:
        # One reward model on the union of both teachers' labels.
        assert lemur.reward.reward_dim == 1 and lemur.reward.teacher_names == ["pooled"]
        assert lemur.learner.fitted["pooled"]
    assert lemur.queries_used() == {"A": 100, "B": 100}
    results = lemur.results()
    assert results["algo"] == algo and len(results["final_members"]["front"]) == 1 and len(results["front"][0]) == 2
    json.dumps(results, allow_nan=False)  # strict JSON: undefined figures are null


def test_same_seed_same_run(tmp_path: Path) -> None:
    overrides = ["n_timesteps:600", "explorer_steps:400", "population.exchange_every:300", "population.pop_size:2",
                 "queries_per_session:30", "total_queries:60", "feedback_interval:300", "checkpoint_freq:0"]  # fmt: skip
    outcomes = []
    for attempt in range(2):
        config = load_zoo_config("lemur", ENV_ID, overrides=overrides)
        lemur = LEMUR(ENV_ID, config, tmp_path / f"run_{attempt}", seed=3, verbose=0)
        lemur.learn()
        labels = PreferenceDataset.open(tmp_path / f"run_{attempt}" / "preferences" / "A")
        outcomes.append((lemur.results()["front"], labels.labels.copy(), labels.observations0.copy()))
    (front_a, labels_a, obs_a), (front_b, labels_b, obs_b) = outcomes
    assert front_a == front_b
    np.testing.assert_array_equal(labels_a, labels_b)
    np.testing.assert_array_equal(obs_a, obs_b)


def test_evaluate_cli_re_evaluates_saved_members(tmp_path: Path, capsys) -> None:
    from sb3_lemur.evaluate import main as evaluate_main

    params = ["n_timesteps:500", "explorer_steps:300", "population.exchange_every:250", "queries_per_session:20"]
    train_main(["--env", ENV_ID, "-f", str(tmp_path), "--verbose", "0", "--no-plots", "-params", *params, "total_queries:20"])
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    results = evaluate_main([str(run_dir), "--episodes", "2"])
    saved = json.loads((run_dir / "evaluation.json").read_text())
    assert saved["eval_episodes"] == 2 and len(saved["final_members"]["front"]) == 3
    assert saved["hypervolume"] == results["hypervolume"]
    assert "member 0 weight" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        evaluate_main([str(tmp_path)])


def test_evaluate_archive_scores_every_archived_policy_and_restores_the_member(tmp_path: Path, capsys) -> None:
    from sb3_lemur.evaluate import main as evaluate_main

    params = ["n_timesteps:750", "explorer_steps:300", "population.exchange_every:250", "queries_per_session:20"]
    train_main(["--env", ENV_ID, "-f", str(tmp_path), "--verbose", "0", "--no-plots", "-params", *params, "total_queries:20"])
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    results = evaluate_main([str(run_dir), "--episodes", "1", "--archive"])
    archive = json.loads((run_dir / "evaluation.json").read_text())["archive"]
    assert json.dumps(archive) == json.dumps(results["archive"]) and "archive:" in capsys.readouterr().out  # NaN sparsity

    lemur = load_run(run_dir, verbose=0)
    population = lemur.population
    entries = population.archive.entries
    assert len(archive["front"]) == len(archive["steps"]) == len(entries) >= 1
    assert archive["steps"] == [entry.step for entry in entries] and all(len(row) == 2 for row in archive["front"])
    ref_point = np.asarray(results["ref_point"])
    assert archive["hypervolume"] == pytest.approx(hypervolume(np.asarray(archive["front"]), ref_point))
    # The member that plays the archived policies gets its own parameters back.
    before = {key: value.clone() for key, value in population.members[0].policy.state_dict().items()}
    again = population.evaluate_archive(episodes=1)
    after = population.members[0].policy.state_dict()
    assert all(th.equal(before[key], after[key]) for key in before)
    np.testing.assert_allclose(again["front"], archive["front"], rtol=1e-5)  # same archived parameters, same episodes


def test_reward_learning_demo_runs(tmp_path: Path) -> None:
    from sb3_lemur.demo import main as demo_main

    summary = demo_main(["--queries", "40", "--buffer-steps", "2000", "--epochs", "10", "-f", str(tmp_path)])
    assert set(summary["teachers"]) == {"A", "B"} and summary["teachers"]["A"]["labels"] == 40
    assert (tmp_path / "reward_models" / "vector_reward.json").exists()


def test_without_pretraining_the_first_session_waits_for_segments(tmp_path: Path) -> None:
    # The sequential engine, whose turns end on the step.
    overrides = ["n_timesteps:1000", "explorer_steps:0", "population.exchange_every:500", "checkpoint_freq:0",
                 "population.engine:sequential"]  # fmt: skip
    lemur = LEMUR(ENV_ID, load_zoo_config("lemur", ENV_ID, overrides=overrides), tmp_path / "run", seed=0, verbose=0)
    lemur.learn()
    assert lemur.explorer_timesteps == 0
    assert lemur.last_feedback_step == 500 and lemur.queries_used() == {"A": 100, "B": 100}
