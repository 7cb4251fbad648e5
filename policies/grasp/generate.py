"""Grasp generators for users: sampling a trained model, with or without guidance.

``DiffusionGenerator(checkpoint, guidance=lambda, ddim_steps=None)`` samples grasps for an
object (a built-in name or a mesh path). With ``guidance > 0`` each reverse step whose t lies
in ``window`` is pushed down the gradient of the penetration cost phi_o (``policies.grasp.guidance``)
in the normalised pose space, in the paper's form (``form="variance"``: lambda times the step's
posterior variance, the gradient's norm clipped per sample at ``clip``) or the appendix's
(``form="appendix"``: lambda grad, each entry clipped at ``clip``), on all dimensions or on
the finger joints only (``dims="fingers"``: not the root pose, not the joints that move the
palm); ``guidance=0`` samples the model alone. ``attraction`` and ``self_penetration`` add
those terms to phi with their weights (not in the paper). The cost reads ``guide_points``
samples of the hand's surface (the benchmark's metric reads 3,200). ``penetration="cloud"``
(the default) measures their depth under the object's point cloud with normals, the
observation a policy is given (``CloudPenetrationCost``); ``penetration="exact"`` in the
object's convex parts, the metric's own geometry (the paper's form, an SDF of the mesh; a
labelled setting, not the shipped one).

Two last steps, on the same cost phi (its penetration term as ``penetration`` says,
with the ``attraction`` and ``self_penetration`` weights): ``rank=k`` draws k n samples and
keeps the n with the lowest phi (``policies.grasp.refine.cheapest``); ``refine_steps`` > 0 then
descends phi on each kept grasp with Adam at ``refine_lr`` (``policies.grasp.refine.descend``).

They are generators in harness's sense (``harness.grasp.generators``: ``hand``, ``source``,
``generate``, ``generate_from_cloud``): ``harness.grasp.generators.write_grasps`` writes their
grasp files and ``harness.envs.modules.GeneratorModule`` makes them GraspEnv modules.
"""

from __future__ import annotations

import numpy as np
import torch

from harness.api import hand_description, resolve_object
from policies.common import checkpoint
from policies.common.diffusion import Guidance
from policies.common.kinematics import HandKinematics
from policies.grasp.data import asset_cloud
from policies.grasp.guidance import CloudPenetrationCost, GraspCost, PenetrationCost, SelfPenetration, SurfaceAttraction
from policies.grasp.models import KIND, build
from policies.grasp.refine import cheapest, descend

GUIDED_DIMS = ("all", "fingers")
PENETRATION = ("exact", "cloud")  # phi_o from the object's parts, or from the observed cloud alone


OBSERVATION_POINTS = 2048  # GraspEnv's default cloud


def observation(obj) -> torch.Tensor:
    """The cloud ``GraspEnv`` observes for an object: (2048, 6) points and normals, seed 0."""
    return asset_cloud(obj, OBSERVATION_POINTS)


def finger_joints(desc) -> np.ndarray:
    """(J,) 0 for the joints that move the palm (on the palm body or above it: the Shadow Hand's
    two wrist joints), 1 for the others (the fingers)."""
    m = desc.model
    palm_and_above, b = set(), desc.palm_body
    while b > 0:
        palm_and_above.add(b)
        b = int(m.body_parentid[b])
    return np.array([0.0 if int(m.jnt_bodyid[j]) in palm_and_above else 1.0 for j in desc.joint_ids])


class DiffusionGenerator:
    def __init__(self, ckpt: str, guidance: float = 0.0, ddim_steps: int | None = None, clip: float | None = 1.0,
                 window: tuple[int, int] = (0, 10**9), hand: str | None = None, attraction: float = 0.0,
                 self_penetration: float = 0.0, guide_points: int = 1024, form: str = "variance",
                 dims: str = "all", penetration: str = "cloud", rank: int = 1, refine_steps: int = 0,
                 refine_lr: float = 1e-3):
        ck = checkpoint.load(ckpt, KIND, hand)
        self.model, self.hand = build(ck), ck["hand"]
        self.guidance, self.ddim_steps, self.clip, self.window = guidance, ddim_steps, clip, window
        self.attraction, self.self_penetration, self.form = attraction, self_penetration, form
        if dims not in GUIDED_DIMS:
            raise ValueError(f"guided dims {dims!r}: use {' or '.join(GUIDED_DIMS)}")
        self.dims = dims
        if penetration not in PENETRATION:
            raise ValueError(f"guidance penetration {penetration!r}: use {' or '.join(PENETRATION)}")
        self.penetration = penetration
        for bad, what in ((rank < 1, f"rank {rank} must be at least 1"),
                          (refine_steps < 0, f"refine_steps {refine_steps} must be at least 0"),
                          (not refine_lr > 0, f"refine_lr {refine_lr} must be positive")):
            if bad:
                raise ValueError(what)
        self.rank, self.refine_steps, self.refine_lr = rank, refine_steps, refine_lr
        costed = guidance > 0 or rank > 1 or refine_steps > 0
        self.fk = HandKinematics(hand_description(self.hand, guide_points), torch.float32) if costed else None
        self._self = SelfPenetration(self.fk) if costed and self_penetration > 0 else None
        self.source = {"checkpoint": str(ckpt), "guidance": guidance, "ddim_steps": ddim_steps, "window": list(window),
                       "attraction": attraction, "self_penetration": self_penetration,
                       "guide_points": guide_points, "form": form, "clip": clip, "dims": dims,
                       "penetration": penetration}
        if rank > 1 or refine_steps > 0:
            self.source.update(rank=rank, refine_steps=refine_steps, refine_lr=refine_lr)

    def _cost(self, obj, cloud: torch.Tensor) -> GraspCost:
        """phi of grasps in the object frame (``obj`` read only by the exact penetration)."""
        attract = SurfaceAttraction(cloud, self.fk) if self.attraction > 0 else None
        pen = PenetrationCost(obj, self.fk) if self.penetration == "exact" else CloudPenetrationCost(cloud, self.fk)
        return GraspCost(pen, attract, self.attraction, self._self, self.self_penetration)

    def _guidance(self, obj, cloud: torch.Tensor, cost: GraspCost | None = None) -> Guidance | None:
        if self.guidance <= 0:
            return None
        cost = cost if cost is not None else self._cost(obj, cloud)
        m, frame = self.model, self.model.frame_of(cloud[: self.model.config.n_points])

        def phi(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            return cost(m.decode(x, frame)).to(x.dtype)

        mask = None
        if self.dims == "fingers":
            mask = torch.cat([torch.zeros(9), torch.as_tensor(finger_joints(self.fk.desc), dtype=torch.float32)])
        return Guidance(phi, self.guidance, self.window, self.clip, self.form, mask)

    def generate(self, obj_ref: str, n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
        """``n`` grasp vectors (n, D) for the object, in its frame, from its observation (the
        cloud ``GraspEnv`` gives)."""
        obj = resolve_object(obj_ref, scale)
        return self.generate_from_cloud(observation(obj), n, seed, obj)

    def generate_from_cloud(self, observed: torch.Tensor, n: int, seed: int = 0, obj=None) -> np.ndarray:
        """``n`` grasp vectors (n, D) from an observed cloud (N, 6) of surface points and outward
        normals in the object's frame. The encoder reads its first ``n_points`` (a cloud's
        points come in random order); the cloud-based costs read all of it. ``obj`` (its
        ``ObjectAsset``) is needed only with ``penetration="exact"``."""
        if self.penetration == "exact" and self.fk is not None and obj is None:
            raise ValueError("penetration 'exact' reads the object's parts: pass the object, or use 'cloud'")
        observed = torch.as_tensor(observed, dtype=torch.float32)
        need = self.model.config.n_points
        if observed.ndim != 2 or observed.shape[1] != 6 or observed.shape[0] < need:
            raise ValueError(f"the observed cloud has shape {tuple(observed.shape)}: give (N, 6) points and "
                             f"outward normals with N >= {need}")
        cloud = observed[:need]
        g = torch.Generator().manual_seed(int(seed))
        cost = self._cost(obj, observed) if self.fk is not None else None
        out = self.model.sample(cloud, n * self.rank, g, self.ddim_steps,
                                 None if cost is None else self._guidance(obj, cloud, cost))
        if self.rank > 1:
            out = cheapest(out, cost, n)
        if self.refine_steps > 0:
            out = descend(out, cost, self.refine_steps, self.refine_lr, lambda x: self.model.output_map(x.float()))
        return out.double().numpy()


class CVAEGenerator:
    """The cVAE baseline; ``tta_steps`` > 0 post-optimises each sample's penetration (TTA),
    measured as ``penetration`` says (``DiffusionGenerator``'s two settings)."""

    def __init__(self, ckpt: str, tta_steps: int = 0, tta_lr: float = 2e-3, hand: str | None = None,
                 penetration: str = "cloud"):
        ck = checkpoint.load(ckpt, "grasp-cvae", hand)
        self.model, self.hand = build(ck), ck["hand"]
        if penetration not in PENETRATION:
            raise ValueError(f"test-time adaptation penetration {penetration!r}: use {' or '.join(PENETRATION)}")
        self.tta_steps, self.tta_lr, self.penetration = tta_steps, tta_lr, penetration
        self.fk = HandKinematics(hand_description(self.hand)) if tta_steps > 0 else None
        self.source = {"checkpoint": str(ckpt), "tta_steps": tta_steps, "tta_lr": tta_lr}
        if tta_steps > 0:
            self.source["penetration"] = penetration

    def generate(self, obj_ref: str, n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
        obj = resolve_object(obj_ref, scale)
        cloud = asset_cloud(obj, self.model.config.n_points)
        cost = None
        if self.tta_steps > 0:
            cost = PenetrationCost(obj, self.fk) if self.penetration == "exact" else CloudPenetrationCost(cloud, self.fk)
        g = torch.Generator().manual_seed(int(seed))
        return self.model.sample(cloud, n, g, cost, self.tta_steps, self.tta_lr).double().numpy()
