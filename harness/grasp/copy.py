"""The ``copy`` baseline: the most similar training object's grasps, played unchanged.

A generator has to beat this to show that it learned more than a lookup. For each object
it finds the training object with the most similar shape descriptor, then plays that
object's successful training grasps unchanged (the grasp vectors are in the object frame,
so the hand is put where it held the training object).

Descriptor: the object's principal extents, 2 * sqrt of the eigenvalues of the covariance of
its surface point cloud (2,048 points, seed 0), sorted. Similarity is the L2 distance of
their logarithms, so shapes of the same proportions and size are near, whatever their
orientation. The training grasps are those of a data-engine grasp file (all successes).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.contract import InputError, load_grasp_file
from harness.sim.objects import ObjectAsset, resolve_object


def descriptor(obj: ObjectAsset) -> np.ndarray:
    """Sorted principal extents (m) of the object's surface point cloud."""
    pts, _ = obj.point_cloud(2048, seed=0)
    ev = np.linalg.eigvalsh(np.cov((pts - pts.mean(0)).T))
    return np.sort(2 * np.sqrt(np.maximum(ev, 1e-12)))


def nearest_training_object(obj: ObjectAsset, train: dict[str, np.ndarray]) -> str:
    """The name in ``train`` (name -> descriptor) nearest to ``obj``'s descriptor."""
    d = np.log(descriptor(obj))
    names = sorted(train)
    dist = [float(np.linalg.norm(np.log(train[n]) - d)) for n in names]
    return names[int(np.argmin(dist))]


class CopyGenerator:
    """The copy baseline as a generator (``harness.grasp.generators``): ``train`` is the
    data-engine grasp file it copies from. One generator seeded with ``seed`` picks the copied
    grasps of a whole list (``generate_many``), so a list's rows depend on its order."""

    def __init__(self, train: str | Path | None = None):
        if train is None:
            raise InputError("the copy generator needs the training grasps it copies: --train GRASPS.npz "
                             "(the option train)")
        gf = load_grasp_file(train)
        self.hand = gf.hand or "shadow"
        self.source = {"generator": "copy", "train": str(train)}
        self._by_obj: dict[str, list[np.ndarray]] = {}
        for q, o in zip(gf.qpos, gf.objects):
            self._by_obj.setdefault(o, []).append(q)
        self._train = {o: descriptor(resolve_object(o)) for o in self._by_obj}
        self._dim = gf.qpos[0].shape[0]

    def generate_many(self, objects: list[str], n: int, seed: int = 0, scale: float = 1.0) -> tuple[np.ndarray, dict]:
        """``n`` copied grasps per object, and which training object each copied; a neighbour
        with fewer grasps than asked is cycled through."""
        rng = np.random.default_rng(seed)
        rows, neighbours = [], {}
        for o in objects:
            src = nearest_training_object(resolve_object(o, scale), self._train)
            neighbours[o] = src
            pool = self._by_obj[src]
            order = rng.permutation(len(pool))
            rows += [pool[order[k % len(pool)]] for k in range(n)]
        return np.asarray(rows, float).reshape(-1, self._dim), {"neighbours": neighbours}

    def generate(self, obj: str, n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
        return self.generate_many([obj], n, seed, scale)[0]


def copy_grasps(train_file: str | Path, objects: list[str], n_per_object: int, out: str | Path,
                seed: int = 0, object_scale: float = 1.0) -> dict:
    """Write ``n_per_object`` copied grasps per object to ``out``; the report says which
    training object each object copied (``neighbours``)."""
    from harness.grasp.generators import write_grasps

    return write_grasps(CopyGenerator(train_file), objects, n_per_object, out, seed, object_scale)
