"""Experiment configuration: rl-zoo-style YAML files keyed by env id, validated into typed sections."""

from __future__ import annotations

import copy
import fnmatch
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sb3_lemur.baselines.settings import EnvelopeConfig, FPbRLConfig, MORALConfig, PPOConfig
from sb3_lemur.human.settings import HumanConfig
from sb3_lemur.reward_models.config import RewardModelConfig
from sb3_lemur.safe_paths import UnsafeNameError, check_name
from sb3_lemur.scalarization import check_weight

ZOO_CONFIG_DIR = Path(__file__).resolve().parent.parent / "zoo_configs"
# A zoo file may start from another one: ``base_config: lemur`` makes every env block of ``lemur.yml`` the starting point of
# the same env's block here (the paper runs every baseline with LEMUR's budgets and settings, so the baselines' files
# hold only what differs, and cannot drift from LEMUR's). ``all_envs`` is merged into every env block after the base.
# ``default`` is only a holder of YAML anchors (``<<: *default``), never an env.
BASE_KEY = "base_config"
ALL_ENVS_KEY = "all_envs"
DEFAULT_KEY = "default"


class ConfigError(ValueError):
    """A user mistake in a config file, an override or a CLI argument; the message names the key and the fix."""


@dataclass
class TeacherConfig:
    """One teacher.

    :param name: unique name (names its dataset, model and log keys)
    :param weights: ground-truth weights of a scripted teacher over the native objectives (its anchor); for a human
        teacher, the declared anchor (default: the centre of the simplex)
    :param preset: B-Pref preset (oracle, stoc, mistake, skip, myopic, equal)
    :param eps: mistake probability, overrides the preset's
    :param start_step: env step (of the MORL stage) at which the teacher joins; 0 = from the start
    :param schedule: ``[[step, weights], ...]`` later changes of the ground-truth weights (non-stationary teacher)
    :param scale: typical |segment utility| for the skip / equal thresholds of the presets
    :param kind: ``scripted`` (answers from the ground-truth reward) or ``human`` (a person, on the labelling page)
    """

    name: str
    weights: list[float] | None = None
    preset: str = "oracle"
    eps: float | None = None
    start_step: int = 0
    schedule: list[list[Any]] = field(default_factory=list)
    scale: float = 1.0
    kind: str = "scripted"


TEACHER_KINDS = ("scripted", "human")


@dataclass
class PopulationConfig:
    """MORL/D settings (see :class:`~sb3_lemur.morld.population.MORLDPopulation`).

    ``transfer_rule``: ``morld`` (MORL/D as published: in the first iteration, a trained member's actor to its untrained
    neighbours) or ``dominated_full_state`` (the rule before: a dominating neighbour's full learner state to each
    dominated member after every turn).
    """

    pop_size: int = 6
    exchange_every: int = 10_000
    update_passes: int = 10
    neighborhood_size: int = 2
    weight_adaptation: str | None = "psa"
    delta: float = 0.1
    transfer: bool = True
    shared_buffer: bool = True
    relabel: bool = True
    scalarization: str = "ws"
    engine: str = "sequential"  # or "batched": all members act at once and learn in one fused update (README)
    transfer_rule: str = "morld"


@dataclass
class MemberConfig:
    """Hyperparameters of every SAC member (SB3 names; ``critic_learning_rate`` sets the Q learning rate apart).

    MO-SAC's options (continuous-action members only; SAC-discrete members ignore them, as ``critic_learning_rate``):
    ``ent_coef_learning_rate`` (the entropy coefficient's own LR), ``actor_update_freq`` (k: the actor and the entropy
    coefficient take k steps every k-th gradient step), ``vector_critic`` (one Q output per learned objective,
    scalarised by the member's weight), ``network_init`` (``sb3`` or ``mo_sac``: orthogonal layers, zero biases, a
    quieter first policy). See :mod:`sb3_lemur.morld.member_sac`.

    ``target_entropy_convention``: how continuous-action members read ``target_entropy_scale``. ``morl_generalization``
    (default): as the MORL-Generalization benchmark's MO-SAC, which the paper runs: the scale sets the discrete target
    ``scale * log(n_actions)`` and continuous members keep ``-action_dim``; ``scaled``: continuous members use
    ``-scale * action_dim`` (see :func:`~sb3_lemur.morld.members.make_member`).
    """

    learning_rate: float = 3e-4
    critic_learning_rate: float | None = None
    ent_coef_learning_rate: float | None = None
    actor_update_freq: int = 1
    vector_critic: bool = False
    network_init: str = "sb3"
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    learning_starts: int = 0
    train_freq: int = 1
    gradient_steps: int = 1
    target_entropy_scale: float | None = None
    target_entropy_convention: str = "morl_generalization"
    net_arch: list[int] = field(default_factory=lambda: [256, 256])


@dataclass
class ExplorerConfig:
    """The k-NN state-entropy pre-training explorer (an SB3 SAC)."""

    learning_rate: float = 3e-4
    batch_size: int = 128
    learning_starts: int = 1000
    k: int = 5
    log_distance: bool = False
    max_reference: int = 10_000
    net_arch: list[int] = field(default_factory=lambda: [256, 256])


@dataclass
class LemurConfig:
    """A whole run.

    :param n_timesteps: environment steps of the MORL stage (over all members)
    :param explorer_steps: pre-training steps (0 disables pre-training: the ablation)
    :param buffer_size: shared replay buffer capacity
    :param segment_length: H
    :param pad_terminations: segments may end in termination, padded with the absorbing state (teachers see falls); False
        keeps only segments of H real steps inside one episode (the earlier behaviour; with ``reward_model.absorbing:
        false`` it is exactly the earlier pipeline)
    :param queries_per_session: M, queries per teacher per feedback session
    :param total_queries: query budget per teacher (sessions stop when it is spent); the default is the paper's 3900 =
        13 sessions of M = 300
    :param feedback_interval: K, MORL steps between feedback sessions (a session starts at the first member-turn
        boundary after the interval); the default fits 13 sessions in 7.5e5 steps (0, 60k, ..., 720k), see
        :func:`~sb3_lemur.preferences.schedule.feedback_schedule`
    :param query_sampler: ``uniform`` or ``entropy``
    :param relabel_all: recompute the whole buffer's cache after each reward update (otherwise lazily at sample time)
    :param eval_episodes: deterministic evaluation episodes per member
    :param checkpoint_freq: MORL steps between checkpoints (0: only at stage ends)
    :param ref_point: hypervolume reference point in teacher-utility space, one entry per teacher (all teachers,
        including those that join later)
    :param n_envs: parallel training envs
    :param env_kwargs: env constructor arguments
    :param device: torch device
    :param envelope: Envelope Q-learning (PbMORL on discrete actions)
    :param ppo: PPO (FPbRL on continuous actions)
    :param fpbrl: FPbRL's welfare settings
    :param moral: MORAL's expert, AIRL and active-learning settings
    """

    n_timesteps: int = 750_000
    explorer_steps: int = 100_000
    buffer_size: int = 1_000_000
    segment_length: int = 50
    pad_terminations: bool = True
    queries_per_session: int = 300
    total_queries: int = 3_900
    feedback_interval: int = 60_000
    query_sampler: str = "uniform"
    relabel_all: bool = False
    eval_episodes: int = 1
    checkpoint_freq: int = 50_000
    ref_point: list[float] | None = None
    n_envs: int = 1
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    device: str = "auto"
    teachers: list[TeacherConfig] = field(default_factory=list)
    reward_model: RewardModelConfig = field(default_factory=RewardModelConfig)
    population: PopulationConfig = field(default_factory=PopulationConfig)
    member: MemberConfig = field(default_factory=MemberConfig)
    explorer: ExplorerConfig = field(default_factory=ExplorerConfig)
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    fpbrl: FPbRLConfig = field(default_factory=FPbRLConfig)
    moral: MORALConfig = field(default_factory=MORALConfig)
    human: HumanConfig = field(default_factory=HumanConfig)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (what ``config.yml`` holds)."""
        return asdict(self)


_SECTIONS = {
    "reward_model": RewardModelConfig,
    "population": PopulationConfig,
    "member": MemberConfig,
    "explorer": ExplorerConfig,
    "envelope": EnvelopeConfig,
    "ppo": PPOConfig,
    "fpbrl": FPbRLConfig,
    "moral": MORALConfig,
    "human": HumanConfig,
}
# Range of every number in the config, by dotted key (fnmatch patterns, first match wins); types come from the
# dataclasses' annotations. Lists of numbers (net_arch, hidden_sizes) follow their key's rule element by element.
# Keys checked by their own dataclass (with its own message) or free of any range.
_FREE_KEYS = ("ref_point", "teachers.weights", "teachers.schedule", "fpbrl.ggf_weights", "fpbrl.return_decay", "env_kwargs")
_RANGES: tuple[tuple[str, str], ...] = (
    ("*gamma", "(0, 1]"), ("*tau", "(0, 1]"), ("*gae_lambda", "(0, 1]"), ("*[._]eps", "[0, 1]"), ("*exploration_*", "[0, 1]"),
    ("explorer_steps", ">= 0"), ("total_queries", ">= 0"), ("checkpoint_freq", ">= 0"), ("*learning_starts", ">= 0"),
    ("*start_step", ">= 0"), ("*weight_decay", ">= 0"), ("*delta", ">= 0"), ("*homotopy_steps", ">= 0"),
    ("*ent_coef", ">= 0"), ("population.update_passes", ">= 0"), ("population.neighborhood_size", ">= 0"),
    ("reward_model.epochs_update", ">= 0"), ("human.port", ">= 0"),
    ("*validation_fraction", "[0, 1)"), ("*early_stopping_patience", ">= 0"),
    ("*", "> 0"),  # every other number is a size, a count, a number of steps or a rate
)  # fmt: skip
_IN_RANGE = {
    "(0, 1]": lambda v: 0 < v <= 1, "[0, 1]": lambda v: 0 <= v <= 1, "[0, 1)": lambda v: 0 <= v < 1,
    ">= 0": lambda v: v >= 0, "> 0": lambda v: v > 0, ">= 1": lambda v: v >= 1,
}  # fmt: skip


def _range_of(key: str) -> str:
    rule = next(rule for pattern, rule in _RANGES if fnmatch.fnmatchcase(key, pattern))
    return rule if rule[0] in "<>" else f"in {rule}"


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _checked_number(value: Any, kind: str, key: str) -> int | float:
    """``value`` as an int or float of the key's range (YAML writes 1e6 as a float: integral floats pass as ints)."""
    is_number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    integral = is_number and float(value).is_integer()
    rule = _range_of(key)
    if kind == "int" and rule == "> 0":
        rule = ">= 1"
    if kind == "int" and not integral or kind == "float" and not (is_number and np.isfinite(value)):
        hint = " (YAML reads 1e4 as a string: write 10000 or 1.0e4)" if isinstance(value, str) and _numeric(value) else ""
        raise ConfigError(f"{key} must be {'an integer' if kind == 'int' else 'a number'} {rule}, got {value!r}{hint}")
    number = int(value) if kind == "int" else float(value)
    if not _IN_RANGE[rule.removeprefix("in ")](number):
        raise ConfigError(f"{key} must be {rule}, got {value!r}")
    return number


def _checked_value(value: Any, annotation: str, key: str) -> Any:
    """Check one config value against its dataclass annotation and range; return it converted."""
    kind = annotation.replace(" | None", "")
    if kind != annotation and value is None or key in _FREE_KEYS:
        return value
    if kind in ("int", "float"):
        return _checked_number(value, kind, key)
    if kind in ("list[int]", "list[float]"):
        if not isinstance(value, (list, tuple)) or not value:
            raise ConfigError(f"{key} must be a non-empty list of numbers {_range_of(key)}, got {value!r}")
        return [_checked_number(v, kind[5:-1], key) for v in value]
    expected = {"bool": bool, "str": str}.get(kind)
    if expected is not None and not isinstance(value, expected):
        raise ConfigError(f"{key} must be {'true or false' if expected is bool else 'a string'}, got {value!r}")
    return value


def _check_keys(values: dict[str, Any], cls: type, where: str) -> None:
    valid = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - valid)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r} in {where}: valid keys are {', '.join(sorted(valid))}")


def _build(cls: type, values: dict[str, Any], where: str, prefix: str = "") -> Any:
    if not isinstance(values, dict):
        raise ConfigError(f"{where} must be a mapping of keys to values, got {values!r}")
    _check_keys(values, cls, where)
    annotations = {f.name: str(f.type) for f in fields(cls)}
    try:
        values = {key: _checked_value(value, annotations[key], prefix + key) for key, value in values.items()}
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None
    try:
        return cls(**values)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{where}: {error}") from None


def parse_config(values: dict[str, Any], where: str = "config") -> LemurConfig:
    """Validate a nested dict into a :class:`LemurConfig`.

    :param values: the env's block (after YAML anchors and overrides)
    :param where: how messages name the source (file and env)
    :raises ConfigError: for unknown keys, wrong types, teacher weights of the wrong length or off the simplex, a
        reference point of the wrong dimension
    """
    values = copy.deepcopy(values)
    _check_keys(values, LemurConfig, where)
    for name, cls in _SECTIONS.items():
        values[name] = _build(cls, values.get(name, {}) or {}, f"{where} [{name}]", f"{name}.")
    teachers = values.get("teachers") or []
    if teachers == "human":  # ``-params teachers:human``: one person labels, at the centre of the simplex
        teachers = values["teachers"] = [{"name": "human", "kind": "human"}]
        if len(values.get("ref_point") or []) != 1:
            values["ref_point"] = None  # the env block's reference point was one entry per replaced teacher
    if not isinstance(teachers, list) or not teachers:
        raise ConfigError(f"{where}: 'teachers' must be a non-empty list of {{name, weights}} entries")
    values["teachers"] = [_build(TeacherConfig, t, f"{where} [teachers[{i}]]", "teachers.") for i, t in enumerate(teachers)]
    for i, teacher in enumerate(values["teachers"]):
        try:
            check_name(teacher.name, f"teachers[{i}].name")
        except UnsafeNameError as error:
            raise ConfigError(f"{where}: {error}") from None
    config = _build(LemurConfig, values, where)
    _validate(config, where)
    return config


def _validate(config: LemurConfig, where: str) -> None:
    names = [t.name for t in config.teachers]
    if len(set(names)) != len(names):
        raise ConfigError(f"{where}: teacher names must be unique, got {names}")
    for teacher in config.teachers:
        if teacher.kind not in TEACHER_KINDS:
            raise ConfigError(f"{where}: teacher {teacher.name!r} has kind {teacher.kind!r}: use 'scripted' or 'human'")
        if teacher.kind == "scripted" and teacher.weights is None:
            raise ConfigError(f"{where}: scripted teacher {teacher.name!r} needs weights (one per native objective)")
        if teacher.kind == "human" and teacher.schedule:
            raise ConfigError(f"{where}: human teacher {teacher.name!r} cannot have a schedule: remove it")
    dims = {len(t.weights) for t in config.teachers if t.weights is not None}
    if len(dims) > 1:
        raise ConfigError(f"{where}: every teacher needs the same number of weights (one per native objective), got {dims}")
    for teacher in config.teachers:
        if teacher.weights is None:
            continue
        try:
            check_weight(teacher.weights, None, name=f"teacher {teacher.name!r} weights")
            for entry in teacher.schedule:
                if not (isinstance(entry, list | tuple) and len(entry) == 2):
                    raise ValueError(f"teacher {teacher.name!r} schedule entries must be [step, weights], got {entry!r}")
                check_weight(entry[1], len(teacher.weights), name=f"teacher {teacher.name!r} scheduled weights")
        except ValueError as error:
            raise ConfigError(f"{where}: {error}") from None
    if config.segment_length > config.buffer_size:
        raise ConfigError(f"{where}: segment_length {config.segment_length} exceeds buffer_size {config.buffer_size}")
    if not any(t.start_step == 0 for t in config.teachers):
        raise ConfigError(f"{where}: at least one teacher must start at step 0")
    if config.ref_point is not None and len(config.ref_point) != len(config.teachers):
        raise ConfigError(
            f"{where}: ref_point has {len(config.ref_point)} entries but there are {len(config.teachers)} teachers: "
            "give one hypervolume reference value per teacher"
        )
    if config.query_sampler not in ("uniform", "entropy"):
        raise ConfigError(f"{where}: query_sampler {config.query_sampler!r} is unknown: use 'uniform' or 'entropy'")
    if config.population.weight_adaptation not in ("psa", None):
        raise ConfigError(f"{where}: population.weight_adaptation must be 'psa' or null")
    if config.member.target_entropy_convention not in ("morl_generalization", "scaled"):
        raise ConfigError(f"{where}: member.target_entropy_convention must be 'morl_generalization' or 'scaled'")
    if config.population.transfer_rule not in ("morld", "dominated_full_state"):
        raise ConfigError(f"{where}: population.transfer_rule must be 'morld' or 'dominated_full_state'")
    if config.population.scalarization not in ("ws", "tchebycheff"):
        raise ConfigError(f"{where}: population.scalarization must be 'ws' or 'tchebycheff'")
    if config.population.engine not in ("sequential", "batched"):
        raise ConfigError(f"{where}: population.engine {config.population.engine!r} is unknown: use 'sequential' or 'batched'")
    if config.population.engine == "batched" and not config.population.shared_buffer:
        raise ConfigError(f"{where}: population.shared_buffer: false needs population.engine: sequential")


def parse_override(text: str) -> tuple[list[str], Any]:
    """``key:value`` (rl-zoo's ``-params``), dotted keys for sections: ``population.pop_size:4``.

    :param text: the override
    """
    if ":" not in text:
        raise ConfigError(f"override {text!r} must look like key:value (e.g. population.pop_size:4)")
    key, raw = text.split(":", 1)
    if not key or "" in key.split("."):
        raise ConfigError(f"override {text!r} has an empty key: write key:value (e.g. population.pop_size:4)")
    try:
        return key.split("."), yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise ConfigError(f"override {text!r}: the value is not valid YAML ({' '.join(str(error).split())})") from None


def apply_overrides(values: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``key:value`` overrides to a config dict (unknown keys are caught later by :func:`parse_config`).

    :param values: the env's block
    :param overrides: the ``-params`` list
    """
    values = copy.deepcopy(values)
    for text in overrides:
        path, value = parse_override(text)
        target = values
        for part in path[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ConfigError(f"override {text!r}: {part!r} is not a section")
        target[path[-1]] = value
    return values


def deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``update`` merged in: mappings recursively, every other value replaced.

    :param base: the starting mapping (not modified)
    :param update: the values that win
    """
    merged = copy.deepcopy(base)
    for key, value in (update or {}).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def zoo_config_file(algo: str) -> Path:
    """``zoo_configs/<algo>.yml``."""
    return ZOO_CONFIG_DIR / f"{algo}.yml"


def read_zoo_file(file: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, dict[str, Any]]:
    """Every env block of a zoo file, resolved: YAML anchors, then ``base_config`` and ``all_envs`` merged in.

    :param file: the YAML file
    :return: env id -> block
    :raises ConfigError: for a missing file, a base that does not exist or a cycle of bases
    """
    file = Path(file).resolve()
    if file in _seen:
        raise ConfigError(f"{file.name}: base_config cycle through {' -> '.join(p.name for p in (*_seen, file))}")
    if not file.exists():
        raise ConfigError(f"config file {file} not found: pass -conf FILE or use one of {available_algos()}")
    if not file.is_file():
        raise ConfigError(f"config file {file} is not a file: pass -conf FILE.yml")
    try:
        with open(file) as handle:
            data = yaml.load(handle, Loader=yaml.FullLoader) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"{file} is not valid YAML: {' '.join(str(error).split())}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"config file {file} cannot be read ({error})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{file.name} must map env ids to blocks of keys")
    base_name = data.pop(BASE_KEY, None)
    data.pop(DEFAULT_KEY, None)
    all_envs = data.pop(ALL_ENVS_KEY, None) or {}
    blocks: dict[str, dict[str, Any]] = {}
    if base_name is not None:
        base_file = file.parent / f"{base_name}.yml"
        if not base_file.exists():
            raise ConfigError(f"{file.name}: base_config {base_name!r} has no file {base_file}")
        blocks = read_zoo_file(base_file, (*_seen, file))
    for env_id, block in data.items():
        if block is not None and not isinstance(block, dict):
            raise ConfigError(f"{file.name}: the block of {env_id!r} must be a mapping of keys to values, got {block!r}")
    for env_id in sorted(set(blocks) | set(data)):
        blocks[env_id] = deep_merge(deep_merge(blocks.get(env_id, {}), all_envs), data.get(env_id) or {})
    return blocks


def load_zoo_config(algo: str, env_id: str, path: str | Path | None = None, overrides: list[str] | None = None) -> LemurConfig:
    """Read ``zoo_configs/<algo>.yml`` (or ``path``), take the env's block, apply overrides, validate.

    :param algo: algorithm name (the file name)
    :param env_id: the env block to use
    :param path: explicit config file (rl-zoo's ``-conf``)
    :param overrides: ``key:value`` overrides
    """
    file = Path(path) if path is not None else zoo_config_file(algo)
    blocks = read_zoo_file(file)
    if env_id not in blocks:
        raise ConfigError(f"{file.name} has no block for env {env_id!r}: configured envs are {', '.join(sorted(blocks))}")
    values = apply_overrides(blocks[env_id], overrides or [])
    return parse_config(values, where=f"{file.name} [{env_id}]")


def available_algos() -> list[str]:
    """Algorithms with a shipped zoo config."""
    return sorted(p.stem for p in ZOO_CONFIG_DIR.glob("*.yml"))


def configured_envs(algo: str) -> list[str]:
    """Env ids configured in ``zoo_configs/<algo>.yml`` (its base's included)."""
    return sorted(read_zoo_file(zoo_config_file(algo)))


def teacher_matrix(config: LemurConfig) -> np.ndarray:
    """(m, d) initial ground-truth weights of all configured teachers."""
    return np.asarray([t.weights for t in config.teachers], dtype=np.float32)
