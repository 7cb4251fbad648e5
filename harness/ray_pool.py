"""The Ray backend of ``harness.parallel.worker_pool``: the pool's ``imap_unordered`` on Ray.

Each task runs the evaluator's own worker function on ``task_size`` consecutive inputs in a Ray
worker process and returns their results, which stream back to the driver as tasks finish
(``ray.wait``), so the driver stays the only writer of the result files, as with the local pool.

Two ways to run, as the local pool's two:

- Long-lived workers (the pool's default): ``workers`` Ray actors of one CPU each, the pool's
  processes. An actor gets work once Ray has placed it (so ``workers`` above the cluster's free
  CPUs runs on those there are), then holds ``QUEUE_DEPTH`` tasks, so it starts its next task
  the moment one ends instead of waiting for the driver's round trip (3 ms rather than 8 ms a
  task here); its process keeps its caches (compiled models) across tasks, as a pool worker
  does. An actor that dies is replaced: its results that got out are kept, its other tasks are
  resubmitted, and the death is charged to the oldest of those, the one it was running (an
  actor runs its tasks in order). A task that had finished but whose reply died with the
  process (replies are sent asynchronously) is the oldest then, and is charged instead, so the
  task that killed the process gets one try more.
- ``fresh_process`` (the pool's ``maxtasksperchild=1``): every task, of one input whatever the
  task size, is a Ray task in a worker that exits after it (``max_calls=1``), so a per-process
  seed (OMPL's) is set as in the local run; at most ``workers`` run at once, and Ray reruns a
  task whose worker dies.

Either way a task is tried at most ``max_retries + 1`` times; one whose worker dies on every try
raises ``RayTaskFailed`` naming its first input, as does any other failure of Ray's (a lost node,
the object store). The driver yields a task's results once, when it has finished. A task's own
exception is raised in the driver as it would be locally (Ray's wrapper, which holds the remote
traceback, chained as its cause). One ``imap_unordered`` runs at a time: a new call cancels the
unfinished tasks of the last.

Ray is an optional extra (``pip install -e ".[ray]"``); without it ``RayUnavailable`` names
what to install.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterable, Iterator
from itertools import islice
from typing import NamedTuple

from harness.errors import HarnessError

INSTALL = 'pip install -e ".[ray]"'
QUEUE_DEPTH = 2
PROBE_TIMEOUT_S = 5.0


class RayUnavailable(HarnessError, RuntimeError):
    """Ray is not installed, or its cluster cannot be reached."""


class RayTaskFailed(HarnessError, RuntimeError):
    """Ray could not finish a task: its worker died on every try (a crash in the simulator, a
    lost node), or Ray itself failed (the object store, a worker that would not start)."""


def _ray():
    try:
        import ray
    except ImportError:
        raise RayUnavailable(f"--backend ray needs Ray, which is not installed: {INSTALL}") from None
    return ray


def _probe(address: str) -> None:
    """Refuse a HOST:PORT where nothing listens within ``PROBE_TIMEOUT_S``, before
    ``ray.init``, which would retry for a minute or more."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "://" in address:
        return  # "auto", "local", a ray:// client address: Ray's own checks answer
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=PROBE_TIMEOUT_S).close()
    except OSError as e:
        raise RayUnavailable(f"cannot reach the Ray cluster at {address}: nothing answers there "
                             f"({e.strerror or type(e).__name__}); is `ray start --head` running?") from None


def connect(address: str | None, workers: int) -> None:
    """Join the Ray cluster at ``address`` ("auto": the one ``ray start`` began on this node;
    HOST:PORT: a head node's GCS, refused at once where nothing listens; None: ``RAY_ADDRESS``
    if set), or else start a private local instance with ``workers`` CPUs. A process already
    connected stays so."""
    ray = _ray()
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is not None:
        _probe(address)
    kw = {"include_dashboard": False, "configure_logging": False, "ignore_reinit_error": True}
    try:
        if address is None:
            ray.init(address="local", num_cpus=max(1, workers), **kw)
        else:
            ray.init(address=address, **kw)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise RayUnavailable(f"cannot reach the Ray cluster at {address or 'a new local instance'}: "
                             f"{' '.join(str(e).split())[:200]}") from None


def _run_task(fn: Callable, items: list) -> list:
    return [fn(x) for x in items]


class _Worker:
    """One long-lived worker process (a Ray actor)."""

    def run(self, fn: Callable, items: list) -> list:
        return _run_task(fn, items)


def _input(job) -> str:
    """The job's first input, for a message (cut at 80 characters)."""
    r = repr(job.chunk[0]) if job.chunk else "none (a worker's start)"
    return r if len(r) <= 80 else r[:80] + "..."


def _died(tries: int, job) -> RayTaskFailed:
    return RayTaskFailed(f"a Ray worker process died {tries} times running the task of input {_input(job)}; "
                         "the rows written so far are kept")


class _Job(NamedTuple):
    actor: object  # None: a fresh-process task
    chunk: list | None  # None: an actor's readiness probe
    tries: int  # deaths charged to this chunk so far
    seq: int  # submission order (an actor runs its tasks in this order)


class RayPool:
    """The part of ``multiprocessing.Pool`` the evaluators use (``imap_unordered``,
    ``terminate``, the context manager), over Ray actors or tasks."""

    def __init__(self, workers: int, address: str | None = None, fresh_process: bool = False,
                 task_size: int | None = None, max_retries: int = 3):
        if task_size is not None and task_size < 1:
            raise ValueError(f"task size must be at least 1, not {task_size}")
        connect(address, workers)
        ray = _ray()
        self.workers, self.fresh_process, self.task_size = max(1, workers), fresh_process, task_size
        self.max_retries = max_retries
        if fresh_process:
            self._remote = ray.remote(num_cpus=1, max_retries=max_retries, max_calls=1)(_run_task)
        else:
            self._actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Worker)
        self._actors: list = []
        self._pending: dict = {}  # ObjectRef -> _Job
        self._seq = 0

    def _submit(self, actor, chunk: list | None, tries: int, ref_fn) -> None:
        if chunk is None:
            ref = actor.__ray_ready__.remote()
        elif actor is None:
            ref = self._remote.remote(ref_fn, chunk)
        else:
            ref = actor.run.remote(ref_fn, chunk)
        self._seq += 1
        self._pending[ref] = _Job(actor, chunk, tries, self._seq)

    def _start_actor(self) -> None:
        actor = self._actor_cls.remote()
        self._actors.append(actor)
        self._submit(actor, None, 0, None)

    def imap_unordered(self, fn: Callable, iterable: Iterable, chunksize: int = 1) -> Iterator:
        ray = _ray()
        self._cancel()  # the tasks of an abandoned earlier call
        size = 1 if self.fresh_process else (self.task_size or chunksize)
        items = iter(iterable)
        ref_fn = ray.put(fn)
        retry: list[tuple[list, int]] = []  # chunks of dead actors, with their tries
        failed_starts, exhausted = 0, False

        def next_chunk() -> tuple[list, int] | None:
            nonlocal exhausted
            if retry:
                return retry.pop(0)
            chunk = [] if exhausted else list(islice(items, size))
            exhausted = not chunk
            return (chunk, 0) if chunk else None

        def running() -> bool:  # an unplaced actor's probe alone, once all work is out, is no reason to wait
            return any(j.chunk is not None for j in self._pending.values()) or bool(self._pending) and (
                bool(retry) or not exhausted)

        def fill(actor) -> None:
            while sum(j.actor is actor and j.chunk is not None for j in self._pending.values()) < QUEUE_DEPTH:
                nxt = next_chunk()
                if nxt is None:
                    return
                self._submit(actor, nxt[0], nxt[1], ref_fn)

        if self.fresh_process:
            while len(self._pending) < self.workers and (nxt := next_chunk()):
                self._submit(None, nxt[0], 0, ref_fn)
        else:
            while len(self._actors) < self.workers:
                self._start_actor()
        while running():
            ready, _ = ray.wait(list(self._pending), num_returns=1)
            job = self._pending.pop(ready[0])
            try:
                results = self._get(ready[0], job)
            except ray.exceptions.RayActorError:
                failed_starts += job.chunk is None
                yield from self._lost(job, retry, failed_starts)
                continue
            if job.actor is None:
                if (nxt := next_chunk()) is not None:
                    self._submit(None, nxt[0], 0, ref_fn)
            else:
                fill(job.actor)
            if job.chunk is not None:
                yield from results
        assert not retry, "chunks of a dead actor were left unrun"

    def _get(self, ref, job: _Job):
        """The task's results; its own exception as it would be raised locally; Ray's failures as
        ``RayTaskFailed``, except an actor's death (``RayActorError``), which the caller handles."""
        ray = _ray()
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as e:
            cause = getattr(e, "cause", None)
            if isinstance(cause, BaseException):
                raise cause from e
            raise RayTaskFailed(f"the task of input {_input(job)} failed in Ray: {' '.join(str(e).split())[:200]}") from None
        except ray.exceptions.RayActorError:
            raise
        except ray.exceptions.WorkerCrashedError:
            raise _died(self.max_retries + 1, job) from None
        except ray.exceptions.RayError as e:
            raise RayTaskFailed(f"Ray could not finish the task of input {_input(job)}: {type(e).__name__}: "
                                f"{' '.join(str(e).split())[:200]}") from None

    def _lost(self, job: _Job, retry: list, failed_starts: int) -> list:
        """An actor died. Its other tasks end too (a result that got out, or the death): the
        results that got out are returned; of the rest, the oldest was running and is charged a
        try, and all go back to the queue; a new actor takes the dead one's place."""
        ray = _ray()
        if job.actor not in self._actors:
            return []  # already handled, at its first failed task
        if failed_starts > self.max_retries:
            raise RayTaskFailed(f"Ray worker processes died {failed_starts} times before they could start")
        others = {r: j for r, j in self._pending.items() if j.actor is job.actor}
        for ref in others:
            del self._pending[ref]
        if others:
            ray.wait(list(others), num_returns=len(others))
        done, failed = [], [job]
        for ref, j in others.items():
            try:
                results = self._get(ref, j)
            except ray.exceptions.RayActorError:
                failed.append(j)
                continue
            if j.chunk is not None:
                done += results
        failed = sorted((j for j in failed if j.chunk is not None), key=lambda j: j.seq)
        back = []
        for j in failed:
            tries = j.tries + (j is failed[0])
            if tries > self.max_retries:
                raise _died(tries, j)
            back.append((j.chunk, tries))
        retry[:0] = back
        self._actors.remove(job.actor)
        ray.kill(job.actor, no_restart=True)
        self._start_actor()
        return done

    def _cancel(self) -> None:
        ray = _ray()
        for ref, job in self._pending.items():
            if job.actor is None:
                ray.cancel(ref, force=True)
        if any(job.actor is not None for job in self._pending.values()):
            self._kill_actors()  # an actor's queued tasks go with it
        self._pending = {}

    def _kill_actors(self) -> None:
        ray = _ray()
        for actor in self._actors:
            ray.kill(actor, no_restart=True)
        self._actors = []

    def terminate(self) -> None:
        self._cancel()
        self._kill_actors()

    def __enter__(self) -> RayPool:
        return self

    def __exit__(self, *exc) -> None:
        self.terminate()
