"""grasp-import and grasp-export: each format's conventions against a hand built in that
convention, round trips, the joint-limit policy, and an import scored end to end."""

import functools
import json

import mujoco
import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from harness.cli import main
from harness.contract import load_grasp_file
from harness.formats.conventions import scenediffuser_rot6d_to_matrix
from harness.formats.importer import import_grasps
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.sim import assets
from harness.sim.hands import SHADOW
from harness.sim.scene import scene_for

RNG = np.random.default_rng(7)
LIMITS = SHADOW.joint_limits
TIPS = [f"robot0:C_{f}distal" for f in ("ff", "mf", "rf", "lf", "th")]

# The source conventions, written here from the datasets' own descriptions (shared/FACTS.md):
# which body each rh_ joint turns, and the joints whose axis the rh_ hands turn the other way.
RH_JOINT_BODY = {"rh_WRJ2": "wrist", "rh_WRJ1": "palm", "rh_LFJ5": "lfmetacarpal", "rh_THJ5": "thbase",
                 "rh_THJ4": "thproximal", "rh_THJ3": "thhub", "rh_THJ2": "thmiddle", "rh_THJ1": "thdistal"}
for _f in ("ff", "mf", "rf", "lf"):
    RH_JOINT_BODY.update({f"rh_{_f.upper()}J4": f"{_f}knuckle", f"rh_{_f.upper()}J3": f"{_f}proximal",
                          f"rh_{_f.upper()}J2": f"{_f}middle", f"rh_{_f.upper()}J1": f"{_f}distal"})
RH_FLIPPED_BODIES = ("ffknuckle", "mfknuckle", "thmiddle", "thdistal")
FINGER_ORDER = {"FF": 4, "MF": 4, "RF": 4, "LF": 5, "TH": 5}


def source_hand(root: str, rh: bool) -> mujoco.MjModel:
    """The gymnasium-robotics Shadow Hand rebuilt in a source's convention: its mocap body at the
    palm, the wrist or the forearm (sr_grasp_description's wrist origin), with rh_ joint names and
    axes where ``rh``."""
    spec = mujoco.MjSpec.from_file(str(assets.shadow_hand_xml()))
    mount = spec.body("robot0:hand mount")
    mount.mocap = True
    mount.pos = [0, 0, 0]
    mount.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
    mount.quat = [1, 0, 0, 0]
    spec.body("robot0:forearm").pos = [0, 0, 0]
    spec.body("robot0:wrist").pos = {"palm": [0, 0, 0], "wrist": [0, 0, 0], "forearm": [0, -0.010, 0.213]}[root]
    if root == "palm":
        spec.body("robot0:palm").pos = [0, 0, 0]
    if rh:
        for body in RH_FLIPPED_BODIES:
            joint = spec.body(f"robot0:{body}").joints[0]
            joint.axis = -np.asarray(joint.axis)
            joint.range = [-joint.range[1], -joint.range[0]]
    return spec.compile()


def source_tips(m: mujoco.MjModel, pos, quat, joints: dict) -> np.ndarray:
    """Fingertip positions: an rh_ joint is set on the body it turns."""
    d = mujoco.MjData(m)
    d.mocap_pos[0], d.mocap_quat[0] = pos, quat
    for name, v in joints.items():
        j = m.body_jntadr[m.body(f"robot0:{RH_JOINT_BODY[name]}").id] if name.startswith("rh_") else m.joint(name).id
        d.qpos[m.jnt_qposadr[j]] = v
    mujoco.mj_kinematics(m, d)
    return np.array([d.geom_xpos[m.geom(g).id] for g in TIPS])


def our_tips(g: np.ndarray) -> np.ndarray:
    scene, d = scene_for(SHADOW, "box_00")
    scene.set_grasp(d, g)
    return np.array([d.geom_xpos[scene.model.geom(t).id] for t in TIPS])


def random_joints(rh: bool, wrist: bool) -> dict:
    """Joint values inside this harness's limits, named as the source names them."""
    names = list(SHADOW.joint_names) if wrist else list(SHADOW.joint_names[2:])
    q = {n: RNG.uniform(*LIMITS[SHADOW.joint_names.index(n)]) for n in names}
    if not rh:
        return q
    m = _hand_model()
    out = {}
    for rh_name, body in RH_JOINT_BODY.items():
        ours = m.joint(m.body_jntadr[m.body(f"robot0:{body}").id]).name
        if ours in q:
            out[rh_name] = -q[ours] if body in RH_FLIPPED_BODIES else q[ours]
    return out


@functools.lru_cache(maxsize=1)
def _hand_model() -> mujoco.MjModel:
    return SHADOW.build().compile()


def rh_vector(joints: dict, fingers: str) -> list[float]:
    return [joints[f"rh_{f}J{k}"] for f in fingers.split() for k in range(FINGER_ORDER[f], 0, -1)]


def random_pose():
    return RNG.uniform(-0.15, 0.15, 3), Rotation.random(random_state=int(RNG.integers(1 << 30)))


def box_pieces(folder, n=2):
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        trimesh.creation.box(extents=[0.03, 0.04, 0.05]).apply_translation([0.03 * k, 0, 0]).export(
            folder / f"convex_piece_{k:03d}.obj")
    return folder


def imported(fmt, src, tmp_path, **kw):
    out = tmp_path / f"{fmt}.npz"
    report = import_grasps(fmt, [str(src)], out, progress=False, **kw)
    return report, load_grasp_file(out)


def test_dexgraspnet_palm_root_and_euler_angles(tmp_path):
    hand = source_hand("palm", rh=False)
    mesh = tmp_path / "meshdata" / "obj-a" / "coacd" / "decomposed.obj"
    mesh.parent.mkdir(parents=True)
    trimesh.creation.box(extents=[0.1, 0.1, 0.1]).export(mesh)
    records, expected = [], []
    for _ in range(3):
        t, R = random_pose()
        rx, ry, rz = R.as_euler("xyz")
        joints = random_joints(rh=False, wrist=False)
        records.append({"qpos": {"WRJTx": t[0], "WRJTy": t[1], "WRJTz": t[2], "WRJRx": rx, "WRJRy": ry, "WRJRz": rz,
                                 **joints}, "scale": 0.08})
        quat = np.empty(4)
        mujoco.mju_euler2Quat(quat, np.array([rx, ry, rz]), "XYZ")  # MuJoCo's own static-axes xyz
        expected.append(source_tips(hand, t, quat, joints))
    (tmp_path / "dataset").mkdir()
    np.save(tmp_path / "dataset" / "obj-a.npy", np.array(records, dtype=object), allow_pickle=True)
    report, gf = imported("dexgraspnet", tmp_path / "dataset", tmp_path)
    assert report["n_converted"] == 3 and gf.objects[0] == str(mesh) and gf.scales == [0.08] * 3
    for g, tips in zip(gf.qpos, expected):
        assert np.abs(our_tips(g) - tips).max() < 1e-3
        assert g[9] == g[10] == 0.0  # no wrist joints


@pytest.mark.parametrize("fmt", ["multidex", "multidex-ur"])
def test_multidex_forearm_root_rh_signs_and_rot6d(tmp_path, fmt):
    hand = source_hand("forearm", rh=True)
    (tmp_path / "objects" / "contactdb" / "cube").mkdir(parents=True)
    trimesh.creation.box(extents=[0.05] * 3).export(tmp_path / "objects" / "contactdb" / "cube" / "cube.stl")
    meta, expected = [], []
    for _ in range(3):
        t, R = random_pose()
        joints = random_joints(rh=True, wrist=True)
        q = rh_vector(joints, "FF MF RF LF TH")
        if fmt == "multidex":  # columns neither unit nor orthogonal, as in the data
            r6 = _unorthonormal(R.as_matrix())
            meta.append((torch.tensor(np.concatenate([t, r6, [joints["rh_WRJ2"], joints["rh_WRJ1"]], q])),
                         "contactdb+cube", "shadowhand"))
            expected.append(source_tips(hand, t, R.as_quat(scalar_first=True), joints))
        else:  # the object rotated by M, the hand unrotated in that frame
            M = R.as_matrix()
            meta.append((torch.tensor(np.concatenate([t, [1, 0, 0, 0, 1, 0], [joints["rh_WRJ2"], joints["rh_WRJ1"]], q])),
                         torch.tensor(M), "contactdb+cube"))
            expected.append(source_tips(hand, t, [1, 0, 0, 0], joints) @ M)  # back to the object's frame: M^T p
    if fmt == "multidex":
        meta.append((torch.zeros(33), "contactdb+cube", "allegro"))
    else:
        meta.append((meta[0][0], torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)), "contactdb+cube"))
    torch.save({"info": {}, "metadata": meta}, tmp_path / "shadowhand.pt")
    report, gf = imported(fmt, tmp_path / "shadowhand.pt", tmp_path, meshes=tmp_path / "objects")
    if fmt == "multidex":
        assert report["n_rows"] == 3 and report["n_unconverted"] == 0 and report["skipped"] == {"rows of robot allegro": 1}
    else:  # a reflection is no object rotation
        assert report["n_rows"] == 4 and gf.import_errors[3].startswith("object_rot_mat is not a rotation")
    for g, tips in zip(gf.qpos, expected):
        assert np.abs(our_tips(g) - tips).max() < 1e-3


def _unorthonormal(R: np.ndarray) -> np.ndarray:
    """Columns a, b of lengths 2 and 1.5, 30 degrees from R's first two, placed symmetrically
    about their bisector: SceneDiffuser's rule gives R back, Gram-Schmidt would keep a."""
    bis, perp = (R[:, 0] + R[:, 1]) / np.sqrt(2), (R[:, 0] - R[:, 1]) / np.sqrt(2)
    phi = np.radians(45 - 30)
    return np.concatenate([2.0 * (bis * np.cos(phi) + perp * np.sin(phi)), 1.5 * (bis * np.cos(phi) - perp * np.sin(phi))])


def test_multidex_rot6d_is_orthonormalised_symmetrically_not_by_gram_schmidt():
    a, b = np.array([2.0, 0.1, 0.0]), np.array([0.3, 1.5, 0.2])  # 2 and 1.5 long, 79 degrees apart
    R = scenediffuser_rot6d_to_matrix(np.concatenate([a, b]))
    x, y = R[:, 0], R[:, 1]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
    ah, bh = a / np.linalg.norm(a), b / np.linalg.norm(b)
    bis = (ah + bh) / np.linalg.norm(ah + bh)
    assert np.allclose((x + y) / np.linalg.norm(x + y), bis)  # the bisector is kept
    assert np.isclose(np.arccos(x @ ah), np.arccos(y @ bh))  # each column moves by half the error
    assert np.degrees(np.arccos(x @ ah)) > 5  # where Gram-Schmidt keeps the first column exactly


def test_dexgraspbench_wrist_root_object_pose_and_stages(tmp_path):
    hand = source_hand("wrist", rh=True)
    obj = tmp_path / "assets" / "DGNObj" / "mug"
    box_pieces(obj / "urdf" / "meshes")
    t_obj, R_obj = random_pose()
    obj_pose = np.concatenate([t_obj, R_obj.as_quat(scalar_first=True)])
    expected = {}
    for k in range(2):
        t, R = random_pose()
        stages = {s: random_joints(rh=True, wrist=False) for s in ("pregrasp", "grasp", "squeeze")}
        pose = np.concatenate([t, R.as_quat(scalar_first=True)])
        rec = {"obj_pose": obj_pose, "obj_scale": 0.1, "obj_path": "assets/DGNObj/mug",
               **{f"{s}_qpos": np.concatenate([pose, rh_vector(j, "FF MF RF LF TH")]) for s, j in stages.items()}}
        if k == 1:  # a file that names its joints, in another order
            names = [f"rh_{f}J{n}" for f in "TH LF RF MF FF".split() for n in range(FINGER_ORDER[f], 0, -1)]
            rec["joint_names"] = names
            rec.update({f"{s}_qpos": np.concatenate([pose, [j[n] for n in names]]) for s, j in stages.items()})
        (tmp_path / "graspdata" / "mug" / "scale010_pose000").mkdir(parents=True, exist_ok=True)
        np.save(tmp_path / "graspdata" / "mug" / "scale010_pose000" / f"{k}.npy", rec, allow_pickle=True)
        world = source_tips(hand, t, pose[3:], stages["squeeze"])
        expected[k] = (world - t_obj) @ R_obj.as_matrix()  # world -> object frame
    report, gf = imported("dexgraspbench", tmp_path / "graspdata", tmp_path, meshes=tmp_path / "assets" / "DGNObj",
                          stage="squeeze")
    assert report["n_converted"] == 2 and gf.objects[0] == str(obj / "urdf" / "meshes") and gf.scales == [0.1, 0.1]
    for k, g in enumerate(gf.qpos):
        assert np.abs(our_tips(g) - expected[k]).max() < 1e-3


def test_bodex_palm_root_thumb_first_and_seeds(tmp_path):
    hand = source_hand("palm", rh=True)
    obj = tmp_path / "objects" / "bottle"
    box_pieces(obj / "urdf" / "meshes")
    (obj / "mesh").mkdir()
    t_obj, R_obj = random_pose()
    robot_pose, expected = [], []
    for _ in range(3):
        t, R = random_pose()
        stages = [random_joints(rh=True, wrist=False) for _ in range(3)]
        pose = np.concatenate([t, R.as_quat(scalar_first=True)])
        robot_pose.append([np.concatenate([pose, rh_vector(j, "TH FF MF RF LF")]) for j in stages])
        expected.append((source_tips(hand, t, pose[3:], stages[1]) - t_obj) @ R_obj.as_matrix())
    world_cfg = [{"mesh": {"bottle_scale006": {"scale": [0.06] * 3, "file_path": str(obj / "mesh" / "simplified.obj"),
                                               "pose": np.concatenate([t_obj, R_obj.as_quat(scalar_first=True)])}}}]
    np.save(tmp_path / "bottle_grasp.npy", {"robot_pose": np.asarray(robot_pose)[None], "world_cfg": world_cfg},
            allow_pickle=True)
    report, gf = imported("bodex", tmp_path / "bottle_grasp.npy", tmp_path)
    assert report["n_rows"] == 3 and gf.objects == [str(obj / "urdf" / "meshes")] * 3 and gf.scales == [0.06] * 3
    for g, tips in zip(gf.qpos, expected):
        assert np.abs(our_tips(g) - tips).max() < 1e-3


def _canonical(n, wrist=False):
    rows = []
    for _ in range(n):
        t, R = random_pose()
        q = np.array([RNG.uniform(lo, hi) for lo, hi in LIMITS])
        if not wrist:
            q[:2] = 0.0
        rows.append(np.concatenate([t, R.as_matrix()[:, 0], R.as_matrix()[:, 1], q]))
    return np.array(rows)


@pytest.mark.parametrize("fmt", ["dexgraspnet", "dexgraspbench"])
def test_export_then_import_is_the_identity(tmp_path, fmt):
    mesh = tmp_path / "ring.obj"
    trimesh.creation.annulus(r_min=0.3, r_max=0.6, height=0.4, sections=12).export(mesh)  # CoACD splits it
    q = np.vstack([_canonical(4), _canonical(3, wrist=True)])
    objects = ["box_00"] * 2 + [str(mesh)] * 5
    scales = [1.0, 1.0, 0.06, 0.06, 0.1, 0.1, 0.1]
    src = tmp_path / "canonical.npz"
    np.savez(src, qpos=q, object=np.array(objects), object_scale=np.array(scales), hand=np.asarray("shadow"))
    assert main(["grasp-export", "--format", fmt, str(src), "--out", str(tmp_path / "out")]) == 0
    sub = "dataset" if fmt == "dexgraspnet" else "graspdata"
    report, gf = imported(fmt, tmp_path / "out" / sub, tmp_path)
    assert report["n_rows"] == 7 and report["n_clamped"] == 0
    back = {(round(s, 9), tuple(np.round(g[9 + 2:], 9))): g for g, s in zip(gf.qpos, gf.scales)}
    for g, s in zip(q, scales):
        mine = back[(round(s, 9), tuple(np.round(g[9 + 2:], 9)))]
        if g[9] == g[10] == 0.0:
            assert np.abs(mine - g).max() < 1e-9  # the identity
        else:  # the wrist folded into the root: every link where it was
            assert mine[9] == mine[10] == 0.0 and np.abs(our_tips(mine) - our_tips(g)).max() < 1e-9
    exported = load_grasp_file(tmp_path / f"{fmt}.npz")
    ring = [o for o in exported.objects if "ring" in o][0]
    from harness.sim.objects import load_mesh_object

    a, b = load_mesh_object(ring, 0.1), load_mesh_object(str(mesh), 0.1)
    assert len(a.parts) == len(b.parts) > 1  # the object's convex pieces travel as they are
    assert np.allclose(sorted(p.vertices.sum() for p in a.parts), sorted(p.vertices.sum() for p in b.parts), atol=1e-6)


def _dgn_dir(tmp_path, rows):
    """A DexGraspNet directory: two pieces (an L of boxes, one ``o`` each), ``rows`` as given."""
    mesh = tmp_path / "meshdata" / "ell" / "coacd" / "decomposed.obj"
    mesh.parent.mkdir(parents=True)
    pieces = [trimesh.creation.box(extents=[0.6, 0.2, 0.2]).apply_translation([0.2, 0, 0]),
              trimesh.creation.box(extents=[0.2, 0.6, 0.2]).apply_translation([0, 0.2, 0])]
    from harness.formats.dexgraspnet import write_object

    write_object(pieces, mesh.parent.parent)
    (tmp_path / "dataset").mkdir()
    np.save(tmp_path / "dataset" / "ell.npy", np.array(rows, dtype=object), allow_pickle=True)
    return tmp_path / "dataset"


def test_joint_limit_policy_clamps_within_the_tolerance_and_names_the_rest(tmp_path, capsys, monkeypatch):
    from harness.formats.dexgraspnet import _record

    g = _canonical(1)[0]
    g[9:] = np.clip(g[9:], LIMITS[:, 0] + 0.01, LIMITS[:, 1] - 0.01)
    base = _record(g, 0.08)
    rfj3 = dict(base, qpos=dict(base["qpos"], **{"robot0:RFJ3": 0.400}))  # 0.051 past +0.349
    thj0 = dict(base, qpos=dict(base["qpos"], **{"robot0:THJ0": 0.5}))  # 0.5 past 0
    broken = {"qpos": {"WRJTx": 0.0}, "scale": 0.08}
    src = _dgn_dir(tmp_path, [base, rfj3, thj0, broken])
    import coacd

    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: pytest.fail("the file's own pieces need no CoACD"))
    out = tmp_path / "imp.npz"
    assert main(["grasp-import", "--format", "dexgraspnet", str(src), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "ell.npy row 2: joint robot0:THJ0 = 0.5 is 0.5 rad outside" in err and "ell.npy row 3: missing key" in err
    gf = load_grasp_file(out)
    k = SHADOW.joint_names.index("robot0:RFJ3")
    assert gf.qpos[1][9 + k] == LIMITS[k, 1] and np.isclose(gf.clamped_rad[1], 0.400 - LIMITS[k, 1])
    assert gf.clamped_rad[0] == 0.0 and gf.import_errors[3].startswith("missing key")
    s = evaluate_file(out, tmp_path / "ev", get_protocol(), progress=False)
    rows = [json.loads(x) for x in (tmp_path / "ev" / "grasps.jsonl").read_text().splitlines()]
    assert [r["status"] == "invalid" for r in rows] == [False, False, True, True]
    assert "robot0:THJ0" in rows[2]["error"] and rows[3]["error"].startswith("import: missing key")
    assert s["n_clamped"] == 1 and np.isclose(s["clamped_rad_max"], 0.051, atol=1e-6)
    assert all(r["contact_num"] is not None and "q1" in r for r in rows[:2])
    strict = import_grasps("dexgraspnet", [str(src)], tmp_path / "strict.npz", tolerance_rad=0.0, progress=False)
    assert strict["n_beyond_tolerance"] == 2 and strict["n_clamped"] == 0
    assert main(["grasp-import", "--format", "multidex", str(src), "--out", str(out)]) == 2  # needs --meshes
    assert "needs --meshes DIR" in capsys.readouterr().err
