"""The grasp evaluator: validate rows, run them in parallel, write rows, resume.

    read the grasp file -> validate each row (width, finite, rot6d, joint limits)
    load each mesh file once, in the workers, with progress (``harness.sim.meshes``: a file's
        own convex pieces, or CoACD once per file; scales multiply the parts afterwards)
    push-test the rows in the workers, grouped by object -> append each row as it lands
    rows in index order -> summary

This is the only place where workers and files meet. Each worker keeps one compiled
model per (hand, object, scale), so nothing is compiled twice per row.
"""

from __future__ import annotations

import hashlib
import os
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from harness.contract import GraspFile, InputError, load_grasp_file, sigma_level, validate_grasp
from harness.grasp.metrics import summarize
from harness.grasp.protocol import PushProtocol
from harness.grasp.push_test import push_test
from harness.parallel import LOCAL, Backend, worker_pool
from harness.results import ResultStore, write_json
from harness.sim.hands import HandSpec, get_hand
from harness.sim.meshes import decompose, is_mesh_ref, mesh_sha256
from harness.sim.objects import resolve_object
from harness.sim.scene import scene_for

if TYPE_CHECKING:
    from harness.warp.sim import WarpConfig


def evaluate_grasp(hand: HandSpec, obj_ref: str, scale: float, q: np.ndarray, protocol: PushProtocol) -> dict:
    scene, _ = scene_for(hand, obj_ref, scale)
    return push_test(scene, q, protocol)


def _load_mesh(ref: str) -> tuple[str, str | None]:
    """Decompose a mesh file (into the disk cache, for the workers that test its rows)."""
    try:
        decompose(ref)
        return ref, None
    except ValueError as e:
        return ref, " ".join(str(e).split())
    except Exception as e:  # noqa: BLE001 - CoACD or trimesh failing on a degenerate mesh
        return ref, f"mesh {ref!r} cannot be decomposed: {type(e).__name__}: {e}"


def _task(args) -> dict:
    index, hand_name, obj_ref, scale, q, proto = args  # the name, not the HandSpec: a row's task stays small
    hand = get_hand(hand_name)
    try:
        scene_for(hand, obj_ref, scale)
    except Exception as e:  # noqa: BLE001 - e.g. convex parts MuJoCo refuses to compile
        return {"index": index, "status": "invalid", "penetration_mm": None, "displacement_mm": {},
                "error": f"object {obj_ref!r} cannot be simulated: {type(e).__name__}: {e}"}
    row = evaluate_grasp(hand, obj_ref, scale, np.asarray(q), PushProtocol.from_dict(proto))
    row["index"] = index
    return row


def _warp_rows(todo: list[tuple], hand: HandSpec, protocol: PushProtocol, warp: "WarpConfig"):
    """The rows of ``todo`` (sorted by object), each object's as batches of ``warp.worlds`` worlds."""
    from itertools import groupby

    from harness.warp.push_test import BatchScorer

    scorer = BatchScorer(protocol, warp)
    for (obj_ref, scale), group in groupby(todo, key=lambda t: (t[2], t[3])):
        group = list(group)
        try:
            scene, _ = scene_for(hand, obj_ref, scale)
        except Exception as e:  # noqa: BLE001 - as _task: convex parts MuJoCo refuses to compile
            for t in group:
                yield {"index": t[0], "status": "invalid", "penetration_mm": None, "displacement_mm": {},
                       "error": f"object {obj_ref!r} cannot be simulated: {type(e).__name__}: {e}"}
            continue
        done = 0
        for rows in scorer.batches(scene, [np.asarray(t[4]) for t in group]):
            for t, row in zip(group[done:], rows):
                row["index"] = t[0]
                yield row
            done += len(rows)


DEFAULT_STATS = Path(__file__).resolve().parent.parent / "data"
ROWS_VERSION = 2  # 2: rows carry DexGraspBench's analysis metrics and clamped_rad; meshes split once per file


def load_stats(path: str | Path | None, hand: HandSpec) -> dict | None:
    """Joint mean/std for the sigma levels. ``"default"``: the shipped training stats."""
    if path == "default":
        shipped = DEFAULT_STATS / f"{hand.name.replace('-', '_')}_train.stats.json"
        path = shipped if shipped.exists() else None
    if path is None or str(path) == "none":
        return None
    import json

    try:
        stats = json.loads(Path(path).read_text())
        mean, std = np.asarray(stats["mean"], float), np.asarray(stats["std"], float)
    except Exception as e:  # noqa: BLE001
        raise InputError(f"cannot read stats file {str(path)!r}: {e}") from None
    n = hand.n_joints
    if mean.shape != (n,) or std.shape != (n,):
        raise InputError(f"stats file {str(path)!r} has {mean.shape[0]} joints, hand {hand.name} has {n}")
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
    warp: "WarpConfig | None" = None,
) -> dict:
    """Evaluate every row of a grasp file into ``out``; return the summary. ``backend``: where
    the push tests run (``harness.parallel``); the rows are the same on either. ``warp``: run
    each object's grasps as the worlds of MuJoCo Warp batches instead (``harness.warp``); the
    rows have the same fields, from float32 physics."""
    grasps = Path(grasps)
    gf: GraspFile = load_grasp_file(grasps)
    if hand and gf.hand and hand != gf.hand:
        raise InputError(f"--hand {hand} disagrees with the file's hand entry {gf.hand!r}")
    hand_name = hand or gf.hand or "shadow"
    spec = get_hand(hand_name)
    st = load_stats(stats, spec)
    is_mesh = {o: is_mesh_ref(o) for o in set(gf.objects)}
    meshes = {o: mesh_sha256(o) for o in sorted(is_mesh) if is_mesh[o] and os.path.exists(o)}  # an edit: another run
    meta = {"rows_version": ROWS_VERSION, "input_sha256": _file_sha(grasps), "hand": hand_name,
            "protocol": protocol.to_dict(),
            "stats": Path(st["path"]).name if st else None, "mesh_sha256": meshes,
            "stats_sha256": hashlib.sha256(np.concatenate([st["mean"], st["std"]]).tobytes()).hexdigest()
            if st else None}
    if warp is not None:
        warp.check()  # Warp installed, the device there: one line before any work
        meta["physics"] = warp.to_dict()  # a CPU run's folder has none: it resumes as before
    store = ResultStore(out, "grasps.jsonl", meta)
    with store:  # released after the last output, or on any error
        proto = protocol.to_dict()
        pending: list[tuple[int, str | None]] = []  # (row, why it is invalid before any simulation)
        for i, (q, obj, scale) in enumerate(zip(gf.qpos, gf.objects, gf.scales)):
            if i in store:
                continue
            err = f"import: {gf.import_errors[i]}" if gf.import_errors and gf.import_errors[i] else None
            err = err or validate_grasp(spec, q)
            if err is None and is_mesh[obj] and not (np.isfinite(scale) and scale > 0):
                err = f"object_scale {scale!r} of mesh {obj!r} must be a finite number > 0"
            if err is None and not is_mesh[obj]:
                try:
                    resolve_object(obj)
                except ValueError as e:
                    err = str(e)
            pending.append((i, err))
        to_load = sorted({gf.objects[i] for i, err in pending if err is None and is_mesh[gf.objects[i]]})

        def clamped_rad(i: int) -> float | None:
            return round(gf.clamped_rad[i], 6) if gf.clamped_rad is not None else None

        def record(row: dict) -> None:
            i = row["index"]
            q = gf.qpos[i]
            row["object"] = gf.objects[i]
            row["joints"] = [round(float(x), 6) for x in q[9:]]
            row["sigma_level"] = round(sigma_level(q[9:], st["mean"], st["std"]), 6) if st else None
            row["clamped_rad"] = clamped_rad(i)
            if row["status"] == "invalid":
                print(f"row {i}: {row['error']}", file=sys.stderr)
            store.append(row)

        def reject(i: int, err: str) -> None:
            print(f"row {i}: {err}", file=sys.stderr)
            store.append({"index": i, "object": gf.objects[i], "status": "invalid", "error": err,
                          "penetration_mm": None, "displacement_mm": {}, "joints": None,
                          "clamped_rad": clamped_rad(i)})

        with ExitStack() as stack:
            pool = None

            def run(fn, inputs: list):
                """``fn`` over ``inputs`` in the workers (here for one worker), results as they finish."""
                nonlocal pool
                if backend.is_local and (workers <= 1 or len(inputs) <= 1):
                    return map(fn, inputs)
                if pool is None:
                    pool = stack.enter_context(worker_pool(workers, backend=backend))
                return pool.imap_unordered(fn, inputs, chunksize=1)

            mesh_err: dict[str, str | None] = {}
            with tqdm(total=len(to_load), desc="meshes", disable=not progress or not to_load, unit="mesh",
                      file=sys.stderr) as bar:
                for ref, err in run(_load_mesh, to_load):
                    mesh_err[ref] = err
                    bar.update(1)
            todo = []
            for i, err in pending:
                err = err or mesh_err.get(gf.objects[i])
                if err is not None:
                    reject(i, err)
                else:
                    todo.append((i, spec.name, gf.objects[i], gf.scales[i], gf.qpos[i].tolist(), proto))
            todo.sort(key=lambda t: (t[2], t[3], t[0]))  # object locality: one compile per object per worker
            with tqdm(total=len(gf.qpos), initial=len(gf.qpos) - len(todo), desc="grasp-eval",
                      disable=not progress, unit="grasp", file=sys.stderr) as bar:
                for row in (run(_task, todo) if warp is None else _warp_rows(todo, spec, protocol, warp)):
                    record(row)
                    bar.update(1)
        rows = store.finalize()
        summary = summarize(rows, has_stats=st is not None, max_penetration_mm=protocol.max_penetration_mm)
        summary.update(protocol=protocol.to_dict(), hand=hand_name, input=str(grasps),
                       stats=st["path"] if st else None, physics=meta.get("physics", {"name": "mujoco"}))
        write_json(Path(out) / "summary.json", summary)
        return summary
