"""Mesh files as convex pieces: what a user's or a dataset's object file becomes.

    several pieces: an OBJ with several ``o`` objects or ``g`` groups, each a closed mesh
                    (DexGraspNet's ``decomposed.obj``), or a directory of pieces
                    (DexGraspBench's ``convex_piece_*.obj``)
                        -> one piece each, as the file gives them; a piece that is not
                           convex within ``CONVEX_TOL`` is split on its own by CoACD
    one mesh:       an OBJ, STL or PLY, or an OBJ whose groups are not all closed (the
                    patches of one surface)
                        -> CoACD (``threshold`` 0.05), cached on disk by the file's bytes

A file is decomposed once, at its own scale (``decompose``); an object scale then multiplies
the pieces' vertices, which is exact for a uniform scale. Each process keeps the
decomposition of each file it has read, keyed by the file's size and mtime, so a second scale
of the same file costs a multiplication and an edited file is read again.

Convexity of a piece: with H its convex hull and d the diagonal of H's bounding box, the piece
is convex when every vertex lies within ``CONVEX_TOL`` x d of H's surface and, for a closed
piece, its volume is at least (1 - ``CONVEX_TOL``) x H's.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

MESH_SUFFIXES = (".obj", ".stl", ".ply")
PIECE_GLOB = "convex_piece_*.obj"
CONVEX_TOL = 0.01
COACD_THRESHOLD = 0.05


@dataclass(frozen=True)
class Decomposition:
    """Convex pieces of a mesh file at the file's own scale."""

    hulls: tuple[np.ndarray, ...]  # each (V, 3): the vertices of one convex part
    surface: trimesh.Trimesh | None  # the file's surface, for a single mesh split by CoACD
    n_pieces: int  # pieces the file gave (1 for a single mesh)
    n_split: int  # of those, how many were not convex and went through CoACD


def is_pieces_dir(path: str | Path) -> bool:
    p = Path(path)
    return p.is_dir() and any(p.glob(PIECE_GLOB))


def is_mesh_ref(ref: str) -> bool:
    """A mesh file (.obj, .stl, .ply) or a directory of convex pieces; a built-in object's name
    has no path separator, so it never names a directory."""
    return ref.lower().endswith(MESH_SUFFIXES) or (os.sep in ref and is_pieces_dir(ref))


def _natural(name: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def piece_files(path: str | Path) -> list[Path]:
    return sorted(Path(path).glob(PIECE_GLOB), key=lambda p: _natural(p.name))


def mesh_signature(ref: str) -> tuple | None:
    """Size and mtime of a mesh file (of each piece of a directory), so an edited one is read again."""
    try:
        files = piece_files(ref) if os.path.isdir(ref) else [Path(ref)]
        return tuple((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files)
    except OSError:
        return None


def mesh_sha256(ref: str) -> str:
    """SHA-256 of a mesh file's bytes, or of a pieces directory's files (names and bytes) in order."""
    if not os.path.isdir(ref):
        return hashlib.sha256(Path(ref).read_bytes()).hexdigest()
    h = hashlib.sha256()
    for f in piece_files(ref):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def cache_dir() -> Path:
    d = Path(os.environ.get("HARNESS_CACHE", Path.home() / ".cache" / "harness"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def _read(path: Path, **kw) -> trimesh.Trimesh | trimesh.Scene:
    try:
        mesh = trimesh.load(path, file_type=path.suffix[1:].lower(), **kw)
        for g in mesh.geometry.values() if isinstance(mesh, trimesh.Scene) else [mesh]:
            g.faces  # noqa: B018 - a face pointing past the vertices fails here
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds for a broken file
        raise ValueError(f"mesh file {str(path)!r} cannot be read: {type(e).__name__}: {e}") from None
    return mesh


def _pieces(path: Path) -> list[trimesh.Trimesh]:
    """The pieces a file or directory gives: a directory's piece files, an OBJ's objects and
    groups (in natural order of their names), or the one mesh of any other file."""
    if path.is_dir():
        out = []
        for f in piece_files(path):
            m = _read(f, force="mesh")
            if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
                raise ValueError(f"piece {str(f)!r} holds no triangles")
            out.append(m)
        return out
    if path.suffix.lower() == ".obj":
        scene = _read(path, force="scene", split_objects=True, split_groups=True, group_material=False)
        geoms = [scene.geometry[k] for k in sorted(scene.geometry, key=_natural)]
        geoms = [g for g in geoms if isinstance(g, trimesh.Trimesh) and len(g.faces)]
        if len(geoms) > 1 and all(g.is_watertight for g in geoms):
            return geoms
    mesh = _read(path, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {str(path)!r} holds no triangles")
    return [mesh]


def hull_halfspaces(hull: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """A convex hull's outward unit face normals n_i (F, 3) and offsets d_i (F,): inside is
    {x : n_i . x <= d_i}."""
    normals = np.asarray(hull.face_normals)
    return normals, np.einsum("ij,ij->i", normals, hull.triangles[:, 0])


def concavity(piece: trimesh.Trimesh) -> float:
    """How far ``piece`` is from convex, relative to its size: the largest of (the deepest
    vertex below its hull's surface / the hull's bounding diagonal) and, for a closed piece,
    1 - its volume / the hull's."""
    hull = trimesh.convex.convex_hull(piece.vertices)
    normals, offsets = hull_halfspaces(hull)
    depth = float(np.max(-np.max(piece.vertices @ normals.T - offsets, axis=1), initial=0.0))
    diag = float(np.linalg.norm(np.ptp(hull.vertices, axis=0)))
    out = depth / diag if diag > 0 else 0.0
    if piece.is_watertight and hull.volume > 0:
        out = max(out, 1.0 - abs(float(piece.volume)) / float(hull.volume))
    return out


def _coacd(vertices: np.ndarray, faces: np.ndarray, threshold: float, key: bytes) -> list[np.ndarray]:
    """CoACD's convex parts of a mesh, cached under ``cache_dir()/coacd`` by ``key``."""
    name = hashlib.sha256(key + f"|{threshold!r}".encode()).hexdigest()[:24]
    cached = cache_dir() / "coacd" / f"{name}.npz"
    if cached.exists():
        with np.load(cached) as z:
            return [z[k] for k in sorted(z.files, key=lambda k: int(k[1:]))]
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(vertices, float), np.asarray(faces)), threshold=threshold, seed=0)
    hulls = [np.asarray(v, float) for v, _ in parts]
    cached.parent.mkdir(parents=True, exist_ok=True)
    tmp = cached.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **{f"p{i}": h for i, h in enumerate(hulls)})
    os.replace(tmp, cached)
    return hulls


@lru_cache(maxsize=64)
def _decompose(path: str, signature: tuple | None, threshold: float) -> Decomposition:
    p = Path(path)
    pieces = _pieces(p)
    if len(pieces) == 1 and not p.is_dir():
        mesh = pieces[0]
        return Decomposition(tuple(_coacd(mesh.vertices, mesh.faces, threshold, p.read_bytes())), mesh, 1, 1)
    hulls: list[np.ndarray] = []
    n_split = 0
    for piece in pieces:
        if concavity(piece) <= CONVEX_TOL:
            hulls.append(np.asarray(piece.vertices, float))
        else:
            n_split += 1
            key = np.ascontiguousarray(piece.vertices, float).tobytes() + np.ascontiguousarray(piece.faces).tobytes()
            hulls += _coacd(piece.vertices, piece.faces, threshold, key)
    return Decomposition(tuple(hulls), None, len(pieces), n_split)


def decompose(path: str | Path, threshold: float = COACD_THRESHOLD) -> Decomposition:
    """The convex pieces of a mesh file or pieces directory, at its own scale (see the module)."""
    p = Path(path)
    if not (p.is_file() or is_pieces_dir(p)):
        what = "directory" if p.is_dir() else "mesh file"
        extra = f" (it holds no {PIECE_GLOB} files)" if p.is_dir() else ""
        raise ValueError(f"{what} {str(p)!r} does not exist{extra}" if not p.exists() else f"{what} {str(p)!r} "
                         f"cannot be used{extra}")
    return _decompose(str(p), mesh_signature(str(p)), threshold)
