"""A human teacher's durable feedback log, kept next to its preference dataset.

Two append-only files in the dataset's directory, framed like ``labels.bin`` (16-byte header: magic, payload length,
CRC32; see :mod:`sb3_lemur.preferences.datasets`), each append flushed and fsynced before it returns, a torn tail
dropped on open:

- ``human_queries.bin`` (magic ``b"HQY1"``): one record per query asked, an ``.npz`` payload (``np.load(...,
  allow_pickle=False)``) with ``query_id`` (int64), ``step`` (int64, the env step it was asked at), ``weight`` (float32,
  (d,) the weight it was asked at, or (0,) when none), ``observations0``, ``actions0``, ``next_observations0``,
  ``observations1``, ``actions1``, ``next_observations1`` (float32 (H, ·)) and, when the segments carry a padding mask
  (episodes that ended early), ``padding_mask0`` / ``padding_mask1`` (bool (H,)).
- ``human_events.bin`` (magic ``b"HEV1"``): one record per answer, skip or undo, a UTF-8 JSON object with ``event``
  (``"label"``, ``"skip"`` or ``"undo"``), ``query_id``, ``labeller``, ``teacher``, ``label`` (for labels), ``time``
  (Unix seconds), ``time_to_answer_s`` (server-measured, from the lease to the answer), ``client_time_to_answer_s`` (what
  the page measured, or null), ``step_asked``, ``step_answered``, ``weight_asked`` (or null) and ``weight_used`` (the
  anchor: a person answers at their own preferences).

The labels themselves are in ``labels.bin`` (the dataset), which is the source of truth: a query is labelled iff its
id is among the dataset's ``query_ids``; a query is skipped iff its last event is a skip. Writes go dataset first, event
second (an undo: dataset truncated first), so a crash between the two is resolved the safe way on reopening.
"""

from __future__ import annotations

import io
import json
import os
import struct
import warnings
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from sb3_lemur.atomic_io import fsync_directory
from sb3_lemur.preferences.datasets import CorruptTailWarning

QUERIES_FILE = "human_queries.bin"
EVENTS_FILE = "human_events.bin"
QUERY_MAGIC = b"HQY1"
EVENT_MAGIC = b"HEV1"
HEADER = struct.Struct("<4sQI")


def _scan(data: bytes, magic: bytes) -> tuple[list[bytes], int]:
    payloads, offset = [], 0
    while offset + HEADER.size <= len(data):
        found, length, crc = HEADER.unpack_from(data, offset)
        start = offset + HEADER.size
        if found != magic or start + length > len(data) or zlib.crc32(data[start : start + length]) != crc:
            break
        payloads.append(data[start : start + length])
        offset = start + length
    return payloads, offset


class _FramedFile:
    """An append-only file of CRC-framed records; a torn tail is dropped (with a warning) when opened.

    :param path: the file
    :param magic: its records' magic
    :param read_only: only read the intact records: nothing is created or truncated, appends are refused
    """

    def __init__(self, path: Path, magic: bytes, read_only: bool = False):
        self.path = path
        self.magic = magic
        self.read_only = read_only
        if read_only:
            self.payloads, _ = _scan(path.read_bytes() if path.exists() else b"", magic)
            return
        if not path.exists():
            with open(path, "wb") as file:
                os.fsync(file.fileno())
            fsync_directory(path.parent)
        data = path.read_bytes()
        self.payloads, valid = _scan(data, magic)
        if valid < len(data):
            warnings.warn(
                f"{path}: dropped {len(data) - valid} bytes of a torn tail after {len(self.payloads)} records",
                CorruptTailWarning,
                stacklevel=3,
            )
            with open(path, "r+b") as file:
                file.truncate(valid)
                os.fsync(file.fileno())

    def append(self, payloads: list[bytes]) -> None:
        if self.read_only:
            raise ValueError(f"{self.path} was opened read-only: open the FeedbackLog without read_only to write")
        data = b"".join(HEADER.pack(self.magic, len(p), zlib.crc32(p)) + p for p in payloads)
        with open(self.path, "ab") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())


def encode_query(query_id: int, step: int, weight: np.ndarray | None, arrays: dict[str, np.ndarray]) -> bytes:
    """The payload of one ``human_queries.bin`` record.

    :param query_id: the query's id
    :param step: env step it was asked at
    :param weight: the weight it was asked at, or None
    :param arrays: segment fields (see the module docstring)
    """
    buffer = io.BytesIO()
    weight_array = np.zeros(0, np.float32) if weight is None else np.asarray(weight, np.float32).reshape(-1)
    np.savez(buffer, query_id=np.int64(query_id), step=np.int64(step), weight=weight_array, **arrays)  # type: ignore[arg-type]  # numpy's stub lets **arrays reach allow_pickle; the keys are segment fields
    return buffer.getvalue()


def decode_query(payload: bytes) -> dict[str, Any]:
    """Read back what :func:`encode_query` wrote."""
    with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
        return {key: npz[key] for key in npz.files}


class FeedbackLog:
    """The queries and events of one human teacher (see the module docstring).

    :param directory: the teacher's dataset directory
    :param read_only: only read (a second reader beside the live run): nothing is created, truncated or appended
    """

    def __init__(self, directory: str | os.PathLike, read_only: bool = False):
        directory = Path(directory)
        if not read_only:
            directory.mkdir(parents=True, exist_ok=True)
        self._queries = _FramedFile(directory / QUERIES_FILE, QUERY_MAGIC, read_only)
        self._events = _FramedFile(directory / EVENTS_FILE, EVENT_MAGIC, read_only)

    def queries(self) -> list[dict[str, Any]]:
        """Every query recorded, in the order asked."""
        return [decode_query(p) for p in self._queries.payloads]

    def events(self) -> list[dict[str, Any]]:
        """Every event recorded, in order."""
        return [json.loads(p.decode("utf-8")) for p in self._events.payloads]

    def add_queries(self, payloads: list[bytes]) -> None:
        """Durably record queries (payloads from :func:`encode_query`)."""
        self._queries.append(payloads)

    def add_event(self, event: dict[str, Any]) -> None:
        """Durably record one event."""
        self._events.append([json.dumps(event, allow_nan=False).encode("utf-8")])
