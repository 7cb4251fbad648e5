"""Seeded cluttered tabletop scenes for the Franka Panda.

World frame: the robot base (``panda0_link0``) at the origin, on the table, whose top
is the plane z = 0. Obstacles are static boxes, cylinders and spheres resting on the
table in front of the robot, ``min_gap`` apart (footprint circles), and none within
``base_clearance`` of the base. A scene is fully described by its parameters
(``scene.json``); the MJCF and the point cloud are derived from them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from functools import lru_cache

import mujoco
import numpy as np

from harness.sim.franka import ARM_JOINTS, franka_spec

N_CLOUD = 4096
CONTACT_SAMPLES = 20  # physics steps of contact history: one planning step of the executor


@dataclass(frozen=True)
class Obstacle:
    kind: str  # box | cylinder | sphere
    size: tuple[float, ...]  # MuJoCo half sizes
    pos: tuple[float, float, float]
    yaw: float

    def __post_init__(self) -> None:
        n = {"box": 3, "cylinder": 2, "sphere": 1}.get(self.kind)
        if n is None:
            raise ValueError(f"obstacle kind {self.kind!r}: use box, cylinder or sphere")
        try:
            size, pos, yaw = np.asarray(self.size, float), np.asarray(self.pos, float), float(self.yaw)
        except (TypeError, ValueError):
            raise ValueError(f"{self.kind} obstacle: size, pos and yaw must be numbers") from None
        if size.shape != (n,) or not (np.isfinite(size).all() and (size > 0).all()):
            raise ValueError(f"{self.kind} obstacle: size must be {n} positive half sizes, got {list(self.size)}")
        if pos.shape != (3,) or not np.isfinite(pos).all() or not np.isfinite(yaw):
            raise ValueError(f"{self.kind} obstacle: pos must be 3 finite numbers and yaw finite")

    @property
    def quat(self) -> tuple[float, float, float, float]:
        return (float(np.cos(self.yaw / 2)), 0.0, 0.0, float(np.sin(self.yaw / 2)))

    @property
    def footprint(self) -> float:
        s = self.size
        return float(np.hypot(s[0], s[1])) if self.kind == "box" else float(s[0])

    @property
    def half_height(self) -> float:
        return float(self.size[{"sphere": 0, "cylinder": 1, "box": 2}[self.kind]])

    @property
    def top(self) -> float:
        return self.pos[2] + self.half_height

    def trimesh(self):
        """The obstacle as a ``trimesh.Trimesh`` in the world frame."""
        import trimesh  # imported here: plan-eval workers never need it

        s = self.size
        if self.kind == "box":
            m = trimesh.creation.box(extents=2 * np.asarray(s))
        elif self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=48)
        else:
            m = trimesh.creation.icosphere(subdivisions=3, radius=s[0])
        T = trimesh.transformations.rotation_matrix(self.yaw, [0, 0, 1])
        T[:3, 3] = self.pos
        return m.apply_transform(T)


@dataclass(frozen=True)
class SceneConfig:
    n_obstacles: tuple[int, int] = (3, 12)
    region_x: tuple[float, float] = (0.25, 0.85)
    region_y: tuple[float, float] = (-0.6, 0.6)
    base_clearance: float = 0.3
    min_gap: float = 0.04
    box_half: tuple[tuple[float, float], ...] = ((0.02, 0.08), (0.02, 0.08), (0.03, 0.15))
    cylinder: tuple[tuple[float, float], ...] = ((0.02, 0.06), (0.03, 0.15))
    sphere_radius: tuple[float, float] = (0.03, 0.07)
    max_tries: int = 500


@dataclass(frozen=True)
class ClutterScene:
    scene_id: int
    seed: int
    obstacles: tuple[Obstacle, ...]
    config: SceneConfig = field(default_factory=SceneConfig)

    def to_dict(self) -> dict:
        return {"scene_id": self.scene_id, "seed": self.seed,
                "obstacles": [asdict(o) for o in self.obstacles], "config": asdict(self.config)}

    @classmethod
    def from_dict(cls, d: dict) -> "ClutterScene":
        cfg = SceneConfig(**{k: _tuples(v) for k, v in d["config"].items()})
        obs = tuple(Obstacle(o["kind"], tuple(o["size"]), tuple(o["pos"]), float(o["yaw"])) for o in d["obstacles"])
        return cls(int(d["scene_id"]), int(d["seed"]), obs, cfg)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n"

    def geoms(self) -> list[dict]:
        """The table and obstacles as MuJoCo geom attributes: the one source for spec and MJCF."""
        out = [table_geom()]
        for i, o in enumerate(self.obstacles):
            size = o.size if o.kind != "sphere" else (o.size[0],)
            out.append(dict(name=f"obstacle{i}", type=o.kind, size=size, pos=o.pos, quat=o.quat,
                            rgba=(0.3, 0.5, 0.8, 1)))
        return out

    def mjcf(self) -> str:
        """Standalone MJCF of the table and obstacles (the robot is added from the wheel)."""
        fmt = lambda v: " ".join(f"{x:.6g}" for x in v)  # noqa: E731
        lines = [f'<mujoco model="clutter_{self.scene_id:04d}">', "  <worldbody>"]
        for g in self.geoms():
            lines.append(f'    <geom name="{g["name"]}" type="{g["type"]}" size="{fmt(g["size"])}" '
                         f'pos="{fmt(g["pos"])}" quat="{fmt(g["quat"])}" rgba="{fmt(g["rgba"])}"/>')
        lines += ["  </worldbody>", "</mujoco>", ""]
        return "\n".join(lines)

    def build_spec(self) -> mujoco.MjSpec:
        from mjcf_assets import CLUTTER_TABLE

        spec = franka_spec()
        spec.modelname = f"clutter_{self.scene_id:04d}"
        spec.option.timestep = 0.002
        # The real arm's controller compensates gravity; the position servos here do the rest.
        for b in spec.bodies:
            if b.name.startswith("panda0_"):
                b.gravcomp = 1.0
        for g in self.geoms():
            spec.worldbody.add_geom(
                name=g["name"], type=getattr(mujoco.mjtGeom, f"mjGEOM_{g['type'].upper()}"),
                size=list(g["size"]) + [0.0] * (3 - len(g["size"])), pos=list(g["pos"]),
                quat=list(g["quat"]), rgba=list(g["rgba"]), contype=1, conaffinity=1)
        stage = mujoco.MjSpec.from_file(str(CLUTTER_TABLE))
        spec.worldbody.add_frame().attach_body(stage.body("viewer"), "stage/", "")  # lights, cameras
        return spec

    def point_cloud(self, n: int = N_CLOUD, seed: int = 0, table_share: float = 0.25) -> np.ndarray:
        """(n, 3) surface points: ``table_share`` on the table top in the obstacle region
        (widened by 0.15 m), the rest on the obstacles, area-weighted."""
        import trimesh

        rng = np.random.default_rng([seed, self.scene_id])
        n_table = int(round(n * table_share))
        c = self.config
        tx = rng.uniform(c.region_x[0] - 0.15, c.region_x[1] + 0.15, n_table)
        ty = rng.uniform(c.region_y[0] - 0.15, c.region_y[1] + 0.15, n_table)
        table = np.stack([tx, ty, np.zeros(n_table)], 1)
        mesh = trimesh.util.concatenate([o.trimesh() for o in self.obstacles])
        pts, _ = trimesh.sample.sample_surface(mesh, 2 * (n - n_table), seed=rng)
        visible = pts[pts[:, 2] > 1e-4]  # bottom faces rest on the table, out of sight
        return np.concatenate([table, visible[: n - n_table]]).astype(np.float32)


@lru_cache(maxsize=1)
def _table_spec() -> tuple:
    from mjcf_assets import CLUTTER_TABLE

    g = mujoco.MjSpec.from_file(str(CLUTTER_TABLE)).geom("table")
    return (tuple(float(x) for x in g.size), tuple(float(x) for x in g.pos), tuple(float(x) for x in g.rgba))


def table_geom() -> dict:
    """The table of ``mjcf_assets/clutter_table.xml`` as geom attributes (its top at z = 0)."""
    size, pos, rgba = _table_spec()
    return dict(name="table", type="box", size=size, pos=pos, quat=(1.0, 0, 0, 0), rgba=rgba)


def _tuples(v):
    if isinstance(v, list):
        return tuple(_tuples(x) for x in v)
    return v


def make_scene(scene_id: int, seed: int = 0, config: SceneConfig = SceneConfig()) -> ClutterScene:
    """Scene ``scene_id`` of the stream seeded by ``seed``: independent of every other id."""
    rng = np.random.default_rng([seed, scene_id])
    u = lambda lo_hi: float(rng.uniform(*lo_hi))  # noqa: E731
    n = int(rng.integers(config.n_obstacles[0], config.n_obstacles[1] + 1))
    placed: list[Obstacle] = []
    tries = 0
    while len(placed) < n and tries < config.max_tries:
        tries += 1
        kind = ("box", "cylinder", "sphere")[int(rng.integers(3))]
        ranges = {"box": config.box_half, "cylinder": config.cylinder, "sphere": (config.sphere_radius,)}[kind]
        size = tuple(round(u(r), 4) for r in ranges)
        x, y = round(u(config.region_x), 4), round(u(config.region_y), 4)
        cand = Obstacle(kind, size, (x, y, 0.0), round(u((-np.pi, np.pi)), 4))
        cand = Obstacle(kind, size, (x, y, cand.half_height), cand.yaw)  # resting on the table
        if np.hypot(x, y) - cand.footprint < config.base_clearance:
            continue
        if any(np.hypot(x - o.pos[0], y - o.pos[1]) < cand.footprint + o.footprint + config.min_gap for o in placed):
            continue
        placed.append(cand)
    if len(placed) < config.n_obstacles[0]:
        raise RuntimeError(f"scene {scene_id}: placed only {len(placed)} obstacles in {tries} tries")
    return ClutterScene(scene_id, seed, tuple(placed), config)


def split_ids(n_scenes: int, n_test: int, seed: int = 0) -> dict[str, list[int]]:
    rng = np.random.default_rng([seed, 10_000_019])
    test = sorted(int(i) for i in rng.choice(n_scenes, n_test, replace=False))
    return {"train": [i for i in range(n_scenes) if i not in set(test)], "test": test}


@dataclass
class ArmModel:
    """A compiled clutter scene with the indices execution and collision checks need."""

    scene: ClutterScene
    model: mujoco.MjModel
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    arm_act: np.ndarray
    finger_act: np.ndarray
    finger_qpos: np.ndarray
    limits: np.ndarray  # (7, 2)
    arm_geoms: np.ndarray
    moving_geoms: np.ndarray  # arm geoms that move (link 0 is welded to the world)
    obstacle_geoms: np.ndarray  # table first
    ee_site: int

    @property
    def is_arm_geom(self) -> np.ndarray:
        """(ngeom,) bool: the geom belongs to the arm (any body but the world)."""
        mask = np.zeros(self.model.ngeom, bool)
        mask[self.arm_geoms] = True
        return mask

    @property
    def is_world_geom(self) -> np.ndarray:
        """(ngeom,) bool: the geom is the table or an obstacle."""
        mask = np.zeros(self.model.ngeom, bool)
        mask[self.obstacle_geoms] = True
        return mask

    @classmethod
    def spec_for(cls, scene: ClutterScene, contact_samples: int = CONTACT_SAMPLES) -> mujoco.MjSpec:
        """``scene`` with the arm's contact sensors (``contact_samples`` readings of history
        each; see ``harness.arm.contacts``): what ``build`` compiles."""
        from harness.arm.contacts import add_contact_sensors

        spec = scene.build_spec()
        add_contact_sensors(spec, contact_samples)
        return spec

    @classmethod
    def build(cls, scene: ClutterScene, contact_samples: int = CONTACT_SAMPLES) -> "ArmModel":
        return cls.from_model(scene, cls.spec_for(scene, contact_samples).compile())

    @classmethod
    def from_model(cls, scene: ClutterScene, m: mujoco.MjModel) -> "ArmModel":
        """The indices of a compiled model of ``scene`` (``build``'s, or one read from a file)."""
        jids = [m.joint(n).id for n in ARM_JOINTS]
        acts = [a for a in range(m.nu) if m.actuator_trnid[a, 0] in jids]
        acts.sort(key=lambda a: jids.index(m.actuator_trnid[a, 0]))
        fingers = [a for a in range(m.nu) if a not in acts]
        world = {g for g in range(m.ngeom) if m.geom_bodyid[g] == 0}
        arm = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0 and (m.geom_contype[g] or m.geom_conaffinity[g])]
        obstacles = sorted(world)
        finger_qpos = [m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in fingers]
        moving = [g for g in arm if m.body_weldid[m.geom_bodyid[g]] != 0]
        return cls(scene, m, m.jnt_qposadr[jids].copy(), m.jnt_dofadr[jids].copy(), np.array(acts),
                   np.array(fingers), np.array(finger_qpos), m.jnt_range[jids].copy(), np.array(arm),
                   np.array(moving), np.array(obstacles), m.site("end_effector").id)
