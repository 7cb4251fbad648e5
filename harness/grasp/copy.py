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

from harness.contract import load_grasp_file
from harness.sim.objects import ObjectAsset, is_mesh_ref, resolve_object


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


def copy_grasps(train_file: str | Path, objects: list[str], n_per_object: int, out: str | Path,
                seed: int = 0, object_scale: float = 1.0) -> dict:
    """Write ``n_per_object`` copied grasps per object to ``out``; return which training object
    each object copied. A neighbour with fewer grasps than asked is cycled through."""
    gf = load_grasp_file(train_file)
    hand = gf.hand or "shadow"
    by_obj: dict[str, list[np.ndarray]] = {}
    for q, o in zip(gf.qpos, gf.objects):
        by_obj.setdefault(o, []).append(q)
    train = {o: descriptor(resolve_object(o)) for o in by_obj}
    rng = np.random.default_rng(seed)
    rows, names, neighbours = [], [], {}
    for o in objects:
        src = nearest_training_object(resolve_object(o, object_scale), train)
        neighbours[o] = src
        pool = by_obj[src]
        order = rng.permutation(len(pool))
        rows += [pool[order[k % len(pool)]] for k in range(n_per_object)]
        names += [o] * n_per_object
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    extra = ({"object_scale": np.asarray([object_scale if is_mesh_ref(n) else 1.0 for n in names])}
             if object_scale != 1.0 else {})
    np.savez(out, qpos=np.asarray(rows, float).reshape(-1, gf.qpos[0].shape[0]), object=np.asarray(names),
             hand=np.asarray(hand), **extra)
    return {"out": str(out), "n_grasps": len(rows), "neighbours": neighbours}
