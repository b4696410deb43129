"""Durable, append-only preference datasets: one per teacher, written as the labels arrive.

On-disk format, version 3 (version 2 had no ``weight``, version 1 no ``absorbing`` fields either; both still open, see
below). One directory per teacher holds two files.

``meta.json``: a UTF-8 JSON object, written once and atomically (``meta.json.tmp``, fsync, ``os.replace``, fsync of
the directory)::

    {"format": "sb3-lemur-preferences", "version": 3, "teacher_name": "speed",
     "obs_dim": 11, "action_dim": 3, "segment_length": 50, "weight_dim": 2}

``weight_dim`` (new in version 3) is d, the length of the weight each label was given at (0 for a dataset whose
labels carry no weight, e.g. FPbRL's welfare labels).

``labels.bin``: nothing but a sequence of records, one per answered query, in the order answered (no file header),
each framed as :mod:`sb3_lemur.preferences.label_log` describes (a 16-byte header: magic ``b"LPR1"``, payload length,
CRC32) around its payload: one ``.npy`` file (as ``np.save`` writes it) holding a 0-d structured array, so
``record = np.load(io.BytesIO(payload), allow_pickle=False)`` and ``record["label"]`` reads it. Its little-endian
fields, in this order:

- ``observations0``: float32 (H, obs_dim), the states s_t of the first segment sigma^0
- ``actions0``: float32 (H, action_dim), its actions a_t
- ``next_observations0``: float32 (H, obs_dim), its next states s_{t+1}
- ``absorbing0``: uint8 (H,), 1 for the steps padded with the absorbing state after a termination (their
  observations, actions and next observations are zeros), else 0
- ``observations1``, ``actions1``, ``next_observations1``, ``absorbing1``: the same for the second segment sigma^1
- ``label``: float32, Eq. 1: 1.0 = sigma^1 preferred, 0.0 = sigma^0 preferred, 0.5 = equally preferable (skipped
  queries are not stored)
- ``step``: int64, the environment step at which the query was answered
- ``query_id``: int64, the query's id (by default a counter over the queries asked of this dataset, skipped ones
  included, so the ids of stored records increase and a gap marks a skipped query)
- ``weight``: float32 (weight_dim,), version 3 and only when ``weight_dim > 0``: the weight on the native-objective
  simplex the teacher answered the query at (a Dirichlet draw around its anchor, or the anchor itself)

Older versions open as they were written and keep being appended in their own version: version 2 (no ``weight_dim`` in
``meta.json``, no ``weight`` field) and version 1 (no ``absorbing`` fields either: no padded step) open with
``weight_dim = 0``, their labels all given at the teacher's anchor.

Every record of a dataset has the same dtype, hence the same payload length. A reader in another language can skip
the ``.npy`` header (its length is in the header's bytes 8-9, NumPy format 1.0) and read the fields packed in order.

Native (ground-truth) rewards are never written: the learner reads only what a human teacher could have seen.

Durability and recovery are the label log's (:mod:`sb3_lemur.preferences.label_log`): an appended label is fsynced
before :meth:`PreferenceDataset.append` returns; :meth:`PreferenceDataset.open` drops a torn tail
(:class:`CorruptTailWarning`) and cuts out damaged bytes, keeping a copy and every intact record
(:class:`CorruptRecordsWarning`); a non-empty file with no intact record raises :class:`CorruptDatasetError`. One
process writes a dataset at a time.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_lemur.atomic_io import fsync_directory, write_atomically
from sb3_lemur.preferences.label_log import (
    CorruptDatasetError,
    CorruptRecordsWarning,
    CorruptTailWarning,
    drop_last_record,
    frame_record,
    recover,
)
from sb3_lemur.preferences.segments import SegmentBatch

FORMAT_NAME = "sb3-lemur-preferences"
FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
META_FILE = "meta.json"
LABELS_FILE = "labels.bin"
# The queries a teacher skipped: one "<step> <query_id>" line each, appended (fsynced) after the labels of the same
# append. Skips store no label; this file lets a resumed run count them among the queries its session already asked.
SKIPS_FILE = "skips.txt"
SEGMENT_FIELDS = ("observations", "actions", "next_observations")
LABEL_VALUES = (0.0, 0.5, 1.0)
_INITIAL_CAPACITY = 64


def _check_positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_weight_dim(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer (0: no weight per label), got {value!r}")
    return int(value)


def record_dtype(
    obs_dim: int, action_dim: int, segment_length: int, weight_dim: int = 0, version: int = FORMAT_VERSION
) -> np.dtype:
    """The structured dtype of one record's payload (see the module docstring).

    :param obs_dim: observation size
    :param action_dim: action size
    :param segment_length: H
    :param weight_dim: d of the per-label weight; 0 for records without one (all of versions 1 and 2)
    :param version: the format version (1 has no absorbing masks)
    """
    dims = {"observations": obs_dim, "actions": action_dim, "next_observations": obs_dim}
    fields: list[tuple[str, str] | tuple[str, str, tuple[int, ...]]] = []
    for side in "01":
        fields += [(field + side, "<f4", (segment_length, dims[field])) for field in SEGMENT_FIELDS]
        if version >= 2:
            fields.append(("absorbing" + side, "u1", (segment_length,)))
    fields += [("label", "<f4"), ("step", "<i8"), ("query_id", "<i8")]
    if weight_dim > 0:
        fields.append(("weight", "<f4", (weight_dim,)))
    return np.dtype(fields)


def _read_skips(path: Path) -> list[tuple[int, int]]:
    """The complete lines of ``skips.txt`` (a torn last line, from a crash mid-append, is ignored)."""
    if not path.exists():
        return []
    skips = []
    for line in path.read_text(encoding="ascii", errors="replace").split("\n")[:-1]:
        fields = line.split()
        if len(fields) == 2 and all(f.isdigit() for f in fields):
            skips.append((int(fields[0]), int(fields[1])))
    return skips


class PreferenceDataset:
    """The labels one teacher gave, kept on disk (append-only) and in memory (for reward-model training).

    Build it with :meth:`create`, :meth:`open` or :meth:`open_or_create`, not with the constructor. The in-memory arrays
    are read-only views, (N, H, ·) float32 for segments, in the order the labels were appended.

    :param directory: the dataset's directory
    :param teacher_name: the teacher whose labels it holds
    :param obs_dim: observation size
    :param action_dim: action size
    :param segment_length: H
    :param weight_dim: d of the weight recorded with each label (0: none)
    :param version: the on-disk format version it is written in (1 or 2 only for datasets created by older releases)
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        teacher_name: str,
        obs_dim: int,
        action_dim: int,
        segment_length: int,
        weight_dim: int = 0,
        version: int = FORMAT_VERSION,
    ):
        self.directory = Path(directory)
        self.teacher_name = teacher_name
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.segment_length = segment_length
        self.weight_dim = int(weight_dim)
        self.version = int(version)
        self.read_only = False
        self._skips: list[tuple[int, int]] = []  # (step, query id) of each skipped query
        self._size = 0
        self._capacity = 0
        self._file_length = 0  # bytes of labels.bin that hold valid records
        self._next_query_id = 0
        self._segments: dict[str, np.ndarray] = {}  # name + "0" / "1" -> (capacity, H, dim) float32
        self._absorbing: dict[str, np.ndarray] = {}  # "0" / "1" -> (capacity, H) bool
        self._labels = np.empty(0, dtype=np.float32)  # (capacity,)
        self._steps = np.empty(0, dtype=np.int64)  # (capacity,)
        self._query_ids = np.empty(0, dtype=np.int64)  # (capacity,)
        self._weights = np.empty((0, self.weight_dim), dtype=np.float32)  # (capacity, weight_dim)
        self._reserve(_INITIAL_CAPACITY)
        self._record_dtype = record_dtype(obs_dim, action_dim, segment_length, self.weight_dim, self.version)
        header = io.BytesIO()
        np.save(header, np.zeros((), dtype=self._record_dtype), allow_pickle=False)
        self._npy_header = header.getvalue()[: -self._record_dtype.itemsize]  # the same for every record

    # ------------------------------------------------------------------ construction

    @property
    def meta(self) -> dict[str, Any]:
        """The content of ``meta.json``."""
        meta: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": self.version,
            "teacher_name": self.teacher_name,
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "segment_length": self.segment_length,
        }
        if self.version >= 3:
            meta["weight_dim"] = self.weight_dim
        return meta

    @property
    def labels_path(self) -> Path:
        """Path of ``labels.bin``."""
        return self.directory / LABELS_FILE

    @classmethod
    def create(
        cls,
        directory: str | os.PathLike,
        teacher_name: str,
        obs_dim: int,
        action_dim: int,
        segment_length: int,
        weight_dim: int = 0,
    ) -> PreferenceDataset:
        """Create an empty dataset in a new (or empty) directory.

        :param directory: where to keep it (created with its parents)
        :param teacher_name: the teacher whose labels it holds
        :param obs_dim: observation size
        :param action_dim: action size
        :param segment_length: H
        :param weight_dim: d, the length of the weight recorded with each label; 0 records none
        :raises ValueError: when the directory already holds a dataset
        """
        if not isinstance(teacher_name, str) or not teacher_name:
            raise ValueError(f"teacher_name must be a non-empty string, got {teacher_name!r}")
        dataset = cls(
            directory,
            teacher_name,
            _check_positive_int(obs_dim, "obs_dim"),
            _check_positive_int(action_dim, "action_dim"),
            _check_positive_int(segment_length, "segment_length"),
            _check_weight_dim(weight_dim, "weight_dim"),
        )
        path = dataset.directory
        if (path / META_FILE).exists():
            raise ValueError(f"{path} already holds a preference dataset: use PreferenceDataset.open or open_or_create")
        labels_path = dataset.labels_path
        if labels_path.exists() and labels_path.stat().st_size > 0:
            raise ValueError(
                f"{labels_path} holds labels but {path} has no {META_FILE}: move it away or pick another directory"
            )
        path.mkdir(parents=True, exist_ok=True)
        # labels.bin first, meta.json last: meta.json is the commit point of the creation.
        with open(labels_path, "wb") as file:
            os.fsync(file.fileno())
        write_atomically(path / META_FILE, (json.dumps(dataset.meta, indent=2) + "\n").encode("utf-8"))
        return dataset

    @classmethod
    def open(cls, directory: str | os.PathLike, read_only: bool = False) -> PreferenceDataset:
        """Reload a dataset exactly as it was appended; a torn or corrupt tail is dropped (with a warning).

        :param directory: the dataset's directory
        :param read_only: only read: nothing is repaired, truncated or created (a tail being written by a live run is
            left alone and not loaded), and the dataset refuses appends; for a second reader of a live run folder
        :raises ValueError: when the directory holds no dataset of this format
        """
        path = Path(directory)
        meta_path = path / META_FILE
        if not meta_path.exists():
            raise ValueError(
                f"no preference dataset in {path} ({META_FILE} missing): create one with PreferenceDataset.create"
            )
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise ValueError(f"{meta_path} is not valid JSON ({error}): restore it or recreate the dataset") from error
        if meta.get("format") != FORMAT_NAME or meta.get("version") not in READABLE_VERSIONS:
            raise ValueError(
                f"{meta_path} describes format {meta.get('format')!r} version {meta.get('version')!r}, "
                f"expected {FORMAT_NAME!r} version {' or '.join(map(str, READABLE_VERSIONS))}: "
                "use a matching sb3_lemur version"
            )
        version = int(meta["version"])
        try:
            dataset = cls(
                path,
                str(meta["teacher_name"]),
                _check_positive_int(meta["obs_dim"], f"obs_dim in {meta_path}"),
                _check_positive_int(meta["action_dim"], f"action_dim in {meta_path}"),
                _check_positive_int(meta["segment_length"], f"segment_length in {meta_path}"),
                _check_weight_dim(meta["weight_dim"], f"weight_dim in {meta_path}") if version >= 3 else 0,
                version=version,
            )
        except KeyError as error:
            raise ValueError(f"{meta_path} lacks the entry {error}: restore it or recreate the dataset") from error
        data = dataset.labels_path.read_bytes() if dataset.labels_path.exists() else b""
        dataset.read_only = read_only
        payloads, valid_length = recover(dataset.labels_path, data, repair=not read_only)
        if not dataset.labels_path.exists() and not read_only:
            with open(dataset.labels_path, "wb") as file:
                os.fsync(file.fileno())
            fsync_directory(path)
        dataset._load(payloads)
        dataset._file_length = valid_length
        dataset._skips = _read_skips(path / SKIPS_FILE)
        if dataset._skips:
            dataset._next_query_id = max(dataset._next_query_id, max(q for _, q in dataset._skips) + 1)
        return dataset

    @staticmethod
    def exists(directory: str | os.PathLike) -> bool:
        """Whether ``directory`` holds a dataset (its ``meta.json``).

        :param directory: the dataset's directory
        """
        return (Path(directory) / META_FILE).exists()

    @classmethod
    def open_or_create(
        cls,
        directory: str | os.PathLike,
        teacher_name: str,
        obs_dim: int,
        action_dim: int,
        segment_length: int,
        weight_dim: int = 0,
    ) -> PreferenceDataset:
        """Open the dataset in ``directory`` if there is one (checking that it matches), else create it.

        :param directory: the dataset's directory
        :param teacher_name: the teacher whose labels it holds
        :param obs_dim: observation size
        :param action_dim: action size
        :param segment_length: H
        :param weight_dim: d of the per-label weight (0: none)
        :raises ValueError: when the existing dataset was created with other settings
        """
        if not (Path(directory) / META_FILE).exists():
            return cls.create(directory, teacher_name, obs_dim, action_dim, segment_length, weight_dim)
        dataset = cls.open(directory)
        expected = {
            "teacher_name": teacher_name,
            "obs_dim": obs_dim,
            "action_dim": action_dim,
            "segment_length": segment_length,
        }
        if dataset.weight_dim != weight_dim:
            raise ValueError(
                f"the preference dataset in {dataset.directory} records weights of length {dataset.weight_dim} "
                f"(format version {dataset.version}), got weight_dim={weight_dim}: "
                + (
                    "its labels were all given at the teacher's anchor; continue it with reward_model.label_weights: "
                    "anchor, or start a new run directory"
                    if dataset.weight_dim == 0
                    else "use another directory or the dataset's own settings"
                )
            )
        for key, value in expected.items():
            if dataset.meta[key] != value:
                raise ValueError(
                    f"the preference dataset in {dataset.directory} has {key}={dataset.meta[key]!r}, got {value!r}: "
                    "use another directory or the dataset's own settings"
                )
        return dataset

    # ------------------------------------------------------------------ loading and appending

    def _reserve(self, needed: int) -> None:
        if needed <= self._capacity:
            return
        capacity = max(needed, 2 * self._capacity, _INITIAL_CAPACITY)
        dims = {"observations": self.obs_dim, "actions": self.action_dim, "next_observations": self.obs_dim}
        for side in "01":
            for field in SEGMENT_FIELDS:
                grown = np.empty((capacity, self.segment_length, dims[field]), dtype=np.float32)
                if field + side in self._segments:
                    grown[: self._size] = self._segments[field + side][: self._size]
                self._segments[field + side] = grown
            mask = np.zeros((capacity, self.segment_length), dtype=bool)
            if side in self._absorbing:
                mask[: self._size] = self._absorbing[side][: self._size]
            self._absorbing[side] = mask
        for attribute, dtype in (("_labels", np.float32), ("_steps", np.int64), ("_query_ids", np.int64)):
            column = np.empty(capacity, dtype=dtype)
            column[: self._size] = getattr(self, attribute)[: self._size]
            setattr(self, attribute, column)
        grown_weights = np.empty((capacity, self.weight_dim), dtype=np.float32)
        grown_weights[: self._size] = self._weights[: self._size]
        self._weights = grown_weights
        self._capacity = capacity

    def _decode(self, index: int, payload: memoryview) -> memoryview | bytes:
        """The raw bytes of one record's structured array, checked against the dataset's dtype."""
        header_length = len(self._npy_header)
        if len(payload) == header_length + self._record_dtype.itemsize and payload[:header_length] == self._npy_header:
            return payload[header_length:]
        # Not the header this version writes (another NumPy may pad it differently): parse it properly.
        try:
            record = np.load(io.BytesIO(payload), allow_pickle=False)
        except (ValueError, EOFError, OSError) as error:
            raise ValueError(
                f"record {index} of {self.labels_path} is not a .npy payload ({error}): restore the file"
            ) from error
        if record.shape != () or record.dtype != self._record_dtype:
            raise ValueError(
                f"record {index} of {self.labels_path} holds {record.dtype} of shape {record.shape}, expected "
                f"{self._record_dtype} of shape () (from {META_FILE}): the file does not belong to this dataset"
            )
        return record.tobytes()

    def _load(self, payloads: list[memoryview]) -> None:
        records = np.empty(len(payloads), dtype=self._record_dtype)
        raw = records.view(np.uint8).reshape(len(payloads), self._record_dtype.itemsize)
        for index, payload in enumerate(payloads):
            raw[index] = np.frombuffer(self._decode(index, payload), dtype=np.uint8)
        self._reserve(len(records))
        for name, storage in self._segments.items():
            storage[: len(records)] = records[name]
        for side, mask in self._absorbing.items():
            mask[: len(records)] = records["absorbing" + side] != 0 if self.version >= 2 else False
        self._labels[: len(records)] = records["label"]
        self._steps[: len(records)] = records["step"]
        self._query_ids[: len(records)] = records["query_id"]
        if self.weight_dim:
            self._weights[: len(records)] = records["weight"]
        self._size = len(records)
        self._next_query_id = int(self._query_ids[self._size - 1]) + 1 if self._size else 0

    def _segment_arrays(self, batch: SegmentBatch, which: str, n_pairs: int) -> dict[str, np.ndarray]:
        dims = {"observations": ("obs_dim", self.obs_dim), "actions": ("action_dim", self.action_dim)}
        dims["next_observations"] = dims["observations"]
        arrays = {}
        for field in SEGMENT_FIELDS:
            array = np.asarray(getattr(batch, field), dtype=np.float32)
            dim_name, dim = dims[field]
            expected = (n_pairs, self.segment_length, dim)
            if array.ndim != 3:
                raise ValueError(f"{which}.{field} must be 3-D (B, H, {dim_name}) = {expected}, got shape {array.shape}")
            axis_names = ("B (the number of labels)", "H (segment_length)", dim_name)
            for axis, (axis_name, wanted) in enumerate(zip(axis_names, expected)):
                if array.shape[axis] != wanted:
                    raise ValueError(
                        f"{which}.{field} has shape {array.shape}, expected {expected}: {axis_name} differs "
                        f"({array.shape[axis]} instead of {wanted})"
                    )
            arrays[field] = array
        return arrays

    def _absorbing_mask(self, batch: SegmentBatch, n_pairs: int) -> np.ndarray:
        if batch.absorbing is None:
            return np.zeros((n_pairs, self.segment_length), dtype=bool)
        mask = np.asarray(batch.absorbing, dtype=bool)
        if mask.shape != (n_pairs, self.segment_length):
            raise ValueError(f"absorbing mask has shape {mask.shape}, expected {(n_pairs, self.segment_length)} (B, H)")
        return mask

    def append(
        self,
        first: SegmentBatch,
        second: SegmentBatch,
        labels: np.ndarray,
        step: int,
        query_ids: np.ndarray | None = None,
        weights: np.ndarray | None = None,
    ) -> int:
        """Store a teacher's answers durably (on disk, fsynced) and in memory; skipped (nan) answers are not stored.

        Only observations, actions, next observations and the absorbing masks are written; ``native_rewards`` never are.

        :param first: the B first segments
        :param second: the B second segments
        :param labels: (B,) answers from :meth:`Teacher.label`: 0, 0.5, 1 or nan
        :param step: the environment step at which the queries were answered
        :param query_ids: (B,) ids of the queries; defaults to the next B values of the dataset's query counter
        :param weights: (B, weight_dim) the weights the answers were given at; required when ``weight_dim > 0``, must
            be None otherwise
        :return: the number of records stored
        :raises ValueError: when a shape differs from the dataset's or a label is not 0, 0.5, 1 or nan
        """
        label_array = np.asarray(labels, dtype=np.float64)
        if label_array.ndim != 1:
            raise ValueError(f"labels must be a 1-D array (B,), got shape {label_array.shape}")
        n_pairs = len(label_array)
        answered = ~np.isnan(label_array)
        if not np.all(np.isin(label_array[answered], LABEL_VALUES)):
            bad = np.unique(label_array[answered & ~np.isin(label_array, LABEL_VALUES)])
            raise ValueError(f"labels must be 0, 0.5, 1 or nan (skipped), got {bad.tolist()}")
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
            raise ValueError(f"step must be a non-negative integer number of environment steps, got {step!r}")
        if query_ids is None:
            ids = self._next_query_id + np.arange(n_pairs, dtype=np.int64)
        else:
            ids = np.asarray(query_ids)
            if ids.shape != (n_pairs,) or not np.issubdtype(ids.dtype, np.integer):
                raise ValueError(f"query_ids must be ({n_pairs},) integers, one per label, got {ids.dtype} {ids.shape}")
            ids = ids.astype(np.int64)
        weight_rows = self._check_weights(weights, n_pairs)
        segments = {
            "0": self._segment_arrays(first, "first", n_pairs),
            "1": self._segment_arrays(second, "second", n_pairs),
        }
        masks = {"0": self._absorbing_mask(first, n_pairs), "1": self._absorbing_mask(second, n_pairs)}
        kept = np.flatnonzero(answered)
        skipped = [(int(step), int(ids[i])) for i in np.flatnonzero(~answered)]
        next_query_id = max(self._next_query_id, int(ids.max()) + 1) if n_pairs else self._next_query_id
        if len(kept) == 0:
            self._add_skips(skipped)
            self._next_query_id = next_query_id
            return 0

        records = np.zeros(len(kept), dtype=self._record_dtype)
        for side in "01":
            for field in SEGMENT_FIELDS:
                records[field + side] = segments[side][field][kept]
            if self.version >= 2:
                records["absorbing" + side] = masks[side][kept]
            elif masks[side][kept].any():
                raise ValueError(f"{self.directory} is format version 1, which has no absorbing steps: start a new dataset")
        records["label"] = label_array[kept]
        records["step"] = step
        records["query_id"] = ids[kept]
        if self.weight_dim:
            records["weight"] = weight_rows[kept]
        self._write(b"".join(frame_record(self._npy_header + record.tobytes()) for record in records))

        start, stop = self._size, self._size + len(kept)
        self._reserve(stop)
        for side in "01":
            for field in SEGMENT_FIELDS:
                self._segments[field + side][start:stop] = segments[side][field][kept]
            self._absorbing[side][start:stop] = masks[side][kept]
        self._labels[start:stop] = label_array[kept]
        self._steps[start:stop] = step
        self._query_ids[start:stop] = ids[kept]
        if self.weight_dim:
            self._weights[start:stop] = weight_rows[kept]
        self._size = stop
        self._add_skips(skipped)
        self._next_query_id = next_query_id
        return len(kept)

    def _add_skips(self, skipped: list[tuple[int, int]]) -> None:
        if not skipped:
            return
        self._check_writable()
        with open(self.directory / SKIPS_FILE, "a", encoding="ascii") as file:
            file.write("".join(f"{step} {query_id}\n" for step, query_id in skipped))
            file.flush()
            os.fsync(file.fileno())
        self._skips.extend(skipped)

    @property
    def skipped(self) -> tuple[np.ndarray, np.ndarray]:
        """(steps, query ids) of the queries the teacher skipped (no label stored), in the order asked."""
        steps = np.array([step for step, _ in self._skips], dtype=np.int64)
        return steps, np.array([query_id for _, query_id in self._skips], dtype=np.int64)

    def _check_weights(self, weights: np.ndarray | None, n_pairs: int) -> np.ndarray:
        """The (B, weight_dim) float32 weights of an append, checked against the dataset's ``weight_dim``."""
        if self.weight_dim == 0:
            if weights is not None:
                raise ValueError(
                    f"{self.directory} records no label weights (weight_dim 0, format version {self.version}): append "
                    "without weights, or start a new dataset with weight_dim"
                )
            return np.zeros((n_pairs, 0), dtype=np.float32)
        if weights is None:
            raise ValueError(
                f"{self.directory} records a weight per label: pass weights of shape ({n_pairs}, {self.weight_dim})"
            )
        rows = np.asarray(weights, dtype=np.float32)
        if rows.shape != (n_pairs, self.weight_dim) or not np.all(np.isfinite(rows)):
            raise ValueError(
                f"weights must be finite, of shape ({n_pairs}, {self.weight_dim}) (one weight per label), got {rows.shape}"
            )
        return rows

    def _check_writable(self) -> None:
        if self.read_only:
            raise ValueError(f"{self.directory} was opened read-only: open it with PreferenceDataset.open to write")

    def _write(self, data: bytes) -> None:
        self._check_writable()
        with open(self.labels_path, "r+b") as file:
            length = os.fstat(file.fileno()).st_size
            if length != self._file_length:
                raise ValueError(
                    f"{self.labels_path} is {length} bytes, expected {self._file_length}: it changed since it was opened "
                    "(another writer, or a failed write); reopen it with PreferenceDataset.open, one writer per dataset"
                )
            file.seek(self._file_length)
            try:
                file.write(data)
                file.flush()
                os.fsync(file.fileno())
            except BaseException:
                # Leave no torn record behind this process's back: later appends must follow a valid prefix.
                file.truncate(self._file_length)
                raise
        self._file_length += len(data)

    def remove_last(self, query_id: int) -> None:
        """Take back the last stored label (a human labeller's undo): ``labels.bin`` is truncated to the record before
        it (fsynced) and the in-memory arrays shrink by one.

        :param query_id: the id the last record must carry (a guard against removing someone else's label)
        :raises ValueError: when the dataset is empty or its last record has another query id
        """
        self._check_writable()
        if self._size == 0 or int(self._query_ids[self._size - 1]) != int(query_id):
            last = int(self._query_ids[self._size - 1]) if self._size else None
            raise ValueError(f"cannot remove query {query_id} from {self.labels_path}: the last stored query is {last}")
        self._file_length = drop_last_record(self.labels_path, self._file_length, self._size)
        self._size -= 1

    # ------------------------------------------------------------------ in-memory access

    @property
    def next_query_id(self) -> int:
        """The id the next query asked of this dataset gets (above every stored and skipped one)."""
        return self._next_query_id

    def __len__(self) -> int:
        return self._size

    def _view(self, array: np.ndarray) -> np.ndarray:
        view = array[: self._size]
        view.flags.writeable = False
        return view

    @property
    def observations0(self) -> np.ndarray:
        """(N, H, obs_dim) float32 states of the first segments."""
        return self._view(self._segments["observations0"])

    @property
    def actions0(self) -> np.ndarray:
        """(N, H, action_dim) float32 actions of the first segments."""
        return self._view(self._segments["actions0"])

    @property
    def next_observations0(self) -> np.ndarray:
        """(N, H, obs_dim) float32 next states of the first segments."""
        return self._view(self._segments["next_observations0"])

    @property
    def observations1(self) -> np.ndarray:
        """(N, H, obs_dim) float32 states of the second segments."""
        return self._view(self._segments["observations1"])

    @property
    def actions1(self) -> np.ndarray:
        """(N, H, action_dim) float32 actions of the second segments."""
        return self._view(self._segments["actions1"])

    @property
    def next_observations1(self) -> np.ndarray:
        """(N, H, obs_dim) float32 next states of the second segments."""
        return self._view(self._segments["next_observations1"])

    @property
    def absorbing0(self) -> np.ndarray:
        """(N, H) bool, True for the first segments' steps padded with the absorbing state after a termination."""
        return self._view(self._absorbing["0"])

    @property
    def absorbing1(self) -> np.ndarray:
        """(N, H) bool, the same for the second segments."""
        return self._view(self._absorbing["1"])

    @property
    def labels(self) -> np.ndarray:
        """(N,) float32 labels in {0, 0.5, 1} (1 = second segment preferred)."""
        return self._view(self._labels)

    @property
    def steps(self) -> np.ndarray:
        """(N,) int64 environment steps at which the labels were given."""
        return self._view(self._steps)

    @property
    def query_ids(self) -> np.ndarray:
        """(N,) int64 query ids."""
        return self._view(self._query_ids)

    @property
    def weights(self) -> np.ndarray:
        """(N, weight_dim) float32 weights the labels were given at ((N, 0) when the dataset records none)."""
        return self._view(self._weights)

    def __repr__(self) -> str:
        return (
            f"PreferenceDataset({str(self.directory)!r}, teacher={self.teacher_name!r}, n={self._size}, "
            f"obs_dim={self.obs_dim}, action_dim={self.action_dim}, segment_length={self.segment_length})"
        )


__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "LABEL_VALUES",
    "LABELS_FILE",
    "META_FILE",
    "READABLE_VERSIONS",
    "SEGMENT_FIELDS",
    "SKIPS_FILE",
    # the label log's names, for the readers of a dataset's errors and warnings
    "CorruptDatasetError",
    "CorruptRecordsWarning",
    "CorruptTailWarning",
    "PreferenceDataset",
    "frame_record",
    "record_dtype",
]
