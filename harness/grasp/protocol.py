"""Force-perturbation test protocols: every number of a grasp test, as one dataclass.

A test runs in three phases (``harness.grasp.push_test``):

    close   the hand, its root held at the grasp by the mocap body, is driven to its
            closing targets: ``fixed`` adds ``squeeze_rad`` toward closing to every
            closing joint; ``normal`` is SceneDiffuser's normal-force step (every finger
            joint that moves a hand surface point lying within ``normal_contact_m`` of the
            object turns ``normal_step_rad`` the way that pushes those points along their
            outward normals: the first step of Adam, lr 0.5); ``scale`` is DexGraspBench's
            pre-grasp -> grasp -> squeeze, the joints starting at ``pregrasp_scale`` x the
            grasp and the targets interpolated to the grasp, then to ``squeeze_scale`` x
            the grasp, over ``approach_s`` each.
    hold    ``settle_s`` with the targets held.
    push    a force of object mass x ``accel`` along each of ``directions`` in turn for
            ``push_s``, at the object's centre of mass or its body origin (``force_at``),
            with (``reset_between``) or without a return to the held state in between.

A push's displacement is measured at the object's centre of mass or its body origin
(``measure_at``), from where it was at the start of the push or before the hand closed
(``reference``), as the largest value over the checks every ``check_every`` physics
steps or the value at the end of the push (``displacement``); rotation likewise. Success:
every push moves the object less than ``max_displacement_m`` (and turns it less than
``max_rotation_deg``). ``success_rate_pen_ok`` also asks for penetration at most
``max_penetration_mm``; with ``pregrasp_max_penetration_mm`` a hand-object contact deeper
than that at the pre-grasp is a fail before any simulation, as in DexGraspBench.

Three presets:

``strict`` (the default): this harness's own test: no damping, a 0.05 rad squeeze,
    the largest displacement during each push at the centre of mass, settling held to the
    same limit. It is the default because it separates good grasps from their weak kinds
    best on average (docs/protocols.md).
``scenediffuser``: the SceneDiffuser authors' IsaacGym test
    (``envs/tasks/grasp_test_force.yaml``, ``grasp_test_force_shadowhand.py``) mapped to
    MuJoCo, with contacts that stand in for PhysX's rigid ones (chosen by
    ``harness.grasp.rigid_check``, at a 0.5 ms step); docs/protocols.md's table gives every value,
    the original and the mapping.
``dexgraspbench``: DexGraspBench's MuJoCo test (JYChen18/DexGraspBench,
    ``config/task/eval.yaml`` at commit cbfd520 and ``src/task/eval_func``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
SQUEEZE_MODES = ("fixed", "normal", "scale")
_CHOICES = {"squeeze": SQUEEZE_MODES, "force_at": ("com", "origin"), "measure_at": ("com", "origin"),
            "reference": ("push", "initial"), "displacement": ("max", "end"),
            "integrator": (None, "euler", "implicitfast", "implicit", "rk4"), "cone": (None, "pyramidal", "elliptic")}
_LATER = ("object_solref", "object_solimp")  # added after the first presets
_TUPLES = ("directions", "gravity", "object_friction", "hand_friction", "hand_solref", "hand_solimp", "object_solref",
           "object_solimp")


@dataclass(frozen=True)
class PushProtocol:
    """``PushProtocol()`` holds the SceneDiffuser test's numbers with the MJCF's contacts; the
    presets (``PRESETS``) are the named, complete protocols."""

    name: str = "custom"
    # object
    object_density: float | None = 1000.0  # kg/m^3; None: the asset's (built-ins: 500)
    object_mass: float | None = None  # kg, set through the density whatever the mesh (wins over density)
    object_friction: tuple[float, ...] | None = (2.0, 0.005, 0.0001)  # sliding, torsional, rolling
    object_lin_damping: float = 10.0  # 1/s: deceleration per unit velocity (PhysX linear_damping)
    object_ang_damping: float = 100.0  # 1/s (PhysX angular_damping)
    object_solref: tuple[float, ...] | None = None  # the object geoms' contact parameters; a hand-object
    object_solimp: tuple[float, ...] | None = None  # pair takes the mean of its geoms' (equal priority)
    # hand
    hand_friction: tuple[float, ...] | None = (2.0, 0.005, 0.0001)
    hand_kp: float | None = 400.0  # N m/rad position gain; None: the MJCF's
    hand_kv: float | None = 400.0  # N m s/rad, the actuators' velocity gain; None: the MJCF's (0)
    hand_effort: float | None = 100.0  # N m actuator limit (the original's URDF); None: the MJCF's forcerange
    hand_armature: float | None = 0.01  # kg m^2; None: the MJCF's
    hand_max_speed: float | None = 0.8  # rad/s (m/s for slides): how fast the position targets
    # move toward each closing target; None: they jump (MuJoCo has no joint speed limit)
    hand_condim: int | None = None
    hand_solref: tuple[float, ...] | None = None
    hand_solimp: tuple[float, ...] | None = None
    # simulation
    timestep: float = 0.002
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    integrator: str | None = "implicitfast"  # None: the model's (Euler)
    cone: str | None = None
    noslip_iterations: int | None = None
    impratio: float | None = None
    # close
    squeeze: str = "normal"
    squeeze_rad: float = 0.05  # fixed: rad added to hinge targets toward closing
    squeeze_slide: float = 0.005  # fixed: m added to slide targets toward closing
    normal_step_rad: float = 0.5  # normal: each finger joint's turn (Adam lr 0.5, first step)
    normal_contact_m: float = 0.005  # normal: hand points this close to an object sample push
    normal_object_points: int = 2048  # normal: object surface samples
    pregrasp_scale: float = 0.9  # scale: pre-grasp joints = this x grasp joints
    squeeze_scale: float = 1.1  # scale: squeeze joints = this x grasp joints
    approach_s: float = 0.4  # scale: each of pre-grasp -> grasp and grasp -> squeeze
    approach_waypoints: int = 10  # scale: control waypoints per segment
    # hold
    settle_s: float = 200 / 60
    check_settle: bool = False  # hold the drift while settling to the push limits too
    # push
    accel: float = 0.5  # m/s^2; force = object mass * accel (the original's 500 N/m^3 x volume)
    push_s: float = 50 / 60
    directions: tuple[str, ...] = DIRECTIONS
    reset_between: bool = False
    force_at: str = "origin"
    # measure
    measure_at: str = "origin"
    reference: str = "push"
    displacement: str = "end"
    check_every: int = 10  # physics steps between displacement / stability checks
    max_displacement_m: float = 0.02
    max_rotation_deg: float | None = None
    max_penetration_mm: float = 10.0  # success_rate_pen_ok: success and penetration at most this
    pregrasp_max_penetration_mm: float | None = None  # a deeper hand-object contact fails at once
    max_speed: float = 50.0  # m/s or rad/s; beyond it the simulation has blown up (the object's
    # linear speed is allowed accel * push_s * len(directions) on top: the push itself)

    def __post_init__(self) -> None:
        bad = [d for d in self.directions if d not in DIRECTIONS]
        if bad:
            raise ValueError(f"unknown push direction(s) {bad}; use {DIRECTIONS}")
        for f, allowed in _CHOICES.items():
            if getattr(self, f) not in allowed:
                raise ValueError(f"protocol {f} must be one of {[a for a in allowed if a]}, got {getattr(self, f)!r}")
        for f in ("accel", "push_s", "timestep", "max_displacement_m", "max_penetration_mm", "approach_s"):
            if not getattr(self, f) > 0:
                raise ValueError(f"protocol {f} must be > 0, got {getattr(self, f)}")
        for f in ("object_lin_damping", "object_ang_damping", "settle_s"):
            if not getattr(self, f) >= 0:
                raise ValueError(f"protocol {f} must be >= 0, got {getattr(self, f)}")
        if self.check_every < 1 or self.approach_waypoints < 1 or self.normal_object_points < 1:
            raise ValueError("protocol check_every, approach_waypoints and normal_object_points must be >= 1")
        for f in ("hand_solref", "object_solref"):
            v = getattr(self, f)
            if v is not None and not (len(v) == 2 and v[0] > 0 and v[1] > 0):
                raise ValueError(f"protocol {f} must be null or [timeconst > 0, dampratio > 0], got {list(v)}")
        for f in ("hand_solimp", "object_solimp"):
            v = getattr(self, f)
            if v is not None and not (len(v) in (3, 5) and 0 < v[0] < 1 and 0 < v[1] < 1 and v[2] > 0
                                      and (len(v) == 3 or (0 < v[3] < 1 and v[4] >= 1))):
                raise ValueError(f"protocol {f} must be null or [d0, dmax, width(, midpoint, power)] with d0 and dmax "
                                 f"in (0, 1), width > 0, midpoint in (0, 1), power >= 1; got {list(v)}")
        for f in ("object_density", "object_mass", "hand_kp", "hand_effort", "hand_max_speed"):
            v = getattr(self, f)
            if v is not None and not v > 0:
                raise ValueError(f"protocol {f} must be > 0 or null, got {v}")

    def steps(self, seconds: float) -> int:
        return int(round(seconds / self.timestep))

    @property
    def settle_steps(self) -> int:
        return self.steps(self.settle_s)

    @property
    def push_steps(self) -> int:
        return self.steps(self.push_s)

    @property
    def approach_steps(self) -> int:
        """Physics steps of the closing before the hold (``scale``: two segments)."""
        if self.squeeze != "scale":
            return 0
        return 2 * self.approach_waypoints * max(1, self.steps(self.approach_s / self.approach_waypoints))

    @property
    def total_steps(self) -> int:
        return self.approach_steps + self.settle_steps + self.push_steps * len(self.directions)

    def to_dict(self) -> dict:
        """Every field, tuples as lists; fields added later are left out while null, so result
        folders written before them still resume."""
        d = dataclasses.asdict(self)
        for f in _TUPLES:
            if d[f] is not None:
                d[f] = list(d[f])
        return {k: v for k, v in d.items() if not (k in _LATER and v is None)}

    @classmethod
    def from_dict(cls, d: dict) -> "PushProtocol":
        d = dict(d)
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown protocol parameter(s): {sorted(unknown)}")
        for f in _TUPLES:
            if d.get(f) is not None:
                d[f] = tuple(d[f])
        return cls(**d)


_STRICT = dict(
    name="strict", integrator=None, object_density=None, object_friction=None, object_lin_damping=0.0, object_ang_damping=0.0,
    hand_friction=None, hand_kp=None, hand_kv=None, hand_effort=None, hand_armature=None, hand_max_speed=None,
    squeeze="fixed", settle_s=1.0, check_settle=True, force_at="com", measure_at="com", displacement="max",
)

# PhysX's rigid contacts, stood in for by the stiffest contacts MuJoCo resolves: each value is
# what ``harness.grasp.rigid_check`` needs (docs/protocols.md: the scenediffuser table)
RIGID_SOLIMP = (0.99, 0.999, 0.0005, 0.5, 2.0)
_SCENEDIFFUSER = dict(
    name="scenediffuser", hand_solref=(0.001, 1.0), hand_solimp=RIGID_SOLIMP, object_solref=(0.001, 1.0), object_solimp=RIGID_SOLIMP,
    timestep=0.0005, cone="elliptic", noslip_iterations=10,
)

_DEXGRASPBENCH = dict(
    name="dexgraspbench", object_density=None, object_mass=0.03,
    object_friction=(0.6, 0.02, 0.0001), hand_friction=(0.6, 0.02, 0.0001), object_lin_damping=0.0,
    object_ang_damping=0.0, hand_kp=None, hand_kv=None, hand_effort=None, hand_armature=None, hand_max_speed=None,
    hand_condim=4,
    hand_solref=(0.005, 1.0), hand_solimp=(0.5, 0.99, 0.0001), timestep=0.004, integrator="implicitfast",
    cone="elliptic", noslip_iterations=2, impratio=10.0, squeeze="scale", settle_s=0.0, accel=10.0, push_s=2.0,
    directions=("-x", "+x", "-y", "+y", "-z", "+z"), reset_between=True, force_at="com", measure_at="origin",
    reference="initial", displacement="max", check_every=50, max_displacement_m=0.05, max_rotation_deg=15.0,
    pregrasp_max_penetration_mm=10.0,
)

PRESETS: dict[str, PushProtocol] = {
    "scenediffuser": PushProtocol(**_SCENEDIFFUSER),
    "dexgraspbench": PushProtocol(**_DEXGRASPBENCH),
    "strict": PushProtocol(**_STRICT),
}
DEFAULT = "strict"


def get_protocol(name: str = DEFAULT, **overrides) -> PushProtocol:
    if name not in PRESETS:
        raise ValueError(f"unknown protocol {name!r}; presets: {', '.join(PRESETS)}")
    return PushProtocol.from_dict(PRESETS[name].to_dict() | overrides) if overrides else PRESETS[name]
