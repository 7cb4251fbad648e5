"""Worker processes for the evaluators and data engines."""

from __future__ import annotations

import multiprocessing as mp

# Imported once in the fork server, so workers start without re-importing. Nothing here
# may import OMPL: its seed can be set only before its first use in a process.
PRELOAD = ["harness.grasp.evaluate", "harness.grasp.synth", "harness.arm.evaluate", "harness.arm.dataset"]


def worker_pool(workers: int, maxtasksperchild: int | None = None, preload: list[str] | None = None):
    """A process pool forked from a clean server that has the harness imported.

    ``forkserver`` starts workers quickly without forking the caller, which may hold
    threads (torch, TorchRL). ``preload`` (default: every evaluator and data engine)
    names the modules the server imports; it applies when a process starts its server,
    that is at its first pool.
    """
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
