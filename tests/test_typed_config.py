"""Typed configs: YAML values coerced to their types, unknown keys answered with the closest name, ranges checked,
``yaml.safe_load``, sections that stay dataclasses, baseline sections registered by the baselines, and a run saved
before configs were typed still loads and resumes."""

from __future__ import annotations

import ast
import copy
import dataclasses
import pickle
from pathlib import Path

import pytest
import yaml

from sb3_lemur import config as config_module
from sb3_lemur.baselines.settings import EnvelopeConfig, FPbRLConfig, MORALConfig, PPOConfig
from sb3_lemur.config import (
    ZOO_CONFIG_DIR,
    ConfigError,
    LemurConfig,
    PopulationConfig,
    load_zoo_config,
    parse_config,
    register_section,
    registered_sections,
)
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.sections import section
from sb3_lemur.train import build_parser, setup
from sb3_lemur.train import main as train_main

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "mo-two-goal-point-v0"
# config.yml of a run started before the configs were typed (``load_zoo_config("lemur", ENV_ID).to_dict()`` at commit
# a5f3265, written by train with yaml.safe_dump), verbatim.
OLD_CONFIG_YML = """\
n_timesteps: 6000
explorer_steps: 2000
buffer_size: 20000
segment_length: 25
pad_terminations: true
queries_per_session: 100
total_queries: 300
feedback_interval: 2000
query_sampler: uniform
relabel_all: false
eval_episodes: 1
checkpoint_freq: 2000
ref_point:
- -200.0
- -200.0
n_envs: 1
env_kwargs: {}
device: auto
teachers:
- name: A
  weights:
  - 0.8
  - 0.2
  preset: oracle
  eps: null
  start_step: 0
  schedule: []
  scale: 1.0
  kind: scripted
- name: B
  weights:
  - 0.2
  - 0.8
  preset: oracle
  eps: null
  start_step: 0
  schedule: []
  scale: 1.0
  kind: scripted
reward_model:
  kind: weight_conditioned
  hidden_sizes:
  - 64
  - 64
  learning_rate: 0.001
  batch_size: 64
  kappa: 30.0
  label_weights: dirichlet
  ensemble_size: 3
  conditioning: anchor
  normalize_inputs: true
  use_next_obs: true
  weight_decay: 0.0
  epochs_first: 50
  epochs_update: 20
  absorbing: true
  validation_fraction: 0.0
  early_stopping_patience: 0
population:
  pop_size: 3
  exchange_every: 1000
  update_passes: 10
  neighborhood_size: 2
  weight_adaptation: psa
  delta: 0.1
  transfer: true
  shared_buffer: true
  relabel: true
  scalarization: ws
  engine: sequential
  transfer_rule: morld
member:
  learning_rate: 0.001
  critic_learning_rate: null
  ent_coef_learning_rate: null
  actor_update_freq: 1
  vector_critic: false
  network_init: sb3
  batch_size: 128
  gamma: 0.99
  tau: 0.005
  learning_starts: 0
  train_freq: 1
  gradient_steps: 1
  target_entropy_scale: null
  target_entropy_convention: morl_generalization
  net_arch:
  - 64
  - 64
explorer:
  learning_rate: 0.001
  batch_size: 64
  learning_starts: 200
  k: 5
  log_distance: false
  max_reference: 10000
  net_arch:
  - 64
  - 64
envelope:
  learning_rate: 0.0003
  batch_size: 256
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 500
  n_weight_samples: 16
  exploration_fraction: 0.2
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  homotopy_steps: 50000
  net_arch:
  - 256
  - 256
ppo:
  learning_rate: 0.0003
  n_steps: 2048
  n_minibatches: 32
  n_epochs: 10
  clip_range: 0.2
  gae_lambda: 0.95
  ent_coef: 0.0
  net_arch:
  - 256
  - 256
fpbrl:
  ggf_weights: null
  return_decay: 0.9
moral:
  expert_steps: 1000000
  expert_learning_starts: 10000
  expert_batch_size: 256
  expert_learning_rate: 0.0003
  expert_buffer_size: 1000000
  expert_ent_coef: 0.2
  expert_tau: 0.005
  expert_net_arch:
  - 256
  - 256
  demo_episodes: 50
  demo_deterministic: false
  airl_hidden: 32
  airl_generator_steps: 200000
  airl_disc_update_interval: 1024
  airl_disc_epochs: 10
  airl_disc_batch: 256
  airl_learning_rate: 0.0003
  airl_generator_buffer: 300000
  airl_generator_batch: 256
  airl_generator_learning_starts: 10000
  airl_generator_net_arch:
  - 256
  - 256
  sac_learning_rate: 0.0003
  sac_batch_size: 256
  active_queries: 5000
  query_interval: 200
  candidate_pairs: 64
  posterior_particles: 2000
  bt_beta: 1.0
human:
  host: 127.0.0.1
  port: 0
  refit_labels: 10
  lease_timeout_s: 300.0
  fps: 15
  frame_size: 256
"""


def cli_error(tmp_path: Path, capsys, *params: str) -> str:
    with pytest.raises(SystemExit) as raised:
        train_main(["--env", ENV_ID, "-f", str(tmp_path / "logs"), "--verbose", "0", "-params", *params])
    err = capsys.readouterr().err.strip()
    assert raised.value.code == 2 and len(err.splitlines()) == 1, err
    assert not (tmp_path / "logs").exists(), "a refused config must leave no run folder"
    return err


def test_yaml_numbers_without_a_tag_are_coerced(tmp_path: Path) -> None:
    (tmp_path / "lemur.yml").write_text((ZOO_CONFIG_DIR / "lemur.yml").read_text())
    mine = tmp_path / "mine.yml"
    mine.write_text(f"base_config: lemur\n{ENV_ID}:\n  member:\n    learning_rate: 3e-4\n  population:\n    delta: 5e-2\n")
    assert yaml.safe_load(mine.read_text())[ENV_ID]["member"]["learning_rate"] == "3e-4"  # YAML 1.1 reads a string
    config = load_zoo_config("mine", ENV_ID, mine)
    assert config.member.learning_rate == pytest.approx(3e-4) and isinstance(config.member.learning_rate, float)
    assert config.population.delta == pytest.approx(0.05)
    # The same through -params, in a baseline's section too, and a quoted integer.
    config = load_zoo_config("lemur", ENV_ID, overrides=["reward_model.learning_rate:1e-3", "ppo.learning_rate:3e-4",
                                                           "population.pop_size:'4'"])  # fmt: skip
    assert config.reward_model.learning_rate == pytest.approx(1e-3) and config.ppo.learning_rate == pytest.approx(3e-4)
    assert config.population.pop_size == 4 and isinstance(config.population.pop_size, int)
    # YAML writes 1e6 as a float: an integral float is an integer.
    assert load_zoo_config("lemur", ENV_ID, overrides=["n_timesteps:1.0e+4"]).n_timesteps == 10_000


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (["member.learning_rate:fast"], "member.learning_rate must be a number > 0, got 'fast'"),
        (["moral.expert_learning_rate:slow"], "moral.expert_learning_rate must be a number > 0, got 'slow'"),
        (["member.learning_rate:.inf"], "member.learning_rate must be a number > 0, got inf"),
        (["population.pop_size:true"], "population.pop_size must be an integer >= 1, got True"),
        (["population.transfer:1"], "population.transfer must be true or false, got 1"),
        (["member.net_arch:[64, wide]"], "member.net_arch must be an integer >= 1, got 'wide'"),
        (["env_kwargs:3"], "env_kwargs must be a mapping, got 3"),
        (["teachers:[{weights: [0.8, 0.2]}]"], "teachers.name is required"),
    ],
)
def test_values_of_the_wrong_type_are_refused_in_one_line_naming_the_key(
    tmp_path: Path, capsys, params: list[str], message: str
) -> None:
    assert message in cli_error(tmp_path, capsys, *params)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (["population.pop_sise:3"], "unknown key 'pop_sise' in lemur.yml [mo-two-goal-point-v0] [population]; "
                                    "did you mean 'pop_size'?"),
        (["n_timestep:3"], "unknown key 'n_timestep' in lemur.yml [mo-two-goal-point-v0]; did you mean 'n_timesteps'?"),
        (["moral.expert_step:3"], "[moral]; did you mean 'expert_steps'?"),
        (["reward_model.hiden_sizes:[8]"], "[reward_model]; did you mean 'hidden_sizes'?"),
        (["teachers:[{name: A, weight: [1.0, 0.0]}]"], "unknown key 'weight' in lemur.yml [mo-two-goal-point-v0] "
                                                       "[teachers[0]]; did you mean 'weights'?"),
        (["population.zzz:3"], "unknown key 'zzz' in lemur.yml [mo-two-goal-point-v0] [population]: valid keys are "
                               "archive_episodes, archive_size, delta, engine"),
    ],
)  # fmt: skip
def test_an_unknown_key_gets_the_closest_valid_name(tmp_path: Path, capsys, params: list[str], message: str) -> None:
    assert message in cli_error(tmp_path, capsys, *params)


def test_the_api_raises_the_same_one_line_errors() -> None:
    with pytest.raises(ConfigError, match=r"^unknown key 'pop_sise' in population; did you mean 'pop_size'\?$"):
        PopulationConfig(pop_sise=3)
    with pytest.raises(ConfigError, match=r"^population.pop_size must be >= 1, got 0$"):
        dataclasses.replace(PopulationConfig(), pop_size=0)
    with pytest.raises(ConfigError, match=r"^unknown key 'pop_sise' in population; did you mean 'pop_size'\?$"):
        LemurConfig(population={"pop_sise": 3})
    with pytest.raises(ConfigError, match=r"^moral.bt_beta must be > 0, got 0$"):
        LemurConfig(moral={"bt_beta": 0})
    with pytest.raises(ConfigError, match="kind 'mlp' is unknown"):  # a section's own check, still one line
        RewardModelConfig(kind="mlp")
    assert RewardModelConfig(learning_rate="2e-4").learning_rate == pytest.approx(2e-4)


def test_zoo_files_are_read_with_safe_load_keeping_tags_and_merges(tmp_path: Path) -> None:
    file = tmp_path / "anchors.yml"
    file.write_text(
        "default: &default\n  n_timesteps: 500\n  member:\n    learning_rate: !!float 1e-3\n"
        f"  teachers: [{{name: A, weights: [0.8, 0.2]}}, {{name: B, weights: [0.2, 0.8]}}]\n"
        f"{ENV_ID}:\n  <<: *default\n  segment_length: 10\n"
    )
    config = load_zoo_config("anchors", ENV_ID, file)
    assert config.n_timesteps == 500 and config.member.learning_rate == pytest.approx(1e-3) and config.segment_length == 10
    unsafe = tmp_path / "unsafe.yml"
    unsafe.write_text(f"{ENV_ID}:\n  device: !!python/object/apply:os.getcwd []\n")
    with pytest.raises(ConfigError, match="unsafe.yml is not valid YAML"):
        load_zoo_config("unsafe", ENV_ID, unsafe)
    source = (ROOT / "sb3_lemur" / "config.py").read_text()
    assert "FullLoader" not in source and "yaml.load(" not in source


def test_sections_stay_dataclasses() -> None:
    config = load_zoo_config("moral", ENV_ID)
    assert dataclasses.is_dataclass(config) and dataclasses.is_dataclass(config.population)
    assert dataclasses.asdict(config.envelope) == config.to_dict()["envelope"]
    assert [f.name for f in dataclasses.fields(EnvelopeConfig)][:2] == ["learning_rate", "batch_size"]
    assert dataclasses.replace(config.reward_model, label_weights="anchor").label_weights == "anchor"
    assert copy.deepcopy(config) == config and pickle.loads(pickle.dumps(config)) == config
    assert dataclasses.replace(config, n_timesteps=5).moral == config.moral
    assert config.moral.expert_steps == 3000 and config.population.pop_size == 3
    # Defaults are the same as before (the sections' own, and every registered section on a bare config).
    bare = LemurConfig()
    assert bare.ppo == PPOConfig() and bare.fpbrl == FPbRLConfig() and bare.moral == MORALConfig()
    assert bare.envelope.learning_rate == 3e-4 and bare.population.pop_size == 6 and bare.member.net_arch == [256, 256]
    config.moral = {"expert_steps": 7}  # assigning a registered section validates it and keeps it in to_dict
    assert config.moral.expert_steps == 7 and config.to_dict()["moral"]["expert_steps"] == 7


def test_the_core_config_never_imports_a_baseline_and_baselines_register_their_sections() -> None:
    tree = ast.parse((ROOT / "sb3_lemur" / "config.py").read_text())
    imported = [node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    imported += [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names]
    assert not [name for name in imported if name and "baselines" in name], imported
    sections = registered_sections()
    for name, model in (("envelope", EnvelopeConfig), ("ppo", PPOConfig), ("fpbrl", FPbRLConfig), ("moral", MORALConfig)):
        assert sections[name] is model
    assert [f.name for f in dataclasses.fields(LemurConfig) if f.name in sections] == [
        "reward_model", "population", "member", "explorer", "human"
    ]  # fmt: skip


def test_a_plugin_section_is_parsed_validated_and_saved() -> None:
    @section("plugin")
    class PluginConfig:
        steps: int = 10
        rate: float = 0.5

    register_section("plugin", PluginConfig)
    try:
        values = load_zoo_config("lemur", ENV_ID).to_dict()
        config = parse_config({**values, "plugin": {"steps": "20", "rate": "1e-2"}})
        assert config.plugin == PluginConfig(steps=20, rate=0.01) and config.to_dict()["plugin"] == {"steps": 20, "rate": 0.01}
        assert parse_config(values).plugin == PluginConfig()  # a config.yml from before the plugin: its defaults
        with pytest.raises(ConfigError, match=r"config \[plugin\]: plugin.steps must be >= 1, got 0"):
            parse_config({**values, "plugin": {"steps": 0}})
        with pytest.raises(ConfigError, match="did you mean 'steps'"):
            parse_config({**values, "plugin": {"step": 3}})
    finally:
        config_module._REGISTERED.pop("plugin")
    with pytest.raises(ValueError, match="declare it with @section"):
        register_section("other", PluginConfig)
    with pytest.raises(ValueError, match="is a key of LemurConfig itself"):
        register_section("population", section("population")(type("Shadow", (), {})))
    with pytest.raises(ValueError, match="is already sb3_lemur.baselines.settings.MORALConfig"):
        register_section("moral", section("moral")(type("OtherMoral", (), {})))


def test_a_config_yml_saved_before_typed_configs_still_loads_and_resumes(tmp_path: Path) -> None:
    saved = yaml.safe_load(OLD_CONFIG_YML)
    # It has no population.engine: its run was sequential (then the only engine) and resumes as one.
    expected = load_zoo_config("lemur", ENV_ID, overrides=["population.engine:sequential", "population.warmup_turns:0"])
    assert parse_config(saved, where="config.yml") == expected
    # train --resume of a run killed before its first checkpoint parses config.yml and rebuilds the run.
    run_dir = tmp_path / "logs" / "lemur" / f"{ENV_ID}_1"
    run_dir.mkdir(parents=True)
    (run_dir / "config.yml").write_text(OLD_CONFIG_YML)
    args = {"algo": "lemur", "env": ENV_ID, "conf_file": None, "n_timesteps": 6000, "seed": 0,
            "log_folder": str(tmp_path / "logs"), "hyperparams": [], "progress": False, "resume": None, "threads": 1,
            "no_plots": True, "verbose": 0, "host": None, "port": None, "run_dir": str(run_dir)}  # fmt: skip
    (run_dir / "args.yml").write_text(yaml.safe_dump(args, sort_keys=False))
    lemur, resumed_dir, target = setup(build_parser().parse_args(["--resume", str(run_dir), "--verbose", "0"]))
    # It resumes as it ran: keys added since it was written take the values it ran with (saved_run_config).
    as_it_ran = dataclasses.replace(
        expected,
        max_padded_share=None,
        reward_model=dataclasses.replace(
            expected.reward_model, absorbing_reward="embedding", absorbing_learning_rate_scale=1.0
        ),
    )
    try:
        assert resumed_dir == run_dir and target == 6000 and lemur.config == as_it_ran
        assert lemur.config.moral == MORALConfig() and lemur.config.envelope == EnvelopeConfig()
    finally:
        lemur.close()
