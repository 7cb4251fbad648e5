"""Worker processes for the evaluators and data engines: a local pool, or Ray workers.

``Backend`` says where the work runs: ``local`` (a forkserver pool on this machine) or ``ray``
(worker processes on a Ray cluster, ``harness.ray_pool``). Either way the evaluator's own worker
functions run on its own task inputs, and the driver writes every result.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Backend:
    """``name``: local or ray; ``address``: the Ray cluster to join (None: start a local
    instance; "auto": the one ``ray start`` began on this node); ``task_size``: inputs per Ray
    task (None: the evaluator's own chunking)."""

    name: str = "local"
    address: str | None = None
    task_size: int | None = None

    def __post_init__(self):
        if self.name not in BACKENDS:
            raise ValueError(f"unknown backend {self.name!r}; use {' or '.join(BACKENDS)}")
        if self.name == "local" and (self.address is not None or self.task_size is not None):
            raise ValueError("--ray-address and --ray-task-size are for --backend ray")
        if self.task_size is not None and self.task_size < 1:
            raise ValueError(f"--ray-task-size must be at least 1, not {self.task_size}")

    @property
    def is_local(self) -> bool:
        return self.name == "local"

    def check(self, workers: int = 1) -> None:
        """Fail at once, in one line, before any work, if the backend cannot run: Ray missing,
        or its cluster out of reach (this connects to it, or starts the local instance)."""
        if not self.is_local:
            from harness.ray_pool import connect

            connect(self.address, workers)


LOCAL = Backend()

# Imported once in the fork server, so workers start without re-importing. Nothing here
# may import OMPL: its seed can be set only before its first use in a process.
PRELOAD = ["harness.grasp.evaluate", "harness.grasp.synth", "harness.arm.evaluate", "harness.arm.dataset"]


def worker_pool(workers: int, maxtasksperchild: int | None = None, preload: list[str] | None = None,
                backend: Backend = LOCAL):
    """A process pool forked from a clean server that has the harness imported, or, with the
    ray backend, a ``harness.ray_pool.RayPool`` of ``workers`` Ray worker processes.

    ``forkserver`` starts workers quickly without forking the caller, which may hold
    threads (torch, TorchRL). ``preload`` (default: every evaluator and data engine)
    names the modules the server imports; it applies when a process starts its server,
    that is at its first pool. ``maxtasksperchild=1`` gives every task a fresh process on
    either backend.
    """
    if not backend.is_local:
        from harness.ray_pool import RayPool

        return RayPool(workers, backend.address, fresh_process=maxtasksperchild == 1, task_size=backend.task_size)
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD if preload is None else preload)
    return ctx.Pool(workers, maxtasksperchild=maxtasksperchild)


def run_together(target, arg_lists: list[tuple]) -> list:
    """Run ``target(*args, barrier, out)`` in one fresh process per ``args``; each waits at
    ``barrier`` so their timed parts start together, and puts its result on ``out``.
    Returns the results (in the order they arrive). Benchmarks time N loops at once with it."""
    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(len(arg_lists)), ctx.Queue()
    procs = [ctx.Process(target=target, args=(*args, barrier, out)) for args in arg_lists]
    for p in procs:
        p.start()
    results = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return results
