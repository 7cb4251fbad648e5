"""OSMesa and Mesa's software EGL render the same pixels (each back end is fixed when mujoco
is first imported, so each renders in its own subprocess)."""

import subprocess
import sys

import numpy as np
import pytest

from harness.sim.render import loads

RENDER_TWO_FRAMES = """
import sys
import numpy as np
import mujoco
from harness.arm.execute import ExecConfig, Executor
from harness.arm.ik import HOME
from harness.arm.scene import ArmModel, make_scene
from harness.sim.hands import SHADOW
from harness.sim.scene import scene_for
from harness.sim.render import ARM_CAMERAS, GRASP_CAMERAS, Renderer, camera

scene, data = scene_for(SHADOW, "union_03")
q = np.concatenate([[0.0, -0.08, 0.05], [1, 0, 0, 0, 0, 1], np.zeros(24)])
scene.set_grasp(data, q)
with Renderer(scene.model, 160, 120) as r:
    grasp = r.render(data, camera(GRASP_CAMERAS["corner"]))
ex = Executor(ArmModel.build(make_scene(0)), ExecConfig())
ex.reset(HOME)
with Renderer(ex.arm.model, 160, 120) as r:
    arm = r.render(ex.data, camera(ARM_CAMERAS["corner"]))
np.savez(sys.argv[1], grasp=grasp, arm=arm)
"""


def _clean_env() -> dict:
    """This process's environment without the GL choice its own mujoco import made."""
    import os

    return {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}


@pytest.mark.skipif(not (loads("osmesa") and loads("egl")),
                    reason="needs libosmesa6 and libegl1 + libegl-mesa0 (.ci/run installs them)")
def test_osmesa_and_egl_render_the_same_frames(tmp_path):
    frames = {}
    for backend in ("osmesa", "egl"):
        out = tmp_path / f"{backend}.npz"
        r = subprocess.run([sys.executable, "-c", RENDER_TWO_FRAMES, str(out)], capture_output=True, text=True,
                           env=_clean_env() | {"MUJOCO_GL": backend}, timeout=300)
        assert r.returncode == 0, r.stderr
        frames[backend] = dict(np.load(out))
    for what in ("grasp", "arm"):
        a, b = frames["osmesa"][what], frames["egl"][what]
        assert a.shape == (120, 160, 3) and a.std() > 10  # a scene, not a blank frame
        assert np.array_equal(a, b), what
