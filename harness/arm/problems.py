"""Start/goal problems: end-effector poses drawn by family, solved by IK.

Each attempt at a problem draws its family from ``ProblemConfig.mix`` (weights), then both
poses; a rejected attempt is not retried in its family, so the families' shares among the
kept problems are the weights times each family's yield (``clutter-make`` datasets record
each problem's family):

open     Above the clutter. A pose is the forward kinematics of a uniformly random
         configuration, kept if the end effector lies in the workspace box, at least
         ``clearance`` above the table and above every obstacle top within
         ``footprint_margin`` of it (xy), and points within ``max_tilt_deg`` of straight
         down. Drawing through FK keeps every pose reachable within the joint limits.
beside   Low among the obstacles: the end effector ``low_z`` above the table, ``side_gap``
         outside one obstacle's footprint circle (and at least that far from every other),
         pointing down within ``low_tilt_deg``. The goal and the start lie on opposite
         sides of the robot (y of opposite signs, |y| >= ``min_abs_y``), so the arm crosses
         the clutter.
between  As ``beside``, but in the gap between two obstacles whose footprints are
         ``gap_width`` apart: on the line joining their centres, near the gap's middle.
across   Start and goal ``side_gap`` outside a tall obstacle (top >= ``tall_top``), on
         opposite sides of it (bearings pi +- ``across_spread_rad`` apart), both low.

Low poses are built, not drawn through FK: position, then the gripper pointing down,
turned so that its thin side faces the obstacle (the hand's x axis within
``yaw_spread_rad`` of the bearing from the obstacle, or of the line across the gap; of the
two half turns, the nearer the home pose's, as the gripper is symmetric), then tilted by up
to ``low_tilt_deg`` about a random horizontal axis. mink
then solves each pose from the home posture, so the joint goal is the IK solution, not
the draw; a pose IK cannot reach, or that a family cannot place in a scene, is a
rejection with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from harness.arm.ik import GoalIK, IKResult
from harness.arm.scene import ArmModel

FAMILIES = ("open", "beside", "between", "across")
HOME_YAW_RAD = -np.pi / 4  # the gripper's yaw at the home posture (the EE site's x axis in the world)


@dataclass(frozen=True)
class ProblemConfig:
    x: tuple[float, float] = (0.25, 0.8)
    y: tuple[float, float] = (-0.55, 0.55)
    z_max: float = 0.6
    clearance: float = 0.08
    footprint_margin: float = 0.1
    max_tilt_deg: float = 45.0
    max_draws: int = 20000
    mix: tuple[tuple[str, float], ...] = (("open", 0.52), ("beside", 0.33), ("between", 0.15))
    low_z: tuple[float, float] = (0.08, 0.18)
    side_gap: tuple[float, float] = (0.05, 0.09)
    gap_width: tuple[float, float] = (0.10, 0.30)
    low_tilt_deg: float = 30.0
    min_abs_y: float = 0.1
    tall_top: float = 0.2
    across_spread_rad: float = 0.5
    yaw_spread_rad: float = np.pi / 6

    def __post_init__(self) -> None:
        mix = tuple((str(f), float(w)) for f, w in self.mix)
        object.__setattr__(self, "mix", mix)
        bad = [f for f, _ in mix if f not in FAMILIES]
        if bad or not mix:
            raise ValueError(f"problem families {bad or '(none)'}: use {', '.join(FAMILIES)}")
        if any(not (w >= 0 and np.isfinite(w)) for _, w in mix) or sum(w for _, w in mix) <= 0:
            raise ValueError(f"problem family weights must be non-negative with a positive sum, got {list(mix)}")


def parse_mix(text: str) -> tuple[tuple[str, float], ...]:
    """``"beside:2,between,across"`` -> ((beside, 2), (between, 1), (across, 1))."""
    out = []
    for part in text.split(","):
        name, _, weight = part.strip().partition(":")
        if name not in FAMILIES:
            raise ValueError(f"unknown problem family {name!r}; use {', '.join(FAMILIES)} (FAMILY[:WEIGHT],...)")
        try:
            w = float(weight) if weight else 1.0
        except ValueError:
            raise ValueError(f"problem family {name!r}: weight {weight!r} is not a number") from None
        out.append((name, w))
    return ProblemConfig(mix=tuple(out)).mix


@dataclass
class Problem:
    scene_id: int
    index: int
    start_pose: np.ndarray  # (7,) position + quaternion (w, x, y, z)
    goal_pose: np.ndarray
    q_start: np.ndarray
    q_goal: np.ndarray
    family: str = "open"

    def to_dict(self) -> dict:
        r = lambda a: [round(float(x), 7) for x in a]  # noqa: E731
        return {"scene_id": self.scene_id, "index": self.index, "start_pose": r(self.start_pose),
                "goal_pose": r(self.goal_pose), "q_start": r(self.q_start), "q_goal": r(self.q_goal),
                "family": self.family}

    @classmethod
    def from_dict(cls, d: dict) -> "Problem":
        def a(k: str) -> np.ndarray:
            v = np.asarray(d[k], float)
            if v.shape != (7,) or not np.isfinite(v).all():
                raise ValueError(f"problem {d.get('index')}: {k} must be 7 finite numbers, got shape {v.shape}")
            return v

        family = d.get("family", "open")
        if family not in FAMILIES:
            raise ValueError(f"problem {d.get('index')}: unknown family {family!r}")
        return cls(int(d["scene_id"]), int(d["index"]), a("start_pose"), a("goal_pose"), a("q_start"), a("q_goal"),
                   family)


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


def down_quat(yaw_rad: float, tilt_rad: float, tilt_axis_rad: float) -> np.ndarray:
    """(w, x, y, z) of the gripper pointing down (site z along world -z), turned by ``yaw_rad``
    about world z, then tilted by ``tilt_rad`` about the horizontal axis at ``tilt_axis_rad``."""
    flip, turn, tilt, out = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    mujoco.mju_axisAngle2Quat(flip, np.array([1.0, 0.0, 0.0]), np.pi)
    mujoco.mju_axisAngle2Quat(turn, np.array([0.0, 0.0, 1.0]), yaw_rad)
    mujoco.mju_axisAngle2Quat(tilt, np.array([np.cos(tilt_axis_rad), np.sin(tilt_axis_rad), 0.0]), tilt_rad)
    mujoco.mju_mulQuat(out, turn, flip)
    mujoco.mju_mulQuat(out, tilt, out.copy())
    return out


class LowPoseSampler:
    """Poses low among the obstacles, for the ``beside``, ``between`` and ``across`` families."""

    def __init__(self, arm: ArmModel, config: ProblemConfig = ProblemConfig()):
        self.arm, self.config = arm, config
        obs = arm.scene.obstacles
        self.centres = np.array([o.pos[:2] for o in obs]).reshape(-1, 2)
        self.radii = np.array([o.footprint for o in obs])

    def _orient(self, rng: np.random.Generator, radial_rad: float) -> np.ndarray:
        """The hand's thin side (its x axis) toward the obstacle, within ``yaw_spread_rad``."""
        c = self.config
        yaw = radial_rad + rng.uniform(-c.yaw_spread_rad, c.yaw_spread_rad)
        yaw = HOME_YAW_RAD + (yaw - HOME_YAW_RAD + np.pi / 2) % np.pi - np.pi / 2  # the half turn nearer home
        return down_quat(yaw, rng.uniform(0.0, np.radians(c.low_tilt_deg)), rng.uniform(-np.pi, np.pi))

    def _free(self, xy: np.ndarray, near: tuple[int, ...], y_sign: float) -> bool:
        c = self.config
        if not (c.x[0] <= xy[0] <= c.x[1] and c.y[0] <= xy[1] <= c.y[1]):
            return False
        if y_sign and (xy[1] * y_sign < c.min_abs_y):
            return False
        d = np.hypot(*(self.centres - xy).T) - self.radii
        others = np.ones(len(d), bool)
        others[list(near)] = False
        return bool((d[others] >= c.side_gap[0]).all() and (d[~others] > 0).all())

    def _pose(self, xy: np.ndarray, rng: np.random.Generator, radial_rad: float) -> np.ndarray:
        return np.concatenate([xy, [rng.uniform(*self.config.low_z)], self._orient(rng, radial_rad)])

    def _outside(self, k: int, bearing_rad: float, rng: np.random.Generator) -> np.ndarray:
        """A point ``side_gap`` outside obstacle ``k``'s footprint, at ``bearing_rad`` from its centre."""
        r = self.radii[k] + rng.uniform(*self.config.side_gap)
        return self.centres[k] + r * np.array([np.cos(bearing_rad), np.sin(bearing_rad)])

    def beside(self, rng: np.random.Generator, y_sign: float = 0.0) -> np.ndarray | None:
        if not len(self.radii):
            return None
        for _ in range(max(1, self.config.max_draws // 100)):
            k = int(rng.integers(len(self.radii)))
            bearing = rng.uniform(-np.pi, np.pi)
            xy = self._outside(k, bearing, rng)
            if self._free(xy, (k,), y_sign):
                return self._pose(xy, rng, bearing)
        return None

    def gaps(self) -> list[tuple[int, int]]:
        lo, hi = self.config.gap_width
        n = len(self.radii)
        return [(i, j) for i in range(n) for j in range(i + 1, n)
                if lo <= np.linalg.norm(self.centres[i] - self.centres[j]) - self.radii[i] - self.radii[j] <= hi]

    def between(self, rng: np.random.Generator, y_sign: float = 0.0) -> np.ndarray | None:
        pairs = self.gaps()
        if not pairs:
            return None
        for _ in range(max(1, self.config.max_draws // 100)):
            i, j = pairs[int(rng.integers(len(pairs)))]
            u = self.centres[j] - self.centres[i]
            length = float(np.linalg.norm(u))
            u /= length
            gap = length - self.radii[i] - self.radii[j]
            along = self.radii[i] + gap * rng.uniform(0.35, 0.65)
            xy = self.centres[i] + along * u + rng.uniform(-0.03, 0.03) * np.array([-u[1], u[0]])
            if self._free(xy, (i, j), y_sign):
                return self._pose(xy, rng, float(np.arctan2(u[1], u[0])))
        return None

    def tall(self) -> list[int]:
        return [k for k, o in enumerate(self.arm.scene.obstacles) if o.top >= self.config.tall_top]

    def across(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        c = self.config
        tall = self.tall()
        if not tall:
            return None
        for _ in range(max(1, c.max_draws // 100)):
            k = tall[int(rng.integers(len(tall)))]
            bearing = rng.uniform(-np.pi, np.pi)
            poses = []
            for b in (bearing, bearing + np.pi + rng.uniform(-c.across_spread_rad, c.across_spread_rad)):
                xy = self._outside(k, b, rng)
                if not self._free(xy, (k,), 0.0):
                    break
                poses.append(self._pose(xy, rng, b))
            if len(poses) == 2:
                return poses[0], poses[1]
        return None


def draw_poses(family: str, open_sampler: PoseSampler, low: LowPoseSampler,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | str:
    """(start, goal) poses of one ``family`` problem, or why the scene cannot place one."""
    if family == "open":
        return open_sampler.sample(rng), open_sampler.sample(rng)
    if family == "across":
        if not low.tall():
            return f"across: no obstacle {low.config.tall_top} m tall"
        pair = low.across(rng)
        return pair if pair is not None else "across: no free pair of poses beside a tall obstacle"
    draw = low.beside if family == "beside" else low.between
    goal = draw(rng, y_sign=float(rng.choice([-1.0, 1.0])))
    if goal is None:
        return f"{family}: no free pose in the scene"  # for between: no gap of the width, or none free
    start = draw(rng, y_sign=-float(np.sign(goal[1])))
    return (start, goal) if start is not None else f"{family}: no free start on the goal's opposite side"


def make_problems(arm: ArmModel, n: int, rng: np.random.Generator, max_attempts: int | None = None,
                  ik: GoalIK | None = None, config: ProblemConfig = ProblemConfig()) -> tuple[list[Problem], list[str]]:
    """Up to ``n`` solved problems, and the reason each rejected pose was rejected."""
    ik = ik or GoalIK(arm)
    sampler, low = PoseSampler(arm, config), LowPoseSampler(arm, config)
    names = [f for f, _ in config.mix]
    weights = np.array([w for _, w in config.mix]) / sum(w for _, w in config.mix)
    problems, rejected = [], []
    attempts = 0
    limit = max_attempts or 4 * n
    while len(problems) < n and attempts < limit:
        attempts += 1
        family = names[int(rng.choice(len(names), p=weights))] if len(names) > 1 else names[0]
        poses = draw_poses(family, sampler, low, rng)
        if isinstance(poses, str):
            rejected.append(poses)
            continue
        sols: list[IKResult] = [ik.solve(p[:3], p[3:], rng) for p in poses]
        bad = [f"{family} {w} pose: {s.reason}" for w, s in zip(("start", "goal"), sols) if s.reason]
        if bad:
            rejected.extend(bad)
            continue
        problems.append(Problem(arm.scene.scene_id, len(problems), poses[0], poses[1], sols[0].q, sols[1].q, family))
    return problems, rejected
