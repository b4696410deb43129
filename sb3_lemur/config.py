"""Experiment configuration: rl-zoo-style YAML files keyed by env id, validated into typed sections."""

from __future__ import annotations

import copy
import importlib.resources
from dataclasses import asdict, field, fields
from pathlib import Path
from typing import Any

import yaml
from pydantic import model_validator
from pydantic_core import ArgsKwargs

from sb3_lemur.human.settings import HumanConfig
from sb3_lemur.reward_models.settings import RewardModelConfig
from sb3_lemur.safe_paths import UnsafeNameError, check_name
from sb3_lemur.scalarization import check_weight
from sb3_lemur.sections import ConfigError, section, unknown_key_message


def _zoo_config_dir() -> Path:
    """The shipped zoo configs: inside the installed package (a wheel, ``pip install .``), else the repository's
    top-level ``zoo_configs/`` (a source checkout, ``pip install -e .``)."""
    packaged = Path(str(importlib.resources.files("sb3_lemur") / "zoo_configs"))
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parent.parent / "zoo_configs"


ZOO_CONFIG_DIR = _zoo_config_dir()
# A zoo file may start from another one: ``base_config: lemur`` makes every env block of ``lemur.yml`` the starting point of
# the same env's block here (the paper runs every baseline with LEMUR's budgets and settings, so the baselines' files
# hold only what differs, and cannot drift from LEMUR's). ``all_envs`` is merged into every env block after the base.
# ``default`` is only a holder of YAML anchors (``<<: *default``), never an env.
BASE_KEY = "base_config"
ALL_ENVS_KEY = "all_envs"
DEFAULT_KEY = "default"


@section("teachers")
class TeacherConfig:
    """One teacher.

    :param name: unique name (names its dataset, model and log keys)
    :param weights: ground-truth weights of a scripted teacher over the native objectives (its anchor); for a human
        teacher, the declared anchor (default: the centre of the simplex)
    :param preset: B-Pref preset (oracle, stoc, mistake, skip, myopic, equal)
    :param eps: mistake probability, overrides the preset's
    :param start_step: env step (of the MORL stage) at which the teacher joins; 0 = from the start
    :param schedule: ``[[step, weights], ...]`` later changes of the ground-truth weights (non-stationary teacher)
    :param scale: typical ``|segment utility|`` for the skip / equal thresholds of the presets
    :param kind: ``scripted`` (answers from the ground-truth reward) or ``human`` (a person, on the labelling page)
    :param answers_at: a scripted teacher answers each query at the weight it is asked at (``asked``, B-Pref's), or by
        its own weights whatever it is asked (``own``: a simulated person, see docs/labelling.md)
    """

    name: str
    weights: list[float] | None = None
    preset: str = "oracle"
    eps: float | None = None
    start_step: int = 0
    schedule: list[Any] = field(default_factory=list)
    scale: float = 1.0
    kind: str = "scripted"
    answers_at: str = "asked"


TEACHER_KINDS = ("scripted", "human")
ANSWERS_AT = ("asked", "own")  # sb3_lemur.preferences.teachers.ANSWERS_AT (kept here: the config is read without torch)
# The names of sb3_lemur.preferences.query_sampling.QUERY_SAMPLERS (kept here: the config is read without torch).
QUERY_SAMPLER_NAMES = ("uniform", "entropy", "disagreement")
QUERY_SOURCES = ("uniform", "recent", "mixture")


@section("population")
class PopulationConfig:
    """MORL/D settings (see :class:`~sb3_lemur.morld.population.MORLDPopulation`).

    :param pop_size: N, members of the population
    :param exchange_every: env steps of one member's turn (collect and train) before the next member's
    :param update_passes: gradient steps every other member takes after a turn (sequential engine)
    :param neighborhood_size: neighbours (closest weights) a member's actor is transferred to
    :param weight_adaptation: ``psa`` (Pareto simulated annealing: weights move away from the nearest archive point)
        or null (weights stay where they started)
    :param delta: PSA step size on the simplex
    :param transfer: transfer weights between neighbours (see ``transfer_rule``); false: no transfer
    :param shared_buffer: all members sample one shared replay buffer; false gives each its own (the ablation)
    :param relabel: relabel rewards with the current reward models at sample time; false fixes each reward at
        insertion (the ablation)
    :param scalarization: ``ws`` (weighted sum) or ``tchebycheff`` (against the batch's ideal point)
    :param engine: ``sequential`` (MORL/D's turns, the paper's) or ``batched`` (all members act at once, each in its
        own env copy, and learn in one fused update)
    :param transfer_rule: ``morld`` (MORL/D as published: in the first iteration, a trained member's actor is copied
        to its untrained neighbours) or ``dominated_full_state`` (after every turn, a dominated member receives the full
        learner state of the dominating neighbour best under its own weight)
    :param archive_size: at most this many policies in the Pareto archive (the run's policy set; null: unbounded), the
        most crowded dropped first (docs/policy-set.md)
    :param archive_episodes: fresh episodes per archived policy in the re-play at the end of a run (null:
        ``eval_episodes``)
    :param warmup_turns: the batched engine's first turns are solo turns as the sequential engine's (one member acts
        in every env copy and takes a gradient step per env step, then transfer and PSA); ``pop_size`` is MORL/D's
        first iteration. 0: all members act at once from the start. The sequential engine's turns are all solo turns,
        so it changes nothing there
    :param warmup_engine: how the batched engine's solo turns collect: ``batched`` (the turn's member acts in every env
        copy, carrying on the episodes left there) or ``sequential`` (the sequential engine's turn: one env, reset for
        each member; with the same seed the warm-up is the sequential engine's step for step, and the buffer is then
        regrouped into one column per member)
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
    engine: str = "sequential"
    transfer_rule: str = "morld"
    archive_size: int | None = None
    archive_episodes: int | None = None
    warmup_turns: int = 0
    warmup_engine: str = "batched"


@section("member")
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

    :param learning_rate: Adam learning rate of actor and critic (of the actor alone with ``critic_learning_rate``)
    :param critic_learning_rate: the critic's own learning rate (null: ``learning_rate``)
    :param ent_coef_learning_rate: the entropy coefficient's own learning rate (null: ``learning_rate``)
    :param actor_update_freq: k, the actor and the entropy coefficient take k steps every k-th gradient step
    :param vector_critic: one Q output per learned objective, scalarised by the member's weight
    :param network_init: ``sb3`` (SB3's initialisation) or ``mo_sac`` (orthogonal layers, zero biases, first
        policies at log-std -1.5)
    :param batch_size: transitions per gradient step
    :param gamma: discount factor
    :param tau: Polyak coefficient of the target critics
    :param learning_starts: transitions in the shared buffer before gradient steps start
    :param train_freq: env steps between training calls
    :param gradient_steps: gradient steps per training call
    :param target_entropy_scale: scale of the entropy target (null: SB3's ``auto``), read as
        ``target_entropy_convention`` says
    :param target_entropy_convention: ``morl_generalization`` or ``scaled``, see above
    :param net_arch: hidden widths of actor and critics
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


@section("explorer")
class ExplorerConfig:
    """The k-NN state-entropy pre-training explorer (an SB3 SAC).

    :param learning_rate: Adam learning rate of the explorer's SAC
    :param batch_size: transitions per gradient step
    :param learning_starts: env steps of random actions before gradient steps start
    :param k: the k of the k-nearest-neighbour state-entropy estimate
    :param log_distance: use ``log(1 + distance)`` as the intrinsic reward instead of the distance itself
    :param max_reference: stored states the k-NN distances are measured against (a random subset once the buffer holds
        more), which bounds the cost of one batch
    :param net_arch: hidden widths of actor and critics
    """

    learning_rate: float = 3e-4
    batch_size: int = 128
    learning_starts: int = 1000
    k: int = 5
    log_distance: bool = False
    max_reference: int = 10_000
    net_arch: list[int] = field(default_factory=lambda: [256, 256])


@section("")
class LemurConfig:
    """A whole run.

    :param n_timesteps: environment steps of the MORL stage (over all members)
    :param explorer_steps: pre-training steps (0 disables pre-training: the ablation)
    :param buffer_size: shared replay buffer capacity
    :param segment_length: H
    :param pad_terminations: segments may end in termination, padded with the absorbing state (teachers see falls); False
        keeps only segments of H real steps inside one episode (with ``reward_model.absorbing: false``, segments and
        rewards as the paper describes them, with no absorbing state)
    :param max_padded_share: with ``pad_terminations``, at most this expected share of the queried segments ends in a
        termination (None: as many as a uniform draw gives); padded queries teach the level of the reward (surviving
        against falling) and full ones its ranking among live states (the user guide's "Episodes that end early")
    :param queries_per_session: M, queries per teacher per feedback session
    :param total_queries: query budget per teacher (sessions stop when it is spent); the default is the paper's 3900 =
        13 sessions of M = 300
    :param feedback_interval: K, MORL steps between feedback sessions (a session starts at the first member-turn
        boundary after the interval); the default fits 13 sessions in 7.5e5 steps (0, 60k, ..., 720k), see
        :func:`~sb3_lemur.preferences.schedule.feedback_schedule`
    :param feedback_steps: the MORL steps of the feedback sessions, in place of one every ``feedback_interval`` (None:
        every K steps); each session starts at the first member-turn boundary at or after its step and asks
        ``queries_per_session`` of each teacher while ``total_queries`` lasts. ``[0, 5000, 10000, 20000, 40000]`` asks
        more of a budget early, while the reward models still rank the members' first running gaits wrongly
    :param query_sampler: which candidate pairs are asked: ``uniform`` (the paper), ``entropy`` (the pairs whose mean
        predicted preference is closest to even) or ``disagreement`` (the pairs the model's uncertainty sources, ensemble
        heads or Dirichlet conditionings, disagree on most), both from a pool of 10 x the session's queries
    :param query_source: where the candidate segments come from: ``uniform`` over the whole buffer (the paper),
        ``recent`` (each segment from the ``query_recent_steps`` most recently stored transitions: the current
        members' data, policy-aligned queries as in QPA) or ``mixture`` (a ``query_recent_share`` of them from there,
        the rest over the whole buffer)
    :param query_recent_steps: the window of the ``recent`` and ``mixture`` sources, in transitions
    :param query_recent_share: the share of a ``mixture`` source's segments taken from the recent window
    :param relabel_all: recompute the whole buffer's cache after each reward update (otherwise lazily at sample time)
    :param eval_episodes: deterministic evaluation episodes per member
    :param checkpoint_freq: MORL steps between checkpoints (0: only at stage ends)
    :param ref_point: hypervolume reference point in teacher-utility space, one entry per teacher (all teachers,
        including those that join later)
    :param native_ref_point: a second reference point, in the env's native objectives (one entry per objective):
        ``results.json`` then also scores the native vector returns there (``native_hypervolume``); MO-LunarLander's
        is the MORL-Generalization benchmark's, the point the paper names (None: no such figure)
    :param n_envs: parallel training envs
    :param env_kwargs: env constructor arguments
    :param device: torch device
    :param sections: the registered sections (:func:`register_section`), by key: a baseline's own settings (the
        ``envelope``, ``ppo``, ``fpbrl`` and ``moral`` sections of :mod:`sb3_lemur.baselines.settings`); each is read
        as an attribute (``config.moral``) and given as a keyword (``LemurConfig(moral={...})``), and ``config.yml``
        holds it as a top-level key like any other section
    """

    n_timesteps: int = 750_000
    explorer_steps: int = 100_000
    buffer_size: int = 1_000_000
    segment_length: int = 50
    pad_terminations: bool = True
    max_padded_share: float | None = 0.35
    queries_per_session: int = 300
    total_queries: int = 3_900
    feedback_interval: int = 60_000
    feedback_steps: list[int] | None = None
    query_sampler: str = "uniform"
    query_source: str = "uniform"
    query_recent_steps: int = 10_000
    query_recent_share: float = 0.5
    relabel_all: bool = False
    eval_episodes: int = 1
    checkpoint_freq: int = 50_000
    ref_point: list[float] | None = None
    native_ref_point: list[float] | None = None
    n_envs: int = 1
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    device: str = "auto"
    teachers: list[TeacherConfig] = field(default_factory=list)
    reward_model: RewardModelConfig = field(default_factory=RewardModelConfig)
    population: PopulationConfig = field(default_factory=PopulationConfig)
    member: MemberConfig = field(default_factory=MemberConfig)
    explorer: ExplorerConfig = field(default_factory=ExplorerConfig)
    human: HumanConfig = field(default_factory=HumanConfig)
    sections: dict[str, Any] = field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _gather_sections(cls, data: Any) -> Any:
        """The keyword arguments named after registered sections go into ``sections``."""
        args, kwargs = (data.args, dict(data.kwargs or {})) if isinstance(data, ArgsKwargs) else ((), data)
        if not isinstance(kwargs, dict):
            return data
        kwargs = dict(kwargs)
        sections = dict(kwargs.pop("sections", None) or {})
        for name in _REGISTERED:
            if name in kwargs:
                sections[name] = kwargs.pop(name)
        kwargs["sections"] = sections
        return ArgsKwargs(tuple(args), kwargs) if isinstance(data, ArgsKwargs) else kwargs

    @model_validator(mode="after")
    def _build_sections(self) -> LemurConfig:
        unknown = [name for name in self.sections if name not in _REGISTERED]
        if unknown:
            raise ValueError(unknown_key_message(unknown[0], list(_top_level_keys()), "LemurConfig"))
        for name, model in _REGISTERED.items():
            value = self.sections.get(name)
            if not isinstance(value, model):
                if value is not None and not isinstance(value, dict):
                    raise ValueError(f"{name} must be a mapping of keys to values, got {value!r}")
                self.sections[name] = model(**(value or {}))
        return self

    def __getattr__(self, name: str) -> Any:
        # Only called when normal lookup fails: a registered section (``config.moral``).
        sections = self.__dict__.get("sections")
        if sections is None or name.startswith("__"):
            raise AttributeError(name)
        if name not in sections and name in _REGISTERED:
            sections[name] = _REGISTERED[name]()  # registered after this config was made
        if name in sections:
            return sections[name]
        raise AttributeError(
            f"{type(self).__name__!r} object has no attribute {name!r} (registered sections: {', '.join(_REGISTERED)})"
        )

    def __setattr__(self, name: str, value: Any) -> None:
        model = _REGISTERED.get(name)
        if model is not None and name not in self.__dataclass_fields__:
            self.sections[name] = value if isinstance(value, model) else model(**value)
        else:
            object.__setattr__(self, name, value)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (what ``config.yml`` holds): the registered sections as top-level keys."""
        values = asdict(self)
        values.update(values.pop("sections"))
        return values


# The core's own sections; a baseline adds its section with :func:`register_section`.
_CORE_SECTIONS: dict[str, type] = {
    "reward_model": RewardModelConfig,
    "population": PopulationConfig,
    "member": MemberConfig,
    "explorer": ExplorerConfig,
    "human": HumanConfig,
}
_REGISTERED: dict[str, type] = {}


def register_section(name: str, model: type) -> type:
    """Add a section to every config: ``name:`` in a zoo block, ``config.<name>`` on a :class:`LemurConfig`.

    A baseline registers its own section from its own module (the core never imports a baseline); whatever loads a
    config that uses it (the CLIs, an algorithm's recipe) imports that module first.

    :param name: the section's key
    :param model: a class declared with :func:`~sb3_lemur.sections.section` under the same name
    :return: ``model``
    """
    if getattr(model, "__section__", None) != name:
        raise ValueError(f"register_section({name!r}, {model.__name__}): declare it with @section({name!r})")
    if name in {f.name for f in fields(LemurConfig)}:
        raise ValueError(f"register_section: {name!r} is a key of LemurConfig itself")
    known = _REGISTERED.get(name)
    if known is not None and (known.__module__, known.__qualname__) != (model.__module__, model.__qualname__):
        raise ValueError(f"register_section: {name!r} is already {known.__module__}.{known.__qualname__}")
    _REGISTERED[name] = model
    return model


def registered_sections() -> dict[str, type]:
    """Every section of a config block, core and registered, by key."""
    return {**_CORE_SECTIONS, **_REGISTERED}


def _top_level_keys() -> list[str]:
    return [f.name for f in fields(LemurConfig) if f.name != "sections"] + list(_REGISTERED)


def _keys_of(cls: type) -> list[str]:
    return _top_level_keys() if cls is LemurConfig else [f.name for f in fields(cls)]


def _check_keys(values: dict[str, Any], cls: type, where: str) -> None:
    valid = _keys_of(cls)
    for key in values:
        if key not in valid:
            raise ConfigError(unknown_key_message(key, valid, where))


def _build(cls: type, values: Any, where: str) -> Any:
    if not isinstance(values, dict):
        raise ConfigError(f"{where} must be a mapping of keys to values, got {values!r}")
    _check_keys(values, cls, where)
    try:
        return cls(**values)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{where}: {' '.join(str(error).split())}") from None


def saved_run_config(values: dict[str, Any]) -> dict[str, Any]:
    """A run's saved config (``config.yml``, a checkpoint's state: complete dicts) with the values it ran with for keys
    added since it was written, so that it resumes as it ran: ``reward_model.absorbing_reward: embedding``,
    ``reward_model.absorbing_learning_rate_scale: 1`` and ``max_padded_share: null`` (what a run that predates these
    keys did).

    :param values: the saved nested dict
    """
    if not isinstance(values, dict):
        return values
    values = copy.deepcopy(values)
    values.setdefault("max_padded_share", None)
    reward_model = values.get("reward_model")
    if isinstance(reward_model, dict):
        reward_model.setdefault("absorbing_reward", "embedding")
        reward_model.setdefault("absorbing_learning_rate_scale", 1.0)
    return values


def parse_config(values: dict[str, Any], where: str = "config") -> LemurConfig:
    """Validate a nested dict into a :class:`LemurConfig`.

    :param values: the env's block (after YAML anchors and overrides)
    :param where: how messages name the source (file and env)
    :raises ConfigError: for unknown keys, wrong types, teacher weights of the wrong length or off the simplex, a
        reference point of the wrong dimension
    """
    if not isinstance(values, dict):
        raise ConfigError(f"{where} must be a mapping of keys to values, got {values!r}")
    values = copy.deepcopy(values)
    _check_keys(values, LemurConfig, where)
    for name, cls in registered_sections().items():
        values[name] = _build(cls, values.get(name, {}) or {}, f"{where} [{name}]")
    teachers = values.get("teachers") or []
    if teachers == "human":  # ``-params teachers:human``: one person labels, at the centre of the simplex
        teachers = values["teachers"] = [{"name": "human", "kind": "human"}]
        if len(values.get("ref_point") or []) != 1:
            values["ref_point"] = None  # the env block's reference point was one entry per replaced teacher
    if not isinstance(teachers, list) or not teachers:
        raise ConfigError(f"{where}: 'teachers' must be a non-empty list of {{name, weights}} entries")
    values["teachers"] = [_build(TeacherConfig, t, f"{where} [teachers[{i}]]") for i, t in enumerate(teachers)]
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
        if teacher.answers_at not in ANSWERS_AT:
            raise ConfigError(
                f"{where}: teacher {teacher.name!r} has answers_at {teacher.answers_at!r}: use 'asked' (at the query's "
                "weight) or 'own' (by its own weights, a simulated person)"
            )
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
    if config.max_padded_share is not None and not 0.0 <= config.max_padded_share <= 1.0:
        raise ConfigError(
            f"{where}: max_padded_share is a share in [0, 1] (or null for no cap), got {config.max_padded_share}"
        )
    if config.segment_length > config.buffer_size:
        raise ConfigError(f"{where}: segment_length {config.segment_length} exceeds buffer_size {config.buffer_size}")
    if not any(t.start_step == 0 for t in config.teachers):
        raise ConfigError(f"{where}: at least one teacher must start at step 0")
    if config.ref_point is not None and len(config.ref_point) != len(config.teachers):
        raise ConfigError(
            f"{where}: ref_point has {len(config.ref_point)} entries but there are {len(config.teachers)} teachers: "
            "give one hypervolume reference value per teacher"
        )
    if config.query_sampler not in QUERY_SAMPLER_NAMES:
        raise ConfigError(
            f"{where}: query_sampler {config.query_sampler!r} is unknown: use one of {', '.join(QUERY_SAMPLER_NAMES)}"
        )
    if config.query_source not in QUERY_SOURCES:
        raise ConfigError(f"{where}: query_source {config.query_source!r} is unknown: use one of {', '.join(QUERY_SOURCES)}")
    steps = config.feedback_steps
    if steps is not None and (not steps or any(b < a for a, b in zip(steps, steps[1:]))):
        raise ConfigError(
            f"{where}: feedback_steps {steps!r} must be a non-empty list of MORL steps in increasing order "
            "(e.g. [0, 5000, 10000, 20000, 40000]), or null for one session every feedback_interval"
        )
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
    if config.population.warmup_engine not in ("batched", "sequential"):
        raise ConfigError(
            f"{where}: population.warmup_engine {config.population.warmup_engine!r} is unknown: use 'batched' or 'sequential'"
        )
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
            data = yaml.safe_load(handle) or {}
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
