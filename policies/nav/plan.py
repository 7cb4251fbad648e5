"""Navigation planners for users: SceneDiffuser's trajectory diffusion and the BC baseline.

Both are nav-eval planners (``reset(episode)`` / ``act(obs)``, the observation of
``harness.nav.execute``). They build the scene's raster from the first observation's cloud
(``policies.nav.maps``), keep their own record of the measured positions, and return the next
waypoint, capped at the 0.08 m step limit.

``NavDiffusionPlanner`` plans by inpainting: every ``replan_every`` planning steps it samples a
trajectory of H = 32 frames whose first ``fixed_frames`` (k, 15 as the paper's) are the last k
measured positions, and sends frame k (+ the steps since the plan). Guidance minimises

    phi = -planning_scale phi_p + collision_scale phi_o

on the free frames, each entry of the gradient step (normalised space) clipped at ``clip``:
phi_p = sum_i exp(1 / max(||G - tau_i||_1, 0.1 m)) (the paper's planning objective) and
phi_o = sum_i sum_v ReLU(r + margin - ||v - tau_i||) over the obstacle points v of the cloud
(above the floor) within 2.4 m (in x and y) of the robot, in the plane (the paper's collision objective,
with ``collision_margin`` added to r). With ``samples`` > 1 it draws that many plans at once and
keeps the one that costs least, collision first (as the grasp generator ranks its draws). An
episode's sampler is seeded from (seed, scene id,
problem index), so its rows repeat exactly.

With ``clear_steps`` > 0 the waypoint sent is then moved off the cloud (``clear_waypoint``): up
to that many steps of ``CLEAR_STEP_M`` down the collision objective of the waypoint and of the
midpoint of the step to it, at r + ``clear_margin``, kept within the step limit. It is the
collision objective again, on the one frame that is executed, after sampling.

``NavBCPlanner`` sends the model's next step at every planning step.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from harness.api import MAX_STEP_M, ROBOT_RADIUS_M
from policies.common import checkpoint
from policies.common.diffusion import Guidance
from policies.common.traced import SharesModelOnCopy
from policies.nav.maps import CELL_M, MAP_CELLS, SceneRaster
from policies.nav.models import build

KINDS = {"diffusion": "nav-diffusion", "bc": "nav-bc"}
D_MIN_M = 0.1
NEAR_M = MAP_CELLS * CELL_M / 2


def _seed(seed: int, episode) -> int:
    return int(np.random.SeedSequence([seed, int(episode.scene.scene_id), int(episode.problem.index)])
               .generate_state(1)[0])


def exp_inv_l1(tau: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """phi_p (B,) of frames (B, n, 2) and goals (B, 2)."""
    return torch.exp(1.0 / (goal[:, None] - tau).abs().sum(-1).clamp_min(D_MIN_M)).sum(-1)


def collision_cost(tau: torch.Tensor, points: torch.Tensor, reach_m: float) -> torch.Tensor:
    """phi_o (B,) of frames (B, n, 2) against obstacle points (P, 2)."""
    d = torch.cdist(tau.reshape(-1, 2), points)
    return torch.relu(reach_m - d).sum(-1).reshape(tau.shape[0], -1).sum(-1)


CLEAR_STEP_M = 0.005


def clear_waypoint(position: np.ndarray, waypoint: np.ndarray, points: np.ndarray, reach_m: float,
                   steps: int) -> np.ndarray:
    """``waypoint`` moved by at most ``steps`` steps of ``CLEAR_STEP_M``, each along the negative
    gradient direction of

        c(w) = sum_v relu(reach - |w - v|) + relu(reach - |(w + p) / 2 - v|)

    over the obstacle points v (P, 2), p the ``position``, and kept within ``MAX_STEP_M`` of p;
    it stops where c = 0 (or the direction vanishes)."""
    w = np.asarray(waypoint, float).copy()
    if not len(points):
        return w
    for _ in range(steps):
        grad = np.zeros(2)
        for q, weight in ((w, 1.0), ((w + position) / 2, 0.5)):
            d = q - points
            n = np.hypot(d[:, 0], d[:, 1])
            hit = (n < reach_m) & (n > 1e-9)
            grad -= weight * (d[hit] / n[hit, None]).sum(0)
        g = float(np.hypot(*grad))
        if g < 1e-9:
            break
        w = _cap(position, w - CLEAR_STEP_M * grad / g)
    return w


def clear_sent(position: np.ndarray, waypoint: np.ndarray, obstacles: np.ndarray, reach_m: float,
               steps: int) -> np.ndarray:
    """``clear_waypoint`` against the obstacle points (P, 2) that a step can reach."""
    near = obstacles[np.abs(obstacles - position).max(-1) < MAX_STEP_M + reach_m]
    return clear_waypoint(position, waypoint, near.astype(float), reach_m, steps)


def _cap(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    d = target - position
    n = float(np.hypot(*d))
    return position + d * min(1.0, MAX_STEP_M / n) if n > 0 else position.copy()


class _Recorder(SharesModelOnCopy):
    model: torch.nn.Module
    seed: int
    checkpoint: str
    settings: dict

    def identity(self) -> dict:
        return {"checkpoint_sha256": hashlib.sha256(Path(self.checkpoint).read_bytes()).hexdigest(),
                "settings": self.settings}

    def rebuild_options(self) -> dict:
        return {"checkpoint": str(Path(self.checkpoint).resolve()), **self.settings}

    def reset(self, episode) -> None:
        self._p: list[np.ndarray] = []
        self._raster = None
        self.generator = torch.Generator().manual_seed(_seed(self.seed, episode))
        self._plan = None

    def _observe(self, obs: dict) -> None:
        if self._raster is None:
            self._raster = SceneRaster(np.asarray(obs["cloud"]))
        self._p.append(np.asarray(obs["position"], float))

    def history(self, k: int) -> torch.Tensor:
        h = self._p[-k:]
        return torch.as_tensor(np.stack([h[0]] * (k - len(h)) + h), dtype=torch.float32)

    def map_here(self, goal: np.ndarray) -> torch.Tensor:
        here = torch.as_tensor(self._p[-1], dtype=torch.float32)[None]
        return self.model.config.view.read([self._raster], here, torch.as_tensor(goal, dtype=torch.float32)[None])


class NavDiffusionPlanner(_Recorder):
    def __init__(self, ckpt: str, fixed_frames: int = 15, replan_every: int = 1, ddim_steps: int | None = 10,
                 planning_scale: float = 0.2, collision_scale: float = 1.0, clip: float = 0.1,
                 collision_margin: float = 0.03, collision_points: int = 2048, samples: int = 1, seed: int = 0,
                 clear_steps: int = 0, clear_margin: float = 0.02, threads: int | None = 1):
        self.checkpoint = ckpt
        self.model = build(checkpoint.load(ckpt, KINDS["diffusion"]))
        H = self.model.horizon
        if not 1 <= fixed_frames < H:
            raise ValueError(f"fixed_frames {fixed_frames}: use 1 .. {H - 1} for this planner's horizon {H}")
        if replan_every < 1:
            raise ValueError(f"replan_every must be at least 1, not {replan_every}")
        if planning_scale < 0 or collision_scale < 0:
            raise ValueError("planning_scale and collision_scale must be >= 0")
        if samples < 1:
            raise ValueError(f"samples must be at least 1, not {samples}")
        if int(clear_steps) != clear_steps or clear_steps < 0 or clear_margin < 0:
            raise ValueError(f"clear_steps must be a whole number >= 0 and clear_margin >= 0, not {clear_steps}, {clear_margin}")
        self.samples, self.clear_steps, self.clear_reach_m = samples, clear_steps, ROBOT_RADIUS_M + clear_margin
        self.settings = {"samples": samples, "fixed_frames": fixed_frames, "replan_every": replan_every, "ddim_steps": ddim_steps,
                         "planning_scale": planning_scale, "collision_scale": collision_scale, "clip": clip,
                         "collision_margin": collision_margin, "collision_points": collision_points, "seed": seed,
                         **({"clear_steps": clear_steps, "clear_margin": clear_margin} if clear_steps else {})}
        self.k, self.replan_every, self.ddim_steps = fixed_frames, replan_every, ddim_steps
        self.planning_scale, self.collision_scale, self.clip = planning_scale, collision_scale, clip
        self.reach_m, self.collision_points, self.seed = ROBOT_RADIUS_M + collision_margin, collision_points, seed
        if threads:
            torch.set_num_threads(threads)

    def _near(self, here: torch.Tensor) -> torch.Tensor:
        """The obstacle points nearest ``here`` (at most ``collision_points``, within the map's square)."""
        pts = self._raster.obstacles
        near = pts[(pts - here).abs().max(-1).values < NEAR_M]
        if len(near) > self.collision_points:  # the nearest ones: those a 32-frame plan can reach
            near = near[torch.topk((near - here).norm(dim=-1), self.collision_points, largest=False).indices]
        return near

    def _pick(self, plans: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Of ``samples`` plans (n, H, 2), the one whose free frames cost least: collision first
        (at the robot's radius plus the margin), then the planning objective."""
        if len(plans) == 1:
            return plans[0]
        free = plans[:, self.k:]
        near = self._near(torch.as_tensor(self._p[-1], dtype=torch.float32))
        hit = collision_cost(free, near, self.reach_m) if len(near) else torch.zeros(len(plans))
        score = hit * 1e6 - exp_inv_l1(free, goal[None].expand(len(plans), -1))
        return plans[int(torch.argmin(score))]

    def _guidance(self, goal: torch.Tensor):
        if self.planning_scale == 0 and self.collision_scale == 0:
            return None
        m, k, H = self.model, self.k, self.model.horizon
        near = self._near(torch.as_tensor(self._p[-1], dtype=torch.float32))

        def make(current: torch.Tensor) -> Guidance:
            def phi(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                tau = m.denormalise(x.reshape(x.shape[0], H, 2), current)[:, k:]
                out = -self.planning_scale * exp_inv_l1(tau, goal[None].expand(x.shape[0], -1))
                if self.collision_scale and len(near):
                    out = out + self.collision_scale * collision_cost(tau, near, self.reach_m)
                return out

            mask = torch.zeros(H, 2)
            mask[k:] = 1
            return Guidance(phi, scale=1.0, clip=self.clip, form="appendix", mask=mask.reshape(-1))

        return make

    def act(self, obs: dict) -> np.ndarray:
        self._observe(obs)
        step = int(obs["step"])
        if self._plan is None or step - self._plan_step >= self.replan_every:
            goal = torch.as_tensor(np.asarray(obs["target"]), dtype=torch.float32)
            plans = self.model.sample(self.map_here(obs["target"]), goal, self.history(self.k), self.samples,
                                      self.generator, self.ddim_steps, self._guidance(goal))
            self._plan = self._pick(plans, goal)
            self._plan_step = step
        i = min(self.k + step - self._plan_step, self.model.horizon - 1)
        here = np.asarray(obs["position"], float)
        w = _cap(here, self._plan[i].double().numpy())
        if self.clear_steps:
            w = clear_sent(here, w, self._raster.obstacles.numpy(), self.clear_reach_m, self.clear_steps)
        return w


class NavBCPlanner(_Recorder):
    def __init__(self, ckpt: str, seed: int = 0, threads: int | None = 1):
        self.checkpoint = ckpt
        self.model = build(checkpoint.load(ckpt, KINDS["bc"]))
        self.seed, self.settings = seed, {"seed": seed}
        if threads:
            torch.set_num_threads(threads)

    def act(self, obs: dict) -> np.ndarray:
        self._observe(obs)
        goal = torch.as_tensor(np.asarray(obs["target"]), dtype=torch.float32)
        nxt = self.model.act(self.map_here(obs["target"]), goal, self.history(self.model.config.history))
        return _cap(np.asarray(obs["position"], float), nxt.double().numpy())
