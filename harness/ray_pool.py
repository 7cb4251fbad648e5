"""The Ray backend of ``harness.parallel.worker_pool``: the pool's ``imap_unordered`` on Ray.

Each task runs the evaluator's own worker function on ``task_size`` consecutive inputs in a Ray
worker process and returns their results, which stream back to the driver as tasks finish
(``ray.wait``), so the driver stays the only writer of the result files, as with the local pool.

Two ways to run, as the local pool's two:

- Long-lived workers (the pool's default): ``workers`` Ray actors of one CPU each, the pool's
  processes. Each holds ``QUEUE_DEPTH`` tasks, so it starts its next task the moment one ends
  instead of waiting for the driver's round trip (about 10 ms a task here); a process keeps its
  caches (compiled models) across tasks as a pool worker does. An actor process that dies is
  restarted by Ray and its unfinished tasks rerun (``max_restarts``, ``max_task_retries``).
- ``fresh_process`` (the pool's ``maxtasksperchild=1``): every task, of one input whatever the
  task size, is a Ray task in a worker that exits after it (``max_calls=1``), so a per-process
  seed (OMPL's) is set as in the local run; at most ``workers`` run at once. A worker that dies
  has its task rerun (``max_retries``).

The driver yields a task's results once, when it has finished. A task's own exception is raised
in the driver as it would be locally (Ray's wrapper removed); a task whose worker dies on every
try raises ``WorkerLost``.

Ray is an optional extra (``pip install -e ".[ray]"``); without it ``RayUnavailable`` names
what to install.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterable, Iterator
from itertools import islice

INSTALL = 'pip install -e ".[ray]"'
QUEUE_DEPTH = 2
PROBE_TIMEOUT_S = 5.0


class RayUnavailable(RuntimeError):
    """Ray is not installed, or its cluster cannot be reached."""


class WorkerLost(RuntimeError):
    """A task's worker process died on every try (a crash in the simulator, or a lost node)."""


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
    HOST:PORT: a head node's GCS, refused at once where nothing listens), or, with None, start a
    private local instance with ``workers`` CPUs; a process already connected stays so."""
    ray = _ray()
    if ray.is_initialized():
        return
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


class RayPool:
    """The subset of ``multiprocessing.Pool`` the evaluators use, over Ray actors or tasks."""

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
        self._actors: list = []
        self._in_flight: dict = {}  # ref -> the actor running it (None: a task)

    def _start_actors(self) -> None:
        ray = _ray()
        cls = ray.remote(num_cpus=1, max_restarts=self.max_retries, max_task_retries=self.max_retries)(_Worker)
        self._actors = [cls.remote() for _ in range(self.workers)]

    def imap_unordered(self, fn: Callable, iterable: Iterable, chunksize: int = 1) -> Iterator:
        ray = _ray()
        self._cancel()  # the tasks of an abandoned earlier call
        size = 1 if self.fresh_process else (self.task_size or chunksize)
        items = iter(iterable)
        ref_fn = ray.put(fn)
        if not self.fresh_process and not self._actors:
            self._start_actors()

        def submit(actor) -> bool:
            chunk = list(islice(items, size))
            if chunk:
                ref = (self._remote.remote(ref_fn, chunk) if actor is None
                       else actor.run.remote(ref_fn, chunk))
                self._in_flight[ref] = actor
            return bool(chunk)

        if self.fresh_process:
            while len(self._in_flight) < self.workers and submit(None):
                pass
        else:
            for _ in range(QUEUE_DEPTH):
                for actor in self._actors:
                    submit(actor)
        while self._in_flight:
            ready, _ = ray.wait(list(self._in_flight), num_returns=1)
            actor = self._in_flight.pop(ready[0])
            try:
                results = ray.get(ready[0])
            except ray.exceptions.RayTaskError as e:
                cause = getattr(e, "cause", None)
                if isinstance(cause, BaseException):
                    raise cause from None
                raise
            except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError):
                raise WorkerLost(f"a Ray worker process died {self.max_retries + 1} times running one task; the "
                                 "rows written so far are kept, and a rerun resumes from them") from None
            submit(actor)
            yield from results

    def _cancel(self) -> None:
        ray = _ray()
        for ref, actor in self._in_flight.items():
            if actor is None:
                ray.cancel(ref, force=True)
        if any(a is not None for a in self._in_flight.values()):
            self._kill_actors()  # an actor's queued tasks go with it
        self._in_flight = {}

    def _kill_actors(self) -> None:
        ray = _ray()
        for actor in self._actors:
            ray.kill(actor, no_restart=True)
        self._actors = []

    def close(self) -> None:
        if not self._in_flight:
            self._kill_actors()

    def join(self) -> None:
        pass

    def terminate(self) -> None:
        self._cancel()
        self._kill_actors()

    def __enter__(self) -> RayPool:
        return self

    def __exit__(self, *exc) -> None:
        self.terminate()
