"""Append-only JSONL results that survive SIGKILL and resume without duplicates."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


class ResumeMismatch(Exception):
    pass


def mean_or_none(xs) -> float | None:
    """The mean of the values that are not None, or None when there are none."""
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def _dump(obj) -> str:
    return json.dumps(obj, sort_keys=True, allow_nan=False, default=float)


class ResultStore:
    """Rows keyed by ``key`` in ``directory/name``, with ``run.json`` guarding resumes.

    Rows are flushed one line at a time, so a killed run loses only rows in flight. A
    torn last line (a kill mid-write) is dropped on load.
    """

    def __init__(self, directory: str | Path, name: str, meta: dict, key: str = "index"):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path, self.key = self.dir / name, key
        meta_path = self.dir / "run.json"
        if meta_path.exists():
            old = json.loads(meta_path.read_text())
            if old != json.loads(_dump(meta)):
                diff = sorted(k for k in set(old) | set(meta) if old.get(k) != json.loads(_dump(meta)).get(k))
                raise ResumeMismatch(
                    f"{self.dir} holds results of a different run (differs in: {', '.join(diff)}); "
                    "use another --out directory or delete this one"
                )
        else:
            meta_path.write_text(_dump(meta) + "\n")
        self.rows: dict = {}
        if self.path.exists():
            self._load()
        self._fh = open(self.path, "a", encoding="utf-8")

    def _load(self) -> None:
        good = 0
        with open(self.path, "rb") as f:
            for line in f:
                if not line.endswith(b"\n"):
                    break
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    break
                self.rows[row[self.key]] = row
                good += len(line)
        if good != self.path.stat().st_size:
            with open(self.path, "r+b") as f:
                f.truncate(good)

    def __contains__(self, k) -> bool:
        return k in self.rows

    def append(self, row: dict) -> None:
        if row[self.key] in self.rows:
            return
        self._fh.write(_dump(row) + "\n")
        self._fh.flush()
        self.rows[row[self.key]] = row

    def finalize(self) -> list[dict]:
        """Rewrite the file in key order (atomically) and return the rows."""
        self._fh.close()
        rows = [self.rows[k] for k in sorted(self.rows)]
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            f.writelines(_dump(r) + "\n" for r in rows)
        os.replace(tmp, self.path)
        return rows

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def write_json(path: str | Path, obj) -> None:
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, allow_nan=False, default=float) + "\n")
    os.replace(tmp, path)
