"""Goal poses to joint goals with mink.

    minimise   ||e_frame(q)||^2_W + 1e-3 ||q - q_posture||^2
    subject to joint limits (ConfigurationLimit), joint speed limits (VelocityLimit),
               and a linearised distance bound between arm and obstacle geoms
               (CollisionAvoidanceLimit),

solved as a QP per iteration by daqp and integrated on the configuration manifold.
A solution is accepted within ``pos_tol`` and ``rot_tol_deg`` and only if MuJoCo finds
it collision-free (an iteration whose QP has no solution, mink's ``NoSolutionFound``, ends
the attempt as a rejection), with ``clearance_m`` (1 cm) to the table and obstacles and no contact
of the arm with itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from harness.arm.collision import CLEARANCE_M, CollisionChecker
from harness.arm.scene import ArmModel
from harness.sim.franka import EE_SITE, FINGERS_OPEN

# The ready pose. This model's link-6 frame is turned a quarter turn from Franka's own
# description, so joint 6 reads 0 where the datasheet's ready pose has pi/2.
HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 0.0, 0.785])


@dataclass(frozen=True)
class IKConfig:
    pos_tol: float = 1e-3
    rot_tol_deg: float = 1.0
    max_iters: int = 200
    max_pos_step: float = 0.02  # m of target motion per iteration
    max_rot_step: float = 0.1  # rad of target motion per iteration
    dt: float = 0.05
    posture_cost: float = 1e-3
    restarts: int = 6
    seed_noise: float = 0.6
    max_joint_speed: float = np.pi
    clearance_m: float = CLEARANCE_M  # a goal must clear the table and obstacles by this much
    min_obstacle_distance: float = CLEARANCE_M + 0.005
    detection_distance: float = 0.05
    approach_height_m: float = 0.35


@dataclass
class IKResult:
    q: np.ndarray | None
    pos_err_m: float
    rot_err_deg: float
    reason: str | None  # None when accepted


def pose_error(data: mujoco.MjData, site: int, pos: np.ndarray, quat: np.ndarray) -> tuple[float, float]:
    p = data.site_xpos[site]
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, data.site_xmat[site])
    dot = min(1.0, abs(float(q @ quat)))
    return float(np.linalg.norm(p - pos)), float(np.degrees(2 * np.arccos(dot)))


class GoalIK:
    def __init__(self, arm: ArmModel, config: IKConfig = IKConfig()):
        self.arm, self.config = arm, config
        m = arm.model
        self.cfg = mink.Configuration(m)
        self.frame = mink.FrameTask(EE_SITE, "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-6)
        self.posture = mink.PostureTask(m, cost=config.posture_cost)
        self.limits = [
            mink.ConfigurationLimit(m),
            mink.VelocityLimit(m, {m.joint(j).name: config.max_joint_speed for j in range(m.njnt)}),
            mink.CollisionAvoidanceLimit(
                m, [(list(arm.moving_geoms), list(arm.obstacle_geoms))],
                minimum_distance_from_collisions=config.min_obstacle_distance,
                collision_detection_distance=config.detection_distance),
        ]
        self.checker = CollisionChecker(arm, config.clearance_m)

    def _full(self, q7: np.ndarray) -> np.ndarray:
        q = self.arm.model.qpos0.copy()
        q[self.arm.arm_qpos] = q7
        q[self.arm.finger_qpos] = FINGERS_OPEN
        return q

    def solve_from(self, pos: np.ndarray, quat: np.ndarray, q_init: np.ndarray) -> IKResult:
        c, arm = self.config, self.arm
        self.cfg.update(self._full(q_init))
        self.posture.set_target(self._full(HOME))
        goal = mink.SE3.from_rotation_and_translation(mink.SO3(quat), pos)
        err = (np.inf, np.inf)
        for _ in range(c.max_iters):
            # Far targets trap the linearised step in local minima: approach along the geodesic.
            here = self.cfg.get_transform_frame_to_world(EE_SITE, "site")
            dist = np.linalg.norm(here.translation() - pos)
            ang = np.linalg.norm((here.inverse() @ goal).rotation().log())
            alpha = min(1.0, c.max_pos_step / max(dist, 1e-12), c.max_rot_step / max(ang, 1e-12))
            self.frame.set_target(here.interpolate(goal, alpha))
            try:
                v = mink.solve_ik(self.cfg, [self.frame, self.posture], c.dt, "daqp", damping=1e-5,
                                  limits=self.limits)
            except mink.NoSolutionFound as e:  # the limits' QP can be infeasible: a rejection, not a crash
                return IKResult(None, *err, f"infeasible IK step: {' '.join(str(e).split())[:120]}")
            self.cfg.integrate_inplace(v, c.dt)
            err = pose_error(self.cfg.data, arm.ee_site, pos, quat)
            if err[0] < c.pos_tol and err[1] < c.rot_tol_deg:
                break
        # Integration can end a hair past a limit; the goal must lie inside them.
        q7 = np.clip(self.cfg.q[arm.arm_qpos], arm.limits[:, 0], arm.limits[:, 1])
        self.cfg.update(self._full(q7))
        err = pose_error(self.cfg.data, arm.ee_site, pos, quat)
        if not (err[0] < c.pos_tol and err[1] < c.rot_tol_deg):
            return IKResult(None, *err, f"no convergence: {err[0] * 1000:.2f} mm, {err[1]:.2f} deg")
        hit = self.checker.first_collision(q7)
        if hit:
            return IKResult(None, *err, f"in collision: {hit}")
        return IKResult(q7, *err, None)

    def solve(self, pos: np.ndarray, quat: np.ndarray, rng: np.random.Generator) -> IKResult:
        """Try from HOME; then, for a goal below ``approach_height_m``, from the solution for the
        same pose raised to that height (z = ``approach_height_m``, absolute), so that a low goal
        among obstacles is reached from above, not through them; then from ``restarts`` random
        seeds around HOME."""
        c = self.config
        last = self.solve_from(pos, quat, HOME)
        if last.reason is None:
            return last
        if pos[2] < c.approach_height_m:
            above = self.solve_from(np.array([pos[0], pos[1], c.approach_height_m]), quat, HOME)
            if above.reason is None:
                last = self.solve_from(pos, quat, above.q)
                if last.reason is None:
                    return last
        for _ in range(c.restarts):
            q0 = np.clip(HOME + rng.uniform(-1, 1, 7) * c.seed_noise, self.arm.limits[:, 0], self.arm.limits[:, 1])
            last = self.solve_from(pos, quat, q0)
            if last.reason is None:
                return last
        return last
