"""MuJoCo evaluation harness for scene-conditioned grasp generation and arm planning."""

import os as _os

if not _os.environ.get("MUJOCO_GL"):
    from harness.sim.render import default_gl as _default_gl

    _gl = _default_gl()  # None: no GL library loads; everything but rendering still works
    if _gl is not None:
        _os.environ["MUJOCO_GL"] = _gl
