import numpy as np
import pytest
import trimesh
from conftest import write_grasps

from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.results import ResumeMismatch
from harness.sim.hands import SHADOW
from harness.sim.objects import builtin_objects, builtin_split, cache_dir, load_mesh_object
from harness.sim.scene import scene_for


def test_builtin_splits_are_disjoint_with_300_training_objects_in_10_families():
    split = builtin_split()
    family = lambda names: {n.rsplit("_", 1)[0] for n in names}  # noqa: E731
    assert len(split["train"]) >= 300 and len(family(split["train"])) >= 10
    assert len(split["test"]) == 10 and len(split["train48"]) == 48 and set(split["train48"]) <= set(split["train"])
    groups = [set(split[k]) for k in ("train", "val", "test", "novel")]
    assert sum(map(len, groups)) == len(set().union(*groups))  # pairwise disjoint
    assert set(split["all"]) == groups[0] | groups[1] | groups[2]
    assert family(split["val"]) <= family(split["train"])  # carved from the training families
    assert "scaled" not in family(split["val"])  # a resized training object cannot validate
    assert not family(split["novel"]) & family(split["all"])  # no novel family is trained on
    assert len(split["novel"]) >= 20 and len(family(split["novel"])) >= 6
    assert set(split["novel"]) <= set(builtin_objects())


@pytest.mark.slow  # 36 s of ICP; the split is fixed in code, so this changes only with the objects or the distance
def test_novel_objects_are_farther_from_training_than_the_test_objects():
    """The split's definition, on the shipped distance (Chamfer after aligning principal axes):
    every novel object is farther from every training object than the 90th percentile of the
    test objects' nearest-training distances."""
    from harness.sim.shape_distance import ShapeCloud, nearest, novel_threshold_mm

    objs, split = builtin_objects(), builtin_split()
    train = [ShapeCloud.of(objs[n]) for n in split["train"]]
    bar = novel_threshold_mm([nearest(ShapeCloud.of(objs[n]), train)[1] for n in split["test"]])
    assert 1.0 < bar < 10.0
    novel = {n: nearest(ShapeCloud.of(objs[n]), train) for n in split["novel"]}
    assert min(d for _, d in novel.values()) > bar, {n: v for n, v in novel.items() if v[1] <= bar}


def test_shape_distance_matches_exact_surface_distances_and_ignores_pose():
    """Against trimesh's exact point-to-surface distances, on the same query points, for two
    boxes whose principal axes are theirs."""
    from harness.sim.objects import ObjectAsset, Part
    from harness.sim.shape_distance import ShapeCloud, aligned_chamfer_mm, nearest

    box = ObjectAsset("box", (Part("box", (0.03, 0.02, 0.015)),))
    moved = ObjectAsset("moved", (Part("box", (0.03, 0.02, 0.015), (0.01, -0.02, 0.005), (0.5, 0.5, 0.5, 0.5)),))
    longer = ObjectAsset("longer", (Part("box", (0.045, 0.02, 0.015)),))
    ball = ObjectAsset("ball", (Part("sphere", (0.025,)),))
    a, b, c, d = map(ShapeCloud.of, (box, moved, longer, ball))
    got, signs = aligned_chamfer_mm(a, c)
    assert np.allclose(a.reference.mean(0), 0) and np.allclose(c.reference.mean(0), 0)  # both centred at the origin
    exact = 1e3 * 0.5 * (trimesh.proximity.closest_point(longer.parts[0].trimesh(), a.query * signs)[1].mean()
                         + trimesh.proximity.closest_point(box.parts[0].trimesh(), c.query * signs)[1].mean())
    assert exact > 2.0 and 0 <= got - exact < 0.5, (got, exact)  # the reference cloud's spacing: under 0.5 mm
    assert aligned_chamfer_mm(a, b)[0] < 1.0  # the same box elsewhere, turned
    assert nearest(a, [d, c, b])[0] == "moved" and aligned_chamfer_mm(a, d)[0] > got


def test_point_cloud_lies_on_the_surface_with_normals():
    for name in ("box_00", "union_03", "convex_02", "sphere_01", "revolve_03", "compound_05", "plate_07",
                 "bowl_01", "torus_00", "stool_01", "frame_00"):
        obj = builtin_objects()[name]
        pts, nrm = obj.point_cloud(2048, seed=0)
        assert pts.shape == nrm.shape == (2048, 3)
        assert np.abs(obj.depth(pts)).max() < 1e-3  # on the boundary of the union
        assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
        inside = obj.depth(pts - 2e-3 * nrm)
        assert (inside > 0).mean() > 0.95  # normals point outward
        p2, _ = obj.point_cloud(2048, seed=0)
        assert np.array_equal(pts, p2)


def test_user_mesh_is_decomposed_cached_and_evaluated(tmp_path, monkeypatch):
    mesh = trimesh.creation.annulus(r_min=0.015, r_max=0.035, height=0.03, sections=24)
    path = tmp_path / "ring.stl"
    mesh.export(path)
    before = set((cache_dir() / "coacd").glob("*.npz"))
    obj = load_mesh_object(path, scale=1.0)
    assert len(obj.parts) >= 3  # a ring is not convex
    assert obj.depth(np.array([[0.0, 0.0, 0.0]]))[0] < 0  # the hole is empty
    assert obj.depth(np.array([[0.025, 0.0, 0.0]]))[0] > 0.005
    assert len(set((cache_dir() / "coacd").glob("*.npz")) - before) == 1
    import coacd

    def no_coacd(*a, **k):
        raise AssertionError("CoACD ran again although the parts were cached")

    monkeypatch.setattr(coacd, "run_coacd", no_coacd)
    again = load_mesh_object(path, scale=1.0)
    assert [len(p.vertices) for p in again.parts] == [len(p.vertices) for p in obj.parts]
    monkeypatch.undo()
    q = np.zeros(33)
    q[:3] = [0.0, 0.0, 0.3]
    q[3:9] = [1, 0, 0, 0, 1, 0]
    f = write_grasps(tmp_path / "ring.npz", [q], [str(path)], "shadow")
    s = evaluate_file(f, tmp_path / "ev", get_protocol(), progress=False)
    assert s["n_invalid"] == 0 and s["success_rate"] == 0.0  # a hand 30 cm away holds nothing
    scene, _ = scene_for(SHADOW, str(path))
    trimesh.creation.box(extents=[0.01, 0.01, 0.01]).export(path)  # the file changes on disk
    fresh, _ = scene_for(SHADOW, str(path))
    assert fresh is not scene and fresh.obj.depth(np.array([[0.025, 0.0, 0.0]]))[0] < 0  # no ring wall there now
    with pytest.raises(ResumeMismatch):
        evaluate_file(f, tmp_path / "ev", get_protocol(), progress=False)


def test_data_engine_on_a_directory_of_user_meshes(tmp_path, capsys):
    """grasp-synth on trimesh-made meshes (a box, a capsule in millimetres, a ring) and a broken
    file: the broken one is skipped in one line, and grasp-eval re-scores the rest unchanged."""
    import json

    from harness.cli import main
    from harness.contract import load_grasp_file

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    (trimesh.creation.box(extents=[40, 50, 60])).export(meshes / "box.stl")
    trimesh.creation.capsule(height=40, radius=18).export(meshes / "capsule.obj")
    trimesh.creation.annulus(r_min=15, r_max=35, height=30, sections=24).export(meshes / "ring.stl")
    (meshes / "broken.ply").write_text("not a mesh")
    out = tmp_path / "user.npz"
    args = ["grasp-synth", "--objects", f"{meshes},box_00", "--object-scale", "0.001", "--n-per-object", "6",
            "--out", str(out), "--quiet"]
    assert main(args) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert [x for x in captured.err.splitlines() if "broken.ply" in x] == \
        [x for x in captured.err.splitlines() if x.startswith("grasp-synth: skipping")]
    assert list(report["skipped"]) == [str((meshes / "broken.ply").resolve())]
    gf = load_grasp_file(out)
    named = set(gf.objects)
    assert {str((meshes / n).resolve()) for n in ("box.stl", "capsule.obj", "ring.stl")} & named  # meshes kept grasps
    assert all(s == (0.001 if o.endswith((".stl", ".obj")) else 1.0) for o, s in zip(gf.objects, gf.scales))
    s = evaluate_file(out, tmp_path / "ev", get_protocol(), progress=False)
    assert s["n_grasps"] == report["n_grasps"] > 0 and s["success_rate"] == 1.0  # the engine's verdicts again
    assert main(args) == 0  # a rerun resumes: nothing is redone
    assert json.loads(capsys.readouterr().out)["objects_this_run"] == 0


def test_shipped_pieces_are_kept_and_a_mesh_is_decomposed_once(tmp_path, monkeypatch):
    """An OBJ of convex pieces (one ``o`` each, DexGraspNet's layout) keeps them; only its
    non-convex piece goes through CoACD; a scale multiplies the parts of the one decomposition."""
    import coacd

    from harness.formats.dexgraspnet import write_object
    from harness.sim.meshes import decompose
    from harness.sim.objects import expand_object_refs, is_mesh_ref, resolve_object

    calls = []
    real = coacd.run_coacd
    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: calls.append(1) or real(*a, **k))
    ring = trimesh.creation.annulus(r_min=0.3, r_max=0.6, height=0.3, sections=16).apply_translation([2, 0, 0])
    pieces = [trimesh.creation.box(extents=[1, 1, 1]), trimesh.creation.icosphere(radius=0.5).apply_translation([0, 1, 0]),
              ring]
    path = write_object(pieces, tmp_path / "obj")
    dec = decompose(path)
    assert (dec.n_pieces, dec.n_split, len(calls)) == (3, 1, 1) and len(dec.hulls) > 3
    assert np.allclose(dec.hulls[0], pieces[0].vertices)  # a convex piece as the file gives it
    half, full = resolve_object(str(path), 0.05), resolve_object(str(path), 0.1)
    assert len(calls) == 1 and all(np.allclose(2 * a.vertices, b.vertices) for a, b in zip(half.parts, full.parts))
    stl = tmp_path / "ring.stl"
    ring.export(stl)
    a, b = resolve_object(str(stl), 0.01), resolve_object(str(stl), 0.03)
    assert len(calls) == 2 and all(np.allclose(3 * x.vertices, y.vertices) for x, y in zip(a.parts, b.parts))
    folder = tmp_path / "dgb" / "mug" / "urdf" / "meshes"
    folder.mkdir(parents=True)
    for k, m in enumerate(pieces[:2]):
        m.export(folder / f"convex_piece_{k:03d}.obj")
    assert is_mesh_ref(str(folder)) and not is_mesh_ref("box_00")
    assert len(resolve_object(str(folder), 0.1).parts) == 2 and len(calls) == 2
    assert expand_object_refs(str(folder.parent)) == [str(folder.resolve())]  # urdf/ holds one pieces folder


def test_an_obj_of_open_groups_is_one_surface(tmp_path):
    """Groups that are patches of one surface (not closed) are not pieces: the file goes to CoACD
    whole, so a ring split into two open halves keeps its hole."""
    from harness.sim.meshes import decompose

    ring = trimesh.creation.annulus(r_min=0.015, r_max=0.035, height=0.03, sections=16)
    top = ring.vertices[ring.faces].mean(axis=1)[:, 2] > 0
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in ring.vertices.tolist()]
    for name, faces in (("top", ring.faces[top]), ("bottom", ring.faces[~top])):
        lines += [f"g {name}"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path = tmp_path / "ring.obj"
    path.write_text("\n".join(lines) + "\n")
    dec = decompose(path)
    assert dec.n_pieces == 1 and dec.surface is not None and len(dec.hulls) >= 3
    obj = load_mesh_object(path)
    assert obj.depth(np.array([[0.0, 0.0, 0.0]]))[0] < 0  # the hole is empty
