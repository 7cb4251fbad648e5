"""TorchRL environments over the two benchmarks, and the policy modules that fit them.

    from harness.envs import GraspEnv, FrankaClutterEnv, NavEnv
    env = FrankaClutterEnv(batch_size=(4,))
    rollout = env.rollout(300, PlannerModule("l2"))
"""

from harness.envs import dm
from harness.envs.clutter_env import FrankaClutterEnv
from harness.envs.grasp_env import STATUS, GraspEnv
from harness.envs.logger import MP4CSVLogger
from harness.envs.modules import (
    GeneratorModule,
    GraspFilePlayer,
    ModulePlanner,
    NavPlannerModule,
    PlannerModule,
    grasp_policy,
)
from harness.envs.nav_env import NavEnv

__all__ = ["GraspEnv", "FrankaClutterEnv", "NavEnv", "STATUS", "PlannerModule", "NavPlannerModule",
           "GeneratorModule", "GraspFilePlayer", "ModulePlanner", "grasp_policy", "MP4CSVLogger", "dm"]
