"""The rigid-contact check (``harness.grasp.rigid_check``) for every preset, and for the
``scenediffuser`` preset with each of its contact parameters put back to the value it had
before (the MJCF's contacts at the original's 2 ms step).

    python scripts/rigid_check.py
"""

from __future__ import annotations

import dataclasses

from harness.grasp.protocol import PRESETS, PushProtocol
from harness.grasp.rigid_check import pad_check, preset_load

CONTACT_FIELDS = ("hand_solref", "hand_solimp", "object_solref", "object_solimp", "timestep", "cone",
                  "noslip_iterations", "impratio")


def _mm(v: float) -> str:
    return "out" if v == float("inf") else "> 1 m" if v > 1000 else f"{v:.3g}"


def _row(label: str, p: PushProtocol, load: tuple[float, float, float]) -> str:
    r = pad_check(p, *load)
    below = max(v for k, v in r.slip_mm.items() if float(k.split()[0]) < 1)
    above = r.slip_mm[next(k for k in r.slip_mm if float(k.split()[0]) > 1)]
    verdict = "passes" if r.passed else "; ".join(dict.fromkeys(f.split(" ")[0] for f in r.failures))
    closed = _mm(r.depth_closed_form_mm) if p.cone == "elliptic" else "–"
    return (f"| {label} | {load[0]:.0f} | {load[1] * 1000:.1f} | {_mm(r.depth_mm)} | {closed} "
            f"| {_mm(below)} | {_mm(above)} | {verdict} |")


def main() -> None:
    print("| protocol | pad force (N) | box (g) | depth (mm) | closed form (mm) | slip below the limit (mm) "
          "| slip above (mm) | check |")
    print("|---|---|---|---|---|---|---|---|")
    loads = {name: preset_load(p) for name, p in PRESETS.items()}
    for name, p in PRESETS.items():
        print(_row(f"`{name}`", p, loads[name]))
    sd, before = PRESETS["scenediffuser"], PushProtocol()
    for f in CONTACT_FIELDS:
        if getattr(sd, f) != getattr(before, f):
            print(_row(f"`scenediffuser`, `{f}` = {getattr(before, f)!r}", dataclasses.replace(sd, **{f: getattr(before, f)}),
                       loads["scenediffuser"]))
    print(_row("`scenediffuser` as before (the MJCF's contacts)", before, loads["scenediffuser"]))


if __name__ == "__main__":
    main()
