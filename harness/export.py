"""``harness export-scene``: one benchmark scene as a self-contained MJCF folder.

    OUT/scene.xml     the composed model (hand or arm from the gymnasium-robotics wheel,
                      this project's stage or table, the object or obstacles), with the state
                      to look at as keyframes. It is the model before a protocol's physics:
                      a grasp protocol's damping, masses, gains and options are applied by the
                      evaluator to a copy of it (harness.grasp.physics), so pressing play in
                      the viewer runs the model's own dynamics, not the protocol's
    OUT/assets/       every mesh file it reads, copied, so the folder can move

    python -m mujoco.viewer --mjcf OUT/scene.xml

A grasp row's keyframe ``grasp`` is the state its push test starts in under the chosen
protocol (the hand at the grasp, the joints and position targets of the protocol's
closing). A clutter problem's keyframes ``start`` and ``goal`` put the arm at its start and
goal joints (servo targets equal); a site ``goal`` marks the goal position of the end
effector. Markers and lights change nothing of the physics.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import mujoco
import numpy as np

VIEWER = "python -m mujoco.viewer --mjcf {}"


def _write(spec: mujoco.MjSpec, out: Path) -> Path:
    """Copy the spec's mesh files into ``out/assets`` and write ``out/scene.xml``."""
    out.mkdir(parents=True, exist_ok=True)
    assets = out / "assets"
    assets.mkdir(exist_ok=True)
    base = Path(spec.modelfiledir or ".") / (spec.meshdir or "")
    for i, mesh in enumerate(spec.meshes):
        if not mesh.file:
            continue
        src = Path(mesh.file) if Path(mesh.file).is_absolute() else base / mesh.file
        dst = assets / f"{i:03d}_{src.name}"
        shutil.copyfile(src, dst)
        mesh.file = str(dst.resolve())
    spec.meshdir = ""
    # MuJoCo writes the files it can open; the folder then gets paths relative to itself.
    xml = _full_precision_keys(spec, spec.to_xml().replace(str(assets.resolve()) + "/", "assets/"))
    path = out / "scene.xml"
    path.write_text(xml)
    return path


def _full_precision_keys(spec: mujoco.MjSpec, xml: str) -> str:
    """``xml`` with each keyframe's vectors written to 17 digits: MuJoCo writes 6, which moves
    a link of the exported arm by microns from the state it was exported in."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    for el in root.iter("key"):
        key = spec.key(el.get("name"))
        for attr in ("qpos", "qvel", "act", "ctrl", "mpos", "mquat"):
            if el.get(attr) is not None:
                el.set(attr, " ".join(f"{float(v):.17g}" for v in np.asarray(getattr(key, attr)).ravel()))
    return ET.tostring(root, encoding="unicode") + "\n"


def export_grasp(grasps: str | Path, row: int, out: str | Path, protocol, hand: str | None = None) -> Path:
    from harness.contract import InputError, load_grasp_file, validate_grasp
    from harness.grasp.squeeze import closing, start_targets
    from harness.sim.hands import get_hand
    from harness.sim.objects import resolve_object
    from harness.sim.scene import compose_grasp_spec, scene_from_model

    gf = load_grasp_file(grasps)
    if not 0 <= row < len(gf.qpos):
        raise InputError(f"row {row} is not in {grasps} ({len(gf.qpos)} rows)")
    spec_h = get_hand(hand or gf.hand or "shadow")
    q = gf.qpos[row]
    err = validate_grasp(spec_h, q)
    if err:
        raise InputError(f"row {row}: {err}")
    obj = resolve_object(gf.objects[row], gf.scales[row])
    spec = compose_grasp_spec(spec_h, obj)
    m = spec.compile()
    scene = scene_from_model(spec_h, obj, m)
    d = mujoco.MjData(m)
    scene.set_grasp(d, q)
    plan = closing(scene, d, q, protocol)
    scene.set_grasp(d, q, joints=plan.start, targets=start_targets(plan, protocol))
    spec.add_key(name="grasp", qpos=d.qpos.tolist(), mpos=d.mocap_pos.ravel().tolist(),
                 mquat=d.mocap_quat.ravel().tolist(), ctrl=d.ctrl.tolist())
    return _write(spec, Path(out))


def export_clutter(scenes: str | Path, scene_id: int, problem: int, out: str | Path) -> Path:
    from harness.arm.dataset import DatasetError, load_problems, load_scene
    from harness.arm.execute import ExecConfig
    from harness.arm.scene import ArmModel

    scene, _ = load_scene(scenes, scene_id)
    problems = load_problems(scenes, scene_id)
    if not 0 <= problem < len(problems):
        raise DatasetError(f"scene {scene_id} has no problem {problem} ({len(problems)} problems)")
    p = problems[problem]
    spec = ArmModel.spec_for(scene)
    spec.worldbody.add_site(name="goal", pos=list(p.goal_pose[:3]), size=[0.02, 0, 0], rgba=[0.1, 0.9, 0.2, 0.6])
    m = spec.compile()
    arm = ArmModel.from_model(scene, m)
    fingers = ExecConfig().fingers
    for name, q in (("start", p.q_start), ("goal", p.q_goal)):
        qpos = m.qpos0.copy()
        qpos[arm.arm_qpos], qpos[arm.finger_qpos] = q, fingers
        ctrl = np.zeros(m.nu)
        ctrl[arm.arm_act], ctrl[arm.finger_act] = q, fingers
        spec.add_key(name=name, qpos=qpos.tolist(), ctrl=ctrl.tolist())
    return _write(spec, Path(out))
