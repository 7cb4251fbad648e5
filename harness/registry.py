"""Planners and grasp generators by name: one registry for ours and everyone else's.

A name resolves, in this order, to a factory:

    built in        harness's own references: the arm planners l2, goal, ompl, replay, the
                    copy generator and the navigation planners l2, astar, replay (``BUILTIN``)
    entry points    the groups ``harness.planners``, ``harness.generators`` and
                    ``harness.nav_planners`` of every
                    installed distribution; this project's learned models are registered in
                    its ``pyproject.toml`` like anyone else's
    module:factory  any importable callable, for code that is not installed

The factory is called with the user's options as keyword arguments (``make``) and returns a
plain object; harness wraps it where it needs more (a TorchRL module, a worker pool):

    planner     reset(episode) and act(obs) -> (7,) joint target (``harness.arm.execute``),
                or a TensorDict module that honours the arm contract (``harness.contract``)
    generator   ``hand`` (str), ``source`` (dict) and generate(obj, n, seed, scale) -> (n, 9 + J)
                grasp vectors (``harness.grasp.generators``)
    nav_planner reset(episode) and act(obs) -> (2,) waypoint (``harness.nav.execute``), or a
                TensorDict module that honours the navigation contract

An unknown name fails in one line that lists the known ones. A name registered twice (by two
distributions, or by a distribution and harness's built-ins) fails until one of them is named by
``module:factory``: a plug-in cannot quietly replace another's planner, nor a built-in one.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata

from harness.errors import HarnessError, one_line

GROUPS = {"planner": "harness.planners", "generator": "harness.generators", "nav_planner": "harness.nav_planners"}
BUILTIN = {
    "planner": {"l2": "harness.arm.planners:L2Planner", "goal": "harness.arm.planners:GoalPlanner",
                "ompl": "harness.arm.planners:OMPLPlanner", "replay": "harness.arm.planners:ReplayPlanner"},
    "generator": {"copy": "harness.grasp.copy:CopyGenerator"},
    "nav_planner": {"l2": "harness.nav.planners:L2NavPlanner", "astar": "harness.nav.planners:AStarNavPlanner",
                    "replay": "harness.nav.planners:ReplayNavPlanner"},
}
ORIGIN_BUILTIN = "harness (built in)"


class RegistryError(HarnessError, ValueError):
    """A name that is not registered, registered twice, or a factory that cannot be loaded or called."""


@dataclass(frozen=True)
class Entry:
    """One registered factory: ``target`` is ``module:attribute``; ``origin`` says who registered it."""

    kind: str
    name: str
    target: str
    origin: str

    def load(self) -> Callable:
        mod, _, attr = self.target.partition(":")
        try:
            obj = importlib.import_module(mod)
            for part in attr.split("."):
                obj = getattr(obj, part)
        except (ImportError, AttributeError) as e:
            raise RegistryError(f"{self.kind} {self.name!r} ({self.target}, from {self.origin}) cannot be loaded: "
                                f"{e}") from None
        if not callable(obj):
            raise RegistryError(f"{self.kind} {self.name!r}: {self.target} is not callable")
        return obj


def _check_kind(kind: str) -> None:
    if kind not in GROUPS:
        raise RegistryError(f"unknown kind {kind!r}; use {', '.join(GROUPS)}")


def _entry_points(kind: str) -> list[Entry]:
    out = []
    for ep in metadata.entry_points(group=GROUPS[kind]):
        dist = getattr(ep, "dist", None)
        origin = f"{dist.name} {dist.version}" if dist is not None else "an entry point"
        out.append(Entry(kind, ep.name, f"{ep.module}:{ep.attr}", origin))
    return out


def _all(kind: str) -> dict[str, list[Entry]]:
    """Every registration of each name, built-ins first (several when two sources clash)."""
    _check_kind(kind)
    found: dict[str, list[Entry]] = {n: [Entry(kind, n, t, ORIGIN_BUILTIN)] for n, t in BUILTIN[kind].items()}
    for e in _entry_points(kind):
        regs = found.setdefault(e.name, [])
        if all(r.target != e.target for r in regs):  # one package installed twice is one registration
            regs.append(e)
    return found


def registered(kind: str) -> dict[str, Entry]:
    """The names of ``kind`` (``planner`` or ``generator``) that resolve, in the order found."""
    return {n: regs[0] for n, regs in _all(kind).items() if len(regs) == 1}


def clashes(kind: str) -> dict[str, list[Entry]]:
    """Names registered by more than one source; ``find`` refuses them."""
    return {n: regs for n, regs in _all(kind).items() if len(regs) > 1}


def find(kind: str, spec: str) -> Entry:
    """The entry a name or a ``module:factory`` string stands for."""
    if not isinstance(spec, str) or not spec:
        raise RegistryError(f"a {kind} is named by a non-empty string, not {spec!r}")
    regs = _all(kind)
    if spec in regs:
        if len(regs[spec]) > 1:
            who = "; ".join(f"{e.target} from {e.origin}" for e in regs[spec])
            raise RegistryError(f"{kind} {spec!r} is registered more than once ({who}): name one as module:factory")
        return regs[spec][0]
    if ":" in spec:
        return Entry(kind, spec, spec, "module:factory")
    known = ", ".join(sorted(regs))
    raise RegistryError(f"unknown {kind} {spec!r}; registered: {known} (`harness plugins` says where each comes "
                        "from), or give module:factory")


def make(kind: str, spec: str, options: dict | None = None):
    """Call the factory of ``spec`` with ``options`` as keyword arguments; a bad option fails in one line."""
    entry = find(kind, spec)
    factory = entry.load()
    options = dict(options or {})
    try:
        inspect.signature(factory).bind(**options)
    except TypeError as e:
        given = ", ".join(sorted(options)) or "none"
        raise RegistryError(f"{kind} {spec!r} does not take the options given ({given}): {e}") from None
    except ValueError:  # no signature to read (a builtin): let the call say
        pass
    try:
        return factory(**options)
    except TypeError as e:  # an option the class behind **options refuses, or one of the wrong type
        given = ", ".join(sorted(options)) or "none"
        raise RegistryError(f"{kind} {spec!r} with the options given ({given}): {one_line(e)}") from None
