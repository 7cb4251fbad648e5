"""Seeded furnished floor plans for the navigation benchmark.

A plan is one to four rooms, made by cutting a rectangle in two (binary space partition) up to
three times; each cut is an interior wall with one doorway, so every room is reachable.
Furniture is boxes and cylinders: beds, sofas and shelves against a wall, tables and round
tables anywhere, chairs and clutter (bins, plants, boxes). A piece is kept only if it keeps
clear of the others and of the doorways' zones, and the floor the robot can use stays one
connected region (``Occupancy.connected``), so every free cell reaches every other.
"""

from __future__ import annotations

import numpy as np

from harness.nav.occupancy import Occupancy
from harness.nav.scene import Door, NavScene, NavSceneConfig, Piece


def _walls(size_m: tuple[float, float], cuts: list[tuple[int, float, float, float, Door]],
           t: float, h: float) -> list[Piece]:
    """The four outer walls (outside the floor rectangle) and each cut's wall, split at its door."""
    w, d = size_m
    out = [Piece("wall_s", "wall", "box", (w / 2, -t / 2), (w / 2 + t, t / 2), 0.0, h),
           Piece("wall_n", "wall", "box", (w / 2, d + t / 2), (w / 2 + t, t / 2), 0.0, h),
           Piece("wall_w", "wall", "box", (-t / 2, d / 2), (t / 2, d / 2), 0.0, h),
           Piece("wall_e", "wall", "box", (w + t / 2, d / 2), (t / 2, d / 2), 0.0, h)]
    for i, (axis, at, lo, hi, door) in enumerate(cuts):
        c = door.center_m[axis]  # the door's position along the wall
        for j, (a, b) in enumerate(((lo, c - door.width_m / 2), (c + door.width_m / 2, hi))):
            if b - a < 1e-3:
                continue
            mid, half = (a + b) / 2, (b - a) / 2
            center, hs = ((mid, at), (half, t / 2)) if axis == 0 else ((at, mid), (t / 2, half))
            out.append(Piece(f"wall{i}_{j}", "wall", "box", center, hs, 0.0, h))
    return out


def _floor_plan(rng: np.random.Generator, c: NavSceneConfig):
    """The outer size, the rooms and the cuts (axis, position, span and door of each interior wall)."""
    n_rooms = int(rng.integers(c.rooms[0], c.rooms[1] + 1))
    cols = 1 if n_rooms == 1 else 2
    rows = int(np.ceil(n_rooms / cols))
    side = lambda k: min(c.max_side_m, float(sum(rng.uniform(*c.room_side_m) for _ in range(k))))  # noqa: E731
    size = (side(cols), side(rows)) if rng.random() < 0.5 else (side(rows), side(cols))
    rooms = [(0.0, 0.0, size[0], size[1])]
    cuts = []
    t = c.wall_thickness_m
    while len(rooms) < n_rooms:
        k = int(np.argmax([max(r[2] - r[0], r[3] - r[1]) for r in rooms]))  # cut the biggest room
        x0, y0, x1, y1 = rooms.pop(k)
        axis = 1 if (x1 - x0) >= (y1 - y0) else 0  # 1: a wall along y (cuts x)
        lo, hi = (x0, x1) if axis == 1 else (y0, y1)
        if hi - lo < 2 * c.min_room_side_m + t:
            rooms.insert(k, (x0, y0, x1, y1))
            break
        at = float(rng.uniform(lo + c.min_room_side_m + t / 2, hi - c.min_room_side_m - t / 2))
        span = (y0, y1) if axis == 1 else (x0, x1)
        width = float(rng.uniform(*c.door_width_m))
        pos = float(rng.uniform(span[0] + width / 2 + 0.15, span[1] - width / 2 - 0.15))
        door = Door((at, pos) if axis == 1 else (pos, at), width, 1 if axis == 1 else 0)
        cuts.append((0 if axis == 0 else 1, at, span[0], span[1], door))
        if axis == 1:
            rooms += [(x0, y0, at - t / 2, y1), (at + t / 2, y0, x1, y1)]
        else:
            rooms += [(x0, y0, x1, at - t / 2), (x0, at + t / 2, x1, y1)]
    return size, rooms, cuts


# (kind, shape, sizes (w, d) or radius ranges, height range, placement)
FURNITURE = (
    ("bed", "box", ((1.4, 1.8), (1.9, 2.1)), (0.45, 0.6), "wall", 0.10),
    ("sofa", "box", ((1.5, 2.2), (0.8, 0.95)), (0.75, 0.9), "wall", 0.12),
    ("shelf", "box", ((0.6, 1.6), (0.3, 0.45)), (1.2, 2.0), "wall", 0.18),
    ("table", "box", ((0.8, 1.6), (0.6, 0.9)), (0.72, 0.78), "free", 0.14),
    ("round_table", "cylinder", ((0.35, 0.6),), (0.72, 0.78), "free", 0.08),
    ("chair", "box", ((0.42, 0.5), (0.42, 0.5)), (0.8, 1.0), "free", 0.18),
    ("clutter", "box", ((0.2, 0.5), (0.2, 0.5)), (0.3, 1.0), "free", 0.10),
    ("clutter", "cylinder", ((0.1, 0.22),), (0.3, 1.2), "free", 0.10),
)


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    if hi < lo:
        raise _NoFit
    return float(rng.uniform(lo, hi))


class _NoFit(Exception):
    """A proposed piece larger than its room."""


def _propose(rng: np.random.Generator, room: tuple, n: int) -> Piece:
    kinds = np.array([f[5] for f in FURNITURE])
    kind, shape, sizes, height, where, _ = FURNITURE[int(rng.choice(len(FURNITURE), p=kinds / kinds.sum()))]
    x0, y0, x1, y1 = room
    h = float(rng.uniform(*height))
    name = f"{kind}{n}"
    if shape == "cylinder":
        r = float(rng.uniform(*sizes[0]))
        return Piece(name, kind, shape, (_u(rng, x0 + r, x1 - r), _u(rng, y0 + r, y1 - r)),
                     (r,), 0.0, h)
    a, b = float(rng.uniform(*sizes[0])) / 2, float(rng.uniform(*sizes[1])) / 2  # width, depth halves
    if where == "wall":  # its back to one of the room's four walls, turned to face in
        side = int(rng.integers(4))
        gap = float(rng.uniform(0.0, 0.04))
        if side < 2:  # the south or north wall: width along x
            cx = _u(rng, x0 + a, x1 - a)
            cy = y0 + b + gap if side == 0 else y1 - b - gap
            return Piece(name, kind, shape, (cx, cy), (a, b), 0.0, h)
        cy = _u(rng, y0 + a, y1 - a)
        cx = x0 + b + gap if side == 2 else x1 - b - gap
        return Piece(name, kind, shape, (cx, cy), (b, a), 0.0, h)
    yaw = float(rng.uniform(0, np.pi)) if kind != "table" or rng.random() < 0.3 else float(rng.integers(2) * np.pi / 2)
    r = float(np.hypot(a, b))
    return Piece(name, kind, shape, (_u(rng, x0 + r * 0.7, x1 - r * 0.7),
                                     _u(rng, y0 + r * 0.7, y1 - r * 0.7)), (a, b), yaw, h)


def make_scene(scene_id: int, seed: int, config: NavSceneConfig = NavSceneConfig()) -> NavScene:
    """Scene ``scene_id`` of ``seed``: the same on every machine (its own generator)."""
    rng = np.random.default_rng([seed, scene_id])
    size, rooms, cuts = _floor_plan(rng, config)
    walls = _walls(size, cuts, config.wall_thickness_m, config.wall_height_m)
    doors = tuple(cut[4] for cut in cuts)
    zones = [d.keep_clear() for d in doors]
    furniture: list[Piece] = []
    base = NavScene(scene_id, seed, size, tuple(rooms), doors, tuple(walls), config)
    occ = Occupancy.of(base)
    area = sum((r[2] - r[0]) * (r[3] - r[1]) for r in rooms)
    attempts = int(round(config.furniture_per_m2 * area))
    for _ in range(attempts):
        room = rooms[int(rng.choice(len(rooms), p=[(r[2] - r[0]) * (r[3] - r[1]) / area for r in rooms]))]
        for _try in range(config.max_tries // max(attempts, 1) + 1):
            try:
                p = _propose(rng, room, len(furniture))
            except _NoFit:
                continue
            if any(_overlaps(p, q, 0.05) for q in furniture) or any(_overlaps(p, z, 0.0) for z in zones):
                continue
            grown = occ.with_piece(p)
            if grown.connected():
                furniture.append(p)
                occ = grown
            break
    return NavScene(scene_id, seed, size, tuple(rooms), doors, tuple(walls + furniture), config)


def _overlaps(p: Piece, q: Piece, gap_m: float) -> bool:
    """Whether two footprints come closer than ``gap_m`` (sampled on ``p``'s outline and centre)."""
    if np.hypot(p.center_m[0] - q.center_m[0], p.center_m[1] - q.center_m[1]) > p.bound_m + q.bound_m + gap_m:
        return False
    return bool(q.contains(_outline(p), gap_m).any() or p.contains(_outline(q), gap_m).any())


def _outline(p: Piece, n: int = 24) -> np.ndarray:
    if p.shape == "cylinder":
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        return np.column_stack([np.cos(a), np.sin(a)]) * p.half_m[0] + p.center_m
    hx, hy = p.half_m
    t = np.linspace(-1, 1, n // 4)
    local = np.concatenate([np.column_stack([t * hx, np.full_like(t, s * hy)]) for s in (-1, 1)]
                           + [np.column_stack([np.full_like(t, s * hx), t * hy]) for s in (-1, 1)] + [[[0, 0]]])
    c, s = np.cos(p.yaw_rad), np.sin(p.yaw_rad)
    return local @ np.array([[c, s], [-s, c]]) + p.center_m


def split_ids(n_scenes: int, n_test: int, seed: int) -> dict[str, list[int]]:
    """A seeded split of the scene ids: ``n_test`` test scenes, the rest train."""
    perm = np.random.default_rng([seed, 24]).permutation(n_scenes)
    test = sorted(int(i) for i in perm[:n_test])
    return {"train": sorted(int(i) for i in perm[n_test:]), "test": test}
