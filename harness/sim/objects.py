"""Graspable objects: a union of convex parts, each a MuJoCo geom.

``ObjectAsset`` is the one description the physics, the penetration metric and the
point cloud all read. Primitive parts become native MuJoCo geoms; hulls become mesh
geoms. The built-in set is generated from a fixed seed, so names and shapes are the
same on every machine. Mesh files become convex parts in ``harness.sim.meshes``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from harness.sim.meshes import COACD_THRESHOLD, cache_dir, decompose, hull_halfspaces, is_mesh_ref, is_pieces_dir  # noqa: F401 - cache_dir and is_mesh_ref are this module's API too
from harness.sim.transforms import quat_to_matrix

DEFAULT_DENSITY = 500.0


@dataclass(frozen=True)
class Part:
    """A convex part. ``size`` follows MuJoCo's geom conventions (half sizes)."""

    kind: str  # box | sphere | cylinder | capsule | mesh
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    vertices: np.ndarray | None = field(default=None, compare=False)
    _planes: tuple | None = field(default=None, compare=False, repr=False)

    def local(self, p: np.ndarray) -> np.ndarray:
        R = quat_to_matrix(self.quat)
        return (p - np.asarray(self.pos)) @ R

    def depth(self, p: np.ndarray) -> np.ndarray:
        """Signed depth of points p (object frame, (N, 3)) inside this part; > 0 inside.

        Exact for every kind: the distance to the nearest boundary point for points
        inside, and a negative value (not necessarily the distance) outside.
        """
        x = self.local(p)
        s = self.size
        if self.kind == "sphere":
            return s[0] - np.linalg.norm(x, axis=1)
        if self.kind == "box":
            return np.min(np.asarray(s[:3]) - np.abs(x), axis=1)
        if self.kind == "cylinder":
            return np.minimum(s[0] - np.linalg.norm(x[:, :2], axis=1), s[1] - np.abs(x[:, 2]))
        if self.kind == "capsule":
            z = np.clip(x[:, 2], -s[1], s[1])
            return s[0] - np.linalg.norm(x - np.stack([0 * z, 0 * z, z], 1), axis=1)
        normals, offsets = _hull_planes(self)
        return -np.max(x @ normals.T - offsets, axis=1)

    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """A hull part's outward unit normals n_i (F, 3) and offsets d_i (F,), in the part
        frame: inside = {x : n_i . x <= d_i}."""
        if self.kind != "mesh":
            raise ValueError(f"a {self.kind} part is not a hull")
        return _hull_planes(self)

    def trimesh(self) -> trimesh.Trimesh:
        s = self.size
        if self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=3, radius=s[0])
        elif self.kind == "box":
            m = trimesh.creation.box(extents=2 * np.asarray(s[:3]))
        elif self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=48)
        elif self.kind == "capsule":
            m = trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[24, 24])
        else:
            m = trimesh.convex.convex_hull(self.vertices)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = quat_to_matrix(self.quat), self.pos
        return m.apply_transform(T)


def _hull_planes(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals n_i and offsets d_i of the hull, inside = {x : n_i.x <= d_i}."""
    if part._planes is None:
        object.__setattr__(part, "_planes", hull_halfspaces(trimesh.convex.convex_hull(part.vertices)))
    return part._planes


@dataclass(frozen=True)
class ObjectAsset:
    name: str
    parts: tuple[Part, ...]
    density: float = DEFAULT_DENSITY
    surface: trimesh.Trimesh | None = field(default=None, compare=False, repr=False)
    """The true surface when it is not the union of the parts (user meshes)."""

    def depth(self, p: np.ndarray) -> np.ndarray:
        """Depth of points inside the object (> 0 inside, <= 0 outside).

        Inside/outside comes from the convex parts. With a true surface (user meshes)
        the depth of an inside point is its exact distance to that surface; otherwise
        it is the largest depth into any one part, exact away from where parts join
        and a lower bound there.
        """
        d = np.max(np.stack([part.depth(p) for part in self.parts]), axis=0)
        if self.surface is not None and (d > 0).any():
            inside = d > 0
            d[inside] = trimesh.proximity.closest_point(self.surface, p[inside])[1]
        return d

    def point_cloud(self, n: int = 2048, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``n`` surface points and outward normals, (n, 3) each, in the object frame."""
        rng = np.random.default_rng(seed)
        if self.surface is not None:
            pts, fid = trimesh.sample.sample_surface(self.surface, n, seed=rng)
            return np.asarray(pts), np.asarray(self.surface.face_normals[fid])
        meshes = [p.trimesh() for p in self.parts]
        areas = np.array([m.area for m in meshes])
        pts_all, nrm_all = [], []
        got = 0
        while got < n:
            counts = rng.multinomial(2 * n, areas / areas.sum())
            for i, (m, c) in enumerate(zip(meshes, counts)):
                if c == 0:
                    continue
                pts, fid = trimesh.sample.sample_surface(m, int(c), seed=rng)
                others = [q for j, q in enumerate(self.parts) if j != i]
                keep = np.ones(len(pts), bool)
                for q in others:
                    keep &= q.depth(pts) <= 1e-6
                pts_all.append(pts[keep])
                nrm_all.append(m.face_normals[fid][keep])
                got += int(keep.sum())
        pts, nrm = np.concatenate(pts_all), np.concatenate(nrm_all)
        order = rng.permutation(len(pts))[:n]
        return pts[order], nrm[order]

    def bounding_radius(self) -> float:
        return float(max(np.linalg.norm(m.vertices, axis=1).max() for m in map(Part.trimesh, self.parts)))


# ---------------------------------------------------------------- built-in set

SEED = 0
N_TRAIN, N_TEST = 48, 10


def _rot_quat(rng: np.random.Generator) -> tuple[float, float, float, float]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(v) for v in q)


def _yaw(a: float) -> tuple[float, float, float, float]:
    return (float(np.cos(a / 2)), 0.0, 0.0, float(np.sin(a / 2)))


def _builtin_specs() -> list[tuple[str, tuple[Part, ...]]]:
    """The 58 built-in objects: primitives, random convex hulls, non-convex unions."""
    rng = np.random.default_rng(SEED)
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    out: list[tuple[str, tuple[Part, ...]]] = []
    for i in range(10):
        out.append((f"box_{i:02d}", (Part("box", (u(0.018, 0.035), u(0.018, 0.035), u(0.02, 0.045))),)))
    for i in range(6):
        out.append((f"sphere_{i:02d}", (Part("sphere", (u(0.022, 0.04),)),)))
    for i in range(8):
        out.append((f"cylinder_{i:02d}", (Part("cylinder", (u(0.018, 0.035), u(0.025, 0.05))),)))
    for i in range(6):
        out.append((f"capsule_{i:02d}", (Part("capsule", (u(0.016, 0.03), u(0.015, 0.035))),)))
    for i in range(14):
        radii = np.array([u(0.02, 0.045), u(0.02, 0.045), u(0.02, 0.045)])
        d = rng.normal(size=(int(rng.integers(8, 24)), 3))
        v = d / np.linalg.norm(d, axis=1, keepdims=True) * radii
        v -= v.mean(axis=0)
        out.append((f"convex_{i:02d}", (Part("mesh", vertices=np.round(v, 6)),)))
    for i in range(14):
        out.append((f"union_{i:02d}", _union(i % 7, rng)))
    return out


def _union(kind: int, rng: np.random.Generator) -> tuple[Part, ...]:
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    if kind == 0:  # L-shape
        a, t, h = u(0.035, 0.05), u(0.012, 0.018), u(0.015, 0.025)
        return (Part("box", (a, t, h), (0, -a + t, 0)), Part("box", (t, a, h), (-a + t, 0, 0)))
    if kind == 1:  # T-shape
        a, t, h = u(0.035, 0.05), u(0.012, 0.018), u(0.015, 0.025)
        return (Part("box", (a, t, h), (0, a - t, 0)), Part("box", (t, a, h), (0, 0, 0)))
    if kind == 2:  # dumbbell
        r, L, rb = u(0.008, 0.012), u(0.03, 0.045), u(0.02, 0.03)
        return (Part("cylinder", (r, L)), Part("sphere", (rb,), (0, 0, L)), Part("sphere", (rb,), (0, 0, -L)))
    if kind == 3:  # mug: body plus a handle of three boxes
        r, h, t = u(0.025, 0.035), u(0.03, 0.045), 0.006
        x0, w = r + 0.012, u(0.012, 0.02)
        return (
            Part("cylinder", (r, h)),
            Part("box", (0.008, t, t), (r + 0.004, 0, w)),
            Part("box", (0.008, t, t), (r + 0.004, 0, -w)),
            Part("box", (t, t, w + t), (x0, 0, 0)),
        )
    if kind == 4:  # plus / cross
        a, t, h = u(0.035, 0.05), u(0.01, 0.016), u(0.015, 0.025)
        return (Part("box", (a, t, h)), Part("box", (t, a, h), quat=_yaw(0.0)))
    if kind == 5:  # U-shape
        a, t, h = u(0.035, 0.045), u(0.01, 0.015), u(0.015, 0.025)
        return (
            Part("box", (a, t, h), (0, -a + t, 0)),
            Part("box", (t, a, h), (-a + t, 0, 0)),
            Part("box", (t, a, h), (a - t, 0, 0)),
        )
    # hammer-like: a handle capsule and a box head
    r, L = u(0.01, 0.014), u(0.04, 0.055)
    hx, hy, hz = u(0.03, 0.04), u(0.012, 0.018), u(0.012, 0.018)
    return (Part("capsule", (r, L)), Part("box", (hx, hy, hz), (0, 0, L + hz)))


# ---------------------------------------------------------------- the procedural training families

PROCEDURAL_SEED = 11
N_PER_FAMILY = 52
N_VAL_PER_FAMILY = 4
PROCEDURAL_FAMILIES = ("revolve", "prism", "plate", "hull", "compound", "scaled")


def _frustums(profile: list[tuple[float, float]], sections: int = 24) -> tuple[Part, ...]:
    """A surface of revolution about z, as one convex frustum per segment of the (z, r) profile."""
    a = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)
    parts = []
    for (z0, r0), (z1, r1) in zip(profile[:-1], profile[1:]):
        v = np.concatenate([ring * r0 + [0, 0, z0], ring * r1 + [0, 0, z1]])
        parts.append(Part("mesh", vertices=np.round(v, 6)))
    return tuple(parts)


def _polygon(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A random convex polygon (k, 2) of 3-8 corners about the origin, ``radius`` on average."""
    k = int(rng.integers(3, 9))
    a = np.sort(rng.uniform(0, 2 * np.pi, k)) if k > 4 else np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(0, np.pi)
    r = radius * rng.uniform(0.75, 1.25, k)
    xy = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    hull = trimesh.convex.convex_hull(np.concatenate([np.c_[xy, np.zeros(k)], np.c_[xy, np.ones(k)]]))
    xy = np.unique(np.round(hull.vertices[:, :2], 6), axis=0)
    return xy - (xy.min(0) + xy.max(0)) / 2


def _extrusion(xy: np.ndarray, half_height: float) -> Part:
    v = np.concatenate([np.c_[xy, np.full(len(xy), -half_height)], np.c_[xy, np.full(len(xy), half_height)]])
    return Part("mesh", vertices=np.round(v, 6))


def _primitive(rng: np.random.Generator, scale: float) -> Part:
    u = lambda a, b: float(rng.uniform(a, b)) * scale  # noqa: E731
    kind = ("box", "sphere", "cylinder", "capsule")[int(rng.integers(4))]
    size = {"box": (u(0.6, 1.2), u(0.6, 1.2), u(0.6, 1.2)), "sphere": (u(0.7, 1.2),),
            "cylinder": (u(0.5, 1.0), u(0.6, 1.4)), "capsule": (u(0.4, 0.8), u(0.6, 1.4))}[kind]
    return Part(kind, size, quat=_rot_quat(rng))


def _scaled(part: Part, s: float) -> Part:
    pos = tuple(float(v) * s for v in part.pos)
    if part.kind == "mesh":
        return Part("mesh", pos=pos, quat=part.quat, vertices=np.round(part.vertices * s, 6))
    return Part(part.kind, tuple(float(v) * s for v in part.size), pos, part.quat)


def _procedural_specs() -> list[tuple[str, tuple[Part, ...]]]:
    """``N_PER_FAMILY`` objects of each procedural training family, from their own seed:
    revolved profiles (bottles, cups, vases), extruded convex polygons, thin plates, hulls of
    random points in a box, unions of 2-4 random primitives at random placements, and the
    first 48 training objects scaled by 0.7-1.4."""
    rng = np.random.default_rng(PROCEDURAL_SEED)
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    out: list[tuple[str, tuple[Part, ...]]] = []
    for i in range(N_PER_FAMILY):  # revolve: a smooth random radius profile
        h, r0, k = u(0.05, 0.11), u(0.016, 0.032), int(rng.integers(4, 8))
        z = np.linspace(-h / 2, h / 2, k + 1)
        w = rng.normal(size=3) * [0.3, 0.2, 0.1]
        t = np.linspace(0, 1, k + 1)
        r = r0 * np.clip(1 + w[0] * np.sin(np.pi * t) + w[1] * np.sin(2 * np.pi * t + u(0, 6.3)) + w[2] * t, 0.45, 1.6)
        out.append((f"revolve_{i:02d}", _frustums(list(zip(z, r)), sections=20)))
    for i in range(N_PER_FAMILY):  # prism: an extruded convex polygon
        out.append((f"prism_{i:02d}", (_extrusion(_polygon(rng, u(0.018, 0.035)), u(0.015, 0.045)),)))
    for i in range(N_PER_FAMILY):  # plate: a thin extruded polygon
        out.append((f"plate_{i:02d}", (_extrusion(_polygon(rng, u(0.03, 0.05)), u(0.004, 0.009)),)))
    for i in range(N_PER_FAMILY):  # hull: random points in a box
        half = np.array([u(0.015, 0.045), u(0.015, 0.045), u(0.015, 0.045)])
        v = rng.uniform(-1, 1, size=(int(rng.integers(6, 30)), 3)) * half
        out.append((f"hull_{i:02d}", (Part("mesh", vertices=np.round(v - v.mean(0), 6)),)))
    for i in range(N_PER_FAMILY):  # compound: 2-4 primitives, each 1.2-2.8 cm from one placed before (most overlap)
        parts: list[Part] = []
        for _ in range(int(rng.integers(2, 5))):
            p = _primitive(rng, 0.018)
            if parts:
                anchor = parts[int(rng.integers(len(parts)))]
                d = rng.normal(size=3)
                pos = np.asarray(anchor.pos) + d / np.linalg.norm(d) * u(0.012, 0.028)
                p = Part(p.kind, p.size, tuple(float(x) for x in pos), p.quat)
            parts.append(p)
        c = np.mean([p.pos for p in parts], axis=0)
        out.append((f"compound_{i:02d}", tuple(Part(p.kind, p.size, tuple(float(x) for x in np.asarray(p.pos) - c),
                                                     p.quat, p.vertices) for p in parts)))
    base = dict(_builtin_specs())
    train48 = _split_58()["train"]
    for i in range(N_PER_FAMILY):  # scaled: a training object at another size
        src = train48[int(rng.integers(len(train48)))]
        s = u(0.7, 0.9) if rng.uniform() < 0.5 else u(1.1, 1.4)
        out.append((f"scaled_{i:02d}", tuple(_scaled(p, s) for p in base[src])))
    return out


# ---------------------------------------------------------------- the novel split

NOVEL_SEED = 7
NOVEL_FAMILIES = ("bowl", "superquadric", "bentcapsule", "ringmug", "tool", "torus", "stool", "jack", "frame")
N_NOVEL_CANDIDATES = 8
NOVEL_PER_FAMILY = 4
NOVEL = ("bowl_00", "bowl_01", "bowl_02", "bowl_03", "bentcapsule_02", "bentcapsule_03",
         "bentcapsule_04", "bentcapsule_06", "ringmug_03", "tool_01", "tool_02", "tool_04",
         "tool_05", "torus_00", "torus_01", "torus_03", "torus_05", "stool_01",
         "stool_02", "stool_03", "stool_04", "jack_00", "jack_01", "jack_02",
         "jack_03", "frame_07")  # python scripts/object_distances.py chose them


def _novel_specs() -> list[tuple[str, tuple[Part, ...]]]:
    """``N_NOVEL_CANDIDATES`` candidates of each of nine families no training family makes:
    bowls, superquadrics, bent capsules, mugs with round handles, tools with heads of other
    shapes, tori, stools (a seat on legs), jacks (three crossed capsules) and rectangular
    frames; from their own seed. ``NOVEL`` names the ones the split keeps."""
    rng = np.random.default_rng(NOVEL_SEED)
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    n = N_NOVEL_CANDIDATES
    out: list[tuple[str, tuple[Part, ...]]] = []
    for i in range(n):  # bowl: a base disk and a flared wall of tilted staves
        rb, rt, h, t, k = u(0.025, 0.032), u(0.038, 0.048), u(0.025, 0.035), 0.004, 10
        parts = [Part("cylinder", (rb, t / 2), (0, 0, -h / 2 + t / 2))]
        tilt = np.arctan2(rt - rb, h)
        for j in range(k):
            yaw = 2 * np.pi * j / k
            rm = (rb + rt) / 2
            c = (rm * np.cos(yaw), rm * np.sin(yaw), 0.0)
            q = _quat_mul(_yaw(yaw), (float(np.cos(tilt / 2)), 0.0, float(np.sin(tilt / 2)), 0.0))  # top outward
            half_w = np.pi * rm / k * 1.05
            parts.append(Part("box", (t / 2, half_w, h / 2 / np.cos(tilt)), c, q))
        out.append((f"bowl_{i:02d}", tuple(parts)))
    for i in range(n):  # superquadric (convex: both exponents <= 1)
        a = np.array([u(0.02, 0.04), u(0.02, 0.04), u(0.02, 0.045)])
        e1, e2 = u(0.3, 1.0), u(0.3, 1.0)
        eta, om = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 13), np.linspace(-np.pi, np.pi, 24, endpoint=False))
        f = lambda x, e: np.sign(x) * np.abs(x) ** e  # noqa: E731
        v = np.stack([a[0] * f(np.cos(eta), e1) * f(np.cos(om), e2), a[1] * f(np.cos(eta), e1) * f(np.sin(om), e2),
                      a[2] * f(np.sin(eta), e1)], -1).reshape(-1, 3)
        out.append((f"superquadric_{i:02d}", (Part("mesh", vertices=np.round(np.unique(np.round(v, 6), axis=0), 6)),)))
    for i in range(n):  # bent capsule: capsules along an arc
        r, R, span, k = u(0.011, 0.016), u(0.04, 0.07), u(1.2, 2.2), 4
        parts = []
        for j in range(k):
            th = -span / 2 + span * (j + 0.5) / k
            seg = span / k * R / 2
            phi = th + np.pi / 2  # the capsule's axis along the arc's tangent
            parts.append(Part("capsule", (r, seg), (R * np.sin(th), 0.0, R * np.cos(th) - R),
                              (float(np.cos(phi / 2)), 0.0, float(np.sin(phi / 2)), 0.0)))
        out.append((f"bentcapsule_{i:02d}", tuple(parts)))
    for i in range(n):  # mug with a round handle of capsules
        r, h = u(0.025, 0.034), u(0.03, 0.045)
        rh, th = u(0.014, 0.02), 0.005
        parts = [Part("cylinder", (r, h))]
        for j in range(5):  # the outer half of a circle of radius rh, centred just outside the wall
            a0 = -np.pi / 2 + np.pi * (j + 0.5) / 5
            parts.append(Part("capsule", (th, np.pi * rh / 10 * 1.1), (r + 0.6 * rh + rh * np.cos(a0), 0.0, rh * np.sin(a0)),
                              (float(np.cos(-a0 / 2)), 0.0, float(np.sin(-a0 / 2)), 0.0)))
        out.append((f"ringmug_{i:02d}", tuple(parts)))
    for i in range(n):  # tool: a handle and a mallet, axe or spatula head
        r, L = u(0.009, 0.013), u(0.04, 0.055)
        handle = Part("capsule", (r, L))
        kind = i % 3
        if kind == 0:
            head = Part("cylinder", (u(0.016, 0.022), u(0.03, 0.04)), (0, 0, L + 0.02), (float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4)), 0.0, 0.0))
        elif kind == 1:
            head = Part("box", (u(0.035, 0.045), u(0.004, 0.006), u(0.015, 0.022)), (u(0.01, 0.02), 0, L + 0.015))
        else:
            head = Part("box", (u(0.02, 0.028), u(0.003, 0.004), u(0.025, 0.035)), (0, 0, L + 0.03))
        out.append((f"tool_{i:02d}", (handle, head)))
    for i in range(n):  # torus: a ring of capsules in the xy plane
        R, r, k = u(0.028, 0.045), u(0.007, 0.013), 10
        parts = []
        for j in range(k):
            a0 = 2 * np.pi * j / k
            q = _quat_mul(_yaw(a0), (float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4)), 0.0, 0.0))  # axis along the tangent
            parts.append(Part("capsule", (r, np.pi * R / k), (R * np.cos(a0), R * np.sin(a0), 0.0), q))
        out.append((f"torus_{i:02d}", tuple(parts)))
    for i in range(n):  # stool: a round or square seat on 3-4 legs
        rs, ts, hl, rl, k = u(0.03, 0.045), u(0.004, 0.007), u(0.02, 0.035), u(0.004, 0.007), int(rng.integers(3, 5))
        seat = Part("cylinder", (rs, ts), (0, 0, hl)) if i % 2 == 0 else Part("box", (rs * 0.85, rs * 0.85, ts), (0, 0, hl))
        parts = [seat]
        for j in range(k):
            a0 = 2 * np.pi * j / k + np.pi / 4
            parts.append(Part("cylinder", (rl, hl / 2 + ts / 2), (0.7 * rs * np.cos(a0), 0.7 * rs * np.sin(a0), hl / 2 - ts / 2)))
        c = np.mean([p.pos for p in parts], axis=0)
        out.append((f"stool_{i:02d}", tuple(Part(p.kind, p.size, tuple(float(x) for x in np.asarray(p.pos) - c), p.quat)
                                           for p in parts)))
    for i in range(n):  # jack: three crossed capsules
        r, L = u(0.006, 0.01), u(0.025, 0.04)
        c45 = float(np.cos(np.pi / 4))
        axes = [(1.0, 0.0, 0.0, 0.0), (c45, c45, 0.0, 0.0), (c45, 0.0, c45, 0.0)]
        out.append((f"jack_{i:02d}", tuple(Part("capsule", (r, L * u(0.8, 1.2)), quat=q) for q in axes)))
    for i in range(n):  # frame: four bars round a rectangular hole
        a, b, t, d = u(0.03, 0.045), u(0.025, 0.04), u(0.005, 0.009), u(0.005, 0.012)
        out.append((f"frame_{i:02d}", (Part("box", (a, t, d), (0, b - t, 0)), Part("box", (a, t, d), (0, -b + t, 0)),
                                        Part("box", (t, b - 2 * t, d), (a - t, 0, 0)),
                                        Part("box", (t, b - 2 * t, d), (-a + t, 0, 0)))))
    return out


def _quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


@lru_cache(maxsize=1)
def builtin_objects() -> dict[str, ObjectAsset]:
    """The 58 original objects, the procedural training families, then the novel candidates."""
    return {name: ObjectAsset(name, parts)
            for name, parts in _builtin_specs() + _procedural_specs() + _novel_specs()}


def _split_58() -> dict[str, tuple[str, ...]]:
    """The original 48/10 split: a seeded draw of 10 test objects stratified by family."""
    names = [n for n, _ in _builtin_specs()]
    rng = np.random.default_rng(SEED + 1)
    families: dict[str, list[str]] = {}
    for n in names:
        families.setdefault(n.rsplit("_", 1)[0], []).append(n)
    quota = {"box": 2, "sphere": 1, "cylinder": 1, "capsule": 1, "convex": 3, "union": 2}
    test = sorted(str(x) for f, q in quota.items() for x in rng.choice(families[f], q, replace=False))
    return {"train": tuple(n for n in names if n not in test), "test": tuple(test)}


@lru_cache(maxsize=1)
def builtin_split() -> dict[str, tuple[str, ...]]:
    """The built-in splits.

    - ``test``: the original 10 test objects; ``train48``: the original 48 training objects.
    - ``val``: ``N_VAL_PER_FAMILY`` objects of each procedural family but ``scaled`` (a seeded
      draw), for model selection and tuning. The 4 ``scaled`` objects of the draw are in no
      split: each is a training object resized, so it could not validate.
    - ``train``: ``train48`` and the rest of the procedural families.
    - ``novel``: ``NOVEL``, the novel candidates farther from every training object than the
      90th percentile of the ``test`` objects' nearest-training distances
      (``harness.sim.shape_distance``; ``scripts/object_distances.py`` chose them).
    - ``all``: train, val and test.
    """
    old = _split_58()
    procedural = [n for n, _ in _procedural_specs()]
    rng = np.random.default_rng(PROCEDURAL_SEED + 1)
    drawn = sorted(str(x) for f in PROCEDURAL_FAMILIES
                   for x in rng.choice([n for n in procedural if n.startswith(f + "_")], N_VAL_PER_FAMILY, replace=False))
    val = [n for n in drawn if not n.startswith("scaled_")]
    train = old["train"] + tuple(n for n in procedural if n not in drawn)
    assert len(old["train"]) == N_TRAIN and len(old["test"]) == N_TEST
    return {"train": train, "val": tuple(val), "test": old["test"], "train48": old["train"],
            "all": train + tuple(val) + old["test"], "novel": NOVEL}


def object_names(split: str) -> tuple[str, ...]:
    splits = builtin_split()
    if split in splits:
        return splits[split]
    names = tuple(s for s in split.split(",") if s)
    unknown = [n for n in names if n not in builtin_objects()]
    if unknown:
        raise ValueError(f"unknown object(s) {unknown}; use a split (train, val, test, novel, train48, all) or built-in names")
    return names


def expand_object_refs(spec: str) -> list[str]:
    """Objects named by a comma-separated ``spec`` of splits (``builtin_split``), built-in
    names, mesh files (OBJ, STL, PLY), directories of convex pieces (one object each) and
    other directories (every mesh file and pieces directory in them, sorted), mixed freely.
    Mesh paths come back absolute, so a grasp file that names them can be read from anywhere;
    duplicates are dropped, order is kept."""
    out: list[str] = []
    for item in (x.strip() for x in spec.split(",")):
        if not item:
            continue
        path = Path(item).expanduser()
        if item in builtin_split():
            refs = list(builtin_split()[item])
        elif item in builtin_objects():
            refs = [item]
        elif is_pieces_dir(path):
            refs = [str(path.resolve())]  # one object, as its convex pieces
        elif path.is_dir():
            refs = sorted(str(p.resolve()) for p in path.iterdir() if p.is_file() and is_mesh_ref(p.name))
            refs += sorted(str(p.resolve()) for p in path.iterdir() if is_pieces_dir(p))
            if not refs:
                raise ValueError(f"directory {item!r} holds no .obj, .stl or .ply file and no directory of convex pieces")
        elif is_mesh_ref(item):
            refs = [str(path.resolve())]
        else:
            raise ValueError(f"unknown object {item!r}: not a split, a built-in name, a mesh file "
                             "(.obj/.stl/.ply) or a directory of them")
        out += [r for r in refs if r not in out]
    if not out:
        raise ValueError("no objects given")
    return out


# ---------------------------------------------------------------- user meshes

def load_mesh_object(path: str | Path, scale: float = 1.0, threshold: float = COACD_THRESHOLD) -> ObjectAsset:
    """A mesh file or pieces directory as convex parts (``harness.sim.meshes``: the file's own
    pieces, or CoACD's split of a single mesh, made once per file), scaled by ``scale``."""
    dec = decompose(path, threshold)
    surface = dec.surface.copy().apply_scale(scale) if dec.surface is not None else None
    parts = tuple(Part("mesh", vertices=np.asarray(h, float) * scale) for h in dec.hulls)
    return ObjectAsset(name=str(path), parts=parts, surface=surface)


def resolve_object(ref: str, scale: float = 1.0) -> ObjectAsset:
    """A built-in name, the path to an OBJ, STL or PLY file, or a directory of convex pieces."""
    if is_mesh_ref(ref):
        return load_mesh_object(ref, scale)
    objs = builtin_objects()
    if ref not in objs:
        raise ValueError(f"unknown object {ref!r}: not a built-in name, an .obj/.stl/.ply path or a directory "
                         "of convex pieces")
    return objs[ref]
