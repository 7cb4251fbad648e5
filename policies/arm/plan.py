"""Arm planners for users: the SceneDiffuser trajectory diffusion planner and the BC baseline.

Both are plan-eval planners (``reset(episode)`` / ``act(obs)``, the arm observation of
``harness.arm.execute``): they read the scene's cloud from the first observation (encoding it
once per episode), keep their own record of the measured joints (the observation's history is
8 frames; the planner's may be longer, padded with the start as the executor pads), and
return the next joint target.

``DiffusionPlanner`` plans by inpainting: every ``replan_every`` planning steps it samples a
trajectory of H frames whose first ``fixed_frames`` (k) frames are the last k measured joint
states, held at every reverse step, and sends frame k - 1 + ``lookahead`` (+ the steps since the
plan) as the target. Guidance, on the reverse steps whose t lies in ``window``, minimises

    phi = -planning_scale * phi_p(free frames, goal) + collision_scale * phi_o(free frames)

in the appendix's form (each entry of the gradient step, in the normalised space, clipped at
``clip``; the authors' code: scale 0.2, clip 0.1), with phi_p one of
``policies.arm.guidance.OBJECTIVES`` and phi_o the sphere-model collision cost against the
cloud, both read on the first ``guide_frames`` free frames (None: all); phi_o only on the reverse
steps with t < ``collision_below_t`` (None: every guided step), since it costs most. ``ddim_steps`` samples
with DDIM on that many steps instead of all T DDPM steps. The sampler of an episode is seeded
from (seed, scene id, problem index), so an episode's rows repeat exactly whatever the worker
or the order.

``BCPlanner`` sends q + the model's step at every planning step.

The shipped planners and their settings are made by ``policies.shipped`` (registered as
``diffusion``, ``diffusion_no_guidance`` and ``bc``); harness wraps them for ``FrankaClutterEnv``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from harness.api import arm_description
from policies.arm.guidance import SphereCollision
from policies.arm.guidance import objective as planning_objective
from policies.arm.models import build
from policies.common import checkpoint
from policies.common.diffusion import Guidance
from policies.common.kinematics import ArmKinematics
from policies.common.traced import SharesModelOnCopy

KINDS = {"diffusion": "arm-diffusion", "bc": "arm-bc"}


def _seed(seed: int, episode) -> int:
    return int(np.random.SeedSequence([seed, int(episode.scene.scene_id), int(episode.problem.index)])
               .generate_state(1)[0])


def _sha256(path: str) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class _Recorder(SharesModelOnCopy):
    """The measured joints of the episode so far, and the scene tokens of its cloud."""

    model: torch.nn.Module
    seed: int
    checkpoint: str
    settings: dict

    def identity(self) -> dict:
        """What made this planner's rows: plan-eval records it, so a resume with another
        checkpoint or other settings is refused."""
        return {"checkpoint_sha256": _sha256(self.checkpoint), "settings": self.settings}

    def rebuild_options(self) -> dict:
        """``checkpoint`` and every setting: the registered factory (``policies.shipped``) given
        these makes an equal planner, whatever ``checkpoints/defaults.json`` says by then
        (plan-eval's workers are built from them)."""
        return {"checkpoint": str(Path(self.checkpoint).resolve()), **self.settings}

    def reset(self, episode) -> None:
        self._q: list[np.ndarray] = []
        self._tokens = None
        self.generator = torch.Generator().manual_seed(_seed(self.seed, episode))
        self._start_scene(episode)

    def _start_scene(self, episode) -> None:
        pass

    def _observe(self, obs: dict) -> None:
        if self._tokens is None:
            cloud = torch.as_tensor(np.asarray(obs["cloud"], np.float32))
            with torch.no_grad():
                self._tokens = self.model.tokens(cloud[None])
            self._on_cloud(np.asarray(obs["cloud"]))
        self._q.append(np.asarray(obs["q"], float))

    def _on_cloud(self, cloud: np.ndarray) -> None:
        pass

    def history(self, k: int) -> torch.Tensor:
        """The last ``k`` measured joint states (k, 7), oldest first, padded with the first."""
        h = self._q[-k:]
        return torch.as_tensor(np.stack([h[0]] * (k - len(h)) + h), dtype=torch.float32)


class DiffusionPlanner(_Recorder):
    def __init__(self, ckpt: str, fixed_frames: int = 15, lookahead: int = 1, replan_every: int = 1,
                 ddim_steps: int | None = None, objective: str = "exp_inv_sum", planning_scale: float = 0.2,
                 collision_scale: float = 0.0, clip: float = 0.1, window: tuple[int, int] = (0, 10**9),
                 collision_points: int = 512, collision_margin: float = 0.02, guide_frames: int | None = None,
                 collision_below_t: int | None = None, seed: int = 0, threads: int | None = 1):
        self.checkpoint = ckpt
        self.model = build(checkpoint.load(self.checkpoint, KINDS["diffusion"]))
        self.settings = {"fixed_frames": fixed_frames, "lookahead": lookahead, "replan_every": replan_every,
                         "ddim_steps": ddim_steps, "objective": objective, "planning_scale": planning_scale,
                         "collision_scale": collision_scale, "clip": clip, "window": list(window),
                         "collision_points": collision_points, "collision_margin": collision_margin,
                         "guide_frames": guide_frames, "collision_below_t": collision_below_t, "seed": seed}
        H = self.model.horizon
        if not 1 <= fixed_frames < H:
            raise ValueError(f"fixed_frames {fixed_frames}: use 1 .. {H - 1} for this planner's horizon {H}")
        if not 1 <= lookahead <= H - fixed_frames:
            raise ValueError(f"lookahead {lookahead}: use 1 .. {H - fixed_frames}")
        if replan_every < 1:
            raise ValueError(f"replan_every must be at least 1, not {replan_every}")
        if planning_scale < 0 or collision_scale < 0:
            raise ValueError("planning_scale and collision_scale must be >= 0")
        self.k, self.lookahead, self.replan_every, self.ddim_steps = fixed_frames, lookahead, replan_every, ddim_steps
        self.phi_p = planning_objective(objective)
        self.planning_scale, self.collision_scale, self.clip, self.window = planning_scale, collision_scale, clip, window
        if guide_frames is not None and guide_frames < 1:
            raise ValueError(f"guide_frames must be at least 1 (or None: all free frames), not {guide_frames}")
        self.collision_points, self.collision_margin, self.seed = collision_points, collision_margin, seed
        self.guide_frames, self.collision_below_t = guide_frames, collision_below_t
        self.kin = ArmKinematics(arm_description(), dtype=torch.float32) if collision_scale > 0 else None
        if threads:
            torch.set_num_threads(threads)

    def _start_scene(self, episode) -> None:
        self._plan, self._plan_step, self._cost = None, 0, None

    def _on_cloud(self, cloud: np.ndarray) -> None:
        if self.collision_scale > 0:
            self._cost = SphereCollision(self.kin, cloud, self.collision_points, self.collision_margin)

    def guidance(self, goal: torch.Tensor) -> Guidance | None:
        if self.planning_scale == 0 and self._cost is None:
            return None
        m, k, H = self.model, self.k, self.model.horizon
        end = H if self.guide_frames is None else min(H, k + self.guide_frames)

        def phi(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            tau = m.denormalise(x.reshape(x.shape[0], H, 7))[:, k:end]
            out = torch.zeros(x.shape[0], dtype=x.dtype)
            if self.planning_scale:
                out = out - self.planning_scale * self.phi_p(tau, goal[None].expand(x.shape[0], -1))
            if self._cost is not None and (self.collision_below_t is None or int(t[0]) < self.collision_below_t):
                out = out + self.collision_scale * self._cost(tau)
            return out

        mask = torch.zeros(H, 7)
        mask[k:end] = 1
        return Guidance(phi, scale=1.0, window=self.window, clip=self.clip, form="appendix", mask=mask.reshape(-1))

    def act(self, obs: dict) -> np.ndarray:
        self._observe(obs)
        step = int(obs["step"])
        if self._plan is None or step - self._plan_step >= self.replan_every:
            goal = torch.as_tensor(np.asarray(obs["q_goal"]), dtype=torch.float32)
            self._plan = self.model.sample(self._tokens, goal, self.history(self.k), 1, self.generator,
                                           self.ddim_steps, self.guidance(goal))[0]
            self._plan_step = step
        i = min(self.k - 1 + self.lookahead + step - self._plan_step, self.model.horizon - 1)
        return self._plan[i].double().numpy()


class BCPlanner(_Recorder):
    def __init__(self, ckpt: str, seed: int = 0, threads: int | None = 1):
        self.checkpoint = ckpt
        self.model = build(checkpoint.load(self.checkpoint, KINDS["bc"]))
        self.seed, self.settings = seed, {"seed": seed}
        if threads:
            torch.set_num_threads(threads)

    def act(self, obs: dict) -> np.ndarray:
        self._observe(obs)
        goal = torch.as_tensor(np.asarray(obs["q_goal"]), dtype=torch.float32)
        return self.model.act(self._tokens, goal, self.history(self.model.config.history)).double().numpy()
