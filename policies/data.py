"""Training data for the grasp generators: a data-engine grasp file and its objects' clouds.

``GraspData`` holds the grasp vectors (N, D) as float32, each row's object index, and one
surface point cloud with outward normals (K, P, 6) per distinct object, sampled once with a
fixed seed. ``batch`` draws rows with a torch generator and returns them with the distinct
objects they use, so each object is encoded once per batch.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from harness.api import load_grasp_file, resolve_object


def object_cloud(ref: str, n_points: int, scale: float = 1.0) -> torch.Tensor:
    """(n_points, 6) surface points and outward normals of an object, in its frame."""
    pts, nrm = resolve_object(ref, scale).point_cloud(n_points, seed=0)
    return torch.as_tensor(np.concatenate([pts, nrm], 1), dtype=torch.float32)


@dataclass
class GraspData:
    grasps: torch.Tensor  # (N, D)
    object_index: torch.Tensor  # (N,) long
    objects: list[str]
    clouds: torch.Tensor  # (K, P, 6)
    hand: str
    sha256: str

    @classmethod
    def load(cls, path: str | Path, n_points: int) -> "GraspData":
        gf = load_grasp_file(path)
        objects = sorted(set(gf.objects))
        index = {o: k for k, o in enumerate(objects)}
        scales = {o: s for o, s in zip(gf.objects, gf.scales)}
        return cls(grasps=torch.as_tensor(np.asarray(gf.qpos), dtype=torch.float32),
                   object_index=torch.as_tensor([index[o] for o in gf.objects], dtype=torch.long),
                   objects=objects, clouds=torch.stack([object_cloud(o, n_points, scales[o]) for o in objects]),
                   hand=gf.hand or "shadow", sha256=hashlib.sha256(Path(path).read_bytes()).hexdigest())

    def batch(self, size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Grasps (B, D), each one's row in the returned clouds (B,), and those clouds (K', P, 6)."""
        rows = torch.randint(0, len(self.grasps), (size,), generator=generator)
        used, inverse = torch.unique(self.object_index[rows], return_inverse=True)
        return self.grasps[rows], inverse, self.clouds[used]
