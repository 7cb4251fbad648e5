"""Force-perturbation test protocols.

A protocol holds every number of the test. Two presets:

``scenediffuser`` (SceneDiffuser, CVPR 2023, appendix; IsaacGym in the original):
    gravity off; the hand root is held at the grasp and the fingers are PD-held at
    the grasp joints plus ``squeeze`` toward closing; after ``settle_s`` a force
    m * 0.5 m/s^2 pushes the object along +x, -x, +y, -y, +z, -z in turn,
    50 steps of 1/60 s (0.833 s) each, with no reset between directions. Success:
    every push moves the object less than 2 cm.

``dexgraspbench`` (DexGraspBench): the state is reset to the settled grasp before
    each direction, the push is 10 m/s^2 for 2 s, and success needs less than
    5 cm and 15 degrees of object motion in every push.

A push's displacement is the largest distance of the object's centre from where it
was at the start of that push, sampled every ``check_every`` physics steps; its
rotation is measured the same way. Drift during settling is held to the same
thresholds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True)
class PushProtocol:
    name: str = "scenediffuser"
    accel: float = 0.5  # m/s^2; the force is object mass * accel
    push_s: float = 50 / 60
    settle_s: float = 1.0
    directions: tuple[str, ...] = DIRECTIONS
    reset_between: bool = False
    max_displacement_m: float = 0.02
    max_rotation_deg: float | None = None
    squeeze: float = 0.05  # rad added to hinge-joint PD targets toward closing
    squeeze_slide: float = 0.005  # m added to slide-joint PD targets toward closing
    timestep: float = 0.002
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    check_every: int = 10  # physics steps between displacement / stability checks
    max_speed: float = 50.0  # m/s or rad/s; beyond it the simulation has blown up (the object's
    # linear speed is allowed accel * push_s * len(directions) on top: the push itself)

    def __post_init__(self) -> None:
        bad = [d for d in self.directions if d not in DIRECTIONS]
        if bad:
            raise ValueError(f"unknown push direction(s) {bad}; use {DIRECTIONS}")
        for f in ("accel", "push_s", "timestep", "max_displacement_m"):
            if not getattr(self, f) > 0:
                raise ValueError(f"protocol {f} must be > 0, got {getattr(self, f)}")
        if self.settle_s < 0 or self.check_every < 1:
            raise ValueError("protocol settle_s must be >= 0 and check_every >= 1")

    @property
    def settle_steps(self) -> int:
        return int(round(self.settle_s / self.timestep))

    @property
    def push_steps(self) -> int:
        return int(round(self.push_s / self.timestep))

    @property
    def total_steps(self) -> int:
        n = len(self.directions)
        return self.settle_steps + self.push_steps * n

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["directions"] = list(self.directions)
        d["gravity"] = list(self.gravity)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PushProtocol":
        d = dict(d)
        d["directions"] = tuple(d.get("directions", DIRECTIONS))
        d["gravity"] = tuple(d.get("gravity", (0.0, 0.0, 0.0)))
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown protocol parameter(s): {sorted(unknown)}")
        return cls(**d)


PRESETS: dict[str, PushProtocol] = {
    "scenediffuser": PushProtocol(),
    "dexgraspbench": PushProtocol(
        name="dexgraspbench", accel=10.0, push_s=2.0, settle_s=0.5, reset_between=True,
        max_displacement_m=0.05, max_rotation_deg=15.0,
    ),
}


def get_protocol(name: str, **overrides) -> PushProtocol:
    if name not in PRESETS:
        raise ValueError(f"unknown protocol {name!r}; presets: {', '.join(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides) if overrides else PRESETS[name]
