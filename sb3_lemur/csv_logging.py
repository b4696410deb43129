"""An SB3 logger output that keeps ``progress.csv`` across resumed runs (SB3's CSV writer truncates the file)."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from stable_baselines3.common.logger import KVWriter

from sb3_lemur.atomic_io import write_atomically


class ResumableCSVOutputFormat(KVWriter):
    """Rows of an existing file are kept and new ones appended; a new key widens the header for every row.

    The whole file is rewritten atomically at each dump (one row per evaluation, so it stays small).

    :param filename: the CSV file
    """

    def __init__(self, filename: str | os.PathLike):
        self.path = Path(filename)
        self.rows: list[dict[str, Any]] = []
        self.keys: list[str] = []
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as handle:
                reader = csv.DictReader(handle)
                self.keys = list(reader.fieldnames or [])
                self.rows = [dict(row) for row in reader]

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0) -> None:
        row = {}
        for key, value in key_values.items():
            excluded = key_excluded.get(key)
            if excluded is not None and "csv" in excluded:
                continue
            if key not in self.keys:
                self.keys.append(key)
            row[key] = value
        self.rows.append(row)
        lines = [",".join(self.keys)]
        for values in self.rows:
            lines.append(",".join("" if values.get(k) in (None, "") else str(values.get(k)) for k in self.keys))
        write_atomically(self.path, "\n".join(lines) + "\n")

    def close(self) -> None:
        pass


def drop_rows_after(filename: str | os.PathLike, key: str, step: float) -> int:
    """Remove the rows of ``filename`` whose ``key`` exceeds ``step``: work a resumed run lost and redoes.

    Rows without the key are kept. The file is rewritten atomically; a missing file is left missing.

    :param filename: a CSV with a header row
    :param key: the column that counts progress (``population/env_steps``)
    :param step: the progress the run resumes from
    :return: the number of rows dropped
    """
    path = Path(filename)
    if not path.exists() or path.stat().st_size == 0:
        return 0
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        keys = list(reader.fieldnames or [])
        rows = [dict(row) for row in reader]

    def lost(row: dict[str, Any]) -> bool:
        try:
            return float(row.get(key) or "nan") > step
        except ValueError:
            return False

    kept = [row for row in rows if not lost(row)]
    if len(kept) < len(rows):
        lines = [",".join(keys)] + [",".join(row.get(k) or "" for k in keys) for row in kept]
        write_atomically(path, "\n".join(lines) + "\n")
    return len(rows) - len(kept)
