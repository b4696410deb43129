"""What setup.cfg cannot say: the repository's top-level ``zoo_configs/`` ships inside the package as
``sb3_lemur/zoo_configs/`` (as rl-zoo3 ships its ``hyperparams/``), so a wheel or ``pip install .`` finds its configs."""

from pathlib import Path

from setuptools import find_packages, setup

ZOO = "zoo_configs"
# zoo_configs/ and each of its folders (zoo_configs/paper/) is a data package of sb3_lemur.
zoo_packages = {
    ".".join(("sb3_lemur", *folder.parts)): str(folder)
    for folder in [Path(ZOO), *sorted(p for p in Path(ZOO).rglob("*") if p.is_dir() and p.name != "__pycache__")]
}

setup(
    packages=find_packages(include=["sb3_lemur", "sb3_lemur.*", "wrappers", "wrappers.*"]) + list(zoo_packages),
    package_dir=zoo_packages,
)
