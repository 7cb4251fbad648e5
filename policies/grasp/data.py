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
from tensordict import TensorDict

from harness.api import ObjectAsset, load_grasp_file, resolve_object


def asset_cloud(obj: ObjectAsset, n_points: int) -> torch.Tensor:
    """(n_points, 6) surface points and outward normals of an object, in its frame."""
    pts, nrm = obj.point_cloud(n_points, seed=0)
    return torch.as_tensor(np.concatenate([pts, nrm], 1), dtype=torch.float32)


def object_cloud(ref: str, n_points: int, scale: float = 1.0) -> torch.Tensor:
    """``asset_cloud`` of a built-in name or mesh path."""
    return asset_cloud(resolve_object(ref, scale), n_points)


@dataclass
class GraspData:
    grasps: torch.Tensor  # (N, D)
    object_index: torch.Tensor  # (N,) long
    objects: list[str]
    clouds: torch.Tensor  # (K, P, 6)
    hand: str
    sha256: str
    ambiguities: list[torch.Tensor] | None = None  # per object (A_k, 3, 3), in principal frames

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

    def batch(self, size: int, generator: torch.Generator,
              objects_per_batch: int = 8) -> tuple[TensorDict, torch.Tensor, torch.Tensor]:
        """``objects_per_batch`` objects drawn uniformly, ``size // objects_per_batch`` of each one's
        grasps: a TensorDict of batch size (B,) with ``grasp`` (B, D) and ``object_index`` (B,),
        each grasp's row in ``clouds`` (K', P, 6), the batch's distinct objects, returned beside
        it with their indices into ``objects`` (K',). Few objects per batch keep the
        encoder's share of a step small."""
        k = min(objects_per_batch, len(self.objects))
        chosen = torch.randperm(len(self.objects), generator=generator)[:k]
        per = max(1, size // k)
        rows = []
        for o in chosen.tolist():
            pool = self.rows_of[o]
            rows.append(pool[torch.randint(0, len(pool), (per,), generator=generator)])
        rows = torch.cat(rows)
        inverse = torch.arange(k).repeat_interleave(per)
        return TensorDict({"grasp": self.grasps[rows], "object_index": inverse}, batch_size=[len(rows)]), \
            self.clouds[chosen], chosen

    def in_principal_frames(self) -> "GraspData":
        """The same data with each object's cloud and grasps in its cloud's principal frame,
        and the frame's ambiguities (``policies.grasp.frames.ambiguities``) per object."""
        from policies.grasp.frames import Frame, ambiguities

        grasps, clouds, amb = self.grasps.clone(), [], []
        for k, cloud in enumerate(self.clouds):
            frame = Frame.of(cloud)
            rows = self.object_index == k
            grasps[rows] = frame.grasp_in(self.grasps[rows].double()).float()
            clouds.append(frame.cloud_in(cloud.double()).float())
            amb.append(ambiguities(clouds[-1]))
        return GraspData(grasps, self.object_index, self.objects, torch.stack(clouds), self.hand, self.sha256, amb)

    def augmented_grasps(self) -> torch.Tensor:
        """Every grasp under every ambiguity of its object (for normalisation stats)."""
        from policies.grasp.frames import apply

        if self.ambiguities is None:
            return self.grasps
        return torch.cat([apply(M, grasps=self.grasps[self.rows_of[k]].double()).float()
                          for k, amb in enumerate(self.ambiguities) for M in amb])

    def augment(self, grasps: torch.Tensor, object_index: torch.Tensor, clouds: torch.Tensor, chosen: torch.Tensor,
                groups: list, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, list, torch.Tensor]:
        """A batch (``batch``'s grasps, object_index, clouds, chosen, and the clouds' encoder
        groups) with one ambiguity drawn per object and applied to its cloud, grasps and token
        centres (farthest-point sampling and nearest-centre membership turn with the cloud);
        returned with the rotations drawn (K, 3, 3)."""
        from policies.grasp.frames import apply

        grasps, clouds, out_groups, drawn = grasps.clone(), clouds.clone(), [], []
        for i, k in enumerate(chosen.tolist()):
            amb = self.ambiguities[k]
            M = amb[int(torch.randint(0, len(amb), (1,), generator=generator))]
            drawn.append(M)
            rows = object_index == i
            grasps[rows] = apply(M, grasps=grasps[rows].double()).float()
            clouds[i] = apply(M, cloud=clouds[i].double()).float()
            centres, member = groups[i]
            out_groups.append((apply(M, cloud=centres.double()).to(centres.dtype), member))
        return grasps, clouds, out_groups, torch.stack(drawn)

    @property
    def rows_of(self) -> list[torch.Tensor]:
        if not hasattr(self, "_rows_of"):
            self._rows_of = [torch.nonzero(self.object_index == k).flatten() for k in range(len(self.objects))]
        return self._rows_of
