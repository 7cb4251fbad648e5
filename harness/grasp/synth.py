"""The data engine: sample, close and keep the grasps that pass the push test.

For each candidate:
  1. pick a surface point p with outward normal n from the object's point cloud;
  2. turn the palm so its approach axis points along -n, rolled by a random angle,
     and put its grasp point at p + gap * n, with a randomised open preshape;
     back off along n while the open hand cuts into the object;
  3. close the fingers kinematically: every closing joint advances from the
     preshape toward the closed pose, and a joint stops as soon as any geom it
     moves touches the object (distance < ``touch_m``); then each tendon-coupled
     follower (Shadow J0) is moved into the range its leader (J1) allows;
  4. run the push test on the result and keep it if it succeeds with
     penetration below ``max_penetration_mm``.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from harness.grasp.protocol import PushProtocol, get_protocol
from harness.grasp.push_test import push_test
from harness.parallel import LOCAL, Backend
from harness.sim.scene import GraspScene, root_to_palm
from harness.sim.transforms import axis_angle, inv_T, make_T, matrix_to_rot6d, rotation_between


@dataclass(frozen=True)
class SynthConfig:
    gap_m: tuple[float, float] = (0.0, 0.01)
    spread_jitter: float = 0.15  # rad, on joints that do not close
    close_steps: int = 100
    touch_m: float = -0.0005
    backoff_m: float = 0.005
    max_backoff: int = 6
    max_penetration_mm: float = 3.0
    n_cloud: int = 1024


def _subtree_joints(m: mujoco.MjModel, joint_ids: list[int]) -> dict[int, np.ndarray]:
    """For each body: which grasp joints (by index) move it."""
    movers: dict[int, list[int]] = {b: [] for b in range(m.nbody)}
    for k, j in enumerate(joint_ids):
        root = m.jnt_bodyid[j]
        for b in range(m.nbody):
            p = b
            while p > 0 and p != root:
                p = m.body_parentid[p]
            if p == root:
                movers[b].append(k)
    return {b: np.array(v, int) for b, v in movers.items()}


class GraspSynth:
    def __init__(self, scene: GraspScene, protocol: PushProtocol, config: SynthConfig = SynthConfig()):
        self.scene, self.protocol, self.config = scene, protocol, config
        m = scene.model
        self.data = mujoco.MjData(m)
        jids = [m.joint(n).id for n in scene.hand.joint_names]
        self.movers = _subtree_joints(m, jids)
        self.object_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] == scene.object_body}
        self.closing = np.asarray(scene.hand.close_direction) != 0
        self.cloud = scene.obj.point_cloud(config.n_cloud, seed=0)

    def _place(self, q0: np.ndarray, p: np.ndarray, n: np.ndarray, roll: float, gap: float) -> np.ndarray:
        hand = self.scene.hand
        a = np.asarray(hand.approach_axis, float)
        R = rotation_between(a, -n) @ axis_angle(a, roll)
        T_w_palm = make_T(R, p + gap * n - R @ np.asarray(hand.palm_point))
        T_w_root = T_w_palm @ inv_T(root_to_palm(self.scene, q0))
        return np.concatenate([T_w_root[:3, 3], matrix_to_rot6d(T_w_root[:3, :3]), q0])

    def _touching(self) -> list[int]:
        d, m = self.data, self.scene.model
        out = []
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist < self.config.touch_m and (c.geom1 in self.object_geoms) != (c.geom2 in self.object_geoms):
                g = c.geom2 if c.geom1 in self.object_geoms else c.geom1
                out.append(int(m.geom_bodyid[g]))
        return out

    def close(self, grasp: np.ndarray) -> np.ndarray:
        """Close the hand from the grasp's preshape until each joint's links touch."""
        sc, d = self.scene, self.data
        q_open = grasp[9:].copy()
        q_closed = np.where(self.closing, np.asarray(sc.hand.closed_pose), q_open)
        moving = self.closing.copy()
        t = np.zeros(len(q_open))
        sc.set_grasp(d, grasp)
        for _ in range(self.config.close_steps):
            if not moving.any():
                break
            t_new = np.where(moving, t + 1.0 / self.config.close_steps, t)
            d.qpos[sc.joint_qpos] = q_open + np.minimum(t_new, 1.0) * (q_closed - q_open)
            mujoco.mj_fwdPosition(sc.model, d)
            stop = np.zeros_like(moving)
            for b in self._touching():
                stop[self.movers[b]] = True
            # A joint whose links just touched keeps its last free angle.
            t = np.where(moving & ~stop, t_new, t)
            moving &= ~stop & (t < 1.0)
        q = q_open + np.minimum(t, 1.0) * (q_closed - q_open)
        return sc.couple(np.clip(q, sc.joint_range[:, 0], sc.joint_range[:, 1]))

    def candidate(self, rng: np.random.Generator) -> np.ndarray | None:
        sc, cfg = self.scene, self.config
        pts, nrm = self.cloud
        i = int(rng.integers(len(pts)))
        q0 = np.asarray(sc.hand.open_pose, float).copy()
        spread = ~self.closing
        q0[spread] += rng.uniform(-cfg.spread_jitter, cfg.spread_jitter, spread.sum())
        q0 = np.clip(q0, sc.joint_range[:, 0], sc.joint_range[:, 1])
        roll = float(rng.uniform(0, 2 * np.pi))
        gap = float(rng.uniform(*cfg.gap_m))
        for _ in range(cfg.max_backoff + 1):
            g = self._place(q0, pts[i], nrm[i], roll, gap)
            sc.set_grasp(self.data, g)
            if sc.penetration_mm(self.data) == 0.0:
                break
            gap += cfg.backoff_m
        else:
            return None
        g[9:] = self.close(g)
        return g

    def run(self, n_candidates: int, rng: np.random.Generator) -> tuple[list[np.ndarray], dict]:
        """Try ``n_candidates``; return the kept grasps and counts by outcome."""
        kept, counts = [], {"candidates": n_candidates, "no_free_placement": 0, "fail": 0,
                            "unstable": 0, "penetration": 0, "success": 0}
        for _ in range(n_candidates):
            g = self.candidate(rng)
            if g is None:
                counts["no_free_placement"] += 1
                continue
            g = np.round(g, 7)  # what the file will hold is what gets tested
            row = push_test(self.scene, g, self.protocol)
            if row["status"] != "success":
                counts[row["status"]] += 1
            elif row["penetration_mm"] > self.config.max_penetration_mm:
                counts["penetration"] += 1
            else:
                counts["success"] += 1
                kept.append(g)
        return kept, counts


def _synth_task(args) -> dict:
    obj_name, obj_index, scale, hand, n, seed, proto, cfg = args
    from harness.sim.scene import scene_for

    try:
        scene, _ = scene_for(hand, obj_name, scale)
    except Exception as e:  # noqa: BLE001 - e.g. convex parts MuJoCo refuses to compile
        return {"object": obj_name, "counts": {"candidates": 0}, "qpos": [],
                "error": " ".join(f"{obj_name} cannot be simulated: {type(e).__name__}: {e}".split())}
    synth = GraspSynth(scene, PushProtocol.from_dict(proto), SynthConfig(**cfg))
    kept, counts = synth.run(n, np.random.default_rng([seed, obj_index]))
    return {"object": obj_name, "counts": counts, "qpos": [g.tolist() for g in kept]}


def _object_seed(ref: str, scale: float, builtin_index: dict[str, int]) -> int:
    """Built-ins: their index; a mesh: a number from its bytes and scale, so its candidates do
    not depend on where the file lies or which other objects run with it."""
    if ref in builtin_index:
        return builtin_index[ref]
    import hashlib

    from harness.sim.meshes import mesh_sha256

    data = Path(ref).read_bytes() if Path(ref).is_file() else mesh_sha256(ref).encode()  # a file, or a pieces folder
    digest = hashlib.sha256(data + f"|{scale!r}".encode()).hexdigest()
    return 1_000 + int(digest[:12], 16)


def stats_path_for(out: str | Path) -> Path:
    out = Path(out)
    return out.with_name(out.stem + ".stats.json")


def synthesize(
    objects: list[str], n_per_object: int, out: str | Path, hand: str = "shadow",
    protocol: PushProtocol | None = None, workers: int = 1, seed: int = 0,
    config: SynthConfig = SynthConfig(), progress: bool = True, object_scale: float = 1.0,
    backend: Backend = LOCAL,
) -> dict:
    """Run the data engine over ``objects`` (built-in names or mesh paths); write the grasp
    file and its joint stats.

    Mesh files are loaded as grasp-eval loads them (trimesh, ``object_scale``, CoACD, the
    same cache); one that cannot be read or simulated is reported in one line and skipped,
    and the others go on. Per-object results are kept in ``OUT.parts/`` so a killed run
    resumes where it stopped. Returns a report with the yield and counts by outcome.
    """
    import dataclasses
    import sys
    import time

    from tqdm import tqdm

    from harness.parallel import worker_pool
    from harness.results import ResultStore, write_json
    from harness.sim.hands import get_hand
    from harness.sim.meshes import mesh_sha256
    from harness.sim.objects import builtin_objects, is_mesh_ref, resolve_object

    protocol = protocol or get_protocol()
    spec = get_hand(hand)
    out = Path(out)
    meta = {"objects": list(objects), "n_per_object": n_per_object, "hand": hand, "seed": seed,
            "protocol": protocol.to_dict(), "config": dataclasses.asdict(config)}
    if object_scale != 1.0:
        meta["object_scale"] = object_scale
    meshes = {o: mesh_sha256(o) for o in objects if is_mesh_ref(o) and Path(o).exists()}
    if meshes:  # a mesh changed on disk is another run, as for grasp-eval
        meta["mesh_sha256"] = meshes
        meta["mesh_decomposition"] = "once per file, then scaled"  # before 2026-12-17: CoACD at each scale
    store = ResultStore(out.with_name(out.name + ".parts"), "objects.jsonl", meta, key="object")
    with store:  # released after the last output, or on any error
        index = {n: i for i, n in enumerate(builtin_objects())}
        skipped: dict[str, str] = {}
        todo = []
        for o in objects:
            if o in store:
                continue
            try:
                resolve_object(o, object_scale)  # a mesh is read and split here, once, into the cache
            except ValueError as e:
                skipped[o] = " ".join(str(e).split())
                print(f"grasp-synth: skipping {o}: {skipped[o]}", file=sys.stderr)
                continue
            todo.append((o, _object_seed(o, object_scale, index), object_scale if is_mesh_ref(o) else 1.0, spec,
                         n_per_object, seed, protocol.to_dict(), dataclasses.asdict(config)))
        t0 = time.perf_counter()
        with tqdm(total=len(objects), initial=len(objects) - len(todo), desc="grasp-synth",
                  unit="object", disable=not progress, file=sys.stderr) as bar:
            in_process = backend.is_local and workers <= 1
            with nullcontext() if in_process else worker_pool(workers, backend=backend) as pool:
                for r in map(_synth_task, todo) if in_process else pool.imap_unordered(_synth_task, todo):
                    if r.get("error"):
                        skipped[r["object"]] = r["error"]
                        print(f"grasp-synth: skipping {r['object']}: {r['error']}", file=sys.stderr)
                    else:
                        store.append(r)
                    bar.update(1)
        rows = store.finalize()
        qpos = [q for r in rows for q in r["qpos"]]
        names = [r["object"] for r in rows for _ in r["qpos"]]
        arr = np.asarray(qpos, float).reshape(-1, spec.dim)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.stem + ".tmp.npz")
        scales = np.asarray([object_scale if is_mesh_ref(n) else 1.0 for n in names], float)
        extra = {"object_scale": scales} if object_scale != 1.0 else {}
        np.savez(tmp, qpos=arr, object=np.asarray(names, dtype=str), hand=np.asarray(hand), **extra)
        tmp.replace(out)
        joints = arr[:, 9:]
        stats = {
            "hand": hand, "joint_names": list(spec.joint_names), "n": int(len(arr)),
            "mean": joints.mean(axis=0).tolist() if len(arr) else [0.0] * spec.n_joints,
            "std": joints.std(axis=0).tolist() if len(arr) else [0.0] * spec.n_joints,
            "source": str(out),
        }
        write_json(stats_path_for(out), stats)
    counts: dict[str, int] = {}
    for r in rows:
        for k, v in r["counts"].items():
            counts[k] = counts.get(k, 0) + v
    return {"n_grasps": int(len(arr)), "n_objects": len(rows), "counts": counts, "skipped": skipped,
            "per_object": {r["object"]: {"candidates": r["counts"]["candidates"], "kept": len(r["qpos"])}
                           for r in rows},
            "objects_this_run": len(todo), "seconds_this_run": round(time.perf_counter() - t0, 2), "out": str(out),
            "stats": str(stats_path_for(out))}
