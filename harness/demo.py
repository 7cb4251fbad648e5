"""``harness demo``: the main job, on built-in data, with nothing downloaded.

It scores what ships today: the data-engine grasps on three built-in test objects, the
registered generators on the same objects (``DEMO_GENERATORS``: the diffusion model with and
without guidance, and the cVAE), the ``l2`` and ``ompl`` planners with the learned ones
(``DEMO_PLANNERS``: the diffusion planner and BC) on a small seeded clutter set, and the
navigation planners (``DEMO_NAV_PLANNERS``) on a small seeded nav-make set; then it renders
one push test, one plan and one navigation episode and writes the report, whose first tables compare every
grasp source and every planner. Every step resumes. With no GL library the videos are
skipped, with one line saying why, and everything else is still done.

    OUT/data/       grasp files, stats, clutter dataset
    OUT/grasp/      grasp-eval results of the data engine
    OUT/gen_<name>/ grasp-eval results of each shipped generator
    OUT/plan_<name>/   plan-eval results (l2, ompl, diffusion, bc)
    OUT/nav_<name>/    nav-eval results (l2, astar, diffusion, bc) on a small nav-make set
    OUT/videos/     grasp_push.mp4, plan_ompl.mp4, nav_astar.mp4
    OUT/report.md, OUT/report.html
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from harness import registry
from harness.errors import HarnessError, one_line


@dataclass(frozen=True)
class DemoSize:
    """How much the demo does: the objects and grasps of the grasp half, the scenes and
    problems of the arm half (``FULL``, the default; ``QUICK``, the same steps in seconds)."""

    objects: tuple[str, ...]
    candidates_per_object: int  # the data engine's tries per object
    gen_per_object: int  # grasps each generator samples per object
    n_scenes: int
    n_test: int
    trajectories_per_scene: int
    learned_per_scene: int  # problems per test scene for the learned planners (they plan at every step)
    max_steps: int = 300  # plan-eval's planning steps per episode
    nav_scenes: int = 3  # the navigation half: nav-make scenes, test scenes, paths per scene
    nav_test: int = 1
    nav_trajectories: int = 6
    video_every: int = 4  # render every k-th physics step of the push test, planning step of the plan
    video_size: tuple[int, int] = (320, 240)


FULL = DemoSize(("box_04", "union_03", "convex_03"), 10, 8, 4, 2, 5, 1, video_every=1)
QUICK = DemoSize(("box_04",), 4, 2, 2, 1, 2, 1, max_steps=20, nav_scenes=2, nav_trajectories=2, video_every=8,
                 video_size=(160, 120))


DEMO_GENERATORS = ("diffusion", "diffusion_no_guidance", "cvae")  # registered names (harness.registry)
DEMO_PLANNERS = ("l2", "ompl", "diffusion", "diffusion_no_guidance", "bc")
REFERENCE_PLANNERS = ("l2", "ompl")  # cheap per step: every problem of the set; the others one per scene
DEMO_NAV_PLANNERS = ("l2", "astar", "diffusion", "bc")
REFERENCE_NAV_PLANNERS = ("l2", "astar")


def _registered(kind: str, names: tuple[str, ...]) -> list[str]:
    """The registered ones among ``names``; each left out gets a line saying so."""
    out = []
    for name in names:
        try:
            registry.find(kind, name)
            out.append(name)
        except registry.RegistryError as e:  # not registered, or registered twice
            print(f"harness demo: {kind} {name} skipped: {one_line(e)}", file=sys.stderr)
    return out


def run_demo(out: str | Path = "results/demo", workers: int = 2, progress: bool = True,
             size: DemoSize = FULL) -> dict:
    from harness.arm.dataset import load_dataset, make_dataset
    from harness.arm.evaluate import evaluate_planner
    from harness.arm.execute import ExecConfig
    from harness.grasp.evaluate import evaluate_file
    from harness.grasp.protocol import get_protocol
    from harness.grasp.synth import stats_path_for, synthesize
    from harness.report import write_report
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
    objects = list(size.objects)
    synthesize(objects, size.candidates_per_object, grasps, protocol=protocol, workers=workers, progress=progress)
    g = evaluate_file(grasps, out / "grasp", protocol, workers=workers, progress=progress)
    from harness.grasp.generators import write_grasps

    generated = {}
    for name in _registered("generator", DEMO_GENERATORS):
        path = out / "data" / f"gen_{name}.npz"
        if not path.exists():  # built only when its grasps are still to sample
            try:
                gen = registry.make("generator", name)
            except HarnessError as e:  # its checkpoint not shipped, say
                print(f"harness demo: generator {name} skipped: {one_line(e)}", file=sys.stderr)
                continue
            write_grasps(gen, objects, size.gen_per_object, path, seed=0)
        generated[name] = evaluate_file(path, out / f"gen_{name}", protocol, workers=workers, progress=progress)
    scenes = out / "data" / "clutter"
    make_dataset(scenes, n_scenes=size.n_scenes, n_test=size.n_test, trajectories_per_scene=size.trajectories_per_scene,
                 workers=workers, progress=progress)
    config = ExecConfig(max_steps=size.max_steps)
    plans = {}
    for p in _registered("planner", DEMO_PLANNERS):
        try:
            plans[p] = evaluate_planner(p, scenes, "test", out / f"plan_{p}", config=config, workers=workers,
                                        progress=progress,
                                        problems_per_scene=None if p in REFERENCE_PLANNERS else size.learned_per_scene)
        except HarnessError as e:  # a learned planner whose checkpoint is not shipped, say
            if p in REFERENCE_PLANNERS:
                raise
            print(f"harness demo: planner {p} skipped: {one_line(e)}", file=sys.stderr)
    from harness.nav.dataset import make_dataset as make_nav_dataset
    from harness.nav.evaluate import evaluate_nav

    nav_scenes = out / "data" / "nav"
    make_nav_dataset(nav_scenes, n_scenes=size.nav_scenes, n_test=size.nav_test,
                     trajectories_per_scene=size.nav_trajectories, workers=workers, progress=progress)
    navs = {}
    for p in _registered("nav_planner", DEMO_NAV_PLANNERS):
        try:
            navs[p] = evaluate_nav(p, nav_scenes, "test", out / f"nav_{p}", workers=workers, progress=progress,
                                   problems_per_scene=None if p in REFERENCE_NAV_PLANNERS else size.learned_per_scene)
        except HarnessError as e:
            if p in REFERENCE_NAV_PLANNERS:
                raise
            print(f"harness demo: navigation planner {p} skipped: {one_line(e)}", file=sys.stderr)
    videos = out / "videos"
    if videos_skipped is None:
        from harness.video import render_grasps, render_nav, render_plans

        try:
            if not (videos / "grasp_push.mp4").exists():
                render_grasps(grasps, [0], videos / "grasp_push.mp4", protocol, size=size.video_size,
                              every=4 * size.video_every)
            if not (videos / "plan_ompl.mp4").exists():
                first = load_dataset(scenes)["split"]["test"][0]
                render_plans(scenes, [(first, 0)], "ompl", videos / "plan_ompl.mp4", config=config,
                             size=size.video_size, every=size.video_every)
            if not (videos / "nav_astar.mp4").exists():
                from harness.nav.dataset import load_dataset as load_nav_dataset

                first = load_nav_dataset(nav_scenes)["split"]["test"][0]
                render_nav(nav_scenes, [(first, 0)], "astar", videos / "nav_astar.mp4", size=size.video_size)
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
        **{f"nav_{p}": {k: s[k] for k in ("n_problems", "success_rate", "spl", "mean_steps", "collision_rate")}
           for p, s in navs.items()},
        "stats": str(stats_path_for(grasps)), "report": [str(md), str(page)], "videos_skipped": videos_skipped,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    (out / "demo.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
