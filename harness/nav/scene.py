"""A navigation scene: floor, walls and furniture as vertical boxes and cylinders.

World frame: the floor is the plane z = 0 and the plan's outer walls enclose the rectangle
[0, width_m] x [0, depth_m]. A scene is fully described by its parameters (``scene.json``);
the MJCF, the point cloud and the occupancy grid (``harness.nav.occupancy``) are derived from
them. ``harness.nav.floorplan`` makes them from a seed.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

ROBOT_RADIUS_M = 0.08  # the paper's cylinder robot
CLOUD_POINTS = 32_768  # the paper's scene cloud
FLOOR_SHARE = 0.2  # of the cloud's points on the floor; the rest on walls and furniture, by area

COLORS = {"wall": (0.85, 0.83, 0.78, 1), "bed": (0.55, 0.65, 0.85, 1), "sofa": (0.7, 0.35, 0.3, 1),
          "shelf": (0.55, 0.4, 0.25, 1), "table": (0.75, 0.6, 0.4, 1), "round_table": (0.75, 0.6, 0.4, 1),
          "chair": (0.45, 0.3, 0.2, 1), "clutter": (0.35, 0.6, 0.4, 1)}


@dataclass(frozen=True)
class Piece:
    """A wall or piece of furniture: a vertical box (half sizes ``half_m`` = (hx, hy)) or cylinder
    (``half_m`` = (radius,)) standing on the floor, centred at ``center_m``, turned by ``yaw_rad``."""

    name: str
    kind: str  # wall | bed | sofa | shelf | table | round_table | chair | clutter
    shape: str  # box | cylinder
    center_m: tuple[float, float]
    half_m: tuple[float, ...]
    yaw_rad: float
    height_m: float

    def __post_init__(self) -> None:
        if self.kind not in COLORS:
            raise ValueError(f"piece {self.name!r}: kind {self.kind!r}; use one of {', '.join(COLORS)}")
        n = {"box": 2, "cylinder": 1}.get(self.shape)
        if n is None:
            raise ValueError(f"piece {self.name!r}: shape {self.shape!r}; use box or cylinder")
        vals = np.asarray([*self.center_m, *self.half_m, self.yaw_rad, self.height_m], dtype=float)
        if len(self.center_m) != 2 or len(self.half_m) != n or not np.isfinite(vals).all():
            raise ValueError(f"piece {self.name!r}: center_m needs 2 numbers and half_m {n}, all finite")
        if min(self.half_m) <= 0 or self.height_m <= 0:
            raise ValueError(f"piece {self.name!r}: sizes and height must be positive")

    @property
    def bound_m(self) -> float:
        """Radius of the footprint's bounding circle."""
        return float(np.hypot(*self.half_m)) if self.shape == "box" else float(self.half_m[0])

    def contains(self, xy: np.ndarray, pad_m: float = 0.0) -> np.ndarray:
        """Whether the points ``xy`` (N, 2) lie in the footprint grown by ``pad_m``."""
        d = np.asarray(xy, float) - self.center_m
        if self.shape == "cylinder":
            return np.einsum("ij,ij->i", d, d) <= (self.half_m[0] + pad_m) ** 2
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
        return (np.abs(u) <= self.half_m[0] + pad_m) & (np.abs(v) <= self.half_m[1] + pad_m)

    def distance_m(self, xy: np.ndarray) -> np.ndarray:
        """The exact distance from the points ``xy`` (N, 2) to the footprint (0 inside it)."""
        d = np.asarray(xy, float) - self.center_m
        if self.shape == "cylinder":
            return np.maximum(np.hypot(d[:, 0], d[:, 1]) - self.half_m[0], 0.0)
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
        return np.hypot(np.maximum(np.abs(u) - self.half_m[0], 0), np.maximum(np.abs(v) - self.half_m[1], 0))

    def geom(self) -> dict:
        """MuJoCo geom attributes (the one source for the MJCF and the compiled model)."""
        hz = self.height_m / 2
        size = (*self.half_m, hz) if self.shape == "box" else (self.half_m[0], hz)
        quat = (float(np.cos(self.yaw_rad / 2)), 0.0, 0.0, float(np.sin(self.yaw_rad / 2)))
        return dict(name=self.name, type=self.shape, size=size, pos=(*self.center_m, hz), quat=quat,
                    rgba=COLORS[self.kind])

    def surface_points(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points on the sides and top (the bottom rests on the floor), area-weighted."""
        h = self.height_m
        if self.shape == "cylinder":
            r = self.half_m[0]
            side, top = 2 * np.pi * r * h, np.pi * r * r
            on_top = rng.random(n) < top / (side + top)
            a = rng.uniform(0, 2 * np.pi, n)
            rad = np.where(on_top, r * np.sqrt(rng.random(n)), r)
            z = np.where(on_top, h, rng.uniform(0, h, n))
            local = np.stack([rad * np.cos(a), rad * np.sin(a)], 1)
        else:
            hx, hy = self.half_m
            areas = np.array([2 * hy * h, 2 * hy * h, 2 * hx * h, 2 * hx * h, 4 * hx * hy])
            face = rng.choice(5, n, p=areas / areas.sum())
            u, w = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
            x = np.select([face == 0, face == 1], [hx, -hx], u * hx)
            y = np.select([face == 2, face == 3], [hy, -hy], np.where(face < 2, u * hy, w * hy))
            z = np.where(face == 4, h, rng.uniform(0, h, n))
            c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
            local = np.stack([x * c - y * s, x * s + y * c], 1)
        return np.column_stack([local + self.center_m, z])

    def area_m2(self) -> float:
        """The area of the sides and the top (the cloud's share of this piece)."""
        h = self.height_m
        if self.shape == "cylinder":
            r = self.half_m[0]
            return 2 * np.pi * r * h + np.pi * r * r
        hx, hy = self.half_m
        return 4 * (hx + hy) * h + 4 * hx * hy

    @classmethod
    def from_dict(cls, d: dict) -> "Piece":
        return cls(str(d["name"]), str(d["kind"]), str(d["shape"]), tuple(float(x) for x in d["center_m"]),
                   tuple(float(x) for x in d["half_m"]), float(d["yaw_rad"]), float(d["height_m"]))


@dataclass(frozen=True)
class NavSceneConfig:
    rooms: tuple[int, int] = (1, 4)
    room_side_m: tuple[float, float] = (2.4, 5.0)  # the sides a room is cut to, about
    max_side_m: float = 10.0
    min_room_side_m: float = 2.0
    wall_thickness_m: float = 0.1
    wall_height_m: float = 2.5
    door_width_m: tuple[float, float] = (0.8, 1.1)
    furniture_per_m2: float = 0.3  # attempts per square metre of floor
    grid_m: float = 0.02  # occupancy cell side
    max_tries: int = 400

    def __post_init__(self) -> None:
        if not (0.005 <= self.grid_m <= 0.1) or self.wall_thickness_m <= 0 or self.wall_height_m <= 0:
            raise ValueError("grid_m must lie in [0.005, 0.1] m, and the walls' thickness and height be positive")


@dataclass(frozen=True)
class Door:
    """A doorway: the gap of an interior wall, ``center_m``, ``width_m``; ``axis`` 0 for a wall
    along x (the door is crossed along y), 1 for a wall along y."""

    center_m: tuple[float, float]
    width_m: float
    axis: int

    def keep_clear(self) -> "Piece":
        """The floor on both sides of the doorway that furniture must leave free."""
        along, across = self.width_m / 2 + 0.1, 0.6
        half = (along, across) if self.axis == 0 else (across, along)
        return Piece("door_zone", "clutter", "box", self.center_m, half, 0.0, 1.0)


@dataclass(frozen=True)
class NavScene:
    scene_id: int
    seed: int
    size_m: tuple[float, float]
    rooms: tuple[tuple[float, float, float, float], ...]  # (x0, y0, x1, y1) inside the outer walls
    doors: tuple[Door, ...]
    pieces: tuple[Piece, ...]  # walls first, then furniture
    config: NavSceneConfig = field(default_factory=NavSceneConfig)

    def to_dict(self) -> dict:
        return {"scene_id": self.scene_id, "seed": self.seed, "size_m": list(self.size_m),
                "rooms": [list(r) for r in self.rooms], "doors": [asdict(d) for d in self.doors],
                "pieces": [asdict(p) for p in self.pieces], "config": asdict(self.config)}

    @classmethod
    def from_dict(cls, d: dict) -> "NavScene":
        """The scene of a ``scene.json``; a bad value raises ``ValueError`` (or ``KeyError``, ``TypeError``)."""
        cfg = NavSceneConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["config"].items()})
        doors = tuple(Door(tuple(x["center_m"]), float(x["width_m"]), int(x["axis"])) for x in d["doors"])
        size = tuple(float(x) for x in d["size_m"])
        if len(size) != 2 or not all(np.isfinite(size)) or min(size) <= 0:
            raise ValueError(f"size_m must be 2 positive numbers, not {d['size_m']}")
        return cls(int(d["scene_id"]), int(d["seed"]), size,
                   tuple(tuple(float(x) for x in r) for r in d["rooms"]), doors,
                   tuple(Piece.from_dict(p) for p in d["pieces"]), cfg)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n"

    @property
    def furniture(self) -> tuple[Piece, ...]:
        return tuple(p for p in self.pieces if p.kind != "wall")

    def mjcf(self) -> str:
        """Standalone MJCF of the floor, walls and furniture (the robot is added by ``harness.nav.robot``)."""
        fmt = lambda v: " ".join(f"{x:.6g}" for x in v)  # noqa: E731
        w, d = self.size_m
        lines = [f'<mujoco model="nav_{self.scene_id:04d}">', "  <worldbody>",
                 f'    <geom name="floor" type="plane" size="{fmt((w / 2 + 0.5, d / 2 + 0.5, 0.1))}" '
                 f'pos="{fmt((w / 2, d / 2, 0))}" rgba="0.6 0.6 0.6 1" contype="0" conaffinity="0"/>']
        for p in self.pieces:
            g = p.geom()
            lines.append(f'    <geom name="{g["name"]}" type="{g["type"]}" size="{fmt(g["size"])}" '
                         f'pos="{fmt(g["pos"])}" quat="{fmt(g["quat"])}" rgba="{fmt(g["rgba"])}"/>')
        lines += ["  </worldbody>", "</mujoco>", ""]
        return "\n".join(lines)

    def point_cloud(self, n: int = CLOUD_POINTS, seed: int = 0) -> np.ndarray:
        """(n, 3) float32 surface points: ``FLOOR_SHARE`` on the floor inside the walls, the rest on
        the walls and furniture, area-weighted (sides and tops)."""
        rng = np.random.default_rng([seed, self.scene_id])
        n_floor = int(round(n * FLOOR_SHARE))
        w, d = self.size_m
        floor = np.column_stack([rng.uniform(0, w, n_floor), rng.uniform(0, d, n_floor), np.zeros(n_floor)])
        areas = np.array([p.area_m2() for p in self.pieces])
        counts = rng.multinomial(n - n_floor, areas / areas.sum())
        parts = [floor] + [p.surface_points(int(k), rng) for p, k in zip(self.pieces, counts) if k]
        return np.concatenate(parts).astype(np.float32)
