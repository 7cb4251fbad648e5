"""Property tests on the inputs users hand the harness: grasp files, planner actions and
clutter datasets, arbitrary and corrupt. Each fails in one line (an InputError or
DatasetError, exit code 2), or marks the row or episode invalid, never with a traceback."""

import json
import shutil

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harness.arm.dataset import make_dataset, scene_dir
from harness.arm.execute import InvalidAction, check_action
from harness.cli import main
from harness.contract import InputError, load_grasp_file, validate_grasp
from harness.envs import FrankaClutterEnv
from harness.sim.franka import arm_joint_limits
from harness.sim.hands import get_hand

FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

numbers = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex64]),
    shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=40),
    elements=None,
)
strings = hnp.arrays(dtype=np.dtype("<U8"), shape=hnp.array_shapes(min_dims=0, max_dims=2, max_side=5))
members = st.dictionaries(st.sampled_from(["qpos", "object", "hand", "object_scale", "clamped_rad", "import_error",
                                          "extra"]),
                          st.one_of(numbers, strings), max_size=5)


@FUZZ
@given(arrays=members)
def test_grasp_files_raise_only_input_errors_and_rows_are_judged(tmp_path_factory, arrays):
    path = tmp_path_factory.mktemp("fuzz") / "g.npz"
    np.savez(path, **arrays)
    try:
        gf = load_grasp_file(path)
    except InputError as e:
        assert "\n" not in str(e) and str(path) in str(e)
        return
    hand = get_hand("shadow")
    for q in gf.qpos:
        err = validate_grasp(hand, q)
        assert err is None or (isinstance(err, str) and err and "\n" not in err)


@FUZZ
@given(raw=st.binary(max_size=300))
def test_a_grasp_file_of_random_bytes_exits_2_in_one_line(tmp_path_factory, capsys, raw):
    path = tmp_path_factory.mktemp("fuzz") / "g.npz"
    path.write_bytes(raw)
    assert main(["grasp-eval", str(path), "--out", str(path.parent / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("harness grasp-eval: error:")


def test_a_batch_of_bad_rows_is_all_invalid_with_messages(tmp_path):
    from harness.grasp.evaluate import evaluate_file
    from harness.grasp.protocol import get_protocol

    rng = np.random.default_rng(0)
    q = rng.normal(size=(12, 33)) * 10  # random poses: rot6d never orthonormal
    q[3, 5] = np.nan
    np.savez(tmp_path / "bad.npz", qpos=q, object=np.asarray(["box_00"] * 6 + ["nope"] * 6))
    s = evaluate_file(tmp_path / "bad.npz", tmp_path / "out", get_protocol(), progress=False)
    rows = [json.loads(x) for x in (tmp_path / "out" / "grasps.jsonl").read_text().splitlines()]
    assert s["n_invalid"] == 12 and all(r["status"] == "invalid" and r["error"] for r in rows)


_shapes = hnp.array_shapes(min_dims=0, max_dims=2, max_side=9)
actions = st.one_of(
    hnp.arrays(np.float64, _shapes, elements=st.floats(allow_nan=True, allow_infinity=True) | st.floats(-3, 3)),
    hnp.arrays(np.int32, _shapes, elements=st.integers(-5, 5)),
    hnp.arrays(np.bool_, _shapes),
    st.lists(st.floats(-3, 3), max_size=9),
)


@FUZZ
@given(a=actions)
def test_the_action_check_accepts_or_rejects_without_a_traceback(a):
    lim = arm_joint_limits()
    try:
        out = check_action(a, lim, 1e-6)
    except InvalidAction as e:
        assert str(e) and "\n" not in str(e)
        return
    assert out.shape == (7,) and np.isfinite(out).all()
    assert ((out >= lim[:, 0] - 1e-6) & (out <= lim[:, 1] + 1e-6)).all()


@pytest.fixture(scope="module")
def env():
    e = FrankaClutterEnv(batch_size=(2,))
    yield e
    e.close()


@FUZZ
@given(a=hnp.arrays(dtype=st.sampled_from([np.float64, np.float32]),
                    shape=st.sampled_from([(2, 7), (2, 9), (2, 7, 1), (2, 1), (2, 3, 7)]),
                    elements=st.floats(-4, 4, width=32) | st.just(float("nan"))))
def test_the_env_ends_bad_actions_as_invalid_and_never_raises(env, a):
    td = env.reset()
    td["action"] = torch.as_tensor(a)
    nxt = env.step(td)["next"]
    inv = nxt["invalid"].squeeze(-1)
    assert inv.shape == (2,)
    for i in range(2):
        row = env.result(i)
        if bool(inv[i]):
            assert row["status"] == "invalid" and row["error"] and nxt["reward"][i].item() == 0.0
        else:
            assert row["steps_run"] == 1


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzzds") / "ds"
    make_dataset(root, n_scenes=2, n_test=1, trajectories_per_scene=1, workers=1, progress=False)
    return root


CORRUPTIBLE = ["scene.json", "problems.json", "cloud.npy", "trajectories.npz"]


@FUZZ
@given(name=st.sampled_from(CORRUPTIBLE), cut=st.floats(0, 0.95), junk=st.binary(max_size=64))
def test_corrupt_or_truncated_dataset_files_exit_2_in_one_line(tiny, tmp_path_factory, capsys, name, cut, junk):
    ds = tmp_path_factory.mktemp("bad") / "ds"
    shutil.copytree(tiny, ds)
    f = scene_dir(ds, 0) / name
    raw = f.read_bytes()
    f.write_bytes(raw[: int(len(raw) * cut)] + junk)  # truncated, then garbage
    code = main(["plan-eval", "--planner", "l2", "--scenes", str(ds), "--split", "all",
                 "--out", str(ds.parent / "out"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    if code == 0:  # the cut and the junk happened to leave a valid file (e.g. a JSON prefix)
        return
    assert code == 2 and len(err) == 1 and err[0].startswith("harness plan-eval: error:"), err
    assert "scene 0" in err[0]


def test_every_command_says_what_it_does_for_the_user():
    from harness.cli import build_parser

    parser = build_parser()
    top = parser.format_help()
    assert "score grasps and arm plans" in top and "call one library function" not in top
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert p.description and len(p.description) > 40, name
        assert "shipped generators" not in p.format_help(), name
        for action in p._actions:
            assert action.help, (name, action.dest)


@FUZZ
@given(name=st.sampled_from(CORRUPTIBLE), cut=st.floats(0, 0.95), junk=st.binary(min_size=1, max_size=64))
def test_clutter_make_refuses_to_resume_over_corrupt_files(tiny, tmp_path_factory, capsys, name, cut, junk):
    ds = tmp_path_factory.mktemp("badmake") / "ds"
    shutil.copytree(tiny, ds)
    f = scene_dir(ds, 1) / name
    raw = f.read_bytes()
    f.write_bytes(raw[: int(len(raw) * cut)] + junk)
    code = main(["clutter-make", "--n-scenes", "2", "--n-test", "1", "--trajectories-per-scene", "1",
                 "--out", str(ds), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    if code == 0:  # the cut and the junk left a valid file
        return
    assert code == 2 and len(err) == 1 and err[0].startswith("harness clutter-make: error:") and "scene 1" in err[0]


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf")])
def test_a_bad_mesh_scale_makes_its_row_invalid(tmp_path, scale):
    import trimesh

    from harness.grasp.evaluate import evaluate_file
    from harness.grasp.protocol import get_protocol

    mesh = tmp_path / "box.stl"
    trimesh.creation.box(extents=[0.04, 0.05, 0.06]).export(mesh)
    q = np.zeros((2, 33))
    q[:, 3:9] = [1, 0, 0, 0, 1, 0]
    q[:, 2] = 0.3
    np.savez(tmp_path / "g.npz", qpos=q, object=np.asarray([str(mesh), "box_00"]), object_scale=[scale, 1.0])
    evaluate_file(tmp_path / "g.npz", tmp_path / "out", get_protocol(), progress=False, stats="none")
    rows = [json.loads(x) for x in (tmp_path / "out" / "grasps.jsonl").read_text().splitlines()]
    assert rows[0]["status"] == "invalid" and "object_scale" in rows[0]["error"]
    assert rows[1]["status"] == "fail"  # the other row is scored


_keys = st.sampled_from(["qpos", "scale", "WRJTx", "WRJRz", "robot0:FFJ3", "obj_pose", "obj_scale", "obj_path",
                         "grasp_qpos", "robot_pose", "world_cfg", "mesh", "file_path", "pose", "joint_names",
                         "metadata", "info"])
_values = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=True) | st.text(max_size=6)
                       | hnp.arrays(np.float64, hnp.array_shapes(max_dims=4, max_side=4)),
                       lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_keys, inner, max_size=5),
                       max_leaves=12)


def _object_array(value):
    """``value`` as np.save stores it: a dict as is, a list as a 1-D object array even when its
    items are ragged arrays (which np.asarray cannot broadcast), anything else as a 0-d one."""
    if isinstance(value, dict):
        return value
    if isinstance(value, list):
        out = np.empty(len(value), dtype=object)
        for i, v in enumerate(value):
            out[i] = v
        return out
    return np.asarray(value, dtype=object)


@FUZZ
@given(fmt=st.sampled_from(["dexgraspnet", "multidex", "multidex-ur", "dexgraspbench", "bodex"]),
       value=_values, raw=st.one_of(st.none(), st.binary(max_size=200)))
def test_grasp_import_of_arbitrary_files_never_raises(tmp_path_factory, capsys, fmt, value, raw):
    """Source files of any content: each bad file or row costs one line, never a traceback."""
    d = tmp_path_factory.mktemp("src")
    path = d / ("g.pt" if fmt.startswith("multidex") else "g.npy")
    if raw is not None:
        path.write_bytes(raw)
    elif fmt.startswith("multidex"):
        torch.save(value, path)
    else:
        np.save(path, _object_array(value), allow_pickle=True)
    code = main(["grasp-import", "--format", fmt, str(path), "--meshes", str(d), "--out", str(d / "out.npz"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code in (0, 2) and all(line.startswith(("grasp-import:", "harness grasp-import: error:")) for line in err)
    if code == 0:
        assert load_grasp_file(d / "out.npz").hand == "shadow"
