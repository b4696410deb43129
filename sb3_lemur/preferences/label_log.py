"""The label log's framing and recovery: ``labels.bin`` as a sequence of self-delimiting records, whatever they hold.

Each record is a 16-byte header, packed little-endian as ``struct`` format ``"<4sQI"``:

- ``magic``, 4 bytes: ``b"LPR1"``
- ``payload_length``, uint64: the number of payload bytes that follow the header
- ``payload_crc32``, uint32: ``zlib.crc32(payload)``

followed by the payload (for a preference dataset, one ``.npy`` record: see :mod:`sb3_lemur.preferences.datasets`).

Durability: :meth:`~sb3_lemur.preferences.datasets.PreferenceDataset.append` writes its records, flushes and fsyncs
before it returns, so an appended label survives a crash or kill. A crash mid-write leaves a torn tail (a prefix of a
header, or a header whose payload is short or fails its CRC, at the end of the file);
:meth:`~sb3_lemur.preferences.datasets.PreferenceDataset.open` (through :func:`recover`) keeps the records before it,
truncates the file back to the last valid record and warns (:class:`CorruptTailWarning`) with the number of bytes
dropped. One process writes a dataset at a time.

Corruption (bytes overwritten, not an interrupted append) is told apart and never costs an intact record: the reader
uses only the framing (magic, length, CRC32), so it works whatever the payload holds; after a bad record it
resynchronises on the next header whose CRC matches. :func:`recover` then copies the damaged file to
``labels.bin.corrupt-<time>-<pid>``, rewrites ``labels.bin`` (atomically) with every intact record in order and warns
(:class:`CorruptRecordsWarning`) with about how many records were skipped and at which byte offsets. A non-empty file
with no intact record at all raises :class:`CorruptDatasetError` naming the file (it is left untouched).
"""

from __future__ import annotations

import os
import shutil
import struct
import time
import warnings
import zlib
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path

from sb3_lemur.atomic_io import write_atomically

RECORD_MAGIC = b"LPR1"
RECORD_HEADER = struct.Struct("<4sQI")  # magic, payload length, CRC32 of the payload


class CorruptTailWarning(UserWarning):
    """Issued when opening a dataset drops a torn tail of ``labels.bin`` (an interrupted append)."""


class CorruptRecordsWarning(UserWarning):
    """Issued when opening a dataset skips damaged bytes of ``labels.bin`` (corruption, not an interrupted append)."""


def frame_record(payload: bytes) -> bytes:
    """One ``labels.bin`` record: the 16-byte header (magic, length, CRC32) followed by the payload.

    :param payload: the record's payload
    """
    return RECORD_HEADER.pack(RECORD_MAGIC, len(payload), zlib.crc32(payload)) + payload


@dataclass
class RecordScan:
    """What :func:`scan_records` found in ``labels.bin``.

    :param payloads: the intact payloads in file order (views into the data)
    :param frames: ``(offset, length)`` of each intact record, header included
    :param damaged: ``(start, end)`` byte ranges that are not intact records and are followed by one, or that do not
        look like an interrupted append (corruption)
    :param torn_tail: offset of a torn tail (an interrupted append: a prefix of a header, or a header whose payload is
        short or fails its CRC, with nothing valid after it), or None
    """

    payloads: list[memoryview] = dataclass_field(default_factory=list)
    frames: list[tuple[int, int]] = dataclass_field(default_factory=list)
    damaged: list[tuple[int, int]] = dataclass_field(default_factory=list)
    torn_tail: int | None = None


def _record_at(data: memoryview, offset: int) -> int:
    """Length of the intact record (header and payload) at ``offset``, or 0 if there is none."""
    if offset + RECORD_HEADER.size > len(data):
        return 0
    magic, length, crc = RECORD_HEADER.unpack_from(data, offset)
    start = offset + RECORD_HEADER.size
    if magic != RECORD_MAGIC or start + length > len(data) or zlib.crc32(data[start : start + length]) != crc:
        return 0
    return RECORD_HEADER.size + length


def _looks_torn(tail: memoryview) -> bool:
    """Whether bytes after the last intact record are an interrupted append rather than corruption."""
    head = bytes(tail[: len(RECORD_MAGIC)])
    return RECORD_MAGIC.startswith(head) if len(tail) < len(RECORD_MAGIC) else head == RECORD_MAGIC


def scan_records(data: bytes | memoryview) -> RecordScan:
    """Split the content of ``labels.bin`` into records, resynchronising after damage on the next intact header.

    Only the framing is read (magic, length, CRC32): the scan does not depend on the payload's layout. A bad record is
    skipped by searching the following bytes for the magic of a record whose CRC matches.

    :param data: the file's bytes
    """
    data = memoryview(data)
    raw = bytes(data)
    scan = RecordScan()
    offset = 0
    while offset < len(data):
        length = _record_at(data, offset)
        if length:
            scan.frames.append((offset, length))
            scan.payloads.append(data[offset + RECORD_HEADER.size : offset + length])
            offset += length
            continue
        resync = raw.find(RECORD_MAGIC, offset + 1)
        while resync != -1 and not _record_at(data, resync):
            resync = raw.find(RECORD_MAGIC, resync + 1)
        if resync == -1:
            if _looks_torn(data[offset:]):
                scan.torn_tail = offset
            else:
                scan.damaged.append((offset, len(data)))
            break
        scan.damaged.append((offset, resync))
        offset = resync
    return scan


class CorruptDatasetError(ValueError):
    """``labels.bin`` holds no intact record at all: the file is not a label log (or is entirely damaged)."""


def recover(labels_path: Path, data: bytes, repair: bool = True) -> tuple[list[memoryview], int]:
    """Scan ``labels.bin`` and repair it in place: drop a torn tail, cut out damaged bytes (keeping a copy).

    :param labels_path: the file
    :param data: its content
    :param repair: write the repair; False only reads the intact records (a reader beside the run that writes it)
    :return: the intact payloads and the length of the repaired file
    :raises CorruptDatasetError: when the file is not empty and holds no intact record (and is not a torn first append)
    """
    scan = scan_records(data)
    if scan.damaged and not scan.frames:
        raise CorruptDatasetError(
            f"{labels_path} holds {len(data)} bytes but not one intact label record: it is damaged or not a label log; "
            "restore it from a backup, or move it away to start this teacher without labels"
        )
    if not repair:
        return scan.payloads, len(data)
    if scan.damaged:
        copy = labels_path.with_name(f"{labels_path.name}.corrupt-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}")
        shutil.copyfile(labels_path, copy)
        record_length = scan.frames[0][1]
        skipped = sum(max(1, round((end - start) / record_length)) for start, end in scan.damaged)
        where = ", ".join(f"{start}-{end}" for start, end in scan.damaged)
        write_atomically(labels_path, b"".join(bytes(data[o : o + n]) for o, n in scan.frames))
        warnings.warn(
            f"{labels_path} is corrupt: skipped about {skipped} damaged record(s) at byte offsets {where} and kept the "
            f"{len(scan.frames)} intact records before and after; the damaged file was copied to {copy}",
            CorruptRecordsWarning,
            stacklevel=3,
        )
        return scan.payloads, sum(n for _, n in scan.frames)
    if scan.torn_tail is not None:
        warnings.warn(
            f"{labels_path}: dropped {len(data) - scan.torn_tail} bytes of a torn tail after {len(scan.frames)} valid "
            "records (an interrupted write); the file was truncated and appends continue",
            CorruptTailWarning,
            stacklevel=3,
        )
        with open(labels_path, "r+b") as file:
            file.truncate(scan.torn_tail)
            file.flush()
            os.fsync(file.fileno())
        return scan.payloads, scan.torn_tail
    return scan.payloads, len(data)


def drop_last_record(labels_path: Path, file_length: int, n_records: int) -> int:
    """Truncate ``labels.bin`` to the record before its last one (fsynced): a labeller's undo.

    :param labels_path: the file
    :param file_length: its length as the caller last knew it
    :param n_records: its number of records as the caller last knew it
    :return: the file's new length
    :raises ValueError: when the file changed since (another length or record count, or damage)
    """
    with open(labels_path, "r+b") as file:
        data = file.read()
        scan = scan_records(data)
        intact = not scan.damaged and scan.torn_tail is None
        if not intact or len(data) != file_length or len(scan.frames) != n_records:
            raise ValueError(f"{labels_path} changed since it was opened: reopen it with PreferenceDataset.open")
        last_start = scan.frames[-1][0]
        file.truncate(last_start)
        file.flush()
        os.fsync(file.fileno())
    return last_start


__all__ = [
    "RECORD_HEADER",
    "RECORD_MAGIC",
    "CorruptDatasetError",
    "CorruptRecordsWarning",
    "CorruptTailWarning",
    "RecordScan",
    "drop_last_record",
    "frame_record",
    "recover",
    "scan_records",
]
