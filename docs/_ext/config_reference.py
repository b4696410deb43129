"""Sphinx extension: the configuration reference, generated from the typed config sections at build time.

Every key of every section a config block accepts (:class:`sb3_lemur.config.LemurConfig`'s own keys, the teacher
entries, the core sections and every section registered with :func:`sb3_lemur.config.register_section`, the
baselines' included) becomes one row: its type, its range (the rule :mod:`sb3_lemur.sections` checks it against), its
default and its meaning, read from the ``:param:`` line of the section's docstring. The page is rewritten on every
build, so it cannot drift from the code; ``tests/test_docs_config_reference.py`` checks that every key is in it.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from pathlib import Path
from typing import Any

PAGE = Path("reference") / "configuration.md"
_PARAM = re.compile(r"^\s*:param (\w+):\s?(.*)$")
_FIELD = re.compile(r"^\s*:(param|type|return|returns|raises|rtype)\b")
_ROLE = re.compile(r":\w+:`(~?)([^`]+)`")


def sections() -> list[tuple[str, type]]:
    """(key prefix, section class) for the top level of a block, its teacher entries and every registered section."""
    from sb3_lemur.config import LemurConfig, TeacherConfig, registered_sections

    return [("", LemurConfig), ("teachers", TeacherConfig), *registered_sections().items()]


def keys(cls: type) -> list[str]:
    """The keys of one section as a user writes them (``LemurConfig.sections`` is not a key: its entries are)."""
    return [f.name for f in dataclasses.fields(cls) if f.name != "sections"]


def param_docs(cls: type) -> dict[str, str]:
    """Each ``:param name: text`` of a class docstring, continuation lines joined into one line."""
    docs: dict[str, str] = {}
    current = None
    for line in (cls.__doc__ or "").splitlines():
        match = _PARAM.match(line)
        if match:
            current = match.group(1)
            docs[current] = match.group(2).strip()
        elif current is not None and line.strip() and not _FIELD.match(line):
            docs[current] += " " + line.strip()
        else:
            current = None
    return {name: _markdown(text) for name, text in docs.items()}


def _markdown(text: str) -> str:
    """reStructuredText roles of a docstring as Markdown code (``:func:`~a.b.c``` -> `` `c` ``)."""
    return _ROLE.sub(lambda m: f"`{m.group(2).split('.')[-1] if m.group(1) else m.group(2)}`", text)


def _type_name(annotation: Any) -> str:
    if isinstance(annotation, str):
        return annotation
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(arg) for arg in typing.get_args(annotation))
    if origin is not None:
        args = ", ".join(_type_name(arg) for arg in typing.get_args(annotation))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if annotation is type(None):
        return "None"
    return getattr(annotation, "__name__", str(annotation))


def _range(prefix: str, name: str, annotation: Any) -> str:
    from sb3_lemur.sections import _FREE_KEYS, _kind, _range_of

    key = f"{prefix}.{name}" if prefix else name
    kind, _ = _kind(annotation)
    if key in _FREE_KEYS or kind not in ("int", "float", "list[int]", "list[float]"):
        return ""
    return _range_of(key, kind.removeprefix("list[").removesuffix("]"))


def _default(field: dataclasses.Field) -> str:
    if field.default is not dataclasses.MISSING:
        value = field.default
    elif field.default_factory is not dataclasses.MISSING:
        value = field.default_factory()
    else:
        return "required"
    if dataclasses.is_dataclass(value):
        return "its section's defaults"
    if isinstance(value, bool) or value is None:
        return {True: "true", False: "false", None: "null"}[value]
    if isinstance(value, str):
        return f"`{value}`" if value else "`''`"
    return f"`{value!r}`"


def _nested(name: str, annotation: Any) -> str:
    """The meaning of a key that holds a section: where its own table is."""
    inner = typing.get_args(annotation)[0] if typing.get_origin(annotation) is list else annotation
    if dataclasses.is_dataclass(inner):
        return f"a {'list of entries' if inner is not annotation else 'section'}: see [`{name}`](#{name.replace('_', '-')})"
    return ""


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render() -> str:
    """The reference page, MyST Markdown."""
    lines = [
        "# Configuration reference",
        "",
        "Generated from the typed config sections when the documentation is built (`docs/_ext/config_reference.py`):",
        "every key a zoo-config block accepts, with its type, the range it is checked against, its default (the",
        "section's own; `zoo_configs/lemur.yml` sets other values per env) and its meaning. A key of a section is",
        "written nested in YAML (`population: {pop_size: 4}`) and dotted on the command line",
        "(`-params population.pop_size:4`). A value outside its range, of the wrong type or an unknown key stops the",
        "run before any env step with one line naming the key.",
        "",
    ]
    for prefix, cls in sections():
        title = "Top-level keys" if not prefix else f"`{prefix}`"
        lines += [f"## {title}", ""]
        summary = (cls.__doc__ or "").strip().split("\n\n")[0]
        lines += [" ".join(summary.split()), "", f"Class: `{cls.__module__}.{cls.__qualname__}`.", ""]
        if prefix == "teachers":
            lines += ["`teachers` is a list; each entry is a mapping of these keys.", ""]
        lines += ["| key | type | range | default | meaning |", "|---|---|---|---|---|"]
        docs = param_docs(cls)
        by_name = {f.name: f for f in dataclasses.fields(cls)}
        hints = typing.get_type_hints(cls)
        for name in keys(cls):
            field = by_name[name]
            annotation = hints.get(name, field.type)
            key = f"{prefix}.{name}" if prefix else name
            meaning = docs.get(name) or _nested(name, annotation)
            row = [f"`{key}`", f"`{_type_name(annotation)}`", _range(prefix, name, annotation), _default(field), meaning]
            lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
        if cls.__name__ == "LemurConfig":
            lines += [
                "",
                "The registered sections (" + ", ".join(f"`{p}`" for p, _ in sections()[2:]) + ") are "
                "top-level keys too; each has its own table below.",
            ]
        lines.append("")
    return "\n".join(lines)


def missing_keys(text: str) -> list[str]:
    """Every key of every section that has no row of its own in ``text`` (a rendered reference page)."""
    rows = {line.split("|")[1].strip().strip("`") for line in text.splitlines() if line.startswith("| `")}
    return [
        f"{prefix}.{name}" if prefix else name
        for prefix, cls in sections()
        for name in keys(cls)
        if (f"{prefix}.{name}" if prefix else name) not in rows
    ]


def write(app: Any) -> None:
    """Write the page into the source folder before Sphinx reads it (only when its text changed)."""
    path = Path(app.srcdir) / PAGE
    path.parent.mkdir(parents=True, exist_ok=True)
    text = render()
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", write)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
