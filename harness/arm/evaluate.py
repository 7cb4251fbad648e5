"""plan-eval: execute a planner on every problem of a split, write rows, resume.

Metrics (from the rows alone):
    success_rate                 ||q - q_goal||_2 < success_tol within max_steps
    mean_steps                   planning steps to success; failures count as max_steps (paper)
    collision_rate               episodes with an arm-obstacle or arm-table contact deeper than
                                 collision_depth_mm (1 mm)
    success_without_collision_rate
    max_penetration_mm           deepest such contact over all episodes (and its mean)
    mean_path_length_rad         sum of ||q_{t+1} - q_t||_2 over executed planning steps
    final_ee_position_error_mm   end-effector distance to the goal position at the end
    planning_time_ms_per_step    wall time of the planner's act(), per planning step
Invalid and unstable episodes count as failures and are left out of the motion means.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

from tqdm import tqdm

from harness.arm.dataset import DatasetError, load_dataset, load_problems, load_scene, load_trajectories, scene_ids
from harness.arm.execute import Episode, ExecConfig, Executor
from harness.arm.planners import PLANNERS, make_planner
from harness.arm.scene import ArmModel
from harness.results import ResultStore, mean_or_none, write_json

_WORKER: dict = {}


def resolve_planner(name: str):
    """A built-in planner name, or ``module:factory`` returning a planner (reset/act) or a
    TensorDict module that honours the arm contract (``harness.contract``)."""
    if name in PLANNERS:
        return make_planner(name)
    if ":" in name:
        mod, fn = name.split(":", 1)
        try:
            obj = getattr(importlib.import_module(mod), fn)()
        except (ImportError, AttributeError) as e:
            raise ValueError(f"cannot load planner {name!r}: {e}") from None
        if hasattr(obj, "act") and hasattr(obj, "reset"):
            return obj
        from tensordict.nn import TensorDictModuleBase

        if isinstance(obj, TensorDictModuleBase):
            from harness.envs.modules import ModulePlanner

            return ModulePlanner(obj)
        raise ValueError(f"{name!r} returned a {type(obj).__name__}: neither a planner (reset/act) nor a TensorDict module")
    raise ValueError(f"unknown planner {name!r}; built in: {', '.join(PLANNERS)}, or module:factory")


def _episode_task(args) -> dict:
    root, sid, k, planner_name, cfg = args
    if _WORKER.get("planner_name") != planner_name:
        _WORKER.update(planner_name=planner_name, planner=resolve_planner(planner_name))
    key = (root, sid, tuple(sorted(cfg.items())))  # one process may score several datasets and configs
    if _WORKER.get("key") != key:
        scene, cloud = load_scene(root, sid)
        _WORKER.update(key=key, scene=scene, cloud=cloud, problems=load_problems(root, sid),
                       trajectories=load_trajectories(root, sid),
                       executor=Executor(ArmModel.build(scene), ExecConfig(**cfg)))
    w = _WORKER
    traj = w["trajectories"][k] if k < len(w["trajectories"]) else None
    episode = Episode(w["scene"], w["problems"][k], w["cloud"], traj)
    row = w["executor"].run(episode, w["planner"])
    row.update(index=f"{sid:04d}/{k:03d}", scene_id=sid, problem=k)
    return row


SCENE_SEED_BASE = 7_919


def _scene_task(args) -> list[dict]:
    """All chosen problems of one scene, in a fresh process with OMPL seeded from the scene."""
    from harness.arm.expert import seed_process

    root, sid, ks, planner_name, cfg = args
    seed_process(SCENE_SEED_BASE + sid)
    return [_episode_task((root, sid, k, planner_name, cfg)) for k in ks]


def summarize(rows: list[dict], config: ExecConfig) -> dict:
    n = len(rows)
    ok = [r for r in rows if r["status"] == "success"]
    moved = [r for r in rows if r["status"] in ("success", "fail")]
    per_scene: dict[int, dict] = {}
    for sid in sorted({r["scene_id"] for r in rows}):
        rs = [r for r in rows if r["scene_id"] == sid]
        per_scene[str(sid)] = {
            "n_problems": len(rs),
            "success_rate": sum(r["status"] == "success" for r in rs) / len(rs),
            "collision_rate": sum(bool(r.get("collision")) for r in rs if r["status"] in ("success", "fail")) / len(rs),
            "mean_steps": mean_or_none(r.get("steps", config.max_steps) if r["status"] != "invalid" else config.max_steps for r in rs),
        }
    return {
        "n_problems": n,
        "n_invalid": sum(r["status"] == "invalid" for r in rows),
        "n_unstable": sum(r["status"] == "unstable" for r in rows),
        "success_rate": len(ok) / n if n else None,
        "success_without_collision_rate": sum(not r["collision"] for r in ok) / n if n else None,
        "mean_steps": mean_or_none(r["steps"] if r["status"] == "success" else config.max_steps for r in rows),
        "collision_rate": sum(bool(r["collision"]) for r in moved) / n if n else None,  # unstable rows' contacts are not physics
        "max_penetration_mm": max((r["max_penetration_mm"] for r in moved), default=None),
        "mean_penetration_mm": mean_or_none(r["max_penetration_mm"] for r in moved),
        "mean_path_length_rad": mean_or_none(r["path_length_rad"] for r in moved),
        "mean_path_length_rad_success": mean_or_none(r["path_length_rad"] for r in ok),
        "final_ee_position_error_mm": mean_or_none(r["final_ee_position_error_mm"] for r in moved),
        "planning_time_ms_per_step": mean_or_none(r["planning_time_ms_per_step"] for r in moved),
        "per_scene": per_scene,
    }


def evaluate_planner(planner: str, scenes: str | Path, split: str, out: str | Path,
                     config: ExecConfig = ExecConfig(), workers: int = 1, problems_per_scene: int | None = None,
                     progress: bool = True) -> dict:
    from harness.parallel import worker_pool

    per_scene_seed = getattr(resolve_planner(planner), "seeded_per_scene", False)  # fails early on a bad name
    root = Path(scenes).resolve()
    ds = load_dataset(root)
    ids = scene_ids(root, split)
    tasks = []
    for sid in ids:
        n = len(load_problems(root, sid))
        load_scene(root, sid)
        tasks += [(str(root), sid, k, planner, config.to_dict()) for k in range(n)][:problems_per_scene]
    if not tasks:
        raise DatasetError(f"split {split!r} of {root} has no problems")
    meta = {"planner": planner, "scenes": str(root), "dataset": ds["meta"], "split": split,
            "problems_per_scene": problems_per_scene, "config": config.to_dict()}
    store = ResultStore(out, "plans.jsonl", meta)
    todo = [t for t in tasks if f"{t[1]:04d}/{t[2]:03d}" not in store]
    with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=f"plan-eval {planner}", unit="episode",
              disable=not progress, file=sys.stderr) as bar:
        if per_scene_seed and todo:
            # A scene is replanned whole, from its seed, so a resumed run's rows equal an
            # uninterrupted run's; rows already stored are kept.
            unfinished = {t[1] for t in todo}
            groups: dict[int, list[int]] = {}
            for t in tasks:
                if t[1] in unfinished:
                    groups.setdefault(t[1], []).append(t[2])
            scene_tasks = [(str(root), sid, ks, planner, config.to_dict()) for sid, ks in groups.items()]
            with worker_pool(max(1, workers), maxtasksperchild=1) as pool:
                for rows_of_scene in pool.imap_unordered(_scene_task, scene_tasks):
                    new = [r for r in rows_of_scene if r["index"] not in store]
                    for r in new:
                        store.append(r)
                    bar.update(len(new))
        elif workers <= 1:
            results = map(_episode_task, todo)
            for r in results:
                store.append(r)
                bar.update(1)
        else:
            with worker_pool(workers) as pool:
                for r in pool.imap_unordered(_episode_task, todo, chunksize=4):
                    store.append(r)
                    bar.update(1)
    rows = store.finalize()
    for r in rows:
        if r["status"] == "invalid":
            print(f"episode {r['index']}: {r['error']}", file=sys.stderr)
    summary = summarize(rows, config)
    summary.update(config=config.to_dict(), planner=planner, split=split, scenes=str(root))
    write_json(Path(out) / "summary.json", summary)
    return summary
