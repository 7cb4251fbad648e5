"""nav-eval: execute a navigation planner on every problem of a split, write rows, resume.

Metrics (from the rows alone; every episode counts, invalid and unstable ones included):
    success_rate               reached the target (within success_tol_m, 0.1 m) within 150 steps,
                               with no contact at any physics step
    reach_rate                 reached the target, contacts allowed
    mean_steps                 planning steps of the successful episodes; every failure (not
                               reached, or reached with a contact) counts as max_steps (150), the
                               paper's reading
    collision_rate             episodes in which the robot touched a wall or furniture
    spl                        success weighted by path length (Anderson et al. 2018):
                               mean of S_i l_i / max(p_i, l_i), l_i the expert path's length,
                               p_i the executed one's
    mean_path_length_m         executed path length (valid episodes)
    planning_time_ms_per_step  wall time of the planner's reset() and act(), per planning step
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tqdm import tqdm

from harness.nav.dataset import NavDatasetError, load_dataset, load_episodes, scene_ids
from harness.nav.execute import NavConfig, NavExecutor
from harness.nav.planners import resolve_nav_planner
from harness.nav.robot import NavModel
from harness.parallel import LOCAL, Backend
from harness.results import ResultStore, chosen_scenes, mean_or_none, write_json

SCENE_CHUNK = 25  # problems per task: a killed run loses at most this many rows per worker
_WORKER: dict = {}


def _chunk_rows(args) -> list[dict]:
    """The chosen problems of one scene, in this worker (its model compiled once)."""
    root, sid, ks, spec, cfg = args
    if _WORKER.get("spec") != spec:
        _WORKER.update(spec=spec, planner=resolve_nav_planner(spec[0], json.loads(spec[1])))
    key = (root, sid, tuple(sorted(cfg.items())))
    if _WORKER.get("key") != key:
        episodes = load_episodes(root, sid)
        config = NavConfig(**cfg)
        _WORKER.update(key=key, episodes=episodes,
                       executor=NavExecutor(NavModel.build(episodes[0].scene, config.physics_steps), config))
    rows = []
    for k in ks:
        row = _WORKER["executor"].run(_WORKER["episodes"][k], _WORKER["planner"])
        row.update(index=f"{sid:04d}/{k:03d}", scene_id=sid, problem=k)
        rows.append(row)
    return rows


def _rates(rs: list[dict], config: NavConfig) -> dict:
    n = len(rs)
    if not n:
        return {"n_problems": 0}
    return {
        "n_problems": n,
        "success_rate": sum(r["success"] for r in rs) / n,
        "reach_rate": sum(r["status"] == "reached" for r in rs) / n,
        "collision_rate": sum(r["collision"] for r in rs) / n,
        "spl": sum(r["spl"] for r in rs) / n,
        "mean_steps": mean_or_none(r["steps"] if r["success"] else config.max_steps for r in rs),
    }


def summarize(rows: list[dict], config: NavConfig) -> dict:
    moved = [r for r in rows if r["status"] in ("reached", "timeout")]
    return {
        **_rates(rows, config),
        "n_invalid": sum(r["status"] == "invalid" for r in rows),
        "n_unstable": sum(r["status"] == "unstable" for r in rows),
        "max_penetration_mm": max((r["max_penetration_mm"] for r in rows if r["max_penetration_mm"] is not None),
                                  default=None),
        "mean_path_length_m": mean_or_none(r["path_length_m"] for r in moved),
        "mean_expert_length_m": mean_or_none(r["expert_length_m"] for r in rows),
        "planning_time_ms_per_step": mean_or_none(r["planning_time_ms_per_step"] for r in moved),
        "per_scene": {str(s): _rates([r for r in rows if r["scene_id"] == s], config)
                      for s in sorted({r["scene_id"] for r in rows})},
    }


def evaluate_nav(planner: str, scenes: str | Path, split: str, out: str | Path, config: NavConfig = NavConfig(),
                 workers: int = 1, problems_per_scene: int | None = None, progress: bool = True,
                 planner_options: dict | None = None, max_scenes: int | None = None,
                 backend: Backend = LOCAL, only_scenes: list[int] | None = None) -> dict:
    """``planner_options``: keyword arguments of the planner's factory (a learned planner's
    ``checkpoint`` among them); ``max_scenes``: the split's first N scenes only; ``only_scenes``:
    these scenes of the split only (a tuning set carved from ``train``)."""
    from harness.parallel import worker_pool

    if max_scenes is not None and max_scenes < 1:
        raise NavDatasetError(f"max_scenes must be at least 1, not {max_scenes}")
    if problems_per_scene is not None and problems_per_scene < 1:
        raise NavDatasetError(f"problems_per_scene must be at least 1, not {problems_per_scene}")
    options = dict(planner_options or {})
    built = resolve_nav_planner(planner, options)  # a bad name or option fails before any work
    identity = built.identity() if callable(getattr(built, "identity", None)) else None
    rebuild = getattr(built, "rebuild_options", None)
    spec = (planner, json.dumps(rebuild() if callable(rebuild) else options, sort_keys=True))
    root = Path(scenes).resolve()
    ds = load_dataset(root)
    ids, only_scenes = chosen_scenes(scene_ids(root, split), only_scenes, NavDatasetError, f"split {split!r} of {root}")
    tasks = []
    for sid in ids[:max_scenes]:  # every file a worker reads is checked here: corrupt exits 2
        episodes = load_episodes(root, sid)
        try:
            NavModel.build(episodes[0].scene, config.physics_steps) if episodes else None
        except Exception as e:  # noqa: BLE001 - a scene.json whose values MuJoCo refuses
            raise NavDatasetError(f"scene {sid} in {root}: scene.json does not compile: {e}") from None
        n = len(episodes)
        tasks += [(sid, k) for k in range(n)][:problems_per_scene]
    if not tasks:
        raise NavDatasetError(f"split {split!r} of {root} has no problems")
    meta = {"planner": planner, **({"planner_options": options} if options else {}),
            **({"planner_identity": identity} if identity is not None else {}), "scenes": str(root),
            "dataset": ds["meta"], "split": split, "problems_per_scene": problems_per_scene,
            **({"max_scenes": max_scenes} if max_scenes else {}),
            **({"only_scenes": only_scenes} if only_scenes is not None else {}), "config": config.to_dict()}
    with ResultStore(out, "episodes.jsonl", meta) as store:
        todo = [t for t in tasks if f"{t[0]:04d}/{t[1]:03d}" not in store]
        chunks: list[tuple] = []
        for sid, k in todo:
            if chunks and chunks[-1][1] == sid and len(chunks[-1][2]) < SCENE_CHUNK:
                chunks[-1][2].append(k)
            else:
                chunks.append((str(root), sid, [k], spec, config.to_dict()))
        with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=f"nav-eval {planner}", unit="episode",
                  disable=not progress, file=sys.stderr) as bar:
            def keep(rows: list[dict]) -> None:
                for r in rows:
                    store.append(r)
                bar.update(len(rows))

            if backend.is_local and workers <= 1:
                for c in chunks:
                    keep(_chunk_rows(c))
            elif chunks:
                with worker_pool(workers, preload=["harness.nav.evaluate"], backend=backend) as pool:
                    for rows in pool.imap_unordered(_chunk_rows, chunks):
                        keep(rows)
        rows = store.finalize()
        for r in rows:
            if r["status"] == "invalid":
                print(f"episode {r['index']}: {r['error']}", file=sys.stderr)
        summary = summarize(rows, config)
        summary.update(config=config.to_dict(), planner=planner, split=split, scenes=str(root))
        if options:
            summary["planner_options"] = options
        write_json(Path(out) / "summary.json", summary)
        return summary
