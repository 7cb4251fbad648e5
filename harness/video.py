"""Videos of push tests and plan executions, rendered off-screen.

The frames are taken by observers of the evaluators' own loops (``push_test``'s
observer, ``Executor.run``'s ``on_step``), so a video shows exactly what was scored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.sim.render import (
    ARM_CAMERAS,
    GRASP_CAMERAS,
    Renderer,
    camera,
    check_video_path,
    overlay_text,
    write_video,
)


def render_grasps(grasps: str | Path, rows: list[int], out: str | Path, protocol, hand: str | None = None,
                  view: str = "corner", size: tuple[int, int] = (320, 240), every: int = 4, fps: int = 25) -> Path:
    """The push test of each chosen row, with the push direction and displacement overlaid."""
    from harness.contract import InputError, load_grasp_file, validate_grasp
    from harness.grasp.physics import protocol_model
    from harness.grasp.protocol import DIRECTIONS
    from harness.grasp.push_test import direction_vector, push_test
    from harness.sim.hands import get_hand
    from harness.sim.scene import scene_for

    check_video_path(out)
    gf = load_grasp_file(grasps)
    spec = get_hand(hand or gf.hand or "shadow")
    frames: list[np.ndarray] = []
    for i in rows:
        if not 0 <= i < len(gf.qpos):
            raise InputError(f"row {i} is not in {grasps} ({len(gf.qpos)} rows)")
        q, obj = gf.qpos[i], gf.objects[i]
        err = validate_grasp(spec, q)
        if err:
            raise InputError(f"row {i}: {err}")
        scene, _ = scene_for(spec, obj, gf.scales[i])
        cam = camera(GRASP_CAMERAS[view])
        count = [0]
        with Renderer(scene.model, *size) as r:
            def observe(d, phase, disp):
                count[0] += 1
                if count[0] % every:
                    return
                pos = d.xpos[scene.object_body]
                pushing = phase in DIRECTIONS
                arrows = [(pos, 0.08 * direction_vector(phase), (1, 0.85, 0, 1))] if pushing else []
                label = {"close": "closing", "settle": "holding"}.get(phase, f"push {phase}")
                frames.append(r.render(d, cam, arrows=arrows, text=[
                    f"row {i}  {Path(obj).name}", f"{protocol.name}: {label}",
                    f"displacement {np.linalg.norm(disp) * 1000:6.1f} mm"]))
            row = push_test(scene, q, protocol, observer=observe)
            _, data = protocol_model(scene, protocol)
            frames += [r.render(data, cam, text=[f"row {i}  {Path(obj).name}", f"status: {row['status']}",
                                                 f"penetration {row['penetration_mm']:.1f} mm"])] * fps
    return write_video(out, frames, fps)


def render_plans(scenes: str | Path, problems: list[tuple[int, int]], planner_name: str, out: str | Path,
                 config=None, view: str = "corner", size: tuple[int, int] = (320, 240), fps: int = 20,
                 every: int = 1) -> Path:
    """The closed-loop execution of each chosen problem, with the goal and step count overlaid
    (every ``every``-th planning step), then its end held for a second."""
    from harness.arm.dataset import load_episodes
    from harness.arm.execute import ExecConfig, Executor
    from harness.arm.planners import resolve_planner
    from harness.arm.scene import ArmModel

    check_video_path(out)
    config = config or ExecConfig()
    planner = resolve_planner(planner_name)
    frames: list[np.ndarray] = []
    for sid, k in problems:
        episode = load_episodes(scenes, sid, [k])[0]
        p = episode.problem
        ex = Executor(ArmModel.build(episode.scene), config)
        cam = camera(ARM_CAMERAS[view])
        goal = [(p.goal_pose[:3], 0.025, (0.1, 0.9, 0.2, 0.7))]
        with Renderer(ex.arm.model, *size) as r:
            def shoot(e, extra=""):
                if e.steps % every and not extra:
                    return
                err = np.linalg.norm(e.q() - p.q_goal)
                frames.append(r.render(e.data, cam, spheres=goal, text=[
                    f"scene {sid} problem {k}  {planner_name}", f"step {e.steps}/{config.max_steps}",
                    f"|q - q_goal| = {err:.3f} rad {extra}"]))
            row = ex.run(episode, planner, on_step=shoot)
            shoot(ex, f"[{row['status']}{', collision' if row['collision'] else ''}]")
            frames += [frames[-1]] * (fps - 1)
    return write_video(out, frames, fps)


def render_nav(scenes: str | Path, problems: list[tuple[int, int]], planner_name: str, out: str | Path,
               config=None, view: str = "top", size: tuple[int, int] = (320, 240), fps: int = 20) -> Path:
    """The closed-loop navigation of each chosen problem (``view``: top or perspective), with the
    target, the recent path and the step count overlaid, then its end held for a second."""
    from harness.envs.nav_env import render_nav as frame
    from harness.nav.dataset import load_episodes
    from harness.nav.execute import NavConfig, NavExecutor
    from harness.nav.planners import resolve_nav_planner
    from harness.nav.robot import NavModel

    check_video_path(out)
    config = config or NavConfig()
    planner = resolve_nav_planner(planner_name)
    frames: list[np.ndarray] = []
    for sid, k in problems:
        episode = load_episodes(scenes, sid, [k])[0]
        ex = NavExecutor(NavModel.build(episode.scene, config.physics_steps), config)
        with Renderer(ex.nav.model, *size) as r:
            row = ex.run(episode, planner, on_step=lambda e: frames.append(frame(r, e, view)))
            last = frame(r, ex, view)
            frames += [overlay_text(last, [f"scene {sid} problem {k}  {planner_name}",
                                           f"[{row['status']}{', collision' if row['collision'] else ''}]"])] * fps
    return write_video(out, frames, fps)
