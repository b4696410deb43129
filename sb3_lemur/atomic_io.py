"""Atomic, durable writes: files (a temporary file, fsync, ``os.replace``, fsync of the directory) and whole folders
(:func:`commit_directory`, with a manifest that :func:`verify_directory` checks on load)."""

from __future__ import annotations

import io
import json
import os
import shutil
import zlib
from pathlib import Path
from typing import Any

import torch as th


def fsync_directory(directory: Path) -> None:
    """Make a created or renamed file's directory entry durable (not every platform can open a directory)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomically(path: str | os.PathLike, content: bytes | str) -> None:
    """Replace ``path`` with ``content`` so that a crash leaves either the old file or the new one, never a mix.

    :param path: the target file
    :param content: bytes, or text (written as UTF-8)
    """
    target = Path(path)
    temporary = target.with_name(target.name + ".tmp")
    data = content.encode() if isinstance(content, str) else content
    with open(temporary, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, target)
    fsync_directory(target.parent)


def torch_save_atomically(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` with the guarantee of :func:`write_atomically`.

    :param obj: anything ``torch.save`` takes
    :param path: the target file
    """
    buffer = io.BytesIO()
    th.save(obj, buffer)
    write_atomically(path, buffer.getvalue())


MANIFEST_FILE = "MANIFEST.json"


class CorruptCheckpointError(ValueError):
    """A file of a committed folder is missing, truncated or altered (its size or CRC32 differs from the manifest)."""


def _crc32_of(path: Path) -> int:
    crc = 0
    with open(path, "rb") as handle:
        while chunk := handle.read(1 << 22):
            crc = zlib.crc32(chunk, crc)
    return crc


def commit_directory(staging: str | os.PathLike, final: str | os.PathLike, previous: str | os.PathLike) -> None:
    """Make the fully written folder ``staging`` become ``final``; the folder it replaces becomes ``previous``.

    A manifest (``MANIFEST.json``: size and CRC32 of every file) is written into ``staging``, every file is fsynced, then
    ``final`` is renamed to ``previous`` (dropping the older ``previous``) and ``staging`` to ``final``. A crash at any
    point leaves at least one complete folder among ``final`` and ``previous``, each checkable by
    :func:`verify_directory`.

    :param staging: the new folder, complete
    :param final: where it goes
    :param previous: where the folder it replaces is kept
    """
    staging, final, previous = Path(staging), Path(final), Path(previous)
    manifest = {}
    for file in sorted(p for p in staging.rglob("*") if p.is_file()):
        with open(file, "rb") as handle:
            os.fsync(handle.fileno())
        manifest[file.relative_to(staging).as_posix()] = {"size": file.stat().st_size, "crc32": _crc32_of(file)}
    write_atomically(staging / MANIFEST_FILE, json.dumps(manifest, indent=1))
    for folder in {p.parent for p in staging.rglob("*")}:
        fsync_directory(folder)
    if final.exists():
        shutil.rmtree(previous, ignore_errors=True)
        os.replace(final, previous)
    os.replace(staging, final)
    fsync_directory(final.parent)


def verify_directory(directory: str | os.PathLike) -> None:
    """Check every file of a folder written by :func:`commit_directory` against its manifest.

    A folder without a manifest (written before manifests existed) passes unchecked.

    :param directory: the folder
    :raises CorruptCheckpointError: naming the first file that is missing or whose size or CRC32 differs
    """
    directory = Path(directory)
    manifest_path = directory / MANIFEST_FILE
    if not manifest_path.exists():
        return
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, ValueError) as error:
        raise CorruptCheckpointError(f"{manifest_path} is unreadable ({error})") from None
    for name, expected in manifest.items():
        file = directory / name
        if not file.is_file():
            raise CorruptCheckpointError(f"{file} is missing")
        size = file.stat().st_size
        if size != expected["size"]:
            raise CorruptCheckpointError(f"{file} is {size} bytes, expected {expected['size']} (truncated or altered)")
        if _crc32_of(file) != expected["crc32"]:
            raise CorruptCheckpointError(f"{file} fails its CRC32 check (altered)")
