"""experiments/learned_return_probe.py: the learned and true returns it prints are the run's reward model and the
teachers' utilities on the episodes it plays (the probe behind docs/results.md's MO-HalfCheetah finding)."""

from __future__ import annotations

import importlib.util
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
PROBE = Path(__file__).resolve().parents[1] / "experiments" / "learned_return_probe.py"
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def load_probe():
    spec = importlib.util.spec_from_file_location("learned_return_probe", PROBE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_probe_reports_the_run_s_learned_and_true_returns_of_each_policy(tmp_path: Path, capsys) -> None:
    params = ["n_timesteps:500", "explorer_steps:300", "population.exchange_every:250", "queries_per_session:20",
              "total_queries:20"]  # fmt: skip
    for algo in ("lemur", "oracle"):
        train_main(["--algo", algo, "--env", ENV_ID, "-f", str(tmp_path), "--verbose", "0", "--no-plots", "-params", *params])
    run_dir, oracle_dir = tmp_path / "lemur" / f"{ENV_ID}_1", tmp_path / "oracle" / f"{ENV_ID}_1"
    probe = load_probe()
    result = probe.main([str(run_dir), str(oracle_dir), "--episodes", "2", "--seed", "7"])
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == json.loads(json.dumps(result))
    returns = result["returns"]
    assert set(returns) == {"still", "random", "oracle_member_for_A", "oracle_member_for_B"}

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
