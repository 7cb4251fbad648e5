"""MuJoCo evaluation harness for scene-conditioned grasp generation and arm planning."""

import os as _os

if not _os.environ.get("MUJOCO_GL"):
    from harness.sim.render import default_gl as _default_gl

    _os.environ["MUJOCO_GL"] = _default_gl()
