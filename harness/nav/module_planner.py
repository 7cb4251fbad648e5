"""A TensorDict module as a nav-eval planner: the navigation contract (``harness.contract``) in reverse.

``NavModulePlanner(module)`` is the arm's ``ModulePlanner`` for NavEnv's keys: it calls the module on
one observation at a time (plus ``scene_id`` and ``problem_id``) and reads its ``action``, a (2,)
waypoint, as every navigation planner returns.
"""

from __future__ import annotations

from harness.arm.module_planner import ModulePlanner
from harness.nav.execute import InvalidWaypoint


class NavModulePlanner(ModulePlanner):
    action_dim, invalid, action_name = 2, InvalidWaypoint, "waypoint"
