"""Graspable objects: a union of convex parts, each a MuJoCo geom.

``ObjectAsset`` is the one description the physics, the penetration metric and the
point cloud all read. Primitive parts become native MuJoCo geoms; hulls become mesh
geoms. The built-in set is generated from a fixed seed, so names and shapes are the
same on every machine. User meshes are split into convex parts by CoACD and cached.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from harness.sim.transforms import quat_to_matrix

MESH_SUFFIXES = (".obj", ".stl", ".ply")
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
        hull = trimesh.convex.convex_hull(part.vertices)
        n = np.asarray(hull.face_normals)
        object.__setattr__(part, "_planes", (n, np.einsum("ij,ij->i", n, hull.triangles[:, 0])))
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


@lru_cache(maxsize=1)
def builtin_objects() -> dict[str, ObjectAsset]:
    return {name: ObjectAsset(name, parts) for name, parts in _builtin_specs()}


@lru_cache(maxsize=1)
def builtin_split() -> dict[str, tuple[str, ...]]:
    """The fixed 48/10 split: a seeded draw of 10 test objects, stratified by family."""
    names = list(builtin_objects())
    rng = np.random.default_rng(SEED + 1)
    families: dict[str, list[str]] = {}
    for n in names:
        families.setdefault(n.rsplit("_", 1)[0], []).append(n)
    quota = {"box": 2, "sphere": 1, "cylinder": 1, "capsule": 1, "convex": 3, "union": 2}
    test = sorted(str(x) for f, q in quota.items() for x in rng.choice(families[f], q, replace=False))
    train = [n for n in names if n not in test]
    assert len(train) == N_TRAIN and len(test) == N_TEST
    return {"train": tuple(train), "test": tuple(test), "all": tuple(names)}


def object_names(split: str) -> tuple[str, ...]:
    splits = builtin_split()
    if split in splits:
        return splits[split]
    names = tuple(s for s in split.split(",") if s)
    unknown = [n for n in names if n not in builtin_objects()]
    if unknown:
        raise ValueError(f"unknown object(s) {unknown}; use train, test, all or built-in names")
    return names


def expand_object_refs(spec: str) -> list[str]:
    """Objects named by a comma-separated ``spec`` of splits (train, test, all), built-in
    names, mesh files (OBJ, STL, PLY) and directories (every mesh file in them, sorted),
    mixed freely. Mesh paths come back absolute, so a grasp file that names them can be
    read from anywhere; duplicates are dropped, order is kept."""
    out: list[str] = []
    for item in (x.strip() for x in spec.split(",")):
        if not item:
            continue
        path = Path(item).expanduser()
        if item in builtin_split():
            refs = list(builtin_split()[item])
        elif item in builtin_objects():
            refs = [item]
        elif path.is_dir():
            refs = sorted(str(p.resolve()) for p in path.iterdir() if p.is_file() and is_mesh_ref(p.name))
            if not refs:
                raise ValueError(f"directory {item!r} holds no .obj, .stl or .ply file")
        elif is_mesh_ref(item):
            refs = [str(path.resolve())]
        else:
            raise ValueError(f"unknown object {item!r}: not train/test/all, a built-in name, a mesh file "
                             "(.obj/.stl/.ply) or a directory of them")
        out += [r for r in refs if r not in out]
    if not out:
        raise ValueError("no objects given")
    return out


# ---------------------------------------------------------------- user meshes

def cache_dir() -> Path:
    d = Path(os.environ.get("HARNESS_CACHE", Path.home() / ".cache" / "harness"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def is_mesh_ref(ref: str) -> bool:
    return ref.lower().endswith(MESH_SUFFIXES)


def load_mesh_object(path: str | Path, scale: float = 1.0, threshold: float = 0.05) -> ObjectAsset:
    """Load a mesh file, scale it, and split it into convex parts with CoACD (cached)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"mesh file {str(path)!r} does not exist")
    data = path.read_bytes()
    try:
        mesh = trimesh.load(path, file_type=path.suffix[1:].lower(), force="mesh")
        mesh.faces  # noqa: B018 - a face pointing past the vertices fails here
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds for a broken file
        raise ValueError(f"mesh file {str(path)!r} cannot be read: {type(e).__name__}: {e}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {str(path)!r} holds no triangles")
    mesh.apply_scale(scale)
    key = hashlib.sha256(data + f"|{scale!r}|{threshold!r}".encode()).hexdigest()[:24]
    cached = cache_dir() / "coacd" / f"{key}.npz"
    if cached.exists():
        with np.load(cached) as z:
            hulls = [z[k] for k in sorted(z.files, key=lambda k: int(k[1:]))]
    else:
        import coacd

        coacd.set_log_level("error")
        parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=threshold, seed=0)
        hulls = [np.asarray(v, float) for v, _ in parts]
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_suffix(".tmp.npz")
        np.savez(tmp, **{f"p{i}": h for i, h in enumerate(hulls)})
        os.replace(tmp, cached)
    return ObjectAsset(
        name=str(path), parts=tuple(Part("mesh", vertices=h) for h in hulls), surface=mesh
    )


def resolve_object(ref: str, scale: float = 1.0) -> ObjectAsset:
    """A built-in name, or the path to an OBJ, STL or PLY file."""
    if is_mesh_ref(ref):
        return load_mesh_object(ref, scale)
    objs = builtin_objects()
    if ref not in objs:
        raise ValueError(f"unknown object {ref!r}: not a built-in name and not an .obj/.stl/.ply path")
    return objs[ref]
