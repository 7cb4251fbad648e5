import json
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import write_grasps

from harness.cli import main
from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.grasp.push_test import push_test
from harness.grasp.synth import GraspSynth
from harness.results import ResumeMismatch
from harness.sim.hands import PANDA_GRIPPER, SHADOW, get_hand
from harness.sim.scene import scene_for
from harness.sim.transforms import matrix_to_rot6d

P = get_protocol()  # strict, the default


def rows(d):
    return [json.loads(line) for line in (d / "grasps.jsonl").read_text().splitlines()]


def test_known_good_grasps_succeed_again(known_good, tmp_path):
    s = evaluate_file(known_good, tmp_path / "ev", P, progress=False,
                      stats=known_good.with_name("good.stats.json"))
    assert s["n_grasps"] >= 3 and s["success_rate"] == 1.0 and s["success_rate_pen_ok"] == 1.0
    assert s["share_success_within_sigma"]["3"] <= s["share_success_within_sigma"]["all"] == 1.0
    assert s["penetration_mm_mean_success"] < 3.0
    assert set(s["per_object"]) <= {"box_00", "union_03"}


def test_grasps_moved_10cm_away_fail(known_good, tmp_path):
    gf = load_grasp_file(known_good)
    q = np.array(gf.qpos)
    away = q[:, :3] / np.linalg.norm(q[:, :3], axis=1, keepdims=True)
    q[:, :3] += 0.10 * away
    f = write_grasps(tmp_path / "away.npz", q, gf.objects, "shadow")
    s = evaluate_file(f, tmp_path / "ev", P, progress=False)
    assert s["success_rate"] == 0.0
    assert all(r["status"] == "fail" for r in rows(tmp_path / "ev"))


def test_palm_pushed_into_object_reports_penetration(known_good, tmp_path):
    gf = load_grasp_file(known_good)
    q = np.array(gf.qpos[0])
    hand = get_hand("shadow")
    scene, data = scene_for(SHADOW, gf.objects[0])
    scene.set_grasp(data, q)
    palm = scene.model.body(hand.palm_body).id
    palm_point = data.xpos[palm] + data.xmat[palm].reshape(3, 3) @ np.array(hand.palm_point)
    q[:3] -= palm_point  # the palm's grasp point now sits at the object's centre
    f = write_grasps(tmp_path / "deep.npz", [q], [gf.objects[0]], "shadow")
    s = evaluate_file(f, tmp_path / "ev", P, progress=False)
    assert s["penetration_mm_mean"] > 10.0 and s["success_rate_pen_ok"] == 0.0
    dex = evaluate_file(f, tmp_path / "dex", get_protocol("dexgraspbench"), progress=False)
    assert dex["success_rate"] == 0.0  # DexGraspBench fails a pre-grasp deeper than 10 mm at once
    assert "pre-grasp penetration" in rows(tmp_path / "dex")[0]["error"]


def _pinch(offset=0.0):
    hand = get_hand("panda-gripper")
    scene, data = scene_for(PANDA_GRIPPER, "box_00")
    R = np.diag([1.0, -1.0, -1.0])  # approach from above, fingers along world y
    g = np.concatenate([-R @ np.array(hand.palm_point), matrix_to_rot6d(R), hand.open_pose])
    g[9:] = GraspSynth(scene, P).close(g)
    g[2] += offset
    return g


def test_gripper_pinch_holds_and_fails_off_the_box(tmp_path):
    good, off = _pinch(), _pinch(0.10)
    assert 0.005 < good[9] < 0.04  # the fingers stopped on the box
    f = write_grasps(tmp_path / "g.npz", [good, off], ["box_00", "box_00"], "panda-gripper")
    evaluate_file(f, tmp_path / "ev", P, progress=False)
    assert [r["status"] for r in rows(tmp_path / "ev")] == ["success", "fail"]


def test_two_runs_give_identical_rows(known_good, tmp_path):
    evaluate_file(known_good, tmp_path / "a", P, progress=False)
    evaluate_file(known_good, tmp_path / "b", P, progress=False, workers=2)
    assert (tmp_path / "a" / "grasps.jsonl").read_bytes() == (tmp_path / "b" / "grasps.jsonl").read_bytes()


def test_killed_run_resumes_to_the_same_summary(known_good, tmp_path):
    gf = load_grasp_file(known_good)
    n = 14
    q = [gf.qpos[i % len(gf.qpos)] for i in range(n)]
    f = write_grasps(tmp_path / "many.npz", q, [gf.objects[i % len(gf.qpos)] for i in range(n)], "shadow")
    full = evaluate_file(f, tmp_path / "full", P, progress=False)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "harness.cli", "grasp-eval", str(f), "--out", str(out), "--quiet"])
    deadline = time.time() + 60
    while time.time() < deadline:
        p = out / "grasps.jsonl"
        if p.exists() and p.read_text().count("\n") >= 3:
            break
        time.sleep(0.02)
    proc.kill()
    proc.wait()
    partial = (out / "grasps.jsonl").read_text().count("\n")
    assert 3 <= partial < n, "the run was not killed mid-way"
    resumed = evaluate_file(f, out, P, progress=False)
    assert resumed == json.loads(json.dumps(full)) | {"input": str(f)}
    assert len(rows(out)) == n and [r["index"] for r in rows(out)] == list(range(n))


def test_resume_refuses_a_different_input(known_good, tmp_path):
    evaluate_file(known_good, tmp_path / "ev", P, progress=False)
    other = get_protocol("strict", accel=1.0)
    assert main([ "grasp-eval", str(known_good), "--out", str(tmp_path / "ev"), "--param", "accel=1.0", "--quiet"]) == 2
    with pytest.raises(Exception, match="different run"):
        evaluate_file(known_good, tmp_path / "ev", other, progress=False)


def test_resume_refuses_other_stats_under_the_same_name(known_good, tmp_path):
    stats = json.loads(known_good.with_name("good.stats.json").read_text())
    for d, scale in (("a", 1.0), ("b", 1e-6)):
        (tmp_path / d).mkdir()
        (tmp_path / d / "train.stats.json").write_text(json.dumps(stats | {"std": [s * scale for s in stats["std"]]}))
    evaluate_file(known_good, tmp_path / "ev", P, stats=tmp_path / "a" / "train.stats.json", progress=False)
    with pytest.raises(ResumeMismatch):
        evaluate_file(known_good, tmp_path / "ev", P, stats=tmp_path / "b" / "train.stats.json", progress=False)


def test_bad_rows_are_invalid_and_the_batch_goes_on(known_good, tmp_path, capsys):
    gf = load_grasp_file(known_good)
    good = np.array(gf.qpos[0])
    obj = gf.objects[0]
    nan = good.copy(); nan[4] = np.nan
    inf = good.copy(); inf[12] = np.inf
    skew = good.copy(); skew[3:9] = [1, 0, 0, 0.3, 1, 0]
    limit = good.copy(); limit[9 + 3] = 2.5  # FFJ2 range is [0, 1.571]
    batch = [good, nan, inf, skew, limit, good]
    objects = [obj] * 5 + ["no_such_object"]
    f = write_grasps(tmp_path / "bad.npz", batch, objects, "shadow")
    s = evaluate_file(f, tmp_path / "ev", P, progress=False)
    r = rows(tmp_path / "ev")
    assert [x["status"] for x in r] == ["success"] + ["invalid"] * 5
    assert s["n_invalid"] == 5
    err = capsys.readouterr().err
    for i, words in [(1, "non-finite"), (2, "non-finite"), (3, "rot6d"), (4, "robot0:FFJ2"), (5, "unknown object")]:
        assert words in r[i]["error"]
        assert f"row {i}: " in err
    broken = tmp_path / "broken.obj"
    broken.write_text("v 0 0 0\nv 1 0 0\nf 1 2 3\n")  # a face past the last vertex
    notply = tmp_path / "junk.ply"
    notply.write_text("not a mesh")
    f = write_grasps(tmp_path / "mesh.npz", [good] * 3, [str(broken), str(notply), obj], "shadow")
    evaluate_file(f, tmp_path / "evm", P, progress=False)
    r = rows(tmp_path / "evm")
    assert [x["status"] for x in r] == ["invalid", "invalid", "success"]
    assert "broken.obj" in r[0]["error"] and "junk.ply" in r[1]["error"]
    wide = write_grasps(tmp_path / "wide.npz", [np.zeros(30)], [obj], "shadow")
    evaluate_file(wide, tmp_path / "ev2", P, progress=False)
    assert "width 30, expected 33" in rows(tmp_path / "ev2")[0]["error"]


def test_unreadable_file_exits_2(tmp_path, capsys):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    assert main(["grasp-eval", str(junk), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "cannot read grasp file" in capsys.readouterr().err
    np.savez(tmp_path / "nokey.npz", q=np.zeros((1, 33)))
    assert main(["grasp-eval", str(tmp_path / "nokey.npz"), "--out", str(tmp_path / "o2"), "--quiet"]) == 2
    corrupt = tmp_path / "corrupt.npz"
    np.savez(corrupt, qpos=np.zeros((50, 33)), object=np.asarray(["box_00"] * 50))
    raw = bytearray(corrupt.read_bytes())
    raw[200] ^= 0xFF  # inside the qpos member: the zip opens, the member fails its CRC
    corrupt.write_bytes(bytes(raw))
    capsys.readouterr()
    assert main(["grasp-eval", str(corrupt), "--out", str(tmp_path / "o3"), "--quiet"]) == 2
    assert "cannot read grasp file" in capsys.readouterr().err


def test_blow_up_is_unstable_never_success(known_good):
    gf = load_grasp_file(known_good)
    scene, data = scene_for(SHADOW, gf.objects[0])
    row = push_test(scene, gf.qpos[0], get_protocol("strict", max_speed=1e-9))
    assert row["status"] == "unstable" and "max_speed" in row["error"]
    # A push strong enough to throw the object away is a failed grasp, not a blow-up.
    # (At 100 m/s^2 for 0.83 s it leaves at ~80 m/s, beyond max_speed.)
    thrown = []
    for q, obj in zip(gf.qpos, gf.objects):
        sc, dt = scene_for(SHADOW, obj)
        for d in ("-x", "+z"):
            r = push_test(sc, q, get_protocol("strict", accel=100.0, directions=(d,)))
            assert r["status"] in ("success", "fail"), r["error"]
            assert r["status"] != "success" or r["displacement_mm"][d] < 20
            if r["displacement_mm"].get(d, 0) > 1000:
                thrown.append(r["status"])
    assert thrown and set(thrown) == {"fail"}
    # A real blow-up: a huge push at a 50 ms step makes MuJoCo itself give up.
    row = push_test(scene, gf.qpos[0], get_protocol("strict", timestep=0.05, accel=1000.0))
    assert row["status"] == "unstable" and "mjWARN_BADQACC" in row["error"]


def test_reset_between_makes_each_push_start_from_the_settled_grasp(known_good):
    gf = load_grasp_file(known_good)
    scene, data = scene_for(SHADOW, gf.objects[0])
    q = gf.qpos[0]
    all_six = push_test(scene, q, get_protocol("dexgraspbench"))["displacement_mm"]
    alone = push_test(scene, q, get_protocol("dexgraspbench", directions=("-y",)))["displacement_mm"]
    chained = push_test(scene, q, get_protocol("dexgraspbench", reset_between=False))["displacement_mm"]
    assert all_six["-y"] == alone["-y"]
    assert chained["-y"] != all_six["-y"]


def test_data_engine_resumes_without_redoing_objects(known_good):
    from harness.grasp.synth import synthesize

    before = known_good.read_bytes()
    report = synthesize(["box_00", "union_03"], 8, known_good, progress=False)
    assert known_good.read_bytes() == before
    assert report["objects_this_run"] == 0  # both objects were already done
    stats = json.loads(known_good.with_name("good.stats.json").read_text())
    assert stats["n"] == report["n_grasps"] and len(stats["std"]) == 24


def test_broken_finger_coupling_is_measured_not_rejected(known_good):
    gf = load_grasp_file(known_good)
    scene, data = scene_for(SHADOW, gf.objects[0])
    assert max(scene.coupling_rad(q[9:]) for q in gf.qpos) < 1e-6  # the data engine keeps the coupling
    q = np.array(gf.qpos[0])
    ff1, ff0 = 9 + 4, 9 + 5  # FFJ1, FFJ0: the tendon holds FFJ0 near 1.14 * FFJ1
    q[ff1], q[ff0] = 0.0, 1.5
    row = push_test(scene, q, P)
    assert row["status"] in ("success", "fail") and abs(row["coupling_rad"] - (1.5 - 0.001 / 0.00705)) < 1e-3
    names = list(scene.hand.joint_names)
    for f in ("FF", "MF", "RF", "LF"):
        j1, j0 = 9 + names.index(f"robot0:{f}J1"), 9 + names.index(f"robot0:{f}J0")
        q[j0] = min(q[j1] * 0.00805 / 0.00705, 1.5707)
    assert push_test(scene, q, P)["coupling_rad"] < 0.15  # within the tendon, up to the J0 limit


def test_a_second_writer_of_a_results_folder_is_stopped_until_the_first_closes(tmp_path):
    from harness.results import ResultStore, StoreBusy

    out = tmp_path / "store"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from harness.results import ResultStore; "
        f"s = ResultStore({str(out)!r}, 'rows.jsonl', {{'a': 1}}); print('open', flush=True); time.sleep(60)")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        with pytest.raises(StoreBusy, match=f"pid {holder.pid}"):
            ResultStore(out, "rows.jsonl", {"a": 1})
    finally:
        holder.kill()
        holder.wait()
    with ResultStore(out, "rows.jsonl", {"a": 1}) as store:  # killed: the kernel dropped its lock
        store.append({"index": 0})
        with pytest.raises(StoreBusy):  # a second store in this process too
            ResultStore(out, "rows.jsonl", {"a": 1})
        assert store.finalize() == [{"index": 0}]
    with pytest.raises(ResumeMismatch):  # closed after an error: the lock is free again
        ResultStore(out, "rows.jsonl", {"a": 2})
    ResultStore(out, "rows.jsonl", {"a": 1}).close()


def test_a_run_that_fails_midway_releases_its_folder(known_good, tmp_path, monkeypatch):
    import harness.grasp.evaluate as ev

    def broken(_args):
        raise RuntimeError("worker broke")

    monkeypatch.setattr(ev, "_task", broken)
    with pytest.raises(RuntimeError):
        evaluate_file(known_good, tmp_path / "r", P, workers=1, progress=False)
    monkeypatch.undo()
    r = subprocess.run([sys.executable, "-m", "harness.cli", "grasp-eval", str(known_good), "--out", str(tmp_path / "r"),
                        "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
