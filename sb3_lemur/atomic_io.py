"""Atomic, durable file writes: a temporary file, fsync, ``os.replace``, fsync of the directory."""

from __future__ import annotations

import io
import os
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
