"""A run's teachers from its config: scripted or human, checked against the env and the recipe before any work starts
(one-line messages that name the fix)."""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from sb3_lemur.config import ConfigError, TeacherConfig
from sb3_lemur.human.settings import HumanConfig
from sb3_lemur.human.teacher import HumanTeacher
from sb3_lemur.preferences.teachers import ScriptedTeacher, Teacher, WeightSchedule
from sb3_lemur.safe_paths import UnsafeNameError, check_name


def build_teacher(config: TeacherConfig, seed: int, human: HumanConfig | None = None) -> Teacher:
    """A teacher from its config entry: scripted (preset, mistake rate, weight schedule) or human (a labelling page).

    :param config: the entry
    :param seed: its label-noise seed
    :param human: the run's ``human`` section (lease timeout of a human teacher)
    """
    if config.kind == "human":
        settings = human or HumanConfig()
        person = HumanTeacher(
            config.name, config.weights, lease_timeout_s=settings.lease_timeout_s, min_view_s=settings.min_view_s
        )
        return cast(Teacher, person)  # its anchor is None until the run gives it the simplex centre
    weights: Any = config.weights
    if config.schedule:
        weights = WeightSchedule([(0, weights), *[(int(step), w) for step, w in config.schedule]])
    teacher = ScriptedTeacher.from_preset(
        config.preset, config.name, weights, scale=config.scale, seed=seed, answers_at=config.answers_at
    )
    if config.eps is not None:
        teacher.eps = float(config.eps)
    return teacher


def check_episode_length(env: Any, segment_length: int, env_id: str) -> None:
    """Refuse a ``segment_length`` longer than every episode of the env (known from its spec's ``max_episode_steps``).

    :param env: the env (its ``spec``)
    :param segment_length: H
    :param env_id: for the message
    :raises ConfigError: when no segment could ever be cut
    """
    spec = getattr(env, "spec", None)
    limit = None if spec is None else spec.max_episode_steps
    if limit is not None and segment_length > limit:
        raise ConfigError(
            f"segment_length {segment_length} is longer than {env_id}'s episodes ({limit} steps, max_episode_steps): "
            f"no segment could be cut; set segment_length:{limit} or less"
        )


def check_teachers(
    config: Any, env_id: str, native_dim: int, algo: str, accepts_humans: bool, teachers: list[Teacher] | None
) -> None:
    """Refuse teachers the env or the algorithm cannot have; give a person with no declared weights the simplex centre.

    :param config: the run's configuration (its ``teachers``)
    :param env_id: for the messages
    :param native_dim: d, the env's native objectives
    :param algo: the algorithm's name, for the messages
    :param accepts_humans: whether the algorithm may have a person among its teachers
    :param teachers: teachers given instead of the configured ones (their names must be safe), or None
    :raises ConfigError: naming the fix
    """
    humans = [tc.name for tc in config.teachers if tc.kind == "human"]
    if humans and not accepts_humans:
        raise ConfigError(
            f"human teachers ({', '.join(humans)}) need --algo lemur: {algo} reads every teacher's ground truth "
            "or pools their labels"
        )
    for tc in config.teachers:
        if tc.kind == "human" and tc.weights is None:
            tc.weights = [1.0 / native_dim] * native_dim  # a person's declared anchor: the simplex centre
        if tc.weights is None or len(tc.weights) != native_dim:
            raise ConfigError(
                f"teacher {tc.name!r} has {len(tc.weights or [])} weights but {env_id} has {native_dim} native objectives"
            )
    for i, teacher in enumerate(teachers or []):
        try:
            check_name(teacher.name, f"teachers[{i}].name")
        except UnsafeNameError as error:
            raise ConfigError(str(error)) from None


def run_teachers(config: Any, seed: int, native_dim: int, teachers: list[Teacher] | None = None) -> list[Teacher]:
    """The run's teachers: ``teachers`` if given, else built from the config (teacher i's noise seeded seed + 101 i);
    a person gets the run's query budget and, without declared weights, the simplex centre as anchor.

    :param config: the run's configuration
    :param seed: the run seed
    :param native_dim: d
    :param teachers: teachers given instead of the configured ones
    """
    out = teachers or [build_teacher(t, seed + 101 * i, config.human) for i, t in enumerate(config.teachers)]
    for teacher in out:
        if isinstance(teacher, HumanTeacher):
            teacher.budget = config.total_queries
            if teacher.anchor is None:
                teacher.anchor = np.full(native_dim, 1.0 / native_dim, dtype=np.float32)
    return out


__all__ = ["build_teacher", "check_episode_length", "check_teachers", "run_teachers"]
