"""The learned arm planners: FK against MuJoCo, guidance, inpainting, training, checkpoints, use."""

import copy
import json

import mujoco
import numpy as np
import pytest
import torch

from harness.api import arm_description
from harness.arm.dataset import load_trajectories, make_dataset
from harness.arm.evaluate import evaluate_planner
from harness.arm.scene import ArmModel, make_scene
from harness.cli import main
from policies.arm.bc import BCConfig
from policies.arm.data import PathData
from policies.arm.guidance import OBJECTIVES, SphereCollision, objective
from policies.arm.models import build
from policies.arm.plan import BCPlanner, DiffusionPlanner
from policies.arm.train import main as train_main
from policies.arm.train import train
from policies.arm.trajectory_diffusion import PlannerConfig
from policies.common import checkpoint
from policies.common.diffusion import linear_schedule, sample_ddim, sample_ddpm
from policies.common.kinematics import ArmKinematics, fit_spheres

TINY = PlannerConfig(horizon=16, chunk=4, width=64, layers=2, heads=2, tokens=8, T=10)
TINY_BC = BCConfig(history=4, width=32, layers=1, heads=2, tokens=8)


@pytest.fixture(scope="module")
def clutter(tmp_path_factory):
    root = tmp_path_factory.mktemp("planclutter") / "ds"
    make_dataset(root, n_scenes=2, n_test=1, trajectories_per_scene=4, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def tiny(clutter, tmp_path_factory):
    d = tmp_path_factory.mktemp("tinyplanner")
    diff = train(clutter, d / "diff.pt", TINY, steps=300, minutes=5, batch=32, lr=3e-3, progress=False)
    bc = train(clutter, d / "bc.pt", TINY_BC, steps=150, minutes=5, batch=32, lr=2e-3, progress=False)
    return {"diffusion": d / "diff.pt", "bc": d / "bc.pt", "report": diff, "bc_report": bc}


def _random_q(n, seed=0):
    lim = arm_description().joint_limits
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, 7))


def test_arm_fk_and_spheres_equal_mujoco_in_a_clutter_scene():
    """The torch FK of the arm's own MJCF against MuJoCo's kinematics of the benchmark's scene model."""
    kin = ArmKinematics(arm_description())
    arm = ArmModel.build(make_scene(3, 0))
    m, d = arm.model, mujoco.MjData(arm.model)
    q = _random_q(16)
    ps, Rs = kin.bodies_world(torch.as_tensor(q))
    centres = kin.spheres(torch.as_tensor(q)).numpy()
    desc = arm_description()
    names = [desc.model.body(b).name for b in kin.bodies]
    local = kin.sphere_local.numpy()
    for i in range(len(q)):
        d.qpos[arm.arm_qpos] = q[i]
        d.qpos[arm.finger_qpos] = 0.04
        mujoco.mj_kinematics(m, d)
        for s, name in enumerate(names):
            b = m.body(name).id
            assert np.abs(d.xpos[b] - ps[i, s].numpy()).max() < 1e-5
            assert np.abs(d.xmat[b].reshape(3, 3) - Rs[i, s].numpy()).max() < 1e-5
        for j, slot in enumerate(kin.sphere_slot.tolist()):
            b = m.body(names[slot]).id
            expect = d.xpos[b] + d.xmat[b].reshape(3, 3) @ local[j]
            assert np.abs(expect - centres[i, j]).max() < 1e-5


def test_fitted_spheres_cover_every_sample_of_their_body():
    pts = np.random.default_rng(1).uniform(-1, 1, size=(500, 3)) * [0.2, 0.03, 0.02]  # a 40 x 6 x 4 cm box
    c, r = fit_spheres(pts, 4)
    inside = (np.linalg.norm(pts[:, None] - c[None], axis=-1) <= r[None] + 1e-9).any(1)
    # four 10 cm slices: each sphere reaches sqrt(0.05^2 + 0.03^2 + 0.02^2) = 6.2 cm, not the box's 20.3 cm
    assert inside.all() and len(r) == 4 and r.max() < 0.065


@pytest.mark.parametrize("name", sorted(OBJECTIVES))
def test_each_planning_objective_gradient_points_toward_the_goal(name):
    gen = torch.Generator().manual_seed(0)
    goal = torch.rand(1, 7, generator=gen)
    tau = (goal[:, None] + torch.rand(1, 6, 7, generator=gen) + 0.2).requires_grad_(True)
    f = objective(name)
    f(tau, goal).sum().backward()
    moved = tau.detach() + 1e-3 * tau.grad / tau.grad.abs().max()
    d0, d1 = (goal[:, None] - tau.detach()).abs().sum(-1), (goal[:, None] - moved).abs().sum(-1)
    which = {"neg_l1_last": [-1], "exp_inv_last": [-1], "neg_l1_min": [int(d0.argmin())]}.get(name, list(range(6)))
    assert (d1[0, which] < d0[0, which]).all()
    assert f(moved, goal).item() > f(tau.detach(), goal).item()


def test_objectives_stay_finite_at_the_goal():
    goal = torch.zeros(1, 7)
    tau = torch.zeros(1, 3, 7, requires_grad=True)
    for name in OBJECTIVES:
        v = objective(name)(tau, goal).sum()
        g, = torch.autograd.grad(v, tau)
        assert torch.isfinite(v) and torch.isfinite(g).all()
    with pytest.raises(ValueError, match="unknown planning objective"):
        objective("nope")


def test_collision_cost_is_zero_on_expert_paths_mostly_and_large_inside_an_obstacle(clutter):
    from harness.arm.dataset import load_scene

    kin = ArmKinematics(arm_description(), dtype=torch.float32)
    _, cloud = load_scene(clutter, 0)
    cost = SphereCollision(kin, cloud, n_points=256, margin=0.0)
    paths = load_trajectories(clutter, 0)
    free = np.mean([(cost(torch.as_tensor(p[:, None], dtype=torch.float32)) == 0).float().mean().item()
                    for p in paths])
    assert free > 0.9
    # the arm folded down onto the table: spheres below z = 0 cost, and the gradient lifts them
    q = torch.tensor([[0.0, 1.7, 0.0, -0.5, 0.0, 2.0, 0.8]], requires_grad=True)
    c = cost(q[:, None])
    assert c.item() > 0
    g, = torch.autograd.grad(c, q)
    assert torch.isfinite(g).all() and g.abs().sum() > 0


def test_collision_gradient_in_closed_form_equals_autograd_through_the_fk(clutter):
    from harness.arm.dataset import load_scene

    kin = ArmKinematics(arm_description(), dtype=torch.float32)
    _, cloud = load_scene(clutter, 0)
    cost = SphereCollision(kin, cloud, n_points=128, margin=0.04)
    q = torch.as_tensor(_random_q(24, seed=2), dtype=torch.float32).reshape(2, 12, 7)
    q[..., 1] = 1.4  # leaning over the table: spheres near it and the obstacles
    x = q.clone().requires_grad_(True)
    c = kin.spheres(x.reshape(-1, 7))
    reach = cost.radius + cost.margin
    nearest = cost.points[torch.cdist(c.detach().reshape(-1, 3), cost.points).argmin(-1)]
    d = (c.reshape(-1, 3) - nearest).norm(dim=-1).reshape(c.shape[:2])
    ref = (torch.relu(reach - c[..., 2]) ** 2 + torch.relu(reach - d) ** 2).reshape(2, -1).sum(-1)
    weights = torch.tensor([1.0, 3.0])
    want, = torch.autograd.grad((ref * weights).sum(), x)
    y = q.clone().requires_grad_(True)
    value = cost(y)
    got, = torch.autograd.grad((value * weights).sum(), y)
    assert torch.allclose(value, ref.detach(), rtol=1e-6, atol=1e-6) and ref.min() > 0
    assert want.abs().max() > 0.1
    assert torch.allclose(got, want, rtol=1e-4, atol=1e-5)


def test_samplers_hold_the_fixed_entries_exactly():
    sched = linear_schedule(10)
    mask = torch.zeros(6, dtype=torch.bool)
    mask[:2] = True
    values = torch.randn(3, 6)
    model = lambda x, t: 0.3 * x  # noqa: E731
    for x in (sample_ddpm(model, sched, (3, 6), torch.Generator().manual_seed(0), fixed=(mask, values)),
              sample_ddim(model, sched, (3, 6), torch.Generator().manual_seed(0), 4, fixed=(mask, values))):
        assert torch.equal(x[:, :2], values[:, :2])
        assert not torch.equal(x[:, 2:], values[:, 2:])


def _window_error(model, data, k=6):
    """Mean |plan - expert| over the free frames of windows of every training path."""
    tokens, errs = model.tokens(data.clouds[:1]), []
    for p in range(data.n_paths):
        path = data.waypoints[data.offsets[p]:data.offsets[p + 1]]
        for s in range(0, len(path) - 1, 4):
            w = path[torch.arange(s - k + 1, s - k + 1 + model.horizon).clamp(0, len(path) - 1)]
            plan = model.sample(tokens, data.goals[p], w[:k], 1, torch.Generator().manual_seed(0))[0]
            errs.append((plan[k:] - w[k:]).abs().mean().item())
    return float(np.mean(errs))


def test_guidance_reads_the_held_entries_and_leaves_them_held():
    """phi sees the fixed values (not the model's guess of them), in both samplers."""
    sched = linear_schedule(10)
    mask = torch.zeros(6, dtype=torch.bool)
    mask[:2] = True
    values = torch.full((3, 6), 2.5)
    seen = []

    def phi(x, t):
        seen.append(x[:, :2].detach().clone())
        return ((x - 1.0) ** 2).sum(-1)

    from policies.common.diffusion import Guidance

    g = Guidance(phi, scale=1.0, clip=0.1, form="appendix", mask=(~mask).float())
    model = lambda x, t: 0.3 * x  # noqa: E731
    for x in (sample_ddpm(model, sched, (3, 6), torch.Generator().manual_seed(0), g, fixed=(mask, values)),
              sample_ddim(model, sched, (3, 6), torch.Generator().manual_seed(0), 4, g, fixed=(mask, values))):
        assert torch.equal(x[:, :2], values[:, :2])
    assert seen and all(torch.equal(v, values[:, :2]) for v in seen)


def test_traced_planning_is_bit_identical_to_eager(clutter, tiny, monkeypatch):
    """The sampler's eps runs through TorchScript traces: the same plans, guided and with the
    collision term (whose gradient is not traced: TorchScript's autodiff changed the rounding)."""
    from types import SimpleNamespace

    from harness.arm.dataset import load_scene
    from policies.common import traced

    _, cloud = load_scene(clutter, 0)
    episode = SimpleNamespace(scene=SimpleNamespace(scene_id=0), problem=SimpleNamespace(index=1))
    q0, goal = _random_q(2, seed=4)

    def plans():
        planner = DiffusionPlanner(str(tiny["diffusion"]), fixed_frames=3, ddim_steps=5, objective="neg_l1_sum",
                                   planning_scale=1.0, clip=1.0, collision_scale=100.0, collision_points=64,
                                   guide_frames=4, collision_below_t=6)
        planner.reset(episode)
        q, out = q0, []
        for step in range(3):
            q = planner.act({"cloud": cloud, "q": q, "q_goal": goal, "step": step})
            out.append(q)
        return np.stack(out), planner

    fast, planner = plans()
    traces = planner.model.__dict__["_traced_eps"]._traces
    assert traces and all(isinstance(v, torch.jit.ScriptModule) for v in traces.values())
    assert copy.deepcopy(planner).model is planner.model  # harness copies planners per episode: one trace
    monkeypatch.setattr(traced.Traced, "__call__", lambda self, *a: self.module(*a))
    eager, _ = plans()
    assert np.array_equal(fast, eager)
    assert not np.array_equal(fast[0], fast[1])


def test_a_tiny_planner_overfits_its_scene(clutter, tiny):
    from policies.arm.trajectory_diffusion import TrajectoryDiffusion

    ck = checkpoint.load(tiny["diffusion"], "arm-diffusion")
    assert np.mean(ck["losses"][-30:]) < 0.3 * np.mean(ck["losses"][:10])
    data = PathData.load(clutter, "train")
    torch.manual_seed(0)
    untrained = TrajectoryDiffusion(TINY, ck["mean"].numpy(), ck["std"].numpy(), ck["limits"].numpy(),
                                    ck["step_std"].numpy()).eval()
    trained, before = _window_error(build(ck), data), _window_error(untrained, data)
    assert trained < 0.3 * before


def test_bc_learns_the_expert_step(clutter, tiny):
    ck = checkpoint.load(tiny["bc"], "arm-bc")
    assert np.mean(ck["losses"][-20:]) < 0.6 * np.mean(ck["losses"][:5])


def test_training_resumes_exactly(clutter, tmp_path):
    full = train(clutter, tmp_path / "a.pt", TINY, steps=6, batch=8, save_every=3, progress=False)
    train(clutter, tmp_path / "b.pt", TINY, steps=3, batch=8, save_every=3, progress=False)
    again = train(clutter, tmp_path / "b.pt", TINY, steps=6, batch=8, save_every=3, progress=False)
    a, b = checkpoint.load(tmp_path / "a.pt", "arm-diffusion"), checkpoint.load(tmp_path / "b.pt", "arm-diffusion")
    assert full["steps"] == again["steps"] == 6
    assert a["losses"] == b["losses"]
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    with pytest.raises(checkpoint.CheckpointError, match="other options"):
        train(clutter, tmp_path / "b.pt", TINY, steps=6, batch=16, progress=False)


def test_checkpoint_round_trip_and_errors(clutter, tiny, tmp_path):
    shipped = tmp_path / "shipped.pt"
    checkpoint.ship(tiny["diffusion"], shipped, "arm-diffusion")
    torch.load(shipped, weights_only=True)
    a, b = DiffusionPlanner(str(tiny["diffusion"]), fixed_frames=4), DiffusionPlanner(str(shipped), fixed_frames=4)
    assert all(torch.equal(x, y) for x, y in zip(a.model.state_dict().values(), b.model.state_dict().values()))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(shipped.read_bytes()[:1000])
    for path, words in [(bad, "cannot be read"), (tmp_path / "none.pt", "does not exist"),
                        (tiny["bc"], "holds a 'arm-bc' model, not 'arm-diffusion'")]:
        with pytest.raises(checkpoint.CheckpointError, match=words):
            DiffusionPlanner(str(path))
    with pytest.raises(ValueError, match="fixed_frames 16"):
        DiffusionPlanner(str(tiny["diffusion"]), fixed_frames=16)
    with pytest.raises(checkpoint.CheckpointError, match="shipped checkpoint"):
        train(clutter, shipped, TINY, steps=400, progress=False)
    assert train_main(["--kind", "arm-diffusion", "--scenes", str(clutter), "--out", str(shipped), "--steps", "1",
                       "--quiet"]) == 2


def test_workers_rebuild_the_planner_the_main_process_resolved(tiny, monkeypatch):
    """plan-eval's workers are built from rebuild_options, so defaults.json edited mid-run changes nothing."""
    from harness.arm.planners import resolve_planner
    from policies import shipped

    real = shipped.settings
    for name in ("diffusion", "diffusion_no_guidance", "bc"):
        built = resolve_planner(name, {"checkpoint": str(tiny[name.split("_")[0]]), "seed": 3})
        monkeypatch.setattr(shipped, "settings", lambda model: {"fixed_frames": 2, "collision_scale": 5.0,
                                                               "objective": "neg_l1_last"}
                            if model == "arm_diffusion" else real(model))
        again = resolve_planner(name, built.rebuild_options())
        assert again.settings == built.settings and again.identity() == built.identity()
        if name == "diffusion":  # the patch would have changed a planner built from the options alone
            assert resolve_planner(name, {"checkpoint": str(tiny["diffusion"])}).settings["fixed_frames"] == 2
        monkeypatch.undo()


def test_plan_eval_scores_the_learned_planners_deterministically(clutter, tiny, tmp_path, capsys):
    opts = {"checkpoint": str(tiny["diffusion"]), "fixed_frames": 4, "ddim_steps": 3, "collision_scale": 1.0}
    from harness.arm.execute import ExecConfig

    cfg = ExecConfig(max_steps=12)
    s1 = evaluate_planner("diffusion", clutter, "all", tmp_path / "a", cfg, progress=False, planner_options=opts)
    s2 = evaluate_planner("diffusion", clutter, "all", tmp_path / "b", cfg, workers=2, progress=False,
                          planner_options=opts)
    rows = [[json.loads(line) for line in open(tmp_path / d / "plans.jsonl")] for d in "ab"]
    strip = lambda r: {k: v for k, v in r.items() if k != "planning_time_ms_per_step"}  # noqa: E731
    assert sorted(map(json.dumps, map(strip, rows[0]))) == sorted(map(json.dumps, map(strip, rows[1])))
    assert s1["n_problems"] == s2["n_problems"] == 8 and s1["n_invalid"] == 0
    assert s1["planning_time_ms_per_step"] > 0 and s1["planner_options"] == opts
    assert main(["plan-eval", "--planner", "bc", "--checkpoint", str(tiny["bc"]), "--scenes", str(clutter),
                 "--split", "all", "--max-scenes", "1", "--out", str(tmp_path / "c"), "--param", "max_steps=5",
                 "--quiet"]) == 0
    assert json.loads((tmp_path / "c" / "summary.json").read_text())["n_problems"] == 4  # one scene's
    assert main(["plan-eval", "--planner", "diffusion", "--checkpoint", str(tiny["diffusion"]), "--scenes",
                 str(clutter), "--out", str(tmp_path / "d"), "--param", "no_such=1", "--quiet"]) == 2
    assert "no_such" in capsys.readouterr().err
    # the same options but another file at the checkpoint's path: the resume is refused
    import shutil

    mine = tmp_path / "mine.pt"
    shutil.copy(tiny["diffusion"], mine)
    args = ["plan-eval", "--planner", "diffusion", "--checkpoint", str(mine), "--scenes", str(clutter), "--split",
            "test", "--problems-per-scene", "1", "--out", str(tmp_path / "f"), "--param", "max_steps=3",
            "--param", "fixed_frames=4", "--param", "ddim_steps=2", "--quiet"]
    assert main(args) == 0
    checkpoint.ship(tiny["diffusion"], mine, "arm-diffusion")  # same weights, other bytes
    capsys.readouterr()
    assert main(args) == 2
    assert "planner_identity" in capsys.readouterr().err
    assert main(["plan-eval", "--planner", "l2", "--scenes", str(clutter), "--out", str(tmp_path / "e"),
                 "--param", "fixed_frames=3", "--quiet"]) == 2


def test_learned_planners_pass_the_clutter_env_contract_batched(clutter, tiny):
    from harness.arm.execute import ExecConfig
    from harness.envs import FrankaClutterEnv, PlannerModule

    env = FrankaClutterEnv(scenes=clutter, split="all", batch_size=(2,), config=ExecConfig(max_steps=6))
    for planner in (DiffusionPlanner(str(tiny["diffusion"]), fixed_frames=4, ddim_steps=2),
                    BCPlanner(str(tiny["bc"]))):
        td = env.rollout(6, PlannerModule(planner), break_when_any_done=False)
        assert td["action"].shape == (2, 6, 7) and torch.isfinite(td["action"]).all()
        lim = torch.as_tensor(arm_description().joint_limits)
        assert ((td["action"] >= lim[:, 0] - 1e-6) & (td["action"] <= lim[:, 1] + 1e-6)).all()
