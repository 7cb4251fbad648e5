"""The grasp-generator contract, and ``write_grasps``, which turns any generator into a grasp file.

A generator (what a ``harness.generators`` factory returns) is a plain object with

    hand        the hand it samples for (``shadow`` or ``panda-gripper``)
    source      a dict that says what made its grasps (checkpoint, settings); stored in the file
    generate(obj, n, seed, scale) -> (n, 9 + J) grasp vectors for one object (a built-in
                name or a mesh path, ``scale`` applied to a mesh), the same for the same seed

and, optionally,

    generate_from_cloud(cloud, n, seed, obj) -> (n, 9 + J), sampling from an observed
                (N, 6) cloud with normals alone (``GraspEnv``'s observation); the TorchRL
                wrapper (``harness.envs.modules.GeneratorModule``) prefers it
    generate_many(objects, n, seed, scale) -> ((len(objects) n, 9 + J), info), for a generator
                whose draws for a list are not independent per object (the copy baseline);
                ``write_grasps`` then calls it once and adds ``info`` to its report

``write_grasps`` seeds the k-th object of its list with (seed, k): a run repeats row for row,
and an object's grasps depend on its place in the list, not on the other objects' samples.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from harness.sim.objects import is_mesh_ref


def object_seed(seed: int, k: int) -> int:
    """The seed of the k-th object of a list written with ``seed``."""
    return seed * 1_000_003 + k


def write_grasps(generator, objects: list[str], n_per_object: int, out: str | Path, seed: int = 0,
                 scale: float = 1.0) -> dict:
    """A grasp file of ``n_per_object`` samples per object that grasp-eval scores unchanged;
    written to a temporary name and moved into place, so a killed run leaves no half file."""
    info: dict = {}
    t = time.perf_counter()
    if hasattr(generator, "generate_many"):
        qpos, info = generator.generate_many(list(objects), n_per_object, seed=seed, scale=scale)
    else:
        qpos = np.concatenate([generator.generate(o, n_per_object, seed=object_seed(seed, k), scale=scale)
                               for k, o in enumerate(objects)])
    seconds = time.perf_counter() - t
    names = [o for o in objects for _ in range(n_per_object)]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    extra = ({"object_scale": np.asarray([scale if is_mesh_ref(o) else 1.0 for o in names])}
             if scale != 1.0 else {})
    tmp = out.with_name(out.stem + ".tmp.npz")
    np.savez(tmp, qpos=np.asarray(qpos, float), object=np.asarray(names), hand=np.asarray(generator.hand),
             made_by=np.asarray(json.dumps({**generator.source, "seed": seed}, sort_keys=True)), **extra)
    tmp.replace(out)
    n = len(names)
    return {"out": str(out), "n_grasps": n, "seconds": round(seconds, 2),
            "samples_per_s": round(n / seconds, 2) if seconds > 0 else None, **info}
