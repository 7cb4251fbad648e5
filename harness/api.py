"""The public API that generators (``policies/``) and other users' code build on.

Everything here is stable; the rest of ``harness`` is internal and may change.

    grasp files        load_grasp_file, GraspFile, InputError, validate_grasp
    TensorDict keys    GRASP_OBS_KEYS, ARM_OBS_KEYS
    hands              hand_description, HandDescription (joint order, limits, MJCF, geoms)
    objects            resolve_object (built-in name or mesh path -> ObjectAsset, with
                       point_cloud(n) and convex ``parts``), object_names, expand_object_refs
    scoring            evaluate_file, get_protocol (grasp-eval as a function)
    geometry           quat_to_matrix (MuJoCo's w-first unit quaternion to a rotation matrix)
"""

from harness.contract import ARM_OBS_KEYS, GRASP_OBS_KEYS, GraspFile, InputError, load_grasp_file, validate_grasp
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.handmodel import HandDescription, hand_description
from harness.sim.objects import ObjectAsset, Part, expand_object_refs, object_names, resolve_object
from harness.sim.transforms import quat_to_matrix

__all__ = ["ARM_OBS_KEYS", "GRASP_OBS_KEYS", "GraspFile", "InputError", "load_grasp_file", "validate_grasp",
           "evaluate_file", "get_protocol", "HandDescription", "hand_description", "ObjectAsset", "Part",
           "expand_object_refs", "object_names", "resolve_object", "quat_to_matrix"]
