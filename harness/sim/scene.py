"""A hand and an object composed into one MuJoCo model, with named indices.

The object sits at the world origin with identity orientation, so at t = 0 the
world frame *is* the object frame in which grasps are written. The hand root is a
mocap body: it is held exactly where the grasp puts it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh

from harness.sim.hands import MOUNT, HandSpec
from harness.sim.meshes import is_mesh_ref, mesh_signature
from harness.sim.objects import ObjectAsset, resolve_object
from harness.sim.transforms import inv_T, make_T, matrix_to_quat, rot6d_to_matrix

OBJECT_BODY = "object"
N_HAND_POINTS = 3200
CONTACT_LINK_M = 0.002  # a hand link this close to the object (or inside it) is in contact


def add_object(spec: mujoco.MjSpec, obj: ObjectAsset, friction: float = 1.0,
               frame: mujoco.MjsBody | None = None) -> None:
    """The object's body, on a free joint, with one geom per convex part. ``frame``: the
    stage's object body, whose name, pose and joint name it takes (not its placeholder mass)."""
    if frame is None:
        body = spec.worldbody.add_body(name=OBJECT_BODY)
        body.add_freejoint(name="object_root")
    else:
        body = spec.worldbody.add_body(name=frame.name, pos=list(frame.pos), quat=list(frame.quat))
        body.add_freejoint(name=frame.joints[0].name)
    for i, part in enumerate(obj.parts):
        kw = dict(name=f"object_part{i}", pos=list(part.pos), quat=list(part.quat),
                  density=obj.density, contype=1, conaffinity=1, condim=4,
                  friction=[friction, 0.005, 0.0001], rgba=[0.85, 0.55, 0.25, 1])
        if part.kind == "mesh":
            mesh = spec.add_mesh(name=f"object_mesh{i}")
            mesh.uservert = np.asarray(part.vertices, float).ravel().tolist()
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, **kw)
        else:
            gtype = getattr(mujoco.mjtGeom, f"mjGEOM_{part.kind.upper()}")
            size = list(part.size) + [0.0] * (3 - len(part.size))
            body.add_geom(type=gtype, size=size, **kw)


@dataclass
class GraspScene:
    """A compiled hand+object model and the indices the grasp test needs."""

    hand: HandSpec
    obj: ObjectAsset
    model: mujoco.MjModel
    joint_qpos: np.ndarray  # qpos address of each hand joint, in grasp order
    joint_dof: np.ndarray
    joint_range: np.ndarray  # (J, 2)
    joint_is_slide: np.ndarray
    act_joint: np.ndarray  # for each actuator: index into the grasp joints
    ctrl_range: np.ndarray
    mocap: int
    object_body: int
    object_qpos: int
    object_dof: int
    T_mount_root: np.ndarray  # the grasp root in the mount frame
    hand_geoms: np.ndarray
    hand_points_local: list[np.ndarray]
    hand_normals_local: list[np.ndarray]  # outward unit normals of those points, in the geom frame
    coupling: np.ndarray  # (K, 6): follower, leader (grasp-joint indices), c_f, c_l, lo, hi
    object_geoms: np.ndarray
    self_pairs: np.ndarray  # (P, 2) hand geoms that may not overlap (see build_scene)
    protocol_models: dict = field(default_factory=dict, repr=False)  # harness.grasp.physics
    def coupling_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per joint of ``q`` (the J joint angles), the range its tendons allow it.

        A fixed tendon couples follower f and leader l as lo <= c_f q_f + c_l q_l <= hi,
        so q_l bounds q_f; a follower of several tendons gets their intersection, and a
        joint that follows nothing gets (-inf, inf)."""
        lo = np.full(len(q), -np.inf)
        hi = np.full(len(q), np.inf)
        for f, l, cf, cl, t_lo, t_hi in self.coupling:
            f, l = int(f), int(l)
            a, b = sorted(((t_lo - cl * q[l]) / cf, (t_hi - cl * q[l]) / cf))
            lo[f], hi[f] = max(lo[f], a), min(hi[f], b)
        return lo, hi

    def couple(self, q: np.ndarray) -> np.ndarray:
        """``q`` with each follower moved into the range its leader allows, then into its joint range."""
        q = np.asarray(q, float)
        lo, hi = self.coupling_bounds(q)
        q = np.where(q < lo, lo, np.where(q > hi, hi, q))
        return np.clip(q, self.joint_range[:, 0], self.joint_range[:, 1])

    def coupling_rad(self, q: np.ndarray) -> float:
        """How far the coupled joints of ``q`` break their tendons: the largest distance (rad)
        of a follower from the range its leader allows."""
        q = np.asarray(q, float)
        lo, hi = self.coupling_bounds(q)
        return float(max(0.0, (lo - q).max(initial=0.0), (q - hi).max(initial=0.0)))

    @property
    def object_mass(self) -> float:
        return float(self.model.body_mass[self.object_body])

    def object_mass_in(self, model: mujoco.MjModel) -> float:
        """The object's mass in ``model``, a copy of this scene's with other physics."""
        return float(model.body_mass[self.object_body])

    def mocap_pose(self, grasp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mount pose that puts the root at the grasp's (t, rot6d) in the object frame."""
        T_obj_root = make_T(rot6d_to_matrix(grasp[3:9]), grasp[:3])
        T = T_obj_root @ inv_T(self.T_mount_root)
        return T[:3, 3].copy(), matrix_to_quat(T[:3, :3])

    def set_grasp(self, data: mujoco.MjData, grasp: np.ndarray, joints: np.ndarray | None = None,
                  targets: np.ndarray | None = None, model: mujoco.MjModel | None = None) -> None:
        """Reset ``data`` to the grasp: object at the origin, the root at the grasp pose, the
        hand joints at ``joints`` and their position targets at ``targets`` (both default to
        the grasp's joints; targets are clipped to the control ranges)."""
        m = model or self.model
        mujoco.mj_resetData(m, data)
        data.mocap_pos[self.mocap], data.mocap_quat[self.mocap] = self.mocap_pose(grasp)
        q = np.asarray(grasp[9:] if joints is None else joints, float)
        data.qpos[self.joint_qpos] = q
        data.qpos[self.object_qpos:self.object_qpos + 7] = [0, 0, 0, 1, 0, 0, 0]
        self.set_targets(data, grasp[9:] if targets is None else targets)
        mujoco.mj_forward(m, data)

    def set_targets(self, data: mujoco.MjData, targets: np.ndarray) -> None:
        """Position targets of the actuated joints from per-joint ``targets`` (J,)."""
        ctrl = np.asarray(targets, float)[self.act_joint]
        data.ctrl[:] = np.clip(ctrl, self.ctrl_range[:, 0], self.ctrl_range[:, 1])

    def object_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        b = self.object_body
        return data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()

    def hand_points(self, data: mujoco.MjData) -> np.ndarray:
        """Hand collision-surface points in the world frame at the current kinematics."""
        out = []
        for g, pts in zip(self.hand_geoms, self.hand_points_local):
            out.append(pts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
        return np.concatenate(out)

    def hand_normals(self, data: mujoco.MjData) -> np.ndarray:
        """Outward normals of ``hand_points``, world frame."""
        return np.concatenate([n @ data.geom_xmat[g].reshape(3, 3).T
                               for g, n in zip(self.hand_geoms, self.hand_normals_local)])

    def hand_point_geoms(self) -> np.ndarray:
        """The geom of each of ``hand_points``."""
        return np.concatenate([np.full(len(p), g) for g, p in zip(self.hand_geoms, self.hand_points_local)])

    def self_penetration_mm(self, data: mujoco.MjData) -> float:
        """Deepest overlap of two hand geoms that may not overlap, at the current kinematics
        (MuJoCo's signed geom distance; 0 when none overlap)."""
        m = self.model
        worst = min((mujoco.mj_geomDistance(m, data, int(a), int(b), 0.0, None) for a, b in self.self_pairs),
                    default=0.0)
        return float(max(0.0, -worst) * 1000.0)

    def contact_links(self, data: mujoco.MjData, within_m: float = CONTACT_LINK_M) -> int:
        """How many hand bodies have a geom within ``within_m`` of the object, or inside it."""
        m = self.model
        bodies = {int(m.geom_bodyid[h]) for h in self.hand_geoms for o in self.object_geoms
                  if mujoco.mj_geomDistance(m, data, int(h), int(o), within_m, None) < within_m}
        return len(bodies)

    def penetration_mm(self, data: mujoco.MjData) -> float:
        """Max depth of the hand surface inside the object (object frame = world at reset)."""
        pos, R = self.object_pose(data)
        p = (self.hand_points(data) - pos) @ R
        return float(max(0.0, self.obj.depth(p).max()) * 1000.0)


def _geom_trimesh(m: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    t, s = int(m.geom_type[g]), m.geom_size[g]
    G = mujoco.mjtGeom
    if t == int(G.mjGEOM_BOX):
        return trimesh.creation.box(extents=2 * s)
    if t == int(G.mjGEOM_SPHERE):
        return trimesh.creation.icosphere(subdivisions=2, radius=s[0])
    if t == int(G.mjGEOM_CAPSULE):
        return trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[12, 12])
    if t == int(G.mjGEOM_CYLINDER):
        return trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=24)
    if t == int(G.mjGEOM_MESH):
        mid = m.geom_dataid[g]
        va, vn = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        fa, fn = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        return trimesh.Trimesh(m.mesh_vert[va:va + vn], m.mesh_face[fa:fa + fn], process=False)
    return None


def sample_collision_geoms(m: mujoco.MjModel, keep, n_points: int, min_per_geom: int = 1
                           ) -> tuple[list[int], list[np.ndarray], list[np.ndarray]]:
    """Surface samples of the collision geoms g with ``keep(g)``, ``n_points`` in all by area (at
    least ``min_per_geom`` each), in each geom's frame, seeded with 0: the geom ids, and each
    geom's points (P, 3) and outward normals (P, 3)."""
    geoms, meshes = [], []
    for g in range(m.ngeom):
        if keep(g) and (m.geom_contype[g] or m.geom_conaffinity[g]):
            tm = _geom_trimesh(m, g)
            if tm is not None:
                geoms.append(g)
                meshes.append(tm)
    areas = np.array([tm.area for tm in meshes])
    counts = np.maximum(min_per_geom, np.round(n_points * areas / areas.sum()).astype(int))
    rng = np.random.default_rng(0)
    pts, nrm = [], []
    for tm, c in zip(meshes, counts):
        p, face = trimesh.sample.sample_surface(tm, int(c), seed=rng)
        pts.append(np.asarray(p))
        nrm.append(np.asarray(tm.face_normals[face]))
    return geoms, pts, nrm


def _hand_bodies(m: mujoco.MjModel, mount: int) -> set[int]:
    out = {mount}
    for b in range(m.nbody):
        p = b
        while p > 0 and p not in out:
            p = m.body_parentid[p]
        if p in out:
            out.add(b)
    return out


def _coupling(m: mujoco.MjModel, hand: HandSpec, jids: list[int]) -> np.ndarray:
    """The limited two-joint fixed tendons that tie each (follower, leader) pair of ``hand``."""
    rows = []
    for follower, leader in hand.coupled:
        f, l = m.joint(follower).id, m.joint(leader).id
        for t in range(m.ntendon):
            adr, num = m.tendon_adr[t], m.tendon_num[t]
            joints = {int(m.wrap_objid[k]): float(m.wrap_prm[k]) for k in range(adr, adr + num)
                      if m.wrap_type[k] == int(mujoco.mjtWrap.mjWRAP_JOINT)}
            if m.tendon_limited[t] and set(joints) == {f, l}:
                lo, hi = m.tendon_range[t]
                rows.append((jids.index(f), jids.index(l), joints[f], joints[l], lo, hi))
    return np.array(rows, float).reshape(-1, 6)


def compose_grasp_spec(hand: HandSpec, obj: ObjectAsset) -> mujoco.MjSpec:
    """The hand's MJCF on the stage of ``mjcf_assets/grasp_stage.xml``: its object frame and
    free joint, its gravity, and its lights and cameras (the static ``viewer`` body)."""
    from mjcf_assets import GRASP_STAGE

    stage = mujoco.MjSpec.from_file(str(GRASP_STAGE))
    spec = hand.build()
    for b in stage.worldbody.bodies:
        if b.mocap and not (spec.body(b.name) and spec.body(b.name).mocap):
            raise ValueError(f"{hand.name}: the stage hangs the hand from mocap body {b.name!r}, "
                             "which the hand's builder does not provide")
    add_object(spec, obj, frame=stage.body(OBJECT_BODY))
    spec.option.gravity = list(stage.option.gravity)
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, stage.visual.global_.offwidth)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, stage.visual.global_.offheight)
    spec.worldbody.add_frame().attach_body(stage.body("viewer"), "stage/", "")
    return spec


def build_scene(hand: HandSpec, obj: ObjectAsset, n_hand_points: int = N_HAND_POINTS) -> GraspScene:
    return scene_from_model(hand, obj, compose_grasp_spec(hand, obj).compile(), n_hand_points)


def scene_from_model(hand: HandSpec, obj: ObjectAsset, m: mujoco.MjModel,
                     n_hand_points: int = N_HAND_POINTS) -> GraspScene:
    """A ``GraspScene`` over a compiled model of ``hand`` and ``obj`` (``build_scene``'s, or
    one read back from an exported scene file)."""
    jids = [m.joint(n).id for n in hand.joint_names]
    mocap_body = m.body(MOUNT).id
    act_joint = []
    for a in range(m.nu):
        j = int(m.actuator_trnid[a, 0])
        if int(m.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT) or j not in jids:
            raise ValueError(f"{hand.name}: actuator {m.actuator(a).name} does not drive a hand joint")
        act_joint.append(jids.index(j))
    ob = m.body(OBJECT_BODY).id
    jnt = m.body_jntadr[ob]

    d = mujoco.MjData(m)
    d.mocap_pos[:] = 0
    d.mocap_quat[:] = [1, 0, 0, 0]
    mujoco.mj_kinematics(m, d)
    rb = m.body(hand.root_body).id
    T_mount_root = make_T(d.xmat[rb].reshape(3, 3), d.xpos[rb])

    hb = _hand_bodies(m, mocap_body)
    geoms, pts, nrm = sample_collision_geoms(m, lambda g: m.geom_bodyid[g] in hb, n_hand_points)
    object_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] == ob])
    return GraspScene(
        hand=hand, obj=obj, model=m,
        joint_qpos=m.jnt_qposadr[jids].copy(), joint_dof=m.jnt_dofadr[jids].copy(),
        joint_range=m.jnt_range[jids].copy(),
        joint_is_slide=m.jnt_type[jids] == int(mujoco.mjtJoint.mjJNT_SLIDE), act_joint=np.array(act_joint),
        ctrl_range=m.actuator_ctrlrange.copy(), mocap=int(m.body_mocapid[mocap_body]),
        object_body=ob, object_qpos=int(m.jnt_qposadr[jnt]), object_dof=int(m.jnt_dofadr[jnt]),
        T_mount_root=T_mount_root, hand_geoms=np.array(geoms), hand_points_local=pts, hand_normals_local=nrm,
        coupling=_coupling(m, hand, jids), object_geoms=object_geoms, self_pairs=_self_pairs(m, d, geoms, hand),
    )


def _self_pairs(m: mujoco.MjModel, d: mujoco.MjData, geoms: list[int], hand: HandSpec) -> np.ndarray:
    """Hand geom pairs that may not overlap: all but parent-child pairs and the pairs the hand's
    own design overlaps at its flat pose (joints at ``flat_pose``), such as a thumb's
    consecutive phalanges, the way an MJCF would list them in ``<exclude>``."""
    flat = mujoco.MjData(m)
    flat.qpos[[m.jnt_qposadr[m.joint(n).id] for n in hand.joint_names]] = hand.flat_pose
    mujoco.mj_kinematics(m, flat)
    par = m.body_parentid
    out = []
    for a, b in itertools.combinations(geoms, 2):
        ba, bb = m.geom_bodyid[a], m.geom_bodyid[b]
        if ba == bb or par[ba] == bb or par[bb] == ba:
            continue
        if mujoco.mj_geomDistance(m, flat, a, b, 0.0, None) >= 0:
            out.append((a, b))
    return np.array(out, int).reshape(-1, 2)


def root_to_palm(scene: GraspScene, joints: np.ndarray) -> np.ndarray:
    """T_root_palm at the given joint angles (forward kinematics with the root at identity)."""
    m = scene.model
    d = mujoco.MjData(m)
    grasp = np.concatenate([np.zeros(3), [1, 0, 0, 0, 1, 0], joints])
    scene.set_grasp(d, grasp)
    pb = m.body(scene.hand.palm_body).id
    return make_T(d.xmat[pb].reshape(3, 3), d.xpos[pb])


_SCENES: dict[tuple, tuple[GraspScene, mujoco.MjData]] = {}


def scene_for(hand: HandSpec, obj_ref: str, scale: float = 1.0) -> tuple[GraspScene, mujoco.MjData]:
    """The cached scene and data of this process for (hand, object, scale); a mesh file
    changed on disk (size or mtime) is loaded again."""
    key = (hand.name, obj_ref, scale, mesh_signature(obj_ref) if is_mesh_ref(obj_ref) else None)
    if key not in _SCENES:
        scene = build_scene(hand, resolve_object(obj_ref, scale))
        _SCENES[key] = (scene, mujoco.MjData(scene.model))
    return _SCENES[key]
