"""Grasp metrics against independent references and hand-computed rows."""

import json

import numpy as np
import pytest
import trimesh
from conftest import write_grasps
from scipy.spatial.transform import Rotation

from harness.arm.evaluate import summarize as summarize_plans
from harness.arm.execute import ExecConfig
from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.metrics import summarize
from harness.grasp.protocol import get_protocol
from harness.grasp.push_test import push_test
from harness.grasp.synth import GraspSynth, synthesize
from harness.sim.hands import SHADOW, get_hand
from harness.sim.objects import builtin_objects, resolve_object
from harness.sim.scene import scene_for
from harness.sim.transforms import matrix_to_rot6d, rot6d_to_matrix

STRICT = get_protocol("strict")


def test_rot6d_holds_the_first_two_columns():
    R = Rotation.from_euler("zyx", [90, 30, -20], degrees=True).as_matrix()  # scipy: an independent rotation
    assert not np.allclose(R, R.T)  # rows and columns differ
    assert np.allclose(matrix_to_rot6d(R), np.concatenate([R[:, 0], R[:, 1]]))
    assert not np.allclose(matrix_to_rot6d(R), np.concatenate([R[0], R[1]]))
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    assert np.allclose(matrix_to_rot6d(quarter), [0, 1, 0, -1, 0, 0])
    assert np.allclose(rot6d_to_matrix([0, 1, 0, -1, 0, 0]), quarter)
    assert np.allclose(rot6d_to_matrix(matrix_to_rot6d(R)), R)


def _row(i, obj, status, pen, sigma, joints, self_pen, links, coupling):
    return {"index": i, "object": obj, "status": status, "penetration_mm": pen, "sigma_level": sigma,
            "joints": joints, "self_penetration_mm": self_pen, "contact_links": links, "coupling_rad": coupling}


def test_grasp_summary_matches_hand_computed_rows():
    rows = [
        _row(0, "a", "success", 1.0, 0.5, [0.0, 1.0], 0.0, 5, 0.0),
        _row(1, "a", "success", 12.0, 1.5, [0.2, 1.4], 2.0, 7, 0.1),
        _row(2, "a", "fail", 3.0, 0.8, [0.5, 0.5], 1.0, 3, 0.0),
        _row(3, "b", "success", 2.0, 2.5, [0.1, 0.1], 0.5, 6, 0.2),
        _row(4, "b", "invalid", None, None, None, None, None, None),
        _row(5, "b", "unstable", 4.0, 3.5, [0.3, 0.3], 3.0, 2, 0.0),
    ]
    s = summarize(rows, has_stats=True, max_penetration_mm=10.0)
    approx = lambda d: pytest.approx(d, abs=1e-12)  # noqa: E731
    assert (s["n_grasps"], s["n_invalid"], s["n_unstable"], s["n_success"]) == (6, 1, 1, 3)
    assert s["success_rate"] == approx(3 / 6)
    assert s["success_rate_pen_ok"] == approx(2 / 6)  # row 1 succeeds 12 mm deep
    # within 1 sigma: rows 0 and 2 (one success); 2 sigma: 0, 1, 2 (two); 3 sigma: 0-3 (three)
    assert s["success_rate_within_sigma"] == approx({"1": 1 / 2, "2": 2 / 3, "3": 3 / 4, "all": 3 / 6})
    assert s["share_within_sigma"] == approx({"1": 2 / 6, "2": 3 / 6, "3": 4 / 6})
    assert s["share_success_within_sigma"] == approx({"1": 1 / 6, "2": 2 / 6, "3": 3 / 6, "all": 3 / 6})
    assert s["diversity_rad"] == approx(0.15)  # object a: std [0.1, 0.2]; b has one success
    assert s["penetration_mm_mean"] == approx((1 + 12 + 3 + 2 + 4) / 5)
    assert s["penetration_mm_mean_success"] == approx((1 + 12 + 2) / 3)
    assert s["self_penetration_mm_mean"] == approx((0 + 2 + 1 + 0.5 + 3) / 5)
    assert s["contact_links_mean"] == approx((5 + 7 + 3 + 6 + 2) / 5)
    assert s["coupling_rad_mean"] == approx((0 + 0.1 + 0 + 0.2 + 0) / 5)
    assert s["penetration_cap_mm"] == 10.0
    assert s["success_rate_pen_3mm"] == approx(2 / 6)  # rows 0 (1 mm) and 3 (2 mm)
    assert s["per_object"]["a"] == approx({"n_grasps": 3, "n_success": 2, "success_rate": 2 / 3,
                                           "success_rate_pen_ok": 1 / 3, "penetration_mm_mean": 16 / 3,
                                           "self_penetration_mm_mean": 1.0, "contact_links_mean": 5.0,
                                           "diversity_rad": 0.15})
    assert s["per_object"]["b"] == {"n_grasps": 3, "n_success": 1, "success_rate": pytest.approx(1 / 3),
                                    "success_rate_pen_ok": pytest.approx(1 / 3), "penetration_mm_mean": 3.0,
                                    "self_penetration_mm_mean": 1.75, "contact_links_mean": 4.0,
                                    "diversity_rad": None}
    none = summarize(rows, has_stats=False, max_penetration_mm=10.0)
    assert none["success_rate_within_sigma"] == {"1": None, "2": None, "3": None, "all": 0.5}


def test_plan_summary_matches_hand_computed_rows():
    def row(sid, k, status, steps, coll, selfc, pen, force, path, ee, think):
        return {"index": f"{sid:04d}/{k:03d}", "scene_id": sid, "problem": k, "status": status, "steps": steps,
                "collision": coll, "self_collision": selfc, "max_penetration_mm": pen, "max_contact_force_n": force,
                "path_length_rad": path, "final_ee_position_error_mm": ee, "planning_time_ms_per_step": think}

    rows = [row(0, 0, "reached", 40, False, False, 0.0, 0.0, 2.0, 40.0, 0.01),
            row(0, 1, "reached", 60, True, True, 0.5, 20.0, 3.0, 50.0, 0.02),
            row(1, 0, "timeout", 300, True, False, 2.0, 100.0, 4.0, 200.0, 0.03),
            row(1, 1, "invalid", 300, True, False, 1.0, 10.0, 0.5, 300.0, 0.5),
            row(1, 2, "unstable", 300, False, False, None, None, 1.0, None, 0.04)]
    s = summarize_plans(rows, ExecConfig())
    approx = lambda d: pytest.approx(d, abs=1e-12)  # noqa: E731
    assert (s["n_problems"], s["n_invalid"], s["n_unstable"]) == (5, 1, 1)
    assert s["success_rate"] == approx(1 / 5)  # reached without a collision: row 0 only
    assert s["reach_rate"] == approx(2 / 5)
    assert s["collision_rate"] == approx(3 / 5)  # the invalid episode's contact counts too
    assert s["penetrating_collision_rate"] == approx(3 / 5)  # rows 1, 2, 3 went deeper than 0
    assert s["self_collision_rate"] == approx(1 / 5)
    assert s["mean_steps"] == approx((40 + 60 + 300 * 3) / 5)  # not reached counts as 300
    assert s["max_penetration_mm"] == 2.0 and s["mean_penetration_mm"] == approx(3.5 / 4)
    assert s["max_contact_force_n"] == 100.0 and s["mean_contact_force_n"] == approx(130 / 4)
    assert s["mean_path_length_rad"] == approx(3.0) and s["mean_path_length_rad_reached"] == approx(2.5)
    assert s["final_ee_position_error_mm"] == approx(290 / 3)
    assert s["planning_time_ms_per_step"] == approx(0.02)
    assert s["per_scene"]["0"] == approx({"n_problems": 2, "success_rate": 0.5, "reach_rate": 1.0,
                                          "collision_rate": 0.5, "self_collision_rate": 0.5,
                                          "penetrating_collision_rate": 0.5, "mean_steps": 50.0})
    assert s["per_scene"]["1"] == approx({"n_problems": 3, "success_rate": 0.0, "reach_rate": 0.0,
                                          "collision_rate": 2 / 3, "self_collision_rate": 0.0,
                                          "penetrating_collision_rate": 2 / 3, "mean_steps": 300.0})


@pytest.mark.parametrize("obj", ["box_00", "cylinder_01", "convex_00"])
def test_penetration_matches_trimesh_signed_distance(obj):
    """Our depth of the hand's surface points against trimesh's exact signed distance to the
    object's mesh, on hands pushed into the object by 0 to 2 cm."""
    scene, data = scene_for(SHADOW, obj)
    (part,) = builtin_objects()[obj].parts
    mesh = part.trimesh()
    synth = GraspSynth(scene, STRICT)
    rng = np.random.default_rng(3)
    depths = []
    for shift in (0.0, 0.9, 0.85, 0.8, 0.75):
        g = None
        while g is None:
            g = synth.candidate(rng)
        if shift:
            g[:3] *= shift  # the root moves toward the object's centre
        scene.set_grasp(data, g)
        ours = scene.penetration_mm(data)
        pts = scene.hand_points(data)
        near = np.all((pts > mesh.bounds[0] - 0.01) & (pts < mesh.bounds[1] + 0.01), axis=1)
        ref = max(0.0, float(trimesh.proximity.signed_distance(mesh, pts[near]).max(initial=-1.0))) * 1000
        assert ours == pytest.approx(ref, abs=1.0), (shift, ours, ref)
        depths.append(ours)
    assert sum(d > 2.0 for d in depths) >= 3 and max(depths) > 5.0  # real penetration, not only contact


@pytest.fixture(scope="module")
def twisting(tmp_path_factory):
    out = tmp_path_factory.mktemp("twist") / "convex_03.npz"
    synthesize(["convex_03"], 10, out, progress=False)
    return load_grasp_file(out)


def test_dexgraspbench_preset_fails_a_grasp_that_twists_out(twisting):
    scene, _ = scene_for(SHADOW, "convex_03")
    dex, no_angle = get_protocol("dexgraspbench"), get_protocol("dexgraspbench", max_rotation_deg=None)
    held = twisted = 0
    for q in twisting.qpos:
        row = push_test(scene, q, dex)
        if row["error"]:  # a pre-grasp fail or a blow-up: neither holds nor twists
            continue
        turn, shift = max(row["rotation_deg"].values()), max(row["displacement_mm"].values())
        if row["status"] == "success":
            held += 1
            assert turn < 15.0 and shift < 50.0
        elif shift < 50.0:  # failed on rotation alone: it passes when rotation is not checked
            assert turn > 15.0
            assert push_test(scene, q, no_angle)["status"] == "success"
            twisted += 1
    assert held and twisted


def test_over_closed_grasps_fail_the_penetration_cap(known_good, tmp_path):
    """Known-bad grasps not made by the data engine: the engine's grasps with every closing
    joint driven 0.4 rad further, and a Panda gripper closed to 0 through a box."""
    gf = load_grasp_file(known_good)
    hand = get_hand("shadow")
    lim = SHADOW.joint_limits
    q = np.array(gf.qpos)
    q[:, 9:] = np.clip(q[:, 9:] + 0.4 * np.asarray(hand.close_direction), lim[:, 0], lim[:, 1])
    f = write_grasps(tmp_path / "over.npz", q, gf.objects, "shadow")
    s = evaluate_file(f, tmp_path / "over", STRICT, progress=False)
    rows = [json.loads(x) for x in (tmp_path / "over" / "grasps.jsonl").read_text().splitlines()]
    assert s["success_rate_pen_ok"] == 0.0 and min(r["penetration_mm"] for r in rows) > 10.0
    gripper = get_hand("panda-gripper")
    R = np.diag([1.0, -1.0, -1.0])
    crush = np.concatenate([-R @ np.array(gripper.palm_point), matrix_to_rot6d(R), [0.0, 0.0]])
    f = write_grasps(tmp_path / "crush.npz", [crush], ["box_00"], "panda-gripper")
    s = evaluate_file(f, tmp_path / "crush", STRICT, progress=False)
    assert s["penetration_mm_mean"] > 15.0 and s["success_rate_pen_ok"] == 0.0


def test_a_protocol_model_is_the_model_compiled_with_its_mass():
    """Mass, inertia and MuJoCo's derived constants of the protocol's copy against a model
    compiled from a spec whose density gives the same mass."""
    import dataclasses

    from harness.grasp.physics import protocol_model
    from harness.sim.scene import add_object

    scene, _ = scene_for(SHADOW, "box_04")
    m, _ = protocol_model(scene, get_protocol("dexgraspbench"))
    obj = builtin_objects()["box_04"]
    spec = scene.hand.build()
    add_object(spec, dataclasses.replace(obj, density=obj.density * 0.03 / scene.object_mass))
    ref = spec.compile()
    b = ref.body("object").id
    assert m.body_mass[scene.object_body] == pytest.approx(0.03)
    for field in ("body_mass", "body_inertia", "body_invweight0"):
        assert np.allclose(getattr(m, field)[scene.object_body], getattr(ref, field)[b], rtol=1e-9), field


def test_displacement_point_and_force_point_against_the_closed_form():
    """A free hammer-like union (its centre of mass 29 mm from its body origin), the hand 1 m
    away, pushed by m * a for t seconds: its centre of mass moves a t^2 / 2 wherever the force
    acts (no gravity, no damping, no contact); its body origin moves the same only when the
    force acts at the centre of mass, which turns nothing."""
    scene, _ = scene_for(SHADOW, "union_06")
    q = np.concatenate([[1.0, 0.0, 0.0], [1, 0, 0, 0, 1, 0], np.zeros(24)])
    base = dict(directions=("+x",), squeeze_rad=0.0, settle_s=0.0, displacement="end", check_settle=False)
    t, a = STRICT.push_s, STRICT.accel
    expected_mm = 1000 * a * t**2 / 2
    at = {}
    for force_at in ("com", "origin"):
        for measure_at in ("com", "origin"):
            p = get_protocol("strict", force_at=force_at, measure_at=measure_at, **base)
            at[force_at, measure_at] = push_test(scene, q, p)["displacement_mm"]["+x"]
    assert at["com", "com"] == pytest.approx(expected_mm, rel=1e-3)
    assert at["origin", "com"] == pytest.approx(expected_mm, rel=1e-3)
    assert at["com", "origin"] == pytest.approx(expected_mm, rel=1e-3)
    assert abs(at["origin", "origin"] - expected_mm) > 1.0  # the off-centre force turns the object


def test_copy_plays_the_nearest_training_objects_grasps_unchanged(known_good, tmp_path):
    from harness.grasp.copy import copy_grasps, descriptor

    # A mesh of box_00 turned 90 degrees about z: the same extents, so box_00 is its neighbour.
    part = builtin_objects()["box_00"].parts[0]
    mesh = part.trimesh().apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1]))
    mesh.export(tmp_path / "turned_box.stl")
    assert np.allclose(descriptor(builtin_objects()["box_00"]), descriptor(resolve_object(str(tmp_path / "turned_box.stl"))),
                       atol=2e-3)
    rep = copy_grasps(known_good, [str(tmp_path / "turned_box.stl"), "union_03"], 5, tmp_path / "copy.npz")
    assert rep["neighbours"] == {str(tmp_path / "turned_box.stl"): "box_00", "union_03": "union_03"}
    gf, train = load_grasp_file(tmp_path / "copy.npz"), load_grasp_file(known_good)
    pool = {o: [tuple(q) for q, oo in zip(train.qpos, train.objects) if oo == o] for o in ("box_00", "union_03")}
    assert len(gf.qpos) == 10 and all(tuple(q) in pool["box_00"] for q in gf.qpos[:5])  # unchanged vectors
    s = evaluate_file(tmp_path / "copy.npz", tmp_path / "ev", STRICT, progress=False)
    assert s["n_grasps"] == 10 and s["n_invalid"] == 0
    # a union copied onto itself is the engine's own grasps: they all hold
    assert s["per_object"]["union_03"]["success_rate"] == 1.0
