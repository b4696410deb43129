"""Every ``--algo`` of the train CLI, for a few hundred steps on the shipped envs: one results.json schema for all."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sb3_lemur.algorithms import ALGORITHMS
from sb3_lemur.export import load_class
from sb3_lemur.policy_set import read_policy_set
from sb3_lemur.train import main as train_main

TINY = ["n_timesteps:300", "explorer_steps:200", "explorer.learning_starts:100", "population.exchange_every:150",
        "population.pop_size:2", "queries_per_session:20", "total_queries:40", "feedback_interval:150",
        "checkpoint_freq:0", "ppo.n_steps:64", "ppo.n_minibatches:2", "envelope.learning_starts:100",
        "moral.expert_steps:300", "moral.expert_learning_starts:100", "moral.demo_episodes:2",
        "moral.airl_generator_steps:300", "moral.airl_generator_learning_starts:100", "moral.airl_disc_update_interval:100",
        "moral.active_queries:20", "moral.query_interval:10"]  # fmt: skip
# Keys every results.json has, whatever the algorithm (the schema is in docs/guide/runs.md).
COMMON_KEYS = {
    "env", "algo", "seed", "env_steps", "explorer_steps", "queries_per_teacher", "wall_time_s", "teacher_names", "front",
    "front_discounted", "hypervolume", "hypervolume_discounted", "ref_point", "sparsity", "eum", "cardinality", "weights",
    "reward_alignment", "success_rate",
}  # fmt: skip


# Every algo on continuous actions, plus the algos whose discrete path differs (Envelope Q-learning, SAC-discrete).
CASES = [(algo, "mo-two-goal-point-v0") for algo in ALGORITHMS]
CASES += [(algo, "mo-two-goal-point-discrete-v0") for algo in ("pbmorl_naive", "fpbrl", "moral")]


@pytest.mark.parametrize(("algo", "env_id"), CASES)
def test_every_algo_trains_and_writes_results(tmp_path: Path, algo: str, env_id: str, one_torch_thread) -> None:
    train_main(["--algo", algo, "--env", env_id, "-f", str(tmp_path), "--verbose", "0", "--no-plots", "-params", *TINY])
    (results_file,) = tmp_path.glob(f"{algo}/{env_id}_1/results.json")
    results = json.loads(results_file.read_text())  # strict JSON: undefined figures are null
    assert COMMON_KEYS <= set(results), COMMON_KEYS - set(results)
    assert results["algo"] == algo and results["env"] == env_id
    assert results["env_steps"] >= 300 and results["explorer_steps"] == 200
    assert results["teacher_names"] == ["A", "B"] and results["hypervolume"] is not None
    assert all(len(point) == 2 for point in results["front"])  # ground-truth teacher returns, whatever the reward
    # Both fronts: the headline is the policy set (the archive re-played), the final members are beside it.
    assert results["front_set"] == "archive" and results["front_returns"] == "true"
    assert results["final_members"]["front"] and results["final_members"]["hypervolume"] is not None
    policies = read_policy_set(results_file.parent)["policies"]
    assert len(policies) == len(results["front"])
    model = load_class(policies[0]["load_with"]).load(results_file.parent / "policy_set" / policies[0]["file"])
    obs = model.observation_space.sample()
    assert model.action_space.contains(np.asarray(model.predict(obs, deterministic=True)[0]).astype(model.action_space.dtype))
    if algo != "oracle":
        assert sum(results["queries_per_teacher"].values()) > 0
    else:
        assert results["reward_alignment"] is None


# MO-HalfCheetah's zoo block asks by disagreement over the mixture source, and every algo that starts from LEMUR's block
# inherits it: the learners whose models differ from LEMUR's (PbMORL's vector model, FPbRL's welfare learner) must score
# disagreement too.
@pytest.mark.parametrize("algo", ["pbmorl_naive", "fpbrl"])
def test_learners_ask_by_disagreement_over_the_mixture(tmp_path: Path, algo: str, one_torch_thread) -> None:
    params = [*TINY, "query_sampler:disagreement", "query_source:mixture", "query_recent_steps:200"]
    train_main(["--algo", algo, "--env", "mo-two-goal-point-v0", "-f", str(tmp_path), "--verbose", "0", "--no-plots",
                "-params", *params])  # fmt: skip
    (results_file,) = tmp_path.glob(f"{algo}/mo-two-goal-point-v0_1/results.json")
    assert json.loads(results_file.read_text())["queries_per_teacher"] == {"A": 40, "B": 40}
