"""The public API that generators (``policies/``) and other users' code build on.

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
    planning           ExecConfig (execution settings: history length, success tolerance),
                       PlannerModule (a planner with reset/act as a FrankaClutterEnv module)
"""

from harness.arm.dataset import DatasetError, load_problems, load_scene, load_trajectories, scene_ids
from harness.arm.execute import ExecConfig
from harness.armmodel import ArmDescription, arm_description
from harness.contract import ARM_OBS_KEYS, GRASP_OBS_KEYS, GraspFile, InputError, load_grasp_file, validate_grasp
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.handmodel import HandDescription, hand_description
from harness.sim.objects import ObjectAsset, Part, expand_object_refs, object_names, resolve_object
from harness.sim.transforms import quat_to_matrix


def __getattr__(name: str):
    if name == "PlannerModule":  # imported on use: it pulls in TorchRL's module base
        from harness.envs.modules import PlannerModule

        return PlannerModule
    raise AttributeError(f"module 'harness.api' has no attribute {name!r}")


__all__ = ["ARM_OBS_KEYS", "GRASP_OBS_KEYS", "GraspFile", "InputError", "load_grasp_file", "validate_grasp",
           "evaluate_file", "get_protocol", "HandDescription", "hand_description", "ObjectAsset", "Part",
           "expand_object_refs", "object_names", "resolve_object", "quat_to_matrix", "ArmDescription",
           "arm_description", "DatasetError", "load_problems", "load_scene", "load_trajectories", "scene_ids",
           "ExecConfig", "PlannerModule"]
