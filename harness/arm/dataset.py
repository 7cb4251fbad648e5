"""The clutter dataset on disk: scenes, problems and expert trajectories.

    DIR/dataset.json              what made it (seed, counts, every config)
    DIR/split.json                {"train": [...], "test": [...]} scene ids
    DIR/scenes/NNNN/scene.json    the parameters that rebuild the scene exactly
    DIR/scenes/NNNN/scene.xml     MJCF of the table and obstacles (the robot comes from the wheel)
    DIR/scenes/NNNN/cloud.npy     (4096, 3) float32 surface point cloud
    DIR/scenes/NNNN/trajectories.npz   waypoints (M, 7), offsets (K + 1,): path k is
                                  waypoints[offsets[k]:offsets[k + 1]], for problem k
    DIR/scenes/NNNN/problems.json problems (start/goal poses and joints) and the reasons
                                  rejected ones were rejected; written last, it marks the
                                  scene complete, so a killed run resumes scene by scene.

Each scene is built in a fresh worker process seeded from (seed, scene id), so the output
does not depend on the worker count or on which scenes ran before.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from harness.arm.execute import Episode
from harness.arm.expert import ExpertConfig
from harness.arm.ik import IKConfig
from harness.arm.problems import Problem, ProblemConfig
from harness.arm.scene import ClutterScene, SceneConfig, make_scene, split_ids
from harness.errors import HarnessError
from harness.parallel import LOCAL, Backend

VERSION = 3  # 2: IK goals and expert paths keep a clearance to the obstacles; 3: problem families


class DatasetError(HarnessError):
    """A clutter dataset, or a part of it, that is missing or cannot be read."""


def scene_dir(root: Path, sid: int) -> Path:
    return Path(root) / "scenes" / f"{sid:04d}"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _build_scene(args) -> dict:
    root, sid, seed, n_traj, cfgs = args
    from harness.arm.expert import seed_process

    seed_process(seed * 100_003 + sid)
    from harness.arm.expert import Expert
    from harness.arm.ik import GoalIK, IKConfig
    from harness.arm.problems import make_problems
    from harness.arm.scene import ArmModel

    t0 = time.perf_counter()
    scene = make_scene(sid, seed, SceneConfig(**cfgs["scene"]))
    d = scene_dir(root, sid)
    d.mkdir(parents=True, exist_ok=True)
    _atomic_write(d / "scene.json", scene.to_json().encode())
    _atomic_write(d / "scene.xml", scene.mjcf().encode())
    cloud_path = d / "cloud.npy"
    np.save(d / "cloud.tmp.npy", scene.point_cloud())
    os.replace(d / "cloud.tmp.npy", cloud_path)
    arm = ArmModel.build(scene)
    ik = GoalIK(arm, IKConfig(**cfgs["ik"]))
    expert = Expert.for_arm(arm, ExpertConfig(**cfgs["expert"]))
    rng = np.random.default_rng([seed, sid, 1])
    problems, paths, rejected = [], [], []
    pcfg = ProblemConfig(**cfgs["problem"])
    attempts = 0
    while len(problems) < n_traj and attempts < 4 * n_traj:
        attempts += 1
        cand, why = make_problems(arm, 1, rng, max_attempts=1, ik=ik, config=pcfg)
        rejected += why
        if not cand:
            continue
        p = cand[0]
        path, reason = expert.plan(p.q_start, p.q_goal)
        if path is None:
            rejected.append(f"expert: {reason}")
            continue
        p.index = len(problems)
        problems.append(p)
        paths.append(path)
    offsets = np.cumsum([0] + [len(p) for p in paths])
    wp = np.concatenate(paths) if paths else np.zeros((0, 7))
    tmp = d / "trajectories.tmp.npz"
    np.savez(tmp, waypoints=np.round(wp, 7), offsets=offsets)
    os.replace(tmp, d / "trajectories.npz")
    doc = {"scene_id": sid, "problems": [p.to_dict() for p in problems], "rejected": rejected}
    _atomic_write(d / "problems.json", (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())
    return {"scene_id": sid, "n_problems": len(problems), "n_rejected": len(rejected),
            "seconds": time.perf_counter() - t0}


def make_dataset(out: str | Path, n_scenes: int = 200, seed: int = 0, n_test: int | None = None,
                 trajectories_per_scene: int = 50, workers: int = 1, progress: bool = True,
                 scene_config: SceneConfig = SceneConfig(), problem_config: ProblemConfig = ProblemConfig(),
                 expert_config: ExpertConfig = ExpertConfig(), ik_config: IKConfig = IKConfig(),
                 backend: Backend = LOCAL) -> dict:
    from tqdm import tqdm

    from harness.parallel import worker_pool

    if n_test is None:
        n_test = int(round(n_scenes / 5))  # 40 of 200, as the paper's 160/40 split
    if n_test >= n_scenes or n_test < 0:
        raise DatasetError(f"--n-test {n_test} must be in [0, n_scenes={n_scenes})")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    cfgs = {"scene": dataclasses.asdict(scene_config), "problem": dataclasses.asdict(problem_config),
            "expert": dataclasses.asdict(expert_config), "ik": dataclasses.asdict(ik_config)}
    meta = {"version": VERSION, "n_scenes": n_scenes, "seed": seed, "n_test": n_test,
            "trajectories_per_scene": trajectories_per_scene, **{f"{k}_config": v for k, v in cfgs.items()}}
    meta = json.loads(json.dumps(meta))
    mpath = root / "dataset.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        if old != meta:
            raise DatasetError(f"{root} holds a dataset made with other settings; use another --out")
    else:
        _atomic_write(mpath, (json.dumps(meta, indent=1, sort_keys=True) + "\n").encode())
    _atomic_write(root / "split.json", (json.dumps(split_ids(n_scenes, n_test, seed)) + "\n").encode())
    done = [sid for sid in range(n_scenes) if (scene_dir(root, sid) / "problems.json").exists()]
    for sid in done:  # a resumed run checks what it keeps: a corrupt scene exits 2, naming it
        load_scene(root, sid)
        load_problems(root, sid)
        load_trajectories(root, sid)
    todo = [(str(root), sid, seed, trajectories_per_scene, cfgs) for sid in range(n_scenes) if sid not in set(done)]
    t0 = time.perf_counter()
    built = []
    with tqdm(total=n_scenes, initial=n_scenes - len(todo), desc="clutter-make", unit="scene",
              disable=not progress, file=sys.stderr) as bar:
        if todo:
            # One fresh process per scene: OMPL's seed can only be set once per process.
            with worker_pool(max(1, workers), maxtasksperchild=1, backend=backend) as pool:
                for r in pool.imap_unordered(_build_scene, todo):
                    built.append(r)
                    bar.update(1)
    per_scene = [len(load_problems(root, s)) for s in range(n_scenes)]
    short = [s for s, n in enumerate(per_scene) if n < trajectories_per_scene]
    if short:
        print(f"clutter-make: {len(short)} scene(s) got fewer than {trajectories_per_scene} trajectories "
              f"(fewest: {min(per_scene)}, in scene {per_scene.index(min(per_scene))}); see their problems.json "
              "for the rejected poses", file=sys.stderr)
    return {"out": str(root), "n_scenes": n_scenes, "scenes_built_this_run": len(built),
            "n_trajectories": sum(per_scene), "min_trajectories_per_scene": min(per_scene),
            "scenes_short_of_target": short, "seconds_this_run": round(time.perf_counter() - t0, 2)}


# ---------------------------------------------------------------- reading

def load_dataset(root: str | Path) -> dict:
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"scene directory {str(root)!r} does not exist")
    try:
        meta = json.loads((root / "dataset.json").read_text())
        split = json.loads((root / "split.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{root} is not a clutter dataset (dataset.json/split.json): {e}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("n_scenes"), int):
        raise DatasetError(f"{root}/dataset.json is corrupt: it needs an integer 'n_scenes'")
    if meta.get("version") != VERSION:
        raise DatasetError(f"{root} was made by clutter-make version {meta.get('version')}; this harness reads "
                           f"version {VERSION} (problem families among the obstacles): make it again with clutter-make")
    if not isinstance(split, dict) or not all(isinstance(v, list) and all(isinstance(i, int) for i in v)
                                              for v in split.values()):
        raise DatasetError(f"{root}/split.json is corrupt: it needs lists of scene ids")
    return {"meta": meta, "split": split}


def scene_ids(root: str | Path, split: str) -> list[int]:
    ds = load_dataset(root)
    if split == "all":
        return list(range(ds["meta"]["n_scenes"]))
    if split not in ds["split"]:
        raise DatasetError(f"unknown split {split!r}; use train, test or all")
    return list(ds["split"][split])


def load_scene(root: str | Path, sid: int) -> tuple[ClutterScene, np.ndarray]:
    d = scene_dir(root, sid)
    try:
        scene = ClutterScene.from_dict(json.loads((d / "scene.json").read_text()))
        cloud = np.load(d / "cloud.npy")
    except Exception as e:  # noqa: BLE001
        raise DatasetError(f"scene {sid} in {root} is missing or corrupt: {e}") from None
    if cloud.ndim != 2 or cloud.shape[1] != 3 or not np.issubdtype(cloud.dtype, np.floating):
        raise DatasetError(f"scene {sid}: cloud.npy has shape {cloud.shape} and dtype {cloud.dtype}, "
                           "expected (N, 3) floats")
    if not np.isfinite(cloud).all():
        raise DatasetError(f"scene {sid}: cloud.npy holds NaN or inf")
    return scene, cloud


def load_problems(root: str | Path, sid: int) -> list[Problem]:
    p = scene_dir(root, sid) / "problems.json"
    try:
        return [Problem.from_dict(x) for x in json.loads(p.read_text())["problems"]]
    except Exception as e:  # noqa: BLE001
        raise DatasetError(f"scene {sid} in {root}: problems.json is missing or corrupt: {e}") from None


def load_trajectories(root: str | Path, sid: int) -> list[np.ndarray]:
    try:
        with np.load(scene_dir(root, sid) / "trajectories.npz") as z:
            wp, off = z["waypoints"], z["offsets"]
    except Exception as e:  # noqa: BLE001
        raise DatasetError(f"scene {sid} in {root}: trajectories.npz is missing or corrupt: {e}") from None
    d = f"scene {sid} in {root}: trajectories.npz"
    if wp.ndim != 2 or wp.shape[1] != 7 or not np.issubdtype(wp.dtype, np.floating) or not np.isfinite(wp).all():
        raise DatasetError(f"{d} is corrupt: waypoints must be finite numbers of shape (M, 7), got {wp.shape}")
    if (off.ndim != 1 or not np.issubdtype(off.dtype, np.integer) or len(off) == 0 or off[0] != 0
            or off[-1] != len(wp) or (np.diff(off) < 0).any()):
        raise DatasetError(f"{d} is corrupt: offsets must rise from 0 to the number of waypoints ({len(wp)})")
    return [wp[off[k]:off[k + 1]] for k in range(len(off) - 1)]


def load_episodes(root: str | Path, sid: int, indices: list[int] | None = None) -> list[Episode]:
    """The episodes of scene ``sid``: problem k of ``indices`` (default: every problem) with the
    scene, its cloud and the k-th expert path (None where no path is stored)."""
    scene, cloud = load_scene(root, sid)
    problems, paths = load_problems(root, sid), load_trajectories(root, sid)
    out = []
    for k in range(len(problems)) if indices is None else indices:
        if not 0 <= k < len(problems):
            raise DatasetError(f"scene {sid} has no problem {k} ({len(problems)} problems)")
        out.append(Episode(scene, problems[k], cloud, paths[k] if k < len(paths) else None))
    return out
