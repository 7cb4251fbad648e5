"""``harness demo``: the main job, on built-in data, with nothing downloaded.

It scores what ships today: the data-engine grasps on three built-in test objects, the
shipped generators on the same objects (the diffusion model with and without guidance, and
the cVAE; ``policies.shipped``), and the ``l2`` and ``ompl`` planners with the shipped learned
ones (the diffusion planner and BC; ``policies.plan``) on a small seeded clutter set; then it
renders one push test and one plan and writes the report, whose first tables compare every
grasp source and every planner. Every step resumes. With no GL library the videos are
skipped, with one line saying why, and everything else is still done.

    OUT/data/       grasp files, stats, clutter dataset
    OUT/grasp/      grasp-eval results of the data engine
    OUT/gen_<name>/ grasp-eval results of each shipped generator
    OUT/plan_<name>/   plan-eval results (l2, ompl, diffusion, bc)
    OUT/videos/     grasp_push.mp4, plan_ompl.mp4
    OUT/report.md, OUT/report.html
"""

from __future__ import annotations

import json
import time
from pathlib import Path

DEMO_OBJECTS = ["box_04", "union_03", "convex_03"]
GEN_PER_OBJECT = 8
LEARNED_PER_SCENE = 1  # problems per test scene for the learned planners (they plan at every step)


def _generators() -> dict:
    """The shipped generators, by report name; none when no checkpoint is shipped."""
    from policies.checkpoint import CheckpointError
    from policies.generate import CVAEGenerator, DiffusionGenerator
    from policies.shipped import default_checkpoint, settings

    try:
        diffusion, cvae = default_checkpoint("diffusion"), default_checkpoint("cvae")
    except CheckpointError:
        return {}
    return {
        "diffusion_guided": lambda: DiffusionGenerator(diffusion, **settings("diffusion")),
        "diffusion_no_guidance": lambda: DiffusionGenerator(diffusion),
        "cvae": lambda: CVAEGenerator(cvae),
    }


def _learned_planners() -> tuple[str, ...]:
    """The shipped learned planners (``policies.plan``); none when no checkpoint is shipped."""
    from policies.plan import FILES, ROOT

    return tuple(name for name, f in FILES.items() if (ROOT / f).exists())


def run_demo(out: str | Path = "results/demo", workers: int = 2, progress: bool = True) -> dict:
    from harness.arm.dataset import load_dataset, make_dataset
    from harness.arm.evaluate import evaluate_planner
    from harness.grasp.evaluate import evaluate_file
    from harness.grasp.protocol import get_protocol
    from harness.grasp.synth import stats_path_for, synthesize
    from harness.report import write_report
    import sys

    from harness.sim.render import RenderError, check_gl

    try:
        check_gl()
        videos_skipped = None
    except RenderError as e:
        videos_skipped = str(e)
        print(f"harness demo: videos skipped: {e}", file=sys.stderr)
    out = Path(out)
    t0 = time.perf_counter()
    protocol = get_protocol()
    grasps = out / "data" / "test_grasps.npz"
    synthesize(DEMO_OBJECTS, 10, grasps, protocol=protocol, workers=workers, progress=progress)
    g = evaluate_file(grasps, out / "grasp", protocol, workers=workers, progress=progress)
    from policies.generate import write_grasps

    generated = {}
    for name, make in _generators().items():
        path = out / "data" / f"gen_{name}.npz"
        if not path.exists():
            write_grasps(make(), DEMO_OBJECTS, GEN_PER_OBJECT, path, seed=0)
        generated[name] = evaluate_file(path, out / f"gen_{name}", protocol, workers=workers, progress=progress)
    scenes = out / "data" / "clutter"
    make_dataset(scenes, n_scenes=4, n_test=2, trajectories_per_scene=5, workers=workers, progress=progress)
    learned = _learned_planners()
    plans = {p: evaluate_planner(p, scenes, "test", out / f"plan_{p}", workers=workers, progress=progress,
                                 problems_per_scene=LEARNED_PER_SCENE if p in learned else None)
             for p in ("l2", "ompl", *learned)}
    videos = out / "videos"
    if videos_skipped is None:
        from harness.video import render_grasps, render_plans

        try:
            if not (videos / "grasp_push.mp4").exists():
                render_grasps(grasps, [0], videos / "grasp_push.mp4", protocol)
            if not (videos / "plan_ompl.mp4").exists():
                first = load_dataset(scenes)["split"]["test"][0]
                render_plans(scenes, [(first, 0)], "ompl", videos / "plan_ompl.mp4")
        except RenderError as e:  # the library loads but no GL context can be made
            videos_skipped = str(e)
            print(f"harness demo: videos skipped: {e}", file=sys.stderr)
    md, page = write_report(out)
    report = {
        "grasp": {k: g[k] for k in ("n_grasps", "success_rate", "penetration_mm_mean", "diversity_rad")},
        **{f"gen_{name}": {k: s[k] for k in ("n_grasps", "success_rate", "success_rate_pen_3mm", "penetration_mm_mean")}
           for name, s in generated.items()},
        **{f"plan_{p}": {k: s[k] for k in ("n_problems", "success_rate", "reach_rate", "mean_steps", "collision_rate")}
           for p, s in plans.items()},
        "stats": str(stats_path_for(grasps)), "report": [str(md), str(page)], "videos_skipped": videos_skipped,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    (out / "demo.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
