"""Names that become file names, and paths built from them that cannot leave the run directory.

Every user string that names a file or folder (teacher names, experiment entry names, run names) must match
:data:`SAFE_NAME`: a letter or digit, then up to 63 letters, digits, ``_``, ``.`` or ``-``, and no ``..``. Such a name
can hold no path separator, cannot be absolute, hidden or empty, and means the same on every file system. The paths
themselves go through :func:`path_under`, which refuses anything that resolves outside its root (symlinks included).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
SAFE_NAME_RULE = "1 to 64 letters, digits, '_', '.', '-', starting with a letter or digit, without '..'"


class UnsafeNameError(ValueError):
    """A user string that would become a file name is not a safe name, or a path escapes its root."""


def check_name(value: object, key: str) -> str:
    """Return ``value`` if it is a safe file name (see the module docstring), else raise naming ``key``.

    :param value: the user string
    :param key: how the message names it (``teachers[0].name``, ``runs[1].name``)
    :raises UnsafeNameError: when it is not a string of the safe character set
    """
    if not isinstance(value, str) or not SAFE_NAME.fullmatch(value) or ".." in value:
        raise UnsafeNameError(f"{key} must be {SAFE_NAME_RULE} (it becomes a file or folder name), got {value!r}")
    return value


def path_under(root: str | os.PathLike, *parts: str) -> Path:
    """``root / parts...``, refused if it resolves outside ``root``.

    :param root: the directory everything must stay under (the run directory)
    :param parts: path components built from user strings
    :raises UnsafeNameError: when the joined path escapes ``root`` (``..``, an absolute part, a symlink out)
    """
    base = Path(root).resolve()
    target = base.joinpath(*parts).resolve()
    if target != base and base not in target.parents:
        raise UnsafeNameError(f"{Path(root).joinpath(*parts)} leaves {base}: use names of {SAFE_NAME_RULE}")
    return Path(root).joinpath(*parts)
