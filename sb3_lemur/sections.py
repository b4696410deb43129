"""Typed config sections: the pydantic dataclass every section of a run's config is declared with, and its checks.

A section is a standard dataclass (``dataclasses.asdict``, ``fields``, ``replace`` and copies work) validated
by pydantic on construction: YAML values are coerced to the declared types (``learning_rate: 3e-4``, which YAML reads
as a string, becomes 0.0003), numbers are checked against the ranges of :data:`_RANGES`, unknown keys are refused with
the closest valid one, and every mistake is one :class:`ConfigError` line that names the key.
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import functools
import types
import typing
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
from pydantic import ConfigDict, ValidationError, ValidationInfo, ValidatorFunctionWrapHandler, field_validator
from pydantic.dataclasses import dataclass as pydantic_dataclass
from typing_extensions import dataclass_transform

T = TypeVar("T")


class ConfigError(ValueError):
    """A user mistake in a config file, an override or a CLI argument; the message names the key and the fix."""


# Range of every number in the config, by dotted key (fnmatch patterns, first match wins); types come from the
# sections' annotations. Lists of numbers (net_arch, hidden_sizes) follow their key's rule element by element.
# Keys checked by their own section (with its own message) or free of any range (their types are still checked).
_FREE_KEYS = (
    "ref_point", "native_ref_point", "teachers.weights", "teachers.schedule", "fpbrl.ggf_weights", "fpbrl.return_decay",
    "env_kwargs",
)  # fmt: skip
_RANGES: tuple[tuple[str, str], ...] = (
    ("*gamma", "(0, 1]"), ("*tau", "(0, 1]"), ("*gae_lambda", "(0, 1]"), ("*[._]eps", "[0, 1]"), ("*exploration_*", "[0, 1]"),
    ("explorer_steps", ">= 0"), ("total_queries", ">= 0"), ("checkpoint_freq", ">= 0"), ("*learning_starts", ">= 0"),
    ("*start_step", ">= 0"), ("*weight_decay", ">= 0"), ("*delta", ">= 0"), ("*homotopy_steps", ">= 0"),
    ("*ent_coef", ">= 0"), ("population.update_passes", ">= 0"), ("population.neighborhood_size", ">= 0"),
    ("population.warmup_turns", ">= 0"),
    ("reward_model.epochs_update", ">= 0"), ("human.port", ">= 0"), ("human.min_view_s", ">= 0"),
    ("*validation_fraction", "[0, 1)"), ("*early_stopping_patience", ">= 0"), ("query_recent_share", "[0, 1]"),
    ("feedback_steps", ">= 0"),
    ("*", "> 0"),  # every other number is a size, a count, a number of steps or a rate
)  # fmt: skip
_IN_RANGE = {
    "(0, 1]": lambda v: 0 < v <= 1, "[0, 1]": lambda v: 0 <= v <= 1, "[0, 1)": lambda v: 0 <= v < 1,
    ">= 0": lambda v: v >= 0, "> 0": lambda v: v > 0, ">= 1": lambda v: v >= 1,
}  # fmt: skip
# Values are coerced to their types, never silently turned into others: no bool for a number, no number for a string.
SECTION_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False)


def _range_of(key: str, kind: str = "float") -> str:
    rule = next(rule for pattern, rule in _RANGES if fnmatch.fnmatchcase(key, pattern))
    if kind == "int" and rule == "> 0":
        rule = ">= 1"
    return rule if rule[0] in "<>" else f"in {rule}"


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _kind(annotation: Any) -> tuple[str, bool]:
    """(``int``, ``float``, ``bool``, ``str``, ``list[int]``, ``list[float]`` or ``other``; whether None is allowed)."""
    optional = False
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and type(None) in typing.get_args(annotation):
        optional = True
        rest = [arg for arg in typing.get_args(annotation) if arg is not type(None)]
        annotation = rest[0] if len(rest) == 1 else Any
    if annotation in (int, float, bool, str):
        return annotation.__name__, optional
    if typing.get_origin(annotation) is list and typing.get_args(annotation) in ((int,), (float,)):
        return f"list[{typing.get_args(annotation)[0].__name__}]", optional
    return "other", optional


def _type_message(key: str, kind: str, value: Any) -> str:
    rule = _range_of(key, kind)
    hint = ""
    if kind == "int" and isinstance(value, str) and _numeric(value):
        hint = " (YAML reads 1e4 as a string: write 10000 or 1.0e+4)"
    return f"{key} must be {'an integer' if kind == 'int' else 'a number'} {rule}, got {value!r}{hint}"


def _check_range(number: int | float, value: Any, kind: str, key: str) -> int | float:
    rule = _range_of(key, kind)
    if not _IN_RANGE[rule.removeprefix("in ")](number):
        raise ValueError(f"{key} must be {rule}, got {value!r}")
    return number


def _check_field(cls: type, value: Any, handler: ValidatorFunctionWrapHandler, info: ValidationInfo) -> Any:
    """Every field of a section: pydantic's coercion to the annotated type, then the key's range, in one message.

    Integral floats pass as ints (YAML writes 1e6 as a float); a bool is never a number.
    """
    name = info.field_name
    assert name is not None
    key = f"{cls.__section__}.{name}" if cls.__section__ else name  # type: ignore[attr-defined]  # section() sets __section__ on the class
    kind, optional = _kind(cls.__pydantic_fields__[name].annotation)  # type: ignore[attr-defined]  # a pydantic dataclass has __pydantic_fields__
    if (value is None and optional) or key in _FREE_KEYS or kind == "other":
        return handler(value)
    if kind in ("int", "float"):
        if isinstance(value, (bool, np.bool_)):
            raise ValueError(_type_message(key, kind, value))
        try:
            number = handler(value)
        except ValidationError:
            raise ValueError(_type_message(key, kind, value)) from None
        return _check_range(number, value, kind, key)
    if kind in ("list[int]", "list[float]"):
        element = kind[5:-1]
        if not isinstance(value, (list, tuple)) or not value:
            raise ValueError(f"{key} must be a non-empty list of numbers {_range_of(key, element)}, got {value!r}")
        for v in value:
            if isinstance(v, (bool, np.bool_)):
                raise ValueError(_type_message(key, element, v))
        try:
            numbers = handler(value)
        except ValidationError as error:
            raise ValueError(_type_message(key, element, error.errors()[0].get("input"))) from None
        return [_check_range(number, v, element, key) for number, v in zip(numbers, value)]
    if kind == "bool" and not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{key} must be true or false, got {value!r}")
    if kind == "str" and not isinstance(value, str):
        raise ValueError(f"{key} must be a string, got {value!r}")
    return handler(value)


def _model_at(model: type, loc: Sequence[int | str]) -> type | None:
    """The section class that holds the key at ``loc`` (for suggestions about a nested unknown key)."""
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(model, "__pydantic_fields__", None)
        if not fields or part not in fields:
            return None
        annotation = fields[part].annotation
        while typing.get_origin(annotation) in (list, typing.Union, types.UnionType):
            annotation = next(a for a in typing.get_args(annotation) if a is not type(None))
        model = annotation
    return model if dataclasses.is_dataclass(model) else None


def _dotted(model: type, loc: Sequence[int | str]) -> str:
    text = model.__section__  # type: ignore[attr-defined]  # section() sets __section__ on the class
    for part in loc:
        text += f"[{part}]" if isinstance(part, int) else f"{'.' if text else ''}{part}"
    return text


def unknown_key_message(key: Any, valid: Sequence[str], where: str) -> str:
    """``unknown key 'pop_sise' in WHERE; did you mean 'pop_size'?`` (or the valid keys, when none is close)."""
    close = difflib.get_close_matches(str(key), list(valid), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else f": valid keys are {', '.join(sorted(valid))}"
    return f"unknown key {key!r} in {where}{hint}"


def one_line(error: ValidationError, model: type) -> str:
    """The first mistake of a pydantic error (an unknown key first) as one line naming the key."""
    errors = error.errors()
    unknown = [e for e in errors if e["type"] in ("unexpected_keyword_argument", "extra_forbidden")]
    first = (unknown or errors)[0]
    loc = [part for part in first["loc"] if not (isinstance(part, str) and part.startswith("function-"))]
    if first["type"] == "value_error":  # our own checks and the sections' __post_init__: already one line
        return " ".join(str(first["ctx"]["error"]).split())
    if unknown:
        holder = _model_at(model, loc[:-1]) or model
        valid = [f.name for f in dataclasses.fields(holder)] if dataclasses.is_dataclass(holder) else []
        where = _dotted(model, loc[:-1]) or model.__name__
        return unknown_key_message(loc[-1], valid, where)
    key = _dotted(model, loc) or model.__name__
    if first["type"] in ("missing", "missing_argument", "missing_keyword_only_argument"):
        return f"{key} is required"
    kind = first["type"].split("_")[0]
    shown = _EXPECTED.get(kind) or first["msg"].removeprefix("Input should be ").removeprefix("a valid ")
    return f"{key} must be {shown}, got {first.get('input')!r}"


# What a pydantic error type (its first word) expected, in the words of the other messages.
_EXPECTED = {"list": "a list", "dict": "a mapping", "float": "a number", "int": "an integer", "string": "a string",
             "bool": "true or false", "finite": "a finite number"}  # fmt: skip


@dataclass_transform(field_specifiers=(dataclasses.field,))
def section(name: str) -> Callable[[type[T]], type[T]]:
    """Declare a config section: a dataclass validated by pydantic, whose keys are ``name.<field>`` in messages and
    in :data:`_RANGES`.

    :param name: the section's key in a config block (``population``; ``""`` for the top level of the block)
    """

    def declare(cls: type[T]) -> type[T]:
        cls.__section__ = name  # type: ignore[attr-defined]  # the section's key, read by the config reference and error messages
        cls._check_field = field_validator("*", mode="wrap")(_check_field)  # type: ignore[attr-defined]  # pydantic collects validators set on the class before it is built
        model = pydantic_dataclass(cls, config=SECTION_CONFIG)
        validating_init = model.__init__

        @functools.wraps(validating_init)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
            try:
                validating_init(self, *args, **kwargs)
            except ValidationError as error:
                raise ConfigError(one_line(error, model)) from None

        model.__init__ = __init__  # type: ignore[method-assign]  # the wrapped __init__ reports bad keys in one line
        return model  # type: ignore[return-value]  # pydantic.dataclasses.dataclass returns the same class, made a dataclass

    return declare


__all__ = ["ConfigError", "section", "unknown_key_message"]
