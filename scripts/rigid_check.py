"""The procedure that chose the ``scenediffuser`` preset's contacts, and its numbers.

1. The rigid-contact check (``harness.grasp.rigid_check``) for every preset, and for
   ``scenediffuser`` with each of its contact parameters put back to the value it had before
   (the MJCF's contacts at the original's 2 ms step). It admits the contact model.
2. The step: the same 1 mm depth limit in the test itself. For each step (2, 1, 0.5 ms, the
   time constant two steps), the depth of the deepest hand-object contact at the end of the
   hold, over the good set (the data engine's grasps on the test objects; ``--grasps``), and
   the grasps with no contact left (the object is gone). The preset takes the largest step at
   which no grasp's contact reaches 1 mm. Only depths are read, no verdict. A last row shows
   an earlier proposal (the hand alone stiffened, at 2 ms) for comparison.

    python scripts/rigid_check.py [--grasps FILE] [--workers 2] [--no-steps]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from harness.contract import InputError, load_grasp_file
from harness.grasp.protocol import PRESETS, RIGID_SOLIMP, PushProtocol
from harness.grasp.rigid_check import MAX_DEPTH_MM, end_of_hold_depth_mm, pad_check, preset_load

CONTACT_FIELDS = ("hand_solref", "hand_solimp", "object_solref", "object_solimp", "timestep", "cone",
                  "noslip_iterations", "impratio")
STEPS_S = (0.002, 0.001, 0.0005)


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


def at_step(p: PushProtocol, step_s: float) -> PushProtocol:
    """``p`` at ``step_s``, the contacts' time constant two steps (the shortest MuJoCo keeps)."""
    return dataclasses.replace(p, timestep=step_s, hand_solref=(2 * step_s, 1.0), object_solref=(2 * step_s, 1.0))


def hold_depth_mm(args) -> float:
    from harness.sim.hands import SHADOW
    from harness.sim.scene import scene_for

    obj, scale, q, proto = args
    scene, _ = scene_for(SHADOW, obj, scale)
    return end_of_hold_depth_mm(scene, np.asarray(q), PushProtocol.from_dict(proto))


ISSUE_COMMAND = dict(hand_solref=(0.002, 1.0), hand_solimp=RIGID_SOLIMP, object_solref=None, object_solimp=None,
                     timestep=0.002, cone="elliptic", noslip_iterations=10, impratio=10.0)


def steps_table(grasps: Path, workers: int) -> None:
    from harness.parallel import worker_pool

    gf = load_grasp_file(grasps)
    print(f"\n| contacts | step (ms) | τ (ms) | end-of-hold depth, median (mm) | 90th percentile | max "
          f"| grasps over {MAX_DEPTH_MM} mm | grasps with no contact |")
    print("|---|---|---|---|---|---|---|---|")
    sd = PRESETS["scenediffuser"]
    runs = [("the preset's", step, at_step(sd, step)) for step in STEPS_S]
    runs.append(("hand only, the MJCF's on the object (an earlier proposal)", 0.002,
                 dataclasses.replace(sd, **ISSUE_COMMAND)))
    with worker_pool(workers) as pool:
        for label, step, p in runs:
            proto = p.to_dict()
            tasks = [(o, s, q.tolist(), proto) for q, o, s in zip(gf.qpos, gf.objects, gf.scales)]
            e = np.array(pool.map(hold_depth_mm, tasks))
            tau = max(p.hand_solref[0], 2 * step) * 1000
            print(f"| {label} | {step * 1000:g} | {tau:g} | {np.median(e):.3f} | {np.percentile(e, 90):.3f} "
                  f"| {e.max():.3f} | {(e >= MAX_DEPTH_MM).sum()} of {len(e)} | {(e == 0).sum()} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=Path, default=Path("results/presets/test_grasps.npz"),
                    help="the good set (made by the data engine on the test objects when missing)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-steps", action="store_true", help="the pad check only")
    args = ap.parse_args()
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
    for step in STEPS_S:
        print(_row(f"`scenediffuser` at a {step * 1000:g} ms step, τ {2 * step * 1000:g} ms", at_step(sd, step),
                   loads["scenediffuser"]))
    if args.no_steps:
        return
    if not args.grasps.exists():
        from harness.grasp.synth import synthesize
        from harness.sim.objects import object_names

        args.grasps.parent.mkdir(parents=True, exist_ok=True)
        synthesize(list(object_names("test")), 20, args.grasps, workers=args.workers, progress=False)
    try:
        steps_table(args.grasps, args.workers)
    except InputError as e:
        sys.exit(f"rigid_check: {e}")


if __name__ == "__main__":
    main()
