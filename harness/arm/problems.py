"""Start/goal problems: end-effector poses above the table and obstacle tops, solved by IK.

A pose is drawn as the forward kinematics of a uniformly random configuration, kept if
the end effector lies in the workspace box, at least ``clearance`` above the table and
above every obstacle top within ``footprint_margin`` of it (xy), and points within
``max_tilt_deg`` of straight down. Drawing through FK keeps every pose reachable within
the model's joint limits; mink then solves it from the home posture, so the joint goal is
the IK solution, not the random draw.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from harness.arm.ik import GoalIK, IKResult
from harness.arm.scene import ArmModel


@dataclass(frozen=True)
class ProblemConfig:
    x: tuple[float, float] = (0.25, 0.8)
    y: tuple[float, float] = (-0.55, 0.55)
    z_max: float = 0.6
    clearance: float = 0.08
    footprint_margin: float = 0.1
    max_tilt_deg: float = 45.0
    max_draws: int = 20000


@dataclass
class Problem:
    scene_id: int
    index: int
    start_pose: np.ndarray  # (7,) position + quaternion (w, x, y, z)
    goal_pose: np.ndarray
    q_start: np.ndarray
    q_goal: np.ndarray

    def to_dict(self) -> dict:
        r = lambda a: [round(float(x), 7) for x in a]  # noqa: E731
        return {"scene_id": self.scene_id, "index": self.index, "start_pose": r(self.start_pose),
                "goal_pose": r(self.goal_pose), "q_start": r(self.q_start), "q_goal": r(self.q_goal)}

    @classmethod
    def from_dict(cls, d: dict) -> "Problem":
        def a(k: str) -> np.ndarray:
            v = np.asarray(d[k], float)
            if v.shape != (7,) or not np.isfinite(v).all():
                raise ValueError(f"problem {d.get('index')}: {k} must be 7 finite numbers, got shape {v.shape}")
            return v

        return cls(int(d["scene_id"]), int(d["index"]), a("start_pose"), a("goal_pose"), a("q_start"), a("q_goal"))


class PoseSampler:
    def __init__(self, arm: ArmModel, config: ProblemConfig = ProblemConfig()):
        self.arm, self.config = arm, config
        self.data = mujoco.MjData(arm.model)

    def _allowed(self, p: np.ndarray, down_cos: float) -> bool:
        c = self.config
        if not (c.x[0] <= p[0] <= c.x[1] and c.y[0] <= p[1] <= c.y[1] and p[2] <= c.z_max):
            return False
        if down_cos < np.cos(np.radians(c.max_tilt_deg)):
            return False
        floor = 0.0
        for o in self.arm.scene.obstacles:
            if np.hypot(p[0] - o.pos[0], p[1] - o.pos[1]) < o.footprint + c.footprint_margin:
                floor = max(floor, o.top)
        return p[2] >= floor + c.clearance

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        m, d, lim = self.arm.model, self.data, self.arm.limits
        for _ in range(self.config.max_draws):
            d.qpos[self.arm.arm_qpos] = rng.uniform(lim[:, 0], lim[:, 1])
            mujoco.mj_kinematics(m, d)
            p = d.site_xpos[self.arm.ee_site]
            R = d.site_xmat[self.arm.ee_site].reshape(3, 3)
            if self._allowed(p, -R[2, 2]):
                q = np.empty(4)
                mujoco.mju_mat2Quat(q, d.site_xmat[self.arm.ee_site])
                return np.concatenate([p, q])
        raise RuntimeError(f"scene {self.arm.scene.scene_id}: no pose in the workspace after "
                           f"{self.config.max_draws} draws")


def make_problems(arm: ArmModel, n: int, rng: np.random.Generator, max_attempts: int | None = None,
                  ik: GoalIK | None = None, config: ProblemConfig = ProblemConfig()) -> tuple[list[Problem], list[str]]:
    """Up to ``n`` solved problems, and the reason each rejected pose was rejected."""
    ik = ik or GoalIK(arm)
    sampler = PoseSampler(arm, config)
    problems, rejected = [], []
    attempts = 0
    limit = max_attempts or 4 * n
    while len(problems) < n and attempts < limit:
        attempts += 1
        poses = [sampler.sample(rng), sampler.sample(rng)]
        sols: list[IKResult] = [ik.solve(p[:3], p[3:], rng) for p in poses]
        bad = [f"{w} pose: {s.reason}" for w, s in zip(("start", "goal"), sols) if s.reason]
        if bad:
            rejected.extend(bad)
            continue
        problems.append(Problem(arm.scene.scene_id, len(problems), poses[0], poses[1], sols[0].q, sols[1].q))
    return problems, rejected



