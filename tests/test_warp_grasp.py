"""The grasp side of the MuJoCo Warp backend on Warp's CPU device: physics against a closed
form, verdicts against the CPU evaluator, and the one-line refusals. A few worlds and short
protocols keep it small; the first run compiles Warp's kernels (a few minutes, then cached
under ~/.cache/warp). The arm side: test_warp_arm.py."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import torch
import pytest

from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.physics import protocol_model
from harness.grasp.protocol import get_protocol
from harness.grasp.weak import weaken
from harness.sim.hands import SHADOW
from harness.sim.scene import scene_for
from harness.warp.sim import BatchSim, WarpConfig, WarpMissing, load
from tests.conftest import write_grasps

pytest.importorskip("mujoco_warp")
CPU = WarpConfig(device="cpu", worlds=16)
SHORT = dict(settle_s=0.3, push_s=0.3)  # the strict test, shortened: same phases, fewer steps


def test_a_free_body_under_a_constant_force_moves_as_semi_implicit_euler_says():
    """Hand parked 1 m away, no gravity, no damping (strict): x_n = h^2 (F/m) n (n + 1) / 2."""
    scene, _ = scene_for(SHADOW, "box_00", 1.0)
    p = get_protocol("strict")
    m, d = protocol_model(scene, p)
    grasp = np.zeros(9 + SHADOW.n_joints)
    grasp[:3], grasp[3:9] = (1.0, 0.0, 0.0), (1, 0, 0, 0, 1, 0)
    scene.set_grasp(d, grasp, model=m)
    forces = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, -0.2, 0.1]])
    sim = BatchSim(m, len(forces), CPU)
    sim.set(qpos=np.tile(d.qpos, (3, 1)), ctrl=np.tile(d.ctrl, (3, 1)), mocap_pos=np.tile(d.mocap_pos, (3, 1, 1)),
            mocap_quat=np.tile(d.mocap_quat, (3, 1, 1)))
    assert sim.get("nacon")[0][0] == 0  # the hand touches nothing
    xfrc = np.zeros((3, m.nbody, 6))
    xfrc[:, scene.object_body, :3] = forces
    sim.set(forward=False, xfrc_applied=xfrc)
    n, h, mass = 200, m.opt.timestep, scene.object_mass_in(m)
    sim.step(n)
    (qpos,) = sim.get("qpos")
    moved = qpos[:, scene.object_qpos:scene.object_qpos + 3]
    expected = h * h * forces / mass * n * (n + 1) / 2
    assert np.abs(moved - expected).max() < 1e-5 + 1e-4 * np.abs(expected).max()
    assert np.linalg.norm(expected[1]) > 0.01  # a displacement float32 resolves, not a rounding error
    assert not sim.bad_qacc().any()


@pytest.fixture(scope="module")
def mixed(known_good, tmp_path_factory):
    """The data engine's grasps on box_00 and the same grasps with the fingers opened, in one file."""
    out = tmp_path_factory.mktemp("warp")
    good = load_grasp_file(known_good)
    opened = load_grasp_file(weaken("opened", known_good, out / "opened.npz"))
    keep = [i for i, o in enumerate(good.objects) if o == "box_00"][:4]
    qpos = np.concatenate([np.asarray(good.qpos)[keep], np.asarray(opened.qpos)[keep]])
    return write_grasps(out / "mixed.npz", qpos, ["box_00"] * len(qpos), hand="shadow")


def test_grasp_eval_on_warp_gives_the_cpu_verdicts(mixed, tmp_path):
    p = get_protocol("strict", **SHORT)
    cpu = evaluate_file(mixed, tmp_path / "cpu", p, progress=False)
    warp = evaluate_file(mixed, tmp_path / "warp", p, progress=False, warp=CPU)
    rows = [[json.loads(x) for x in (tmp_path / k / "grasps.jsonl").read_text().splitlines()] for k in ("cpu", "warp")]
    by_index = [{r["index"]: r for r in rs} for rs in rows]
    statuses = [[rs[i]["status"] for i in sorted(rs)] for rs in by_index]
    assert statuses[0] == statuses[1]
    assert {"success", "fail"} <= set(statuses[0]), statuses[0]  # a grasp that holds and one that fails
    for i, c in by_index[0].items():
        w = by_index[1][i]
        assert set(c) == set(w) and c["penetration_mm"] == w["penetration_mm"]  # the same fields; static ones equal
        firm = max(c["displacement_mm"].values()) < 5.0  # a firm grasp moves alike; a loose one is chaotic
        for k, v in c["displacement_mm"].items():
            assert not firm or abs(v - w["displacement_mm"][k]) < 0.5 + 0.05 * v, (i, k, v, w["displacement_mm"][k])
    assert warp["success_rate"] == cpu["success_rate"] and warp["physics"]["name"] == "warp"
    assert json.loads((tmp_path / "warp" / "run.json").read_text())["physics"]["device"] == "cpu"
    assert "physics" not in json.loads((tmp_path / "cpu" / "run.json").read_text())
    again = evaluate_file(mixed, tmp_path / "warp", p, progress=False, warp=CPU)  # every row there: resumes
    assert again == warp


def test_every_protocol_path_gives_the_cpu_rows(mixed, tmp_path):
    """Ramped targets, forces and measures at the body origin, resets between pushes, the initial
    reference, the displacement at the end, the scale closing and the pre-grasp check (the
    physics of the strict preset, so no new kernels)."""
    p = get_protocol("strict", hand_max_speed=0.8, force_at="origin", measure_at="origin", reset_between=True,
                     reference="initial", displacement="end", squeeze="scale", approach_s=0.04, approach_waypoints=2,
                     pregrasp_max_penetration_mm=1.5, settle_s=0.05, push_s=0.05)
    evaluate_file(mixed, tmp_path / "cpu", p, progress=False)
    evaluate_file(mixed, tmp_path / "warp", p, progress=False, warp=CPU)
    rows = [{r["index"]: r for r in map(json.loads, (tmp_path / k / "grasps.jsonl").read_text().splitlines())}
            for k in ("cpu", "warp")]
    errors = [str(r["error"]) for r in rows[0].values()]
    assert any(e.startswith("pre-grasp") for e in errors) and "None" in errors  # both kinds of row
    for i, c in rows[0].items():
        w = rows[1][i]
        assert (c["status"], c["error"] is None, c["settle_mm"] is None) == \
            (w["status"], w["error"] is None, w["settle_mm"] is None), (i, c, w)
        for k, v in c["displacement_mm"].items():
            assert abs(v - w["displacement_mm"][k]) < 0.5 + 0.05 * v, (i, k, v, w["displacement_mm"][k])


@pytest.mark.slow  # each preset's solver options compile kernels of their own (minutes, once)
@pytest.mark.parametrize("preset", ["scenediffuser", "dexgraspbench"])
def test_the_other_presets_run_on_warp_with_the_cpu_verdicts(mixed, tmp_path, preset):
    p = get_protocol(preset, settle_s=0.02, push_s=0.02, approach_s=0.04)
    cpu = evaluate_file(mixed, tmp_path / "cpu", p, progress=False)
    warp = evaluate_file(mixed, tmp_path / "warp", p, progress=False, warp=CPU)
    assert warp["success_rate"] == cpu["success_rate"] and warp["n_unstable"] == cpu["n_unstable"]


def test_a_batch_too_small_for_its_contacts_is_run_again_with_more_room(mixed, tmp_path, monkeypatch):
    """Two contacts per world cannot hold a grasp's; the rows equal those of roomy buffers."""
    p = get_protocol("strict", settle_s=0.05, push_s=0.02)
    tight = WarpConfig(device="cpu", worlds=16, contacts_per_world=2, rows_per_world=16)
    grown, grow = [], WarpConfig.grow
    monkeypatch.setattr(WarpConfig, "grow", lambda self: grown.append(self.contacts_per_world) or grow(self))
    a = evaluate_file(mixed, tmp_path / "tight", p, progress=False, warp=tight)
    assert grown[0] == 2
    b = evaluate_file(mixed, tmp_path / "roomy", p, progress=False, warp=CPU)
    assert a["success_rate"] == b["success_rate"]
    ra, rb = ((tmp_path / k / "grasps.jsonl").read_text().splitlines() for k in ("tight", "roomy"))
    assert sorted(ra) == sorted(rb)


def test_rows_do_not_depend_on_how_the_grasps_are_batched(mixed, tmp_path):
    p = get_protocol("strict", settle_s=0.05, push_s=0.05)
    for k, worlds in (("a", 3), ("b", 16)):
        evaluate_file(mixed, tmp_path / k, p, progress=False, warp=WarpConfig(device="cpu", worlds=worlds))
    a, b = ((tmp_path / k / "grasps.jsonl").read_text().splitlines() for k in ("a", "b"))
    assert sorted(a) == sorted(b)


def test_a_cpu_evaluation_never_imports_warp(mixed, tmp_path):
    code = ("import sys; from harness.cli import main; "
            f"main(['grasp-eval', {str(mixed)!r}, '--out', {str(tmp_path / 'o')!r}, '--quiet', "
            "'--param', 'settle_s=0.01', '--param', 'push_s=0.01']); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('warp', 'mujoco_warp', 'harness')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = eval(r.stdout.strip().splitlines()[-1])
    assert "harness.grasp.evaluate" in loaded and not [m for m in loaded if "warp" in m], loaded


def test_without_warp_the_backend_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)
    with pytest.raises(WarpMissing, match=r"pip install 'scenediffuser-harness\[warp\]'"):
        load()


@pytest.mark.parametrize("flags, message", [
    (["--warp-worlds", "8"], "--warp-device and --warp-worlds are for --backend warp"),
    (["--backend", "warp", "--warp-device", "cpu", "--warp-worlds", "0"], "--warp-worlds must be at least 1, not 0"),
    (["--backend", "warp", "--warp-device", "tpu"], "--warp-device must be cuda, cuda:N or cpu, not 'tpu'"),
])
def test_the_cli_refuses_bad_warp_flags_in_one_line(mixed, tmp_path, flags, message):
    r = subprocess.run([sys.executable, "-m", "harness.cli", "grasp-eval", str(mixed), "--out", str(tmp_path / "o"),
                        *flags], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [f"harness grasp-eval: error: {message}"], r.stderr


def test_without_a_gpu_cuda_is_refused_in_one_line(mixed, tmp_path):
    from harness.warp.sim import load

    wp, _ = load()
    if wp.get_cuda_device_count():
        pytest.skip("this machine has a GPU")
    r = subprocess.run([sys.executable, "-m", "harness.cli", "grasp-eval", str(mixed), "--out", str(tmp_path / "o"),
                        "--backend", "warp"], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--warp-device cpu" in r.stderr


def test_the_grasp_env_on_warp_gives_the_cpu_envs_verdicts(mixed):
    from torchrl.envs.utils import check_env_specs

    from harness.envs import GraspEnv, GraspFilePlayer

    check_env_specs(GraspEnv(objects=["box_00"], batch_size=(3,), backend="warp"), seed=0)

    gf = load_grasp_file(mixed)
    p = get_protocol("strict", **SHORT)
    tds = []
    for backend in ("mujoco", "warp"):
        env = GraspEnv(objects=gf.objects, protocol=p, batch_size=(len(gf.objects),), backend=backend)
        tds.append(env.rollout(1, GraspFilePlayer(mixed, env_objects=env.objects)))
    assert torch.equal(tds[0]["next", "status"], tds[1]["next", "status"])
    assert torch.equal(tds[0]["next", "reward"], tds[1]["next", "reward"])
