"""experiments/learned_return_probe.py: the learned and true returns it prints are the run's reward model and the
teachers' utilities on the episodes it plays (the probe behind docs/results.md's MO-HalfCheetah finding)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_lemur.algorithms import load_run
from sb3_lemur.env_util import make_mo_env
from sb3_lemur.morld.evaluation import play_episodes
from sb3_lemur.train import main as train_main

ENV_ID = "mo-two-goal-point-v0"
EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
PROBE = EXPERIMENTS / "learned_return_probe.py"
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory) -> tuple[Path, Path]:
    """A LEMUR run (20 labels per teacher) and an Oracle run on the shipped env, at a tiny budget."""
    root = tmp_path_factory.mktemp("probe_runs")
    params = ["n_timesteps:500", "explorer_steps:300", "population.exchange_every:250", "queries_per_session:20",
              "total_queries:20"]  # fmt: skip
    threads = th.get_num_threads()
    th.set_num_threads(1)
    for algo in ("lemur", "oracle"):
        train_main(["--algo", algo, "--env", ENV_ID, "-f", str(root), "--verbose", "0", "--no-plots", "-params", *params])
    th.set_num_threads(threads)
    return root / "lemur" / f"{ENV_ID}_1", root / "oracle" / f"{ENV_ID}_1"


def test_probe_reports_the_run_s_learned_and_true_returns_of_each_policy(tiny_runs, capsys, load_script) -> None:
    run_dir, oracle_dir = tiny_runs
    probe = load_script(PROBE)
    result = probe.main([str(run_dir), str(oracle_dir), "--episodes", "2", "--seed", "7"])
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == json.loads(json.dumps(result))
    returns = result["returns"]
    assert set(returns) == {"still", "random", "oracle_member_for_A", "oracle_member_for_B", "own_policy_for_A",
                            "own_policy_for_B"}  # fmt: skip

    # Recompute "still" by hand: the same seeded episodes, the teachers' anchors on the vector reward, and the run's
    # learned reward model on the same transitions.
    run = load_run(run_dir, log_formats=["csv"], verbose=0)
    space = run.eval_env.action_space
    episodes = play_episodes(lambda obs: np.zeros(space.shape, dtype=np.float32), make_mo_env(ENV_ID), 2, 7)
    reward = run.source.reward
    for index, name in enumerate(reward.teacher_names):
        anchor = np.asarray(run.teacher(name).anchor, dtype=np.float64)
        true = np.mean([(ep.native_rewards.astype(np.float64) @ anchor).sum() for ep in episodes])
        transitions = [(ep.observations, ep.actions, ep.next_observations) for ep in episodes]
        learned = np.mean([reward(*(th.as_tensor(x) for x in arrays)).numpy()[:, index].sum() for arrays in transitions])
        assert returns["still"][name]["true"] == pytest.approx(true, rel=1e-6)
        assert returns["still"][name]["learned"] == pytest.approx(learned, rel=1e-5, abs=1e-5)
    # Different policies, different returns: the probe plays each policy, not one episode four times.
    assert returns["random"]["A"]["true"] != returns["still"]["A"]["true"]
    # The run's own policy for A is its archived policy for weight (1, 0), replayed on the same seeded episodes.
    own = play_episodes(lambda obs: np.asarray(run.predict(obs, weight=np.eye(2)[0])[0]), make_mo_env(ENV_ID), 2, 7)
    anchor = np.asarray(run.teacher("A").anchor, dtype=np.float64)
    own_true = np.mean([(ep.native_rewards.astype(np.float64) @ anchor).sum() for ep in own])
    assert returns["own_policy_for_A"]["A"]["true"] == pytest.approx(own_true, rel=1e-6)


def test_refit_probe_fits_fresh_models_on_the_run_s_own_labels_with_each_setting(tiny_runs, capsys, load_script) -> None:
    run_dir, oracle_dir = tiny_runs
    refit = load_script(EXPERIMENTS / "refit_probe.py")
    result = refit.main([str(run_dir), str(oracle_dir), "--epochs", "5", "--episodes", "1",
                         "--set", "", "--set", "weight_decay=0.5,hidden_sizes=[8]"])  # fmt: skip
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == json.loads(json.dumps(result))
    assert result["labels"] == {"A": 20, "B": 20}  # every label the run's log holds, no other
    assert set(result["settings"]) == {"run", "weight_decay=0.5,hidden_sizes=[8]"}
    run_fit, other_fit = (result["settings"][k][0]["learned"] for k in ("run", "weight_decay=0.5,hidden_sizes=[8]"))
    assert set(run_fit) == {"still", "random", "oracle_member_for_A", "oracle_member_for_B", "own_policy_for_A",
                            "own_policy_for_B"}  # fmt: skip
    assert run_fit["still"] != other_fit["still"]  # the setting reaches the refitted model
    # The true returns are the teachers' utilities of the same episodes the probe plays.
    run = load_run(run_dir, log_formats=["csv"], verbose=0)
    space = run.eval_env.action_space
    (episode,) = play_episodes(lambda obs: np.zeros(space.shape, dtype=np.float32), make_mo_env(ENV_ID), 1, 1000)
    anchors = np.stack([np.asarray(run.teacher(n).anchor, dtype=np.float64) for n in ("A", "B")])
    np.testing.assert_allclose(result["true"]["still"], (episode.native_rewards.astype(np.float64) @ anchors.T).sum(0))
    # Only teachers whose Oracle policy truly beats keeping still are asked whether it is learned as better.
    truly_better = {n for i, n in enumerate("AB") if result["true"]["oracle_member_for_" + n][i] > result["true"]["still"][i]}
    assert set(result["settings"]["run"][0]["running_above_still"]) == truly_better
