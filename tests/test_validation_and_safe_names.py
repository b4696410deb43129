"""Bad input is stopped at the door (one line naming the key, exit code 2, no run folder), and no user string becomes
a path outside the run directory."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sb3_lemur.config import ConfigError, load_zoo_config, parse_config
from sb3_lemur.env_util import make_mo_env
from sb3_lemur.evaluate import main as evaluate_main
from sb3_lemur.experiment import ExperimentError, load_experiment
from sb3_lemur.lemur import LEMUR
from sb3_lemur.preferences.teachers import ScriptedTeacher
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.reward_models.teacher_model import TeacherRewardModel
from sb3_lemur.reward_models.vector_reward import VectorRewardModel
from sb3_lemur.safe_paths import UnsafeNameError, check_name, path_under
from sb3_lemur.train import main as train_main
from wrappers.learned_reward import LearnedVectorReward

ENV_ID = "mo-two-goal-point-v0"
TINY = ["buffer_size:2000", "member.net_arch:[8]", "explorer.net_arch:[8]", "reward_model.hidden_sizes:[8]"]
TRAVERSALS = ["../../../escaped", "/tmp/absolute-escape", "a/b", "..", ".hidden", "", "x" * 65, "a..b", "a\\b", "é"]


def teachers(name: str) -> str:
    return f"teachers:[{{name: '{name}', weights: [0.8, 0.2]}}, {{name: B, weights: [0.2, 0.8]}}]"


def cli_cases(tmp_path: Path) -> list[tuple[list[str], str]]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    bad_yaml = tmp_path / "bad.yml"
    bad_yaml.write_text(f"{ENV_ID}:\n  n_timesteps: [1\n")
    not_a_mapping = tmp_path / "list.yml"
    not_a_mapping.write_text(f"{ENV_ID}: 3\n")
    return [
        (["-n", "-5"], "-n/--n-timesteps"),
        (["-n", "0"], "-n/--n-timesteps"),
        (["--threads", "-1"], "--threads"),
        (["--seed", "-3"], "--seed"),
        (["--verbose", "7"], "--verbose"),
        (["-f", str(a_file)], "-f/--log-folder"),
        (["-conf", str(bad_yaml)], "bad.yml is not valid YAML"),
        (["-conf", str(tmp_path)], "is not a file"),
        (["-conf", str(not_a_mapping)], "the block of 'mo-two-goal-point-v0' must be a mapping"),
        (["-params", "segment_length:500"], "segment_length 500 is longer than mo-two-goal-point-v0's episodes"),
        (["-params", "queries_per_session:0"], "queries_per_session must be >= 1"),
        (["-params", "max_padded_share:1.5"], "max_padded_share is a share in [0, 1] (or null for no cap), got 1.5"),
        (["-params", "member.batch_size:0"], "member.batch_size must be >= 1"),
        (["-params", "buffer_size:0"], "buffer_size must be >= 1"),
        (["-params", "population.pop_size:three"], "population.pop_size must be an integer >= 1, got 'three'"),
        (["-params", "population.pop_size:0"], "population.pop_size must be >= 1"),
        (["-params", "eval_episodes:0"], "eval_episodes must be >= 1"),
        (["-params", "n_timesteps:-1"], "n_timesteps must be >= 1"),
        (["-params", "n_timesteps:2.5"], "n_timesteps must be an integer"),
        (["-params", "n_timesteps:1e4"], "YAML reads 1e4 as a string"),
        (["-params", "total_queries:-3"], "total_queries must be >= 0"),
        (["-params", "member.gamma:1.5"], "member.gamma must be in (0, 1]"),
        (["-params", "member.learning_rate:0"], "member.learning_rate must be > 0"),
        (["-params", "member.net_arch:[64, -1]"], "member.net_arch must be >= 1"),
        (["-params", "reward_model.hidden_sizes:[]"], "reward_model.hidden_sizes must be a non-empty list"),
        (["-params", "reward_model.epochs_first:0"], "reward_model.epochs_first must be >= 1"),
        (["-params", "explorer.k:0"], "explorer.k must be >= 1"),
        (["-params", "relabel_all:maybe"], "relabel_all must be true or false"),
        (["-params", "query_sampler:7"], "query_sampler must be a string"),
        (["-params", "population.pop_size:[1"], "the value is not valid YAML"),
        (["-params", ":3"], "has an empty key"),
        (["-params", "teachers:[{name: A, weights: [0.8, 0.2], eps: 2}, {name: B, weights: [0.2, 0.8]}]"], "eps must be"),
        (["-params", teachers("../../../x")], "teachers[0].name must be"),
        (["-params", teachers("/abs")], "teachers[0].name must be"),
        (["--algo", "ppo"], "unknown --algo 'ppo'"),
        (["--env", "../../etc"], "has no block for env '../../etc'"),
    ]


def test_every_bad_cli_input_exits_2_with_one_line_naming_the_key_and_leaves_no_run_folder(tmp_path: Path, capsys) -> None:
    logs = tmp_path / "logs"
    for argv, message in cli_cases(tmp_path):
        argv = ["--env", ENV_ID, "-f", str(logs), "--verbose", "0", *argv]  # the case's own flags come last and win
        with pytest.raises(SystemExit) as raised:
            train_main(argv)
        err = capsys.readouterr().err.strip()
        assert raised.value.code == 2, argv
        assert message in err and len(err.splitlines()) == 1, (argv, err)
        assert not list(logs.rglob("args.yml")) and not list(logs.rglob(f"{ENV_ID}_*")), (argv, "half-made run folder")


def test_resume_refuses_flags_that_would_change_the_run(tmp_path: Path, capsys) -> None:
    run = tmp_path / "lemur" / f"{ENV_ID}_1"
    run.mkdir(parents=True)
    (run / "args.yml").write_text(yaml.safe_dump({"algo": "lemur", "env": ENV_ID, "seed": 0, "hyperparams": []}))
    (run / "config.yml").write_text("{}\n")
    for argv, message in ((["--algo", "oracle"], "drop --algo 'oracle'"), (["--env", "x"], "drop --env"),
                          (["--seed", "3"], "drop --seed 3"), (["-params", "n_timesteps:5"], "drop -params")):  # fmt: skip
        with pytest.raises(SystemExit) as raised:
            train_main(["--resume", str(run), *argv])
        err = capsys.readouterr().err.strip()
        assert raised.value.code == 2 and message in err and len(err.splitlines()) == 1, err


def test_evaluate_refuses_zero_episodes(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as raised:
        evaluate_main([str(tmp_path), "--episodes", "0"])
    assert raised.value.code == 2 and "--episodes" in capsys.readouterr().err


def test_api_bad_inputs_raise_before_any_work(tmp_path: Path) -> None:
    config = load_zoo_config("lemur", ENV_ID, overrides=TINY)
    with pytest.raises(ConfigError, match="segment_length 101 is longer"):
        LEMUR(ENV_ID, load_zoo_config("lemur", ENV_ID, overrides=[*TINY, "segment_length:101"]), tmp_path / "a", verbose=0)
    assert not (tmp_path / "a").exists()
    bad = ScriptedTeacher("../../escaped", [0.8, 0.2])
    with pytest.raises(ConfigError, match=r"teachers\[0\].name must be"):
        LEMUR(ENV_ID, config, tmp_path / "b", teachers=[bad, ScriptedTeacher("B", [0.2, 0.8])], verbose=0)
    assert not (tmp_path / "b").exists()
    with pytest.raises(ConfigError, match="member.batch_size must be >= 1"):
        parse_config({**config.to_dict(), "member": {**config.to_dict()["member"], "batch_size": 0}})
    lemur = LEMUR(ENV_ID, config, tmp_path / "c", verbose=0)
    with pytest.raises(ValueError, match="n_queries must be a non-negative integer"):
        lemur.learner.collect(lemur.buffer, -1, 0)


def test_learned_reward_wrapper_refuses_a_model_for_another_observation_size() -> None:
    env = make_mo_env(ENV_ID)
    obs_dim = env.observation_space.shape[0]
    wrong = TeacherRewardModel(obs_dim + 3, 2, [0.5, 0.5], RewardModelConfig(hidden_sizes=[8]))
    with pytest.raises(ValueError, match=f"observations of size {obs_dim + 3} but .* has {obs_dim}"):
        LearnedVectorReward(env, VectorRewardModel([wrong]))
    right = TeacherRewardModel(obs_dim, 2, [0.5, 0.5], RewardModelConfig(hidden_sizes=[8]))
    LearnedVectorReward(env, VectorRewardModel([right]))


@pytest.mark.parametrize("name", TRAVERSALS)
def test_unsafe_names_are_refused_everywhere_they_become_paths(tmp_path: Path, name: str) -> None:
    with pytest.raises(UnsafeNameError):
        check_name(name, "teacher name")
    with pytest.raises(ConfigError, match=r"teachers\[0\].name"):
        load_zoo_config("lemur", ENV_ID, overrides=[teachers(name)])
    experiment = tmp_path / "experiment.yml"
    experiment.write_text(yaml.safe_dump({"runs": [{"algo": "lemur", "env": ENV_ID, "name": name}]}))
    with pytest.raises(ExperimentError, match=r"runs\[0\].name must be"):
        load_experiment(experiment)


def test_no_file_is_written_outside_the_run_directory(tmp_path: Path) -> None:
    """Traversal through every user string that names a file, by the API and the CLI: nothing lands outside."""
    run_root = tmp_path / "root" / "logs"
    run_root.mkdir(parents=True)
    outside_before = {p for p in tmp_path.rglob("*") if run_root not in p.parents and p != run_root}
    config = load_zoo_config("lemur", ENV_ID, overrides=TINY)
    for i, name in enumerate(["../../../escaped", str(tmp_path / "absolute"), "../sibling"]):
        with pytest.raises(ConfigError):
            LEMUR(ENV_ID, config, run_root / f"api{i}", teachers=[ScriptedTeacher(name, [0.8, 0.2])], verbose=0)
        with pytest.raises(SystemExit):
            train_main(["--env", ENV_ID, "-f", str(run_root), "--verbose", "0", "-params", teachers(name)])
        with pytest.raises(SystemExit):  # an env id that is a path
            train_main(["--env", name, "-f", str(run_root), "--verbose", "0"])
    # A teacher whose name slipped past the config (a subclass, a changed attribute) still cannot write outside.
    lemur = LEMUR(ENV_ID, config, run_root / "ok", verbose=0)
    evil = ScriptedTeacher("A2", [0.5, 0.5])
    evil.name = "../../../escaped"
    with pytest.raises(UnsafeNameError):
        lemur.learner.add_teacher(evil)
    lemur.learner.trainers["A"].model.teacher_name = "../../escaped"
    with pytest.raises(UnsafeNameError):
        lemur.learner.vector_reward.save(run_root / "ok" / "models")
    with pytest.raises(UnsafeNameError):
        path_under(run_root, "..", "x")
    outside_after = {p for p in tmp_path.rglob("*") if run_root not in p.parents and p != run_root}
    assert outside_after == outside_before, sorted(map(str, outside_after - outside_before))


def test_every_shipped_config_and_its_defaults_pass_the_rules() -> None:
    """The rules accept every shipped block, and every default (what config.yml holds and a resume re-validates)."""
    from sb3_lemur.config import ZOO_CONFIG_DIR, read_zoo_file

    files = sorted(ZOO_CONFIG_DIR.glob("*.yml")) + sorted(ZOO_CONFIG_DIR.glob("*/*.yml"))
    assert files
    for file in files:
        for env_id in read_zoo_file(file):
            parse_config(load_zoo_config(file.stem, env_id, file).to_dict(), where=f"{file} {env_id}")
