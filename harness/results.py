"""Append-only JSONL results that survive SIGKILL and resume without duplicates."""

from __future__ import annotations

import json
import os
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: no folder lock
    fcntl = None

import numpy as np

from harness.errors import HarnessError


class ResumeMismatch(HarnessError):
    """A results folder that holds rows of another run (other inputs or settings)."""


class StoreBusy(ResumeMismatch):
    """Another open store (in this or another process) is writing the same results folder."""


def chosen_scenes(ids: list[int], only_scenes, error: type[HarnessError],
                  where: str) -> tuple[list[int], list[int] | None]:
    """The scene ids of a split (``ids``) that an evaluator scores: all of them, or those in
    ``only_scenes`` (e.g. a validation set carved from ``train``), returned sorted beside them
    for the results' metadata; an empty or foreign choice raises ``error``."""
    if only_scenes is None:
        return ids, None
    only = sorted({int(i) for i in only_scenes})
    missing = sorted(set(only) - set(ids))
    if not only or missing:
        raise error(f"only_scenes {missing or 'is empty'}: use scenes of {where}")
    return [i for i in ids if i in only], only


def mean_or_none(xs) -> float | None:
    """The mean of the values that are not None, or None when there are none."""
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def _dump(obj) -> str:
    return json.dumps(obj, sort_keys=True, allow_nan=False, default=float)


class ResultStore:
    """Rows keyed by ``key`` in ``directory/name``, with ``run.json`` guarding resumes.

    Rows are flushed one line at a time, so a killed run loses only rows in flight. A
    torn last line (a kill mid-write) is dropped on load. While a store is open it holds an
    exclusive ``flock`` on its folder's ``.lock`` (which also names the writer's pid), so a
    second store on the same folder, in this process or another, stops with ``StoreBusy``
    instead of interleaving rows; the kernel releases the lock when the writer closes the
    store or dies. Use it as a context manager, or call ``close`` when done.
    """

    def __init__(self, directory: str | Path, name: str, meta: dict, key: str = "index"):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._fh = None
        self._lock_fd = self._lock()
        try:
            self._open(name, meta, key)
        except BaseException:
            self.close()
            raise

    def _lock(self) -> int | None:
        if fcntl is None:
            return None
        lock = self.dir / ".lock"
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise StoreBusy(f"{self.dir} is being written by another run (pid {holder}); wait for it or use "
                            "another --out directory") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        return fd

    def __enter__(self) -> "ResultStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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
        return rows

    def close(self) -> None:
        """Close the file and release the folder's lock (after the caller's last output)."""
        if self._fh is not None and not self._fh.closed:
            self._fh.close()
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None


def write_json(path: str | Path, obj) -> None:
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, allow_nan=False, default=float) + "\n")
    os.replace(tmp, path)
