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
