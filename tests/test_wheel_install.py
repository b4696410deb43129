"""The package installs without -e: a wheel carries the zoo configs, and once installed in a fresh venv it trains from
a folder outside the repository, finding its configs inside the installed package."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
import setuptools

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "mo-two-goal-point-v0"
TINY = ["n_timesteps:300", "explorer_steps:200", "explorer.learning_starts:100", "population.exchange_every:150",
        "population.pop_size:2", "queries_per_session:20", "total_queries:40", "feedback_interval:150",
        "checkpoint_freq:0", "buffer_size:2000", "member.net_arch:[16]", "explorer.net_arch:[16]",
        "reward_model.hidden_sizes:[16]", "reward_model.epochs_first:2", "reward_model.epochs_update:2"]  # fmt: skip
# What a wheel is built from; the rest of the checkout (tests, docs, logs, virtual environments) stays behind.
LEFT_BEHIND = {".git", ".venv", "build", "dist", "logs", "runs", "tests", "docs", "bench", "experiments", ".pytest_cache",
               ".ruff_cache", "__pycache__"}  # fmt: skip


def _can_build_offline() -> bool:
    """setuptools builds wheels itself from 70.1 on; before, it needs the wheel package (in the test extra)."""
    version = tuple(int(part) for part in setuptools.__version__.split(".")[:2] if part.isdigit())
    return version >= (70, 1) or importlib.util.find_spec("wheel") is not None


def _run(command: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, f"{command}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A wheel of this checkout, built offline from a copy of it (the build leaves nothing in the checkout)."""
    if not _can_build_offline():
        pytest.skip(f"setuptools {setuptools.__version__} needs the wheel package to build a wheel: pip install wheel")
    work = tmp_path_factory.mktemp("wheel")
    source = work / "source"
    shutil.copytree(
        ROOT, source, ignore=lambda folder, names: [n for n in names if n in LEFT_BEHIND or n.endswith(".egg-info")]
    )
    command = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q"]
    _run([*command, "-w", str(work / "dist"), str(source)], cwd=work)
    (built,) = (work / "dist").glob("sb3_lemur-*.whl")
    return built


def test_the_wheel_carries_every_zoo_config_and_the_labelling_page(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    zoo = sorted((ROOT / "zoo_configs").rglob("*.yml"))
    assert len(zoo) >= 9
    missing = [str(file) for file in zoo if f"sb3_lemur/zoo_configs/{file.relative_to(ROOT / 'zoo_configs')}" not in names]
    assert not missing, missing
    assert "sb3_lemur/human/static/index.html" in names and "wrappers/learned_reward.py" in names
    assert not [name for name in names if name.startswith(("zoo_configs/", "tests/"))], (
        "nothing at the top level but the packages"
    )


def test_the_installed_wheel_trains_from_a_folder_outside_the_repository(wheel: Path, tmp_path: Path) -> None:
    # A fresh venv that sees this environment's dependencies (torch and the rest, through a .pth path line) but not its
    # sb3_lemur: a path line adds a folder without running its .pth files, so an editable install's finder stays out.
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp_path)
    python = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    site = Path(
        _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path).stdout.strip()
    )
    outer = dict.fromkeys(sysconfig.get_paths()[key] for key in ("purelib", "platlib"))
    (site / "_outer_dependencies.pth").write_text("".join(f"{path}\n" for path in outer))
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "PYTHONHOME")}
    env["OMP_NUM_THREADS"] = "1"
    # --ignore-installed: pip sees the outer environment's sb3_lemur through the path line and must leave it alone.
    install = [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "-q", str(wheel)]
    _run(install, cwd=tmp_path, env=env)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = (
        "import json, sb3_lemur, sb3_lemur.config as c, wrappers;"
        "print(json.dumps([sb3_lemur.__file__, wrappers.__file__, str(c.ZOO_CONFIG_DIR), c.available_algos(),"
        f" c.load_zoo_config('moral', {ENV_ID!r}).moral.expert_steps]))"
    )
    package, wrappers, zoo, algos, expert_steps = json.loads(_run([str(python), "-c", probe], elsewhere, env).stdout)
    for path in (package, wrappers, zoo):
        assert Path(path).resolve().is_relative_to(site.resolve()), (path, "is not the installed copy")
    assert {"lemur", "moral", "fpbrl", "pbmorl_naive"} <= set(algos) and expert_steps > 0
    command = [str(python), "-m", "sb3_lemur.train", "--algo", "lemur", "--env", ENV_ID, "-f", "logs", "--no-plots",
               "--verbose", "0", "-params", *TINY]  # fmt: skip
    _run(command, cwd=elsewhere, env=env)
    run_dir = elsewhere / "logs" / "lemur" / f"{ENV_ID}_1"
    results = json.loads((run_dir / "results.json").read_text())
    assert results["queries_per_teacher"] == {"A": 40, "B": 40}
    assert (run_dir / "config.yml").is_file()
