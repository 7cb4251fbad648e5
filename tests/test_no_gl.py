"""With no GL library that loads, everything but rendering works (a new user's machine
without libosmesa6, or a cluster node without root)."""

import os
import subprocess
import sys

import pytest

# Hides OSMesa, EGL and libGL from ctypes, through which both PyOpenGL and the harness load
# them: the machine then looks like one where none is installed.
HIDE_GL = '''
import ctypes
import ctypes.util

_HIDDEN = ("OSMesa", "EGL", "libGL.")
_find, _init = ctypes.util.find_library, ctypes.CDLL.__init__


def _find_library(name):
    return None if any(h.rstrip(".") in name for h in _HIDDEN) else _find(name)


def _cdll_init(self, name, *args, **kwargs):
    if name and any(h in str(name) for h in _HIDDEN):
        raise OSError(f"{name}: cannot open shared object file: No such file or directory")
    _init(self, name, *args, **kwargs)


ctypes.util.find_library = _find_library
ctypes.CDLL.__init__ = _cdll_init
'''


@pytest.fixture(scope="module")
def no_gl_env(tmp_path_factory):
    site = tmp_path_factory.mktemp("hide_gl")
    (site / "sitecustomize.py").write_text(HIDE_GL)
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _run(args, env, **kw):
    return subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, timeout=600, **kw)


def test_the_crash_is_real_without_the_fix(no_gl_env):
    """What every command did before: MUJOCO_GL=osmesa set, and mujoco 4 fails at import."""
    r = _run(["-c", "import mujoco"], no_gl_env | {"MUJOCO_GL": "osmesa"})
    assert r.returncode != 0 and "glGetError" in r.stderr


def test_import_and_commands_work_and_rendering_fails_in_one_line(no_gl_env, tmp_path):
    r = _run(["-c", "import os, harness, mujoco; assert 'MUJOCO_GL' not in os.environ"], no_gl_env)
    assert r.returncode == 0, r.stderr
    r = _run(["-m", "harness.cli", "objects"], no_gl_env)
    assert r.returncode == 0 and "box_00" in r.stdout, r.stderr
    r = _run(["-m", "harness.cli", "render", "plans", "--scenes", str(tmp_path), "--out", str(tmp_path / "v.mp4")],
             no_gl_env)
    assert r.returncode == 2 and "libosmesa6" in r.stderr and "Traceback" not in r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1, r.stderr


def test_the_demo_without_gl_skips_only_the_videos_and_a_rerun_with_gl_adds_them(no_gl_env, tmp_path):
    """The demo's every step on its quick set (the full demo is the README's command, not a test):
    with no GL, everything but the videos, and one line saying so; run again with GL into the
    same folder, it resumes every step and renders the videos."""
    from harness.demo import QUICK, run_demo
    from policies.shipped import is_shipped

    out = tmp_path / "demo"
    r = _run(["-m", "harness.cli", "demo", "--quick", "--workers", "1", "--out", str(out), "--quiet"], no_gl_env)
    assert r.returncode == 0, r.stderr
    skipped = [x for x in r.stderr.splitlines() if "videos skipped" in x]
    assert len(skipped) == 1 and "libosmesa6" in skipped[0]
    assert (out / "report.html").exists() and (out / "plan_ompl" / "summary.json").exists()
    assert not (out / "videos").exists()
    rows = out / "plan_l2" / "plans.jsonl"
    written = rows.read_bytes()  # with each episode's planning time: a rescored row would differ

    report = run_demo(out, workers=1, progress=False, size=QUICK)
    assert rows.read_bytes() == written  # resumed, not scored again
    for f in ("grasp/summary.json", "plan_l2/summary.json", "plan_ompl/summary.json", "videos/grasp_push.mp4",
              "videos/plan_ompl.mp4", "nav_l2/summary.json", "nav_astar/summary.json", "videos/nav_astar.mp4",
              "report.md", "report.html"):
        assert (out / f).stat().st_size > 0, f
    assert report["grasp"]["success_rate"] == 1.0 and report["videos_skipped"] is None  # the engine keeps passes
    assert (out / "report.html").read_text().count("data:image/png;base64") >= 5
    md = (out / "report.md").read_text()
    if is_shipped("diffusion") and is_shipped("cvae"):  # the shipped generators, in one comparison table
        for name in ("diffusion", "diffusion_no_guidance", "cvae"):
            assert report[f"gen_{name}"]["n_grasps"] == QUICK.gen_per_object
        table = md[md.index("## Grasp sources compared"):].split("\n\n")[1]
        assert all(f"| {d} |" in table for d in ("grasp", "gen_cvae", "gen_diffusion", "gen_diffusion_no_guidance"))
    table = md[md.index("## Planners compared"):].split("\n\n")[1]
    shipped = [p for p in ("diffusion", "diffusion_no_guidance", "bc") if is_shipped("arm_" + p.split("_")[0])]
    for p in ("l2", "ompl", *shipped):  # the learned planners beside l2 and ompl, in one table
        assert f"| plan_{p} |" in table
        assert report[f"plan_{p}"]["n_problems"] == (QUICK.learned_per_scene if p in shipped else
                                                      QUICK.trajectories_per_scene)
    table = md[md.index("## Navigation planners compared"):].split("\n\n")[1]
    learned = [p for p in ("diffusion", "bc") if is_shipped("nav_" + p)]
    for p in ("l2", "astar", *learned):  # the learned navigation planners beside l2 and the expert
        assert f"| nav_{p} |" in table
    assert report["nav_astar"]["success_rate"] == 1.0

