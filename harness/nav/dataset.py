"""The navigation dataset on disk: scenes, problems and expert paths.

    DIR/dataset.json               what made it (seed, counts, every config)
    DIR/split.json                 {"train": [...], "test": [...]} scene ids
    DIR/scenes/NNNN/scene.json     the parameters that rebuild the scene exactly
    DIR/scenes/NNNN/scene.xml      MJCF of the floor, walls and furniture (the robot: harness.nav.robot)
    DIR/scenes/NNNN/cloud.npy      (32768, 3) float32 surface point cloud
    DIR/scenes/NNNN/occupancy.npy  (rows, cols) uint8 grid: 0 free for the robot, 1 blocked, 2 within
                                   the robot-radius inflation (harness.nav.occupancy; 2 cm cells)
    DIR/scenes/NNNN/paths.npy      (M, 2) float64 expert waypoints of every problem, one after another
    DIR/scenes/NNNN/problems.json  problems (start, target, expert length and steps), the offsets of
                                   their paths in paths.npy, and why rejected draws were rejected;
                                   written last, it marks the scene complete, so a killed run
                                   resumes scene by scene.

Scene i of seed s is made from its own generator, so the files do not depend on the worker
count or on which scenes ran before; every file is written byte for byte the same.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.nav.execute import NavEpisode
from harness.nav.expert import NavProblem, ProblemConfig
from harness.nav.floorplan import make_scene, split_ids
from harness.nav.scene import NavScene, NavSceneConfig
from harness.parallel import LOCAL, Backend

VERSION = 1


class NavDatasetError(HarnessError):
    """A navigation dataset, or a part of it, that is missing or cannot be read."""


def scene_dir(root: Path, sid: int) -> Path:
    return Path(root) / "scenes" / f"{sid:04d}"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _save_npy(path: Path, a: np.ndarray) -> None:
    tmp = path.with_name(path.stem + ".tmp.npy")
    np.save(tmp, a)
    os.replace(tmp, path)


def _build_scene(args) -> dict:
    from harness.nav.expert import GridGraph, make_problems
    from harness.nav.occupancy import Occupancy

    root, sid, seed, n_traj, cfgs = args
    t0 = time.perf_counter()
    scene = make_scene(sid, seed, NavSceneConfig(**cfgs["scene"]))
    d = scene_dir(Path(root), sid)
    d.mkdir(parents=True, exist_ok=True)
    _atomic_write(d / "scene.json", scene.to_json().encode())
    _atomic_write(d / "scene.xml", scene.mjcf().encode())
    _save_npy(d / "cloud.npy", scene.point_cloud())
    occ = Occupancy.of(scene)
    _save_npy(d / "occupancy.npy", occ.to_array())
    problems, paths, rejected = make_problems(GridGraph(occ), n_traj, np.random.default_rng([seed, sid, 1]),
                                              ProblemConfig(**cfgs["problem"]))
    offsets = np.cumsum([0] + [len(p) for p in paths]).tolist()
    _save_npy(d / "paths.npy", np.round(np.concatenate(paths), 9) if paths else np.zeros((0, 2)))
    doc = {"scene_id": sid, "problems": [p.to_dict() for p in problems], "offsets": offsets, "rejected": rejected}
    _atomic_write(d / "problems.json", (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())
    return {"scene_id": sid, "n_problems": len(problems), "seconds": time.perf_counter() - t0}


def make_dataset(out: str | Path, n_scenes: int = 61, seed: int = 0, n_test: int = 15,
                 trajectories_per_scene: int = 100, workers: int = 1, progress: bool = True,
                 scene_config: NavSceneConfig = NavSceneConfig(), problem_config: ProblemConfig = ProblemConfig(),
                 backend: Backend = LOCAL) -> dict:
    """``nav-make``: the paper's 61 scenes, 15 of them test, about 100 expert paths each."""
    from tqdm import tqdm

    from harness.parallel import worker_pool

    if n_scenes < 1:
        raise NavDatasetError(f"--n-scenes must be at least 1, not {n_scenes}")
    if not 0 <= n_test < n_scenes:
        raise NavDatasetError(f"--n-test {n_test} must be in [0, n_scenes={n_scenes})")
    if trajectories_per_scene < 1:
        raise NavDatasetError(f"--trajectories-per-scene must be at least 1, not {trajectories_per_scene}")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    cfgs = {"scene": dataclasses.asdict(scene_config), "problem": dataclasses.asdict(problem_config)}
    meta = json.loads(json.dumps({"version": VERSION, "n_scenes": n_scenes, "seed": seed, "n_test": n_test,
                                  "trajectories_per_scene": trajectories_per_scene,
                                  **{f"{k}_config": v for k, v in cfgs.items()}}))
    mpath = root / "dataset.json"
    if mpath.exists():
        try:
            old = json.loads(mpath.read_text())
        except json.JSONDecodeError:
            raise NavDatasetError(f"{mpath} is corrupt; delete the folder or use another --out") from None
        if old != meta:
            raise NavDatasetError(f"{root} holds a navigation dataset made with other settings; use another --out")
    else:
        _atomic_write(mpath, (json.dumps(meta, indent=1, sort_keys=True) + "\n").encode())
    _atomic_write(root / "split.json", (json.dumps(split_ids(n_scenes, n_test, seed)) + "\n").encode())
    done = {sid for sid in range(n_scenes) if (scene_dir(root, sid) / "problems.json").exists()}
    for sid in sorted(done):  # a resumed run checks what it keeps: a corrupt scene exits 2, naming it
        load_episodes(root, sid)
    todo = [(str(root), sid, seed, trajectories_per_scene, cfgs) for sid in range(n_scenes) if sid not in done]
    t0 = time.perf_counter()
    built = 0
    with tqdm(total=n_scenes, initial=n_scenes - len(todo), desc="nav-make", unit="scene",
              disable=not progress, file=sys.stderr) as bar:
        if todo and workers <= 1 and backend.is_local:
            for _ in map(_build_scene, todo):
                built += 1
                bar.update(1)
        elif todo:
            with worker_pool(workers, preload=["harness.nav.dataset"], backend=backend) as pool:
                for _ in pool.imap_unordered(_build_scene, todo):
                    built += 1
                    bar.update(1)
    stats = step_stats(root)
    return {"out": str(root), "n_scenes": n_scenes, "scenes_built_this_run": built, **stats,
            "seconds_this_run": round(time.perf_counter() - t0, 2)}


def step_stats(root: str | Path) -> dict:
    """The expert paths' step counts over the whole dataset, beside the paper's (60.0, 32 to 120)."""
    n = load_dataset(root)["meta"]["n_scenes"]
    per_scene = [len(load_problems(root, s)) for s in range(n)]
    steps = [p.expert_steps for s in range(n) for p in load_problems(root, s)]
    return {"n_trajectories": len(steps), "min_trajectories_per_scene": min(per_scene),
            "mean_steps": round(float(np.mean(steps)), 2) if steps else None,
            "min_steps": int(min(steps)) if steps else None, "max_steps": int(max(steps)) if steps else None}


# ---------------------------------------------------------------- reading

def load_dataset(root: str | Path) -> dict:
    root = Path(root)
    if not root.is_dir():
        raise NavDatasetError(f"scene directory {str(root)!r} does not exist")
    try:
        meta = json.loads((root / "dataset.json").read_text())
        split = json.loads((root / "split.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise NavDatasetError(f"{root} is not a navigation dataset (dataset.json/split.json): {e}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("n_scenes"), int):
        raise NavDatasetError(f"{root}/dataset.json is corrupt: it needs an integer 'n_scenes'")
    if meta.get("version") != VERSION or "scene_config" not in meta or "problem_config" not in meta:
        raise NavDatasetError(f"{root} is not a nav-make dataset of version {VERSION} (a clutter-make one is read "
                              "by plan-eval); make it with nav-make")
    if not isinstance(split, dict) or not all(isinstance(v, list) and all(isinstance(i, int) for i in v)
                                              for v in split.values()):
        raise NavDatasetError(f"{root}/split.json is corrupt: it needs lists of scene ids")
    ids = [i for v in split.values() for i in v]
    if len(ids) != len(set(ids)) or any(not 0 <= i < meta["n_scenes"] for i in ids):
        raise NavDatasetError(f"{root}/split.json is corrupt: its lists must be disjoint ids in [0, {meta['n_scenes']})")
    return {"meta": meta, "split": split}


def scene_ids(root: str | Path, split: str) -> list[int]:
    ds = load_dataset(root)
    if split == "all":
        return list(range(ds["meta"]["n_scenes"]))
    if split not in ds["split"]:
        raise NavDatasetError(f"unknown split {split!r}; use train, test or all")
    return list(ds["split"][split])


def load_scene(root: str | Path, sid: int) -> tuple[NavScene, np.ndarray]:
    d = scene_dir(root, sid)
    try:
        scene = NavScene.from_dict(json.loads((d / "scene.json").read_text()))
        cloud = np.load(d / "cloud.npy")
    except Exception as e:  # noqa: BLE001
        raise NavDatasetError(f"scene {sid} in {root} is missing or corrupt: {e}") from None
    if cloud.ndim != 2 or cloud.shape[1] != 3 or not np.issubdtype(cloud.dtype, np.floating):
        raise NavDatasetError(f"scene {sid}: cloud.npy has shape {cloud.shape} and dtype {cloud.dtype}, "
                              "expected (N, 3) floats")
    if not np.isfinite(cloud).all():
        raise NavDatasetError(f"scene {sid}: cloud.npy holds NaN or inf")
    return scene, cloud


def load_problems(root: str | Path, sid: int) -> list[NavProblem]:
    p = scene_dir(root, sid) / "problems.json"
    try:
        return [NavProblem.from_dict(x) for x in json.loads(p.read_text())["problems"]]
    except Exception as e:  # noqa: BLE001
        raise NavDatasetError(f"scene {sid} in {root}: problems.json is missing or corrupt: {e}") from None


def load_paths(root: str | Path, sid: int) -> list[np.ndarray]:
    d = scene_dir(root, sid)
    try:
        wp = np.load(d / "paths.npy")
        off = json.loads((d / "problems.json").read_text())["offsets"]
    except Exception as e:  # noqa: BLE001
        raise NavDatasetError(f"scene {sid} in {root}: paths.npy or its offsets are missing or corrupt: {e}") from None
    where = f"scene {sid} in {root}: paths.npy"
    if wp.ndim != 2 or wp.shape[1] != 2 or not np.issubdtype(wp.dtype, np.floating) or not np.isfinite(wp).all():
        raise NavDatasetError(f"{where} is corrupt: it must hold finite numbers of shape (M, 2), got {wp.shape}")
    off = np.asarray(off)
    if (off.ndim != 1 or len(off) == 0 or not np.issubdtype(off.dtype, np.integer) or off[0] != 0
            or off[-1] != len(wp) or (np.diff(off) < 0).any()):
        raise NavDatasetError(f"{where} is corrupt: the offsets must rise from 0 to the number of waypoints ({len(wp)})")
    return [wp[off[k]:off[k + 1]] for k in range(len(off) - 1)]


def load_episodes(root: str | Path, sid: int, indices: list[int] | None = None) -> list[NavEpisode]:
    """The episodes of scene ``sid``: problem k of ``indices`` (default: every problem) with the
    scene, its cloud and the k-th expert path."""
    scene, cloud = load_scene(root, sid)
    problems, paths = load_problems(root, sid), load_paths(root, sid)
    if len(paths) != len(problems):
        raise NavDatasetError(f"scene {sid} in {root}: {len(problems)} problems but {len(paths)} paths")
    out = []
    for k in range(len(problems)) if indices is None else indices:
        if not 0 <= k < len(problems):
            raise NavDatasetError(f"scene {sid} has no problem {k} ({len(problems)} problems)")
        out.append(NavEpisode(scene, problems[k], cloud, paths[k]))
    return out
