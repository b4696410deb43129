"""The configuration reference the documentation build generates covers every key of every config section."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import ModuleType

import pytest

from sb3_lemur.config import LemurConfig, TeacherConfig, registered_sections

EXTENSION = Path(__file__).resolve().parents[1] / "docs" / "_ext" / "config_reference.py"


@pytest.fixture(scope="module")
def reference(load_script) -> ModuleType:
    return load_script(EXTENSION, register=True)


def every_key() -> list[str]:
    """Every key a config block accepts, listed from the code itself (not from the extension)."""
    keys = [f.name for f in dataclasses.fields(LemurConfig) if f.name != "sections"]
    keys += [f"teachers.{f.name}" for f in dataclasses.fields(TeacherConfig)]
    for name, section in registered_sections().items():
        keys += [f"{name}.{f.name}" for f in dataclasses.fields(section)]
    return keys


def rows(text: str) -> dict[str, list[str]]:
    """The reference's table rows by key: [type, range, default, meaning]."""
    table = {}
    for line in text.splitlines():
        if line.startswith("| `"):
            cells = [cell.strip() for cell in line.strip().strip("|").split(" | ")]
            table[cells[0].strip("`")] = cells[1:]
    return table


def test_every_key_of_every_section_has_a_row_with_type_default_and_meaning(reference: ModuleType) -> None:
    table = rows(reference.render())
    keys = every_key()
    assert "moral.expert_steps" in keys and "population.engine" in keys and "n_timesteps" in keys
    missing = [key for key in keys if key not in table]
    assert not missing, f"keys missing from the configuration reference: {missing}"
    for key in keys:
        type_, _, default, meaning = table[key]
        assert type_ and default, key
        assert meaning, f"{key} has no meaning: add a ':param {key.split('.')[-1]}:' line to its section's docstring"
    assert table["population.pop_size"][1] == ">= 1" and table["member.gamma"][1] == "in (0, 1]"
    assert table["population.engine"][2] == "`sequential`"


def test_a_missing_key_is_reported(reference: ModuleType) -> None:
    text = reference.render()
    assert reference.missing_keys(text) == []
    without = "\n".join(line for line in text.splitlines() if not line.startswith("| `reward_model.kappa`"))
    assert reference.missing_keys(without) == ["reward_model.kappa"]
    assert "reward_model.kappa" not in rows(without)


def test_a_section_registered_later_appears(reference: ModuleType, monkeypatch: pytest.MonkeyPatch) -> None:
    from sb3_lemur import config
    from sb3_lemur.sections import section

    @section("extra_section")
    class ExtraConfig:
        """A section a plug-in might register.

        :param knob: how far to turn it
        """

        knob: int = 3

    monkeypatch.setitem(config._REGISTERED, "extra_section", ExtraConfig)
    table = rows(reference.render())
    assert table["extra_section.knob"] == ["`int`", ">= 1", "`3`", "how far to turn it"]
