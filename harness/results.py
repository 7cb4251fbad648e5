"""Append-only JSONL results that survive SIGKILL and resume without duplicates."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


class ResumeMismatch(Exception):
    pass


class StoreBusy(ResumeMismatch):
    """Another live process is writing the same results folder."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _claim(lock: Path) -> None:
    """Make ``lock`` hold this process's pid, unless a live other process holds it."""
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid == os.getpid():
                return
            if pid and _alive(pid):
                raise StoreBusy(f"{lock.parent} is being written by another run (pid {pid}); wait for it, "
                                f"use another --out directory, or delete {lock} if no run is") from None
            lock.unlink(missing_ok=True)  # left by a run that was killed
            continue
        with os.fdopen(fd, "w") as f:
            f.write(f"{os.getpid()}\n")
        return
    raise StoreBusy(f"{lock.parent}: could not claim {lock.name}")


def mean_or_none(xs) -> float | None:
    """The mean of the values that are not None, or None when there are none."""
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def _dump(obj) -> str:
    return json.dumps(obj, sort_keys=True, allow_nan=False, default=float)


class ResultStore:
    """Rows keyed by ``key`` in ``directory/name``, with ``run.json`` guarding resumes.

    Rows are flushed one line at a time, so a killed run loses only rows in flight. A
    torn last line (a kill mid-write) is dropped on load. While a store is open its folder's
    ``.lock`` holds the writer's pid, so a second live run into the same folder stops with
    ``StoreBusy`` instead of interleaving rows; a killed writer's lock is taken over.
    """

    def __init__(self, directory: str | Path, name: str, meta: dict, key: str = "index"):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock = self.dir / ".lock"
        _claim(self._lock)
        try:
            self._open(name, meta, key)
        except BaseException:
            self._release()
            raise

    def _open(self, name: str, meta: dict, key: str) -> None:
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
        self._release()
        return rows

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
        self._release()

    def _release(self) -> None:
        try:
            if int(self._lock.read_text().strip() or 0) == os.getpid():
                self._lock.unlink()
        except (OSError, ValueError):
            pass


def write_json(path: str | Path, obj) -> None:
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, allow_nan=False, default=float) + "\n")
    os.replace(tmp, path)
