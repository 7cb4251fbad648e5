"""The MuJoCo Warp backend: many worlds of one model stepped in one call (``mujoco_warp``).

Nothing outside this package imports Warp, and this package imports it only through
``harness.warp.sim.load``, so the CPU path never does; without the ``[warp]`` extra,
``--backend warp`` fails in one line that says what to install.
"""
