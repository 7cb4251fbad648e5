"""The grasp evaluator: validate rows, run them in parallel, write rows, resume.

This is the only place where workers and files meet. Each worker keeps one compiled
model per (hand, object), so nothing is compiled twice per row.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from harness.contract import GraspFile, InputError, load_grasp_file, sigma_level, validate_grasp
from harness.grasp.metrics import summarize
from harness.grasp.protocol import PushProtocol
from harness.grasp.push_test import push_test
from harness.parallel import LOCAL, Backend, worker_pool
from harness.results import ResultStore, write_json
from harness.sim.hands import get_hand
from harness.sim.objects import is_mesh_ref, resolve_object
from harness.sim.scene import GraspScene, build_scene

_SCENES: dict[tuple, tuple[GraspScene, mujoco.MjData]] = {}


def _mesh_signature(obj_ref: str) -> tuple | None:
    """Size and mtime of a mesh file, so a file changed on disk is loaded again."""
    if not is_mesh_ref(obj_ref):
        return None
    try:
        st = os.stat(obj_ref)
    except OSError:
        return None
    return (st.st_size, st.st_mtime_ns)


def scene_for(hand_name: str, obj_ref: str, scale: float = 1.0) -> tuple[GraspScene, mujoco.MjData]:
    """The cached scene and data of this process for (hand, object)."""
    key = (hand_name, obj_ref, scale, _mesh_signature(obj_ref))
    if key not in _SCENES:
        scene = build_scene(get_hand(hand_name), resolve_object(obj_ref, scale))
        _SCENES[key] = (scene, mujoco.MjData(scene.model))
    return _SCENES[key]


def evaluate_grasp(hand_name: str, obj_ref: str, scale: float, q: np.ndarray, protocol: PushProtocol) -> dict:
    scene, _ = scene_for(hand_name, obj_ref, scale)
    return push_test(scene, q, protocol)


def _task(args) -> dict:
    index, hand_name, obj_ref, scale, q, proto = args
    try:
        scene_for(hand_name, obj_ref, scale)
    except Exception as e:  # noqa: BLE001 - e.g. convex parts MuJoCo refuses to compile
        return {"index": index, "status": "invalid", "penetration_mm": None, "displacement_mm": {},
                "error": f"object {obj_ref!r} cannot be simulated: {type(e).__name__}: {e}"}
    row = evaluate_grasp(hand_name, obj_ref, scale, np.asarray(q), PushProtocol.from_dict(proto))
    row["index"] = index
    return row


DEFAULT_STATS = Path(__file__).resolve().parent.parent / "data"


def load_stats(path: str | Path | None, hand_name: str) -> dict | None:
    """Joint mean/std for the sigma levels. ``"default"``: the shipped training stats."""
    if path == "default":
        shipped = DEFAULT_STATS / f"{hand_name.replace('-', '_')}_train.stats.json"
        path = shipped if shipped.exists() else None
    if path is None or str(path) == "none":
        return None
    import json

    try:
        stats = json.loads(Path(path).read_text())
        mean, std = np.asarray(stats["mean"], float), np.asarray(stats["std"], float)
    except Exception as e:  # noqa: BLE001
        raise InputError(f"cannot read stats file {str(path)!r}: {e}") from None
    n = get_hand(hand_name).n_joints
    if mean.shape != (n,) or std.shape != (n,):
        raise InputError(f"stats file {str(path)!r} has {mean.shape[0]} joints, hand {hand_name} has {n}")
    return {"mean": mean, "std": std, "path": str(path)}


def _file_sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def evaluate_file(
    grasps: str | Path,
    out: str | Path,
    protocol: PushProtocol,
    hand: str | None = None,
    workers: int = 1,
    stats: str | Path | None = "default",
    progress: bool = True,
    backend: Backend = LOCAL,
) -> dict:
    """Evaluate every row of a grasp file into ``out``; return the summary. ``backend``: where
    the push tests run (``harness.parallel``); the rows are the same on either."""
    grasps = Path(grasps)
    gf: GraspFile = load_grasp_file(grasps)
    if hand and gf.hand and hand != gf.hand:
        raise InputError(f"--hand {hand} disagrees with the file's hand entry {gf.hand!r}")
    hand_name = hand or gf.hand or "shadow"
    spec = get_hand(hand_name)
    st = load_stats(stats, hand_name)
    meshes = {o: _file_sha(Path(o)) for o in sorted(set(gf.objects))
              if is_mesh_ref(o) and Path(o).is_file()}  # a mesh changed on disk is another run
    meta = {"input_sha256": _file_sha(grasps), "hand": hand_name, "protocol": protocol.to_dict(),
            "stats": Path(st["path"]).name if st else None, "mesh_sha256": meshes,
            "stats_sha256": hashlib.sha256(np.concatenate([st["mean"], st["std"]]).tobytes()).hexdigest()
            if st else None}
    store = ResultStore(out, "grasps.jsonl", meta)
    todo = []
    proto = protocol.to_dict()
    mesh_ok: dict[tuple, str | None] = {}
    for i, (q, obj, scale) in enumerate(zip(gf.qpos, gf.objects, gf.scales)):
        if i in store:
            continue
        err = validate_grasp(spec, q)
        if err is None and is_mesh_ref(obj) and not (np.isfinite(scale) and scale > 0):
            err = f"object_scale {scale!r} of mesh {obj!r} must be a finite number > 0"
        if err is None:
            key = (obj, scale)
            if key not in mesh_ok:
                try:
                    resolve_object(obj, scale)  # loads built-ins; runs CoACD once per mesh here
                    mesh_ok[key] = None
                except ValueError as e:
                    mesh_ok[key] = str(e)
            err = mesh_ok[key]
        if err is not None:
            print(f"row {i}: {err}", file=sys.stderr)
            store.append({"index": i, "object": obj, "status": "invalid", "error": err,
                          "penetration_mm": None, "displacement_mm": {}, "joints": None})
            continue
        todo.append((i, hand_name, obj, scale, q.tolist(), proto))
    todo.sort(key=lambda t: (t[2], t[0]))  # object locality: one compile per object per worker
    bar = tqdm(total=len(gf.qpos), initial=len(gf.qpos) - len(todo), desc="grasp-eval",
               disable=not progress, unit="grasp", file=sys.stderr)

    def record(row: dict) -> None:
        i = row["index"]
        q = gf.qpos[i]
        row["object"] = gf.objects[i]
        row["joints"] = [round(float(x), 6) for x in q[9:]]
        row["sigma_level"] = round(sigma_level(q[9:], st["mean"], st["std"]), 6) if st else None
        if row["status"] == "invalid":
            print(f"row {i}: {row['error']}", file=sys.stderr)
        store.append(row)
        bar.update(1)

    try:
        if backend.is_local and (workers <= 1 or len(todo) <= 1):
            for t in todo:
                record(_task(t))
        else:
            with worker_pool(workers, backend=backend) as pool:
                for row in pool.imap_unordered(_task, todo, chunksize=1):
                    record(row)
    finally:
        bar.close()
    rows = store.finalize()
    summary = summarize(rows, has_stats=st is not None, max_penetration_mm=protocol.max_penetration_mm)
    summary.update(protocol=protocol.to_dict(), hand=hand_name, input=str(grasps),
                   stats=st["path"] if st else None)
    write_json(Path(out) / "summary.json", summary)
    return summary
