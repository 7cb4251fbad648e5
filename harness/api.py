"""The public API that generators (``policies/``) and other users' code build on.

It imports no TorchRL: the TorchRL side (the environments, ``PlannerModule`` and
``GeneratorModule``, which wrap any planner or generator, or a registered name) is
``harness.envs``.

Everything here is stable; the rest of ``harness`` is internal and may change.

    grasp files        load_grasp_file, GraspFile, InputError, validate_grasp
    TensorDict keys    GRASP_OBS_KEYS, ARM_OBS_KEYS
    hands              hand_description, HandDescription (joint order, limits, MJCF, geoms)
    objects            resolve_object (built-in name or mesh path -> ObjectAsset, with
                       point_cloud(n) and convex ``parts``), object_names, expand_object_refs
    scoring            evaluate_file, get_protocol (grasp-eval as a function)
    geometry           quat_to_matrix (MuJoCo's w-first unit quaternion to a rotation matrix)
    the arm            arm_description, ArmDescription (joint order, limits, MJCF, collision geoms)
    clutter datasets   scene_ids, load_scene, load_problems, load_trajectories, DatasetError
                       (the scenes, problems and expert paths clutter-make writes)
    planning           ExecConfig (execution settings: history length, success tolerance)
    navigation         nav_scene_ids, load_nav_scene, load_nav_problems, load_nav_paths, NavDatasetError
                       (the scenes, problems and expert paths nav-make writes), NavConfig,
                       ROBOT_RADIUS_M, MAX_STEP_M
    generators         write_grasps (any generator -> a grasp file; the contract in
                       harness.grasp.generators)
    plug-ins           registry (planners and generators by name: entry points, module:factory)
    errors             HarnessError, the base of every error harness raises on purpose
"""

from harness import registry
from harness.arm.dataset import DatasetError, load_problems, load_scene, load_trajectories, scene_ids
from harness.arm.execute import ExecConfig
from harness.armmodel import ArmDescription, arm_description
from harness.contract import ARM_OBS_KEYS, GRASP_OBS_KEYS, GraspFile, InputError, load_grasp_file, validate_grasp
from harness.errors import HarnessError
from harness.grasp.evaluate import evaluate_file
from harness.grasp.generators import write_grasps
from harness.grasp.protocol import get_protocol
from harness.handmodel import HandDescription, hand_description
from harness.nav.dataset import NavDatasetError
from harness.nav.dataset import load_paths as load_nav_paths
from harness.nav.dataset import load_problems as load_nav_problems
from harness.nav.dataset import load_scene as load_nav_scene
from harness.nav.dataset import scene_ids as nav_scene_ids
from harness.nav.execute import NavConfig
from harness.nav.expert import MAX_STEP_M
from harness.nav.scene import ROBOT_RADIUS_M
from harness.sim.objects import ObjectAsset, Part, expand_object_refs, object_names, resolve_object
from harness.sim.transforms import quat_to_matrix

__all__ = ["ARM_OBS_KEYS", "GRASP_OBS_KEYS", "GraspFile", "InputError", "load_grasp_file", "validate_grasp",
           "evaluate_file", "get_protocol", "HandDescription", "hand_description", "ObjectAsset", "Part",
           "expand_object_refs", "object_names", "resolve_object", "quat_to_matrix", "ArmDescription",
           "arm_description", "DatasetError", "load_problems", "load_scene", "load_trajectories", "scene_ids",
           "ExecConfig", "write_grasps", "registry", "HarnessError", "NavDatasetError", "load_nav_paths",
           "load_nav_problems", "load_nav_scene", "nav_scene_ids", "NavConfig", "MAX_STEP_M", "ROBOT_RADIUS_M"]
