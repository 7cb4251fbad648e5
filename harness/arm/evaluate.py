"""plan-eval: execute a planner on every problem of a split, write rows, resume.

Metrics (from the rows alone; every episode counts, invalid and unstable ones included):
    success_rate                 reached the goal (||q - q_goal||_2 < success_tol within max_steps)
                                 with no collision, as MpiNets and cuRobo count it
    reach_rate                   reached the goal, collisions allowed (the SceneDiffuser criterion)
    mean_steps                   planning steps to reach the goal; episodes that did not reach
                                 it count as max_steps (the paper's reading)
    collision_rate               episodes in which the arm touched the table, an obstacle or
                                 itself at any physics step: any contact MuJoCo generates, so a
                                 distance < 0, or < 1 mm for the finger pads' margin
                                 (``harness.arm.contacts``)
    penetrating_collision_rate   episodes with a contact at distance < 0 (a penetration)
    self_collision_rate          episodes in which two arm links touched
    max_penetration_mm           deepest penetration over all episodes (and its mean)
    max_contact_force_n          largest normal contact force over all episodes (and its mean)
    mean_path_length_rad         sum of ||q_{t+1} - q_t||_2 over executed planning steps
    final_ee_position_error_mm   end-effector distance to the goal position at the end
    planning_time_ms_per_step    wall time of the planner's act(), per planning step
The motion means (path length, end-effector error, planning time) leave out invalid and
unstable episodes, whose motion was cut short.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from harness.arm.dataset import (
    DatasetError,
    load_dataset,
    load_episodes,
    load_problems,
    load_scene,
    load_trajectories,
    scene_ids,
)
from harness.arm.execute import ExecConfig, Executor
from harness.arm.planners import resolve_planner
from harness.arm.scene import ArmModel
from harness.parallel import LOCAL, Backend
from harness.results import ResultStore, chosen_scenes, mean_or_none, write_json

if TYPE_CHECKING:
    from harness.warp.sim import WarpConfig

_WORKER: dict = {}


def _episode_task(args) -> dict:
    root, sid, k, spec, cfg = args  # spec: (planner name, its options as sorted JSON)
    if _WORKER.get("planner_spec") != spec:
        _WORKER.update(planner_spec=spec, planner=resolve_planner(spec[0], json.loads(spec[1])))
    key = (root, sid, tuple(sorted(cfg.items())))  # one process may score several datasets and configs
    if _WORKER.get("key") != key:
        episodes = load_episodes(root, sid)
        _WORKER.update(key=key, episodes=episodes,
                       executor=Executor(ArmModel.build(episodes[0].scene), ExecConfig(**cfg)))
    episode = _WORKER["episodes"][k]
    row = _WORKER["executor"].run(episode, _WORKER["planner"])
    row.update(index=f"{sid:04d}/{k:03d}", scene_id=sid, problem=k, family=episode.problem.family)
    return row


SCENE_SEED_BASE = 7_919
SCENE_CHUNK = 25  # problems per task: a killed run loses at most this many rows per worker


def _scene_chunks(todo: list[tuple], root: str, planner: tuple, cfg: dict) -> list[tuple]:
    """Consecutive problems of the same scene, at most ``SCENE_CHUNK`` per task."""
    out: list[tuple] = []
    for _, sid, k, _, _ in todo:
        if out and out[-1][1] == sid and len(out[-1][2]) < SCENE_CHUNK:
            out[-1][2].append(k)
        else:
            out.append((root, sid, [k], planner, cfg))
    return out


def _scene_rows(args) -> list[dict]:
    """The chosen problems of one scene, in this worker (its model is compiled once)."""
    root, sid, ks, planner_name, cfg = args
    return [_episode_task((root, sid, k, planner_name, cfg)) for k in ks]


def _scene_task(args) -> list[dict]:
    """All chosen problems of one scene, in a fresh process with OMPL seeded from the scene."""
    from harness.arm.expert import seed_process

    seed_process(SCENE_SEED_BASE + args[1])
    return _scene_rows(args)


def _warp_scene_rows(args) -> list[dict]:
    """The chosen problems of one scene as the worlds of MuJoCo Warp batches (``harness.warp``)."""
    from harness.warp.execute import BatchExecutor
    from harness.warp.sim import WarpConfig, put_model, with_room

    root, sid, ks, spec, cfg, warp = args
    warp = WarpConfig(**warp)
    if _WORKER.get("planner_spec") != spec:
        _WORKER.update(planner_spec=spec, planner=resolve_planner(spec[0], json.loads(spec[1])))
    episodes = load_episodes(root, sid)
    arm = ArmModel.build(episodes[0].scene)
    wmodel = put_model(arm.model, warp)
    rows = []
    for j in range(0, len(ks), warp.worlds):
        chunk = ks[j:j + warp.worlds]
        got, warp = with_room(warp, lambda c: BatchExecutor(arm, len(chunk), ExecConfig(**cfg), c, wmodel=wmodel)
                              .run([episodes[k] for k in chunk], _WORKER["planner"]))
        for k, row in zip(chunk, got):
            row.update(index=f"{sid:04d}/{k:03d}", scene_id=sid, problem=k, family=episodes[k].problem.family)
            rows.append(row)
    return rows


def _warp_scene_task(args) -> list[dict]:
    """``_warp_scene_rows`` in a fresh process with OMPL seeded from the scene, as ``_scene_task``."""
    from harness.arm.expert import seed_process

    seed_process(SCENE_SEED_BASE + args[1])
    return _warp_scene_rows(args)


def succeeded(row: dict) -> bool:
    """A plan-eval row's success: it reached the goal, with no collision on the way."""
    return row["status"] == "reached" and not row["collision"]


def _rates(rs: list[dict], config: ExecConfig) -> dict:
    n = len(rs)
    reached = [r for r in rs if r["status"] == "reached"]
    return {
        "n_problems": n,
        "success_rate": sum(succeeded(r) for r in rs) / n if n else None,
        "reach_rate": len(reached) / n if n else None,
        "collision_rate": sum(bool(r["collision"]) for r in rs) / n if n else None,
        "self_collision_rate": sum(bool(r["self_collision"]) for r in rs) / n if n else None,
        "penetrating_collision_rate": sum((r["max_penetration_mm"] or 0) > 0 for r in rs) / n if n else None,
        "mean_steps": mean_or_none(r["steps"] if r["status"] == "reached" else config.max_steps for r in rs),
    }


def summarize(rows: list[dict], config: ExecConfig) -> dict:
    moved = [r for r in rows if r["status"] in ("reached", "timeout")]
    reached = [r for r in rows if r["status"] == "reached"]
    scenes = sorted({r["scene_id"] for r in rows})
    return {
        **_rates(rows, config),
        "n_invalid": sum(r["status"] == "invalid" for r in rows),
        "n_unstable": sum(r["status"] == "unstable" for r in rows),
        "max_penetration_mm": max((r["max_penetration_mm"] for r in rows if r["max_penetration_mm"] is not None),
                                  default=None),
        "mean_penetration_mm": mean_or_none(r["max_penetration_mm"] for r in rows),
        "max_contact_force_n": max((r["max_contact_force_n"] for r in rows if r["max_contact_force_n"] is not None),
                                   default=None),
        "mean_contact_force_n": mean_or_none(r["max_contact_force_n"] for r in rows),
        "mean_path_length_rad": mean_or_none(r["path_length_rad"] for r in moved),
        "mean_path_length_rad_reached": mean_or_none(r["path_length_rad"] for r in reached),
        "final_ee_position_error_mm": mean_or_none(r["final_ee_position_error_mm"] for r in moved),
        "planning_time_ms_per_step": mean_or_none(r["planning_time_ms_per_step"] for r in moved),
        "per_family": {f: _rates([r for r in rows if r.get("family", "open") == f], config)
                       for f in sorted({r.get("family", "open") for r in rows})},
        "per_scene": {str(sid): _rates([r for r in rows if r["scene_id"] == sid], config) for sid in scenes},
    }


def evaluate_planner(planner: str, scenes: str | Path, split: str, out: str | Path,
                     config: ExecConfig = ExecConfig(), workers: int = 1, problems_per_scene: int | None = None,
                     progress: bool = True, planner_options: dict | None = None, max_scenes: int | None = None,
                     backend: Backend = LOCAL, warp: "WarpConfig | None" = None,
                     only_scenes: list[int] | None = None) -> dict:
    """``planner_options``: ``checkpoint`` and keyword arguments of a learned planner;
    ``max_scenes``: the split's first N scenes only (a tuning slice); ``only_scenes``: these
    scenes of the split only (a validation set carved from ``train``); ``backend``: where the
    episodes run (``harness.parallel``); the rows are the same on either. ``warp``: run each
    scene's problems as the worlds of MuJoCo Warp batches instead (``harness.warp``), the
    planners acting world by world; the rows have the same fields, from float32 physics."""
    from harness.parallel import worker_pool

    if max_scenes is not None and max_scenes < 1:
        raise DatasetError(f"max_scenes must be at least 1, not {max_scenes}")
    options = dict(planner_options or {})
    # Built here once: a bad name, option or checkpoint fails before any work is done.
    built = resolve_planner(planner, options)
    per_scene_seed = getattr(built, "seeded_per_scene", False)
    identity = built.identity() if callable(getattr(built, "identity", None)) else None
    # A learned planner's workers get every setting this process resolved, not its defaults again.
    rebuild = getattr(built, "rebuild_options", None)
    spec = (planner, json.dumps(rebuild() if callable(rebuild) else options, sort_keys=True))
    root = Path(scenes).resolve()
    ds = load_dataset(root)
    ids, only_scenes = chosen_scenes(scene_ids(root, split), only_scenes, DatasetError, f"split {split!r} of {root}")
    ids = ids[:max_scenes]
    tasks = []
    for sid in ids:  # every file a worker will read is checked here, so a corrupt one exits 2 at once
        n = len(load_problems(root, sid))
        load_scene(root, sid)
        load_trajectories(root, sid)
        tasks += [(str(root), sid, k, spec, config.to_dict()) for k in range(n)][:problems_per_scene]
    if not tasks:
        raise DatasetError(f"split {split!r} of {root} has no problems")
    meta = {"planner": planner, **({"planner_options": options} if options else {}),
            **({"planner_identity": identity} if identity is not None else {}), "scenes": str(root), "dataset": ds["meta"], "split": split,
            "problems_per_scene": problems_per_scene, **({"max_scenes": max_scenes} if max_scenes else {}),
            **({"only_scenes": only_scenes} if only_scenes is not None else {}),
            "config": config.to_dict()}
    if warp is not None:
        warp.check()
        meta["physics"] = warp.to_dict()  # a CPU run's folder has none: it resumes as before
    store = ResultStore(out, "plans.jsonl", meta)
    with store:  # released after the last output, or on any error
        todo = [t for t in tasks if f"{t[1]:04d}/{t[2]:03d}" not in store]
        with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=f"plan-eval {planner}", unit="episode",
                  disable=not progress, file=sys.stderr) as bar:
            # A scene of a per-scene-seeded planner is replanned whole, from its seed, so a resumed
            # run's rows equal an uninterrupted run's; rows already stored are kept.
            unfinished = {t[1] for t in todo}
            groups: dict[int, list[int]] = {}
            for t in (tasks if per_scene_seed else todo):
                if t[1] in unfinished:
                    groups.setdefault(t[1], []).append(t[2])

            def keep(rows_of_scene: list[dict]) -> None:
                new = [r for r in rows_of_scene if r["index"] not in store]
                for r in new:
                    store.append(r)
                bar.update(len(new))

            if warp is not None and todo:
                # One scene at a time, its problems as worlds (a seeded planner's in a fresh process).
                from dataclasses import asdict

                jobs = [(str(root), sid, ks, spec, config.to_dict(), asdict(warp)) for sid, ks in groups.items()]
                if per_scene_seed:
                    with worker_pool(1, maxtasksperchild=1, preload=["harness.arm.evaluate"]) as pool:
                        for rows_of_scene in pool.imap_unordered(_warp_scene_task, jobs):
                            keep(rows_of_scene)
                else:
                    for job in jobs:
                        keep(_warp_scene_rows(job))
            elif per_scene_seed and todo:
                scene_tasks = [(str(root), sid, ks, spec, config.to_dict()) for sid, ks in groups.items()]
                with worker_pool(max(1, workers), maxtasksperchild=1, preload=["harness.arm.evaluate"],
                                 backend=backend) as pool:
                    for rows_of_scene in pool.imap_unordered(_scene_task, scene_tasks):
                        keep(rows_of_scene)
            elif backend.is_local and workers <= 1:
                results = map(_episode_task, todo)
                for r in results:
                    store.append(r)
                    bar.update(1)
            else:
                # Whole scenes (in chunks) per task, so a worker compiles each of its scenes once.
                scene_tasks = _scene_chunks(todo, str(root), spec, config.to_dict())
                with worker_pool(workers, preload=["harness.arm.evaluate"], backend=backend) as pool:
                    for rows_of_chunk in pool.imap_unordered(_scene_rows, scene_tasks):
                        for r in rows_of_chunk:
                            store.append(r)
                        bar.update(len(rows_of_chunk))
        rows = store.finalize()
        for r in rows:
            if r["status"] == "invalid":
                print(f"episode {r['index']}: {r['error']}", file=sys.stderr)
        summary = summarize(rows, config)
        summary.update(config=config.to_dict(), planner=planner, split=split, scenes=str(root),
                       physics=meta.get("physics", {"name": "mujoco"}))
        if options:
            summary["planner_options"] = options
        write_json(Path(out) / "summary.json", summary)
        return summary
