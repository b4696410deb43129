"""Failed writes of a run, as a cluster user meets them: a full disk (``ENOSPC``), a quota (``EDQUOT``), a read-only
filesystem (``EROFS``) or a folder without write permission (``EACCES``). A checkpoint that cannot be written is
removed half-written, so the previous one stays the resume point; the error is one line naming the folder and the
bytes needed. Before a checkpoint, the free space is checked against the last checkpoint's size.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

from sb3_lemur.stopping import resume_command

WRITE_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EACCES, getattr(errno, "EDQUOT", errno.ENOSPC)}


def folder_size(path: Path) -> int:
    """Bytes of the files under ``path`` (0 when it does not exist)."""
    if not path.exists():
        return 0
    return sum(file.stat().st_size for file in path.rglob("*") if file.is_file())


def free_bytes(path: Path) -> int | None:
    """Bytes free to this user on the filesystem of ``path`` (or of its nearest existing parent); None if unknown."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return None


def is_write_error(error: BaseException) -> bool:
    """Whether ``error`` (or what caused it) is a write refused by the filesystem (see :data:`WRITE_ERRNOS`)."""
    while error is not None:
        if isinstance(error, CheckpointWriteError) or (isinstance(error, OSError) and error.errno in WRITE_ERRNOS):
            return True
        error = error.__cause__ or error.__context__  # type: ignore[assignment]  # a chained exception is a BaseException; the loop stops at None
    return False


def _errno_of(error: BaseException) -> OSError | None:
    while error is not None:
        if isinstance(error, OSError) and error.errno is not None:
            return error
        error = error.__cause__ or error.__context__  # type: ignore[assignment]  # a chained exception is a BaseException; the loop stops at None
    return None


class CheckpointWriteError(OSError):
    """A checkpoint could not be written; the half-written folder is removed, the previous checkpoint is intact.

    :param folder: the run directory the checkpoint was written in
    :param needed: bytes the checkpoint needs (the last checkpoint's size, or what was written before the error)
    :param free: bytes free there after the half-written folder was removed (None: unknown)
    :param kept: the checkpoint a resume goes on from, and its MORL step (None: none yet)
    :param cause: the error the write raised
    """

    def __init__(self, folder: Path, needed: int, free: int | None, kept: tuple[Path, int] | None, cause: BaseException):
        found = _errno_of(cause)
        code = found.errno if found is not None else errno.EIO
        super().__init__(code, found.strerror if found is not None else str(cause))
        self.folder, self.needed, self.free, self.kept = Path(folder), int(needed), free, kept

    def line(self) -> str:
        """One line: the folder, the error, the bytes needed and free, what is intact, what to do."""
        name = errno.errorcode.get(self.errno or 0, "EIO")
        free = "" if self.free is None else f", {self.free} free"
        kept = (
            f"the previous checkpoint {self.kept[0]} (MORL step {self.kept[1]}) and every label are intact"
            if self.kept is not None
            else "no checkpoint yet; every label is intact (a resume restarts from the beginning, reusing them)"
        )
        fix = "free space" if self.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", None)) else "make it writable"
        return (
            f"cannot write a checkpoint in {self.folder}: {self.strerror} ({name}); it needs about {self.needed} bytes"
            f"{free}; {kept}: {fix}, then: {resume_command(self.folder)}"
        )


def checkpoint_write_error(error: BaseException, staging: Path, run_dir: Path, newest: Path | None) -> CheckpointWriteError:
    """Remove the half-written checkpoint ``staging`` and describe the failure.

    :param error: what the write raised
    :param staging: the folder being written
    :param run_dir: the run directory
    :param newest: the newest complete checkpoint folder, or None
    """
    written = folder_size(staging)
    shutil.rmtree(staging, ignore_errors=True)
    needed = max(written, folder_size(newest) if newest is not None else 0)
    kept = None
    if newest is not None:
        try:
            kept = (newest, int(json.loads((newest / "lemur.json").read_text())["num_timesteps"]))
        except (OSError, ValueError, KeyError):
            kept = (newest, -1)
    return CheckpointWriteError(run_dir, needed, free_bytes(run_dir), kept, error)


def write_error_line(error: BaseException, run_dir: Path) -> str:
    """One line for a write error raised anywhere in a run (a checkpoint, a label, a log, ``results.json``).

    :param error: the error (see :func:`is_write_error`)
    :param run_dir: the run directory
    """
    if isinstance(error, CheckpointWriteError):
        return error.line()
    found = _errno_of(error)
    where = Path(found.filename).parent if found is not None and found.filename else run_dir
    name = errno.errorcode.get(found.errno, "EIO") if found is not None and found.errno is not None else "EIO"
    strerror = found.strerror if found is not None else str(error)
    free = free_bytes(where)
    return (
        f"cannot write in {where}: {strerror} ({name}); it needs at least the last checkpoint's "
        f"{folder_size(run_dir / 'checkpoint')} bytes{'' if free is None else f', {free} free'}; the last "
        f"checkpoint and every label stored so far are intact: free space or make it writable, then: "
        f"{resume_command(run_dir)}"
    )


def space_shortfall(run_dir: Path, newest: Path | None) -> str | None:
    """A warning when the free space of ``run_dir`` is below the last checkpoint's size (a new checkpoint is written
    beside the last two before the oldest is dropped); None when there is room or no checkpoint yet.

    :param run_dir: the run directory
    :param newest: the newest checkpoint folder, or None
    """
    if newest is None:
        return None
    needed, free = folder_size(newest), free_bytes(run_dir)
    if free is None or free >= needed:
        return None
    return (
        f"only {free} bytes free in {run_dir}, the last checkpoint took {needed}: this checkpoint is skipped "
        f"({newest.name} stays the resume point) and training goes on; free space to checkpoint again"
    )


def clean_stale(run_dir: Path, names: tuple[str, ...] = ("checkpoint.tmp",)) -> list[Path]:
    """Remove what an interrupted write left in ``run_dir``: half-written checkpoint folders and ``*.tmp`` files of
    atomic writes.

    :param run_dir: the run directory
    :param names: the staging folders' names
    :return: what was removed
    """
    removed = []
    for name in names:
        if (run_dir / name).is_dir():
            shutil.rmtree(run_dir / name, ignore_errors=True)
            removed.append(run_dir / name)
    if run_dir.is_dir():
        for file in run_dir.glob("*.tmp"):
            if file.is_file():
                os.remove(file)
                removed.append(file)
    return removed


__all__ = [
    "WRITE_ERRNOS", "CheckpointWriteError", "checkpoint_write_error", "clean_stale", "folder_size", "free_bytes",
    "is_write_error", "space_shortfall", "write_error_line",
]  # fmt: skip
