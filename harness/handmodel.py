"""The public description of a hand, for generators and other code outside the harness.

``hand_description(name)`` gives what a grasp generator needs to know about a hand without
reaching into the simulator: the grasp vector's layout (joint order, limits, dimension), the
compiled MJCF of the hand alone (the same model the benchmark composes, hung from its mocap
body at the world origin), the transform from that body to the grasp root, and the hand's
collision geoms with surface samples in each geom's frame.

Frames: a grasp puts the root (``root_body`` at zero joints) at T_obj_root (translation and
rot6d of the grasp vector) in the object frame; the mocap body then sits at
T_obj_root @ inv(T_mount_root).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from harness.sim.hands import MOUNT, get_hand


@dataclass(frozen=True)
class CollisionGeom:
    geom_id: int
    body_id: int
    points: np.ndarray  # (P, 3) surface samples in the geom frame
    normals: np.ndarray  # (P, 3) their outward unit normals, geom frame


@dataclass(frozen=True)
class HandDescription:
    name: str
    joint_names: tuple[str, ...]
    joint_limits: np.ndarray  # (J, 2), from the model
    close_direction: np.ndarray  # (J,) +1 / -1 closes, 0 spreads
    flat_pose: np.ndarray  # (J,) the flat open hand
    model: mujoco.MjModel  # the hand alone, its mocap body at the origin
    mount_body: int
    root_body: int
    T_mount_root: np.ndarray  # (4, 4)
    joint_ids: np.ndarray  # (J,) model joint ids in grasp order
    geoms: tuple[CollisionGeom, ...]
    palm_body: int
    tip_bodies: tuple[int, ...]  # the bodies with collision geoms and none below them: fingertips

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def dim(self) -> int:
        """Grasp vector width: translation (3), rot6d (6), joints (J)."""
        return 9 + self.n_joints


@lru_cache(maxsize=None)
def hand_description(name: str, n_points: int = 3200) -> HandDescription:
    """The description of the built-in hand ``name`` (shadow or panda-gripper)."""
    from harness.sim.objects import builtin_objects
    from harness.sim.scene import build_scene

    spec = get_hand(name)
    m = spec.build().compile()
    scene = build_scene(spec, builtin_objects()["box_00"], n_points)  # the same geoms and samples
    geoms = []
    for g, pts, nrm in zip(scene.hand_geoms, scene.hand_points_local, scene.hand_normals_local):
        gname = scene.model.geom(int(g)).name
        bname = scene.model.body(int(scene.model.geom_bodyid[g])).name
        gid = m.geom(gname).id if gname else _geom_by_order(m, scene.model, int(g))
        geoms.append(CollisionGeom(gid, m.body(bname).id, np.asarray(pts), np.asarray(nrm)))
    jids = np.array([m.joint(n).id for n in spec.joint_names])
    return HandDescription(
        name=name, joint_names=spec.joint_names, joint_limits=m.jnt_range[jids].copy(),
        close_direction=np.asarray(spec.close_direction, float), flat_pose=np.asarray(spec.flat_pose, float),
        model=m, mount_body=m.body(MOUNT).id, root_body=m.body(spec.root_body).id,
        T_mount_root=scene.T_mount_root.copy(), joint_ids=jids, geoms=tuple(geoms),
        palm_body=m.body(spec.palm_body).id, tip_bodies=_tips(m, {g.body_id for g in geoms}))


def _tips(m: mujoco.MjModel, with_geoms: set[int]) -> tuple[int, ...]:
    def below(b: int) -> bool:
        return any(int(m.body_parentid[c]) == b and (c in with_geoms or below(c)) for c in range(b + 1, m.nbody))

    return tuple(b for b in sorted(with_geoms) if not below(b))


def _geom_by_order(hand_model: mujoco.MjModel, scene_model: mujoco.MjModel, g: int) -> int:
    """An unnamed geom: the same position in its body's geom list (the hand comes first in
    the composed model, so its geoms keep their order)."""
    b = scene_model.body(int(scene_model.geom_bodyid[g])).name
    k = g - int(scene_model.body_geomadr[scene_model.geom_bodyid[g]])
    return int(hand_model.body_geomadr[hand_model.body(b).id]) + k
