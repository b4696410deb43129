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
