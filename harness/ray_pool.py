"""The Ray backend of ``harness.parallel.worker_pool``: the pool's ``imap_unordered`` as Ray tasks.

Each task runs the evaluator's own worker function on ``task_size`` consecutive inputs in a Ray
worker process and returns their results; at most ``workers`` tasks are in flight, and results
stream back to the driver as tasks finish (``ray.wait``), so the driver stays the only writer
of the result files, as with the local pool. A worker process that dies mid-task has its task
rerun by Ray (``max_retries``), and the driver yields a task's results only once, when it
finishes. ``fresh_process`` (the pool's ``maxtasksperchild=1``) runs every task, of one input
whatever the task size, in a worker that exits after it (``max_calls=1``), so a per-process seed
(OMPL's) is set as in the local run; one command makes one pool, so no other task of the job
has run in that worker before. A task's own exception is raised in the driver as it would be
locally (Ray's wrapper removed).

Ray is an optional extra (``pip install -e ".[ray]"``); without it ``RayUnavailable`` names
what to install.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from itertools import islice

INSTALL = 'pip install -e ".[ray]"'


class RayUnavailable(RuntimeError):
    """Ray is not installed, or its cluster cannot be reached."""


def _ray():
    try:
        import ray
    except ImportError:
        raise RayUnavailable(f"--backend ray needs Ray, which is not installed: {INSTALL}") from None
    return ray


def connect(address: str | None, workers: int) -> None:
    """Join the Ray cluster at ``address`` ("auto": the one ``ray start`` began on this node),
    or, with None, start a private local instance with ``workers`` CPUs; a process already
    connected stays so."""
    ray = _ray()
    if ray.is_initialized():
        return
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


class RayPool:
    """The subset of ``multiprocessing.Pool`` the evaluators use, over Ray tasks."""

    def __init__(self, workers: int, address: str | None = None, fresh_process: bool = False,
                 task_size: int | None = None, max_retries: int = 3):
        if task_size is not None and task_size < 1:
            raise ValueError(f"task size must be at least 1, not {task_size}")
        connect(address, workers)
        ray = _ray()
        self.workers, self.fresh_process, self.task_size = max(1, workers), fresh_process, task_size
        opts = {"num_cpus": 1, "max_retries": max_retries}
        if fresh_process:
            opts["max_calls"] = 1
        self._remote = ray.remote(**opts)(_run_task)
        self._in_flight: list = []

    def imap_unordered(self, fn: Callable, iterable: Iterable, chunksize: int = 1) -> Iterator:
        ray = _ray()
        self.terminate()  # the tasks of an abandoned earlier call
        size = 1 if self.fresh_process else (self.task_size or chunksize)
        items = iter(iterable)
        ref_fn = ray.put(fn)

        def submit() -> bool:
            chunk = list(islice(items, size))
            if chunk:
                self._in_flight.append(self._remote.remote(ref_fn, chunk))
            return bool(chunk)

        while len(self._in_flight) < self.workers and submit():
            pass
        while self._in_flight:
            ready, self._in_flight = ray.wait(self._in_flight, num_returns=1)
            try:
                results = ray.get(ready[0])
            except ray.exceptions.RayTaskError as e:
                cause = getattr(e, "cause", None)
                if isinstance(cause, BaseException):
                    raise cause from None
                raise
            submit()
            yield from results

    def close(self) -> None:
        pass

    def join(self) -> None:
        pass

    def terminate(self) -> None:
        ray = _ray()
        for ref in self._in_flight:
            ray.cancel(ref, force=True)
        self._in_flight = []

    def __enter__(self) -> RayPool:
        return self

    def __exit__(self, *exc) -> None:
        self.terminate()
