"""How far apart two objects' shapes are: Chamfer distance after aligning principal axes.

Each object's surface cloud (``ObjectAsset.point_cloud``, seed 0) is centred on its mean and
rotated into its principal axes (eigenvectors of the point covariance, largest first). With
``A`` sampled sparsely (``N_QUERY`` points) and ``B`` densely (``N_REFERENCE``),

    chamfer(A, B) = 1/2 (mean_a min_b |a - b| + mean_b min_a |a - b|)   [mm]

so two samples of one surface come out about 1 mm apart, not half a point spacing. The axes'
signs are not defined, so the aligned distance is the least over the 8 sign patterns (mirror
images included: a mirrored copy counts as seen). Principal axes of near-symmetric shapes
(cubes, spheres, the round axes of cylinders) are arbitrary, so the ``refine`` nearest by the
aligned distance are refined by ICP (rigid, from their best sign pattern), and the least of
the two distances is kept; ICP moves a onto b, so the refined distance is not exactly
symmetric. Refinement only brings shapes closer. ``nearest`` searches a shortlist picked by a
rough distance (32 query points against 512 reference points); a true nearest object left off
it would make the answer too large, so ``scripts/object_distances.py`` chooses the novel split
on the full search and reports where the shortlist disagrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from harness.sim.objects import ObjectAsset

N_QUERY, N_REFERENCE, N_COARSE = 512, 4096, 512
NOVEL_PERCENTILE = 90
SIGNS = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], float)


@dataclass(frozen=True)
class ShapeCloud:
    """An object's surface in its principal frame: sparse query points and a dense reference."""

    name: str
    query: np.ndarray  # (N_QUERY, 3) m
    reference: np.ndarray  # (N_REFERENCE, 3) m
    tree: cKDTree
    coarse: cKDTree  # over the first N_COARSE reference points, for the shortlist

    @classmethod
    def of(cls, obj: ObjectAsset) -> "ShapeCloud":
        pts, _ = obj.point_cloud(N_REFERENCE, seed=0)
        centred = pts - pts.mean(0)
        _, vecs = np.linalg.eigh(np.cov(centred.T))
        canon = centred @ vecs[:, ::-1]
        return cls(obj.name, canon[-N_QUERY:].copy(), canon, cKDTree(canon), cKDTree(canon[:N_COARSE]))


def aligned_chamfer_mm(a: ShapeCloud, b: ShapeCloud, rough: bool = False) -> tuple[float, np.ndarray]:
    """The least Chamfer distance over the 8 sign patterns of a's axes, and that pattern.
    ``rough``: on 32 query points against ``N_COARSE`` reference points, for a shortlist."""
    n = 32 if rough else N_QUERY
    ta, tb = (a.coarse, b.coarse) if rough else (a.tree, b.tree)
    aq, bq = a.query[:n], b.query[:n]  # flips are their own inverse: b flips into a's frame by s too
    ab = tb.query((aq[None] * SIGNS[:, None]).reshape(-1, 3))[0].reshape(8, -1).mean(1)
    ba = ta.query((bq[None] * SIGNS[:, None]).reshape(-1, 3))[0].reshape(8, -1).mean(1)
    d = 0.5 * (ab + ba)
    k = int(np.argmin(d))
    return 1e3 * float(d[k]), SIGNS[k]


def icp_chamfer_mm(a: ShapeCloud, b: ShapeCloud, signs: np.ndarray, iterations: int = 20) -> float:
    """Chamfer distance after rigid ICP of a's query points onto b, from the sign pattern ``signs``."""
    R, t = np.diag(signs), np.zeros(3)
    for _ in range(iterations):
        p = a.query @ R.T + t
        _, idx = b.tree.query(p)
        q = b.reference[idx]
        pc, qc = p.mean(0), q.mean(0)
        U, _, Vt = np.linalg.svd((p - pc).T @ (q - qc))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        dR = Vt.T @ D @ U.T
        R, t = dR @ R, dR @ (t - pc) + qc
    b_in_a = (b.query - t) @ np.linalg.inv(R).T  # R keeps the reflection of ``signs``
    return 1e3 * 0.5 * float(b.tree.query(a.query @ R.T + t)[0].mean() + a.tree.query(b_in_a)[0].mean())


def nearest(a: ShapeCloud, pool: list[ShapeCloud], shortlist: int = 24, refine: int = 5) -> tuple[str, float]:
    """The object in ``pool`` nearest to ``a`` and its distance in mm (see the module docstring).

    The rough aligned distance picks a ``shortlist``; those get the full one, and the
    ``refine`` nearest of them ICP as well."""
    rough = np.array([aligned_chamfer_mm(a, b, rough=True)[0] for b in pool])
    short = [pool[k] for k in np.argsort(rough, kind="stable")[:shortlist]]
    aligned = [aligned_chamfer_mm(a, b) for b in short]
    order = np.argsort([d for d, _ in aligned], kind="stable")
    best_name, best = short[order[0]].name, aligned[order[0]][0]
    for k in order[:refine]:
        d = min(aligned[k][0], icp_chamfer_mm(a, short[k], aligned[k][1]))
        if d < best:
            best_name, best = short[k].name, d
    return best_name, best


def novel_threshold_mm(test_distances_mm: list[float]) -> float:
    """The bar a novel object must clear: the ``NOVEL_PERCENTILE`` percentile of the test
    objects' nearest-training distances."""
    return float(np.percentile(test_distances_mm, NOVEL_PERCENTILE))
