"""How often MuJoCo Warp gives the CPU evaluator's verdict, on the same grasps (docs/warp.md).

The grasps: the data engine's on the 10 test objects (20 candidates each, the set
``scripts/grasp_presets.py`` makes) and each of its weak kinds (``harness.grasp.weak``: the
fingers opened, the palm moved back, the hand turned, a pinch), all in one file so each object's
rows run as one Warp batch. Both backends score that file under one preset; per set it reports
the share of rows whose verdicts agree, both success rates, and the spread of the displacement
differences, and it lists every disagreement with both displacements.

    python scripts/warp_agreement.py [--protocol strict] [--device cuda|cpu] [--worlds 4096] \
        [--workers 2] [--out results/warp_agreement]

``--plans`` does the same for plan-eval on a small clutter set (made under ``--out``): the
``l2``, ``ompl`` and ``diffusion`` planners, each row's status, collision flag and success
compared, with the spread of the path-length and contact-step differences.

    python scripts/warp_agreement.py --plans [--planners l2,ompl,diffusion] [--device cuda|cpu]

Every evaluation is a grasp-eval result folder under ``--out``, so a killed run resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.grasp.synth import synthesize
from harness.grasp.weak import KINDS, weaken
from harness.sim.objects import object_names
from harness.warp.sim import WarpConfig


def grasp_sets(out: Path, workers: int) -> tuple[Path, list[str]]:
    """One file of the good set and its weak kinds, and each row's set name."""
    good = out / "test_grasps.npz"
    if not good.exists():
        synthesize(list(object_names("test")), 20, good, workers=workers, progress=False)
    files = {"good": good} | {k: weaken(k, good, out / f"{k}_grasps.npz") for k in KINDS}
    loaded = {k: load_grasp_file(f) for k, f in files.items()}
    labels = [k for k, g in loaded.items() for _ in g.qpos]
    both = out / "all_grasps.npz"
    np.savez(both, qpos=np.concatenate([np.asarray(g.qpos) for g in loaded.values()]),
             object=np.concatenate([np.asarray(g.objects, dtype=str) for g in loaded.values()]),
             object_scale=np.concatenate([np.asarray(g.scales, float) for g in loaded.values()]),
             hand=np.asarray(loaded["good"].hand or "shadow"))
    return both, labels


def _rows(folder: Path) -> dict[int, dict]:
    return {r["index"]: r for r in map(json.loads, (folder / "grasps.jsonl").read_text().splitlines())}


def compare(cpu: dict[int, dict], warp: dict[int, dict], labels: list[str], limit_mm: float) -> dict:
    """Per set: agreement, rates, and |warp - cpu| of every push's displacement both measured."""
    out: dict[str, dict] = {}
    for name in [*dict.fromkeys(labels), "weak (all)"]:
        idx = [i for i, k in enumerate(labels) if k == name or (name == "weak (all)" and k != "good")]
        agree = [cpu[i]["status"] == warp[i]["status"] for i in idx]
        diffs = [abs(warp[i]["displacement_mm"][d] - v) for i in idx for d, v in cpu[i]["displacement_mm"].items()
                 if d in warp[i]["displacement_mm"]]
        q = np.percentile(diffs, [50, 90, 99, 100]) if diffs else [np.nan] * 4
        out[name] = {
            "n": len(idx), "agree": float(np.mean(agree)),
            "cpu_success": float(np.mean([cpu[i]["status"] == "success" for i in idx])),
            "warp_success": float(np.mean([warp[i]["status"] == "success" for i in idx])),
            "cpu_unstable": sum(cpu[i]["status"] == "unstable" for i in idx),
            "warp_unstable": sum(warp[i]["status"] == "unstable" for i in idx),
            "disp_diff_mm": dict(zip(("p50", "p90", "p99", "max"), map(float, q))),
            "disagree": [{"index": i, "object": cpu[i]["object"], "cpu": cpu[i]["status"], "warp": warp[i]["status"],
                          "cpu_max_mm": max(cpu[i]["displacement_mm"].values(), default=None),
                          "warp_max_mm": max(warp[i]["displacement_mm"].values(), default=None),
                          "cpu_settle_mm": cpu[i].get("settle_mm"), "warp_settle_mm": warp[i].get("settle_mm"),
                          "warp_error": warp[i].get("error")}
                         for i, a in zip(idx, agree) if not a],
        }
    out["_limit_mm"] = limit_mm
    return out


def compare_plans(cpu: dict[str, dict], warp: dict[str, dict]) -> dict:
    keys = sorted(cpu)
    ok = lambda r: r["status"] == "reached" and not r["collision"]  # noqa: E731
    dl = [abs(warp[k]["path_length_rad"] - cpu[k]["path_length_rad"]) for k in keys]
    dc = [abs(warp[k]["contact_steps"] - cpu[k]["contact_steps"]) for k in keys]
    return {"n": len(keys), "status_agree": float(np.mean([cpu[k]["status"] == warp[k]["status"] for k in keys])),
            "collision_agree": float(np.mean([cpu[k]["collision"] == warp[k]["collision"] for k in keys])),
            "success_agree": float(np.mean([ok(cpu[k]) == ok(warp[k]) for k in keys])),
            "cpu_success": float(np.mean([ok(cpu[k]) for k in keys])),
            "warp_success": float(np.mean([ok(warp[k]) for k in keys])),
            "steps_equal": float(np.mean([cpu[k]["steps"] == warp[k]["steps"] for k in keys])),
            "path_diff_rad_max": float(max(dl)), "contact_steps_diff_max": int(max(dc)),
            "disagree": [{"index": k, "cpu": [cpu[k]["status"], cpu[k]["collision"], cpu[k]["steps"]],
                          "warp": [warp[k]["status"], warp[k]["collision"], warp[k]["steps"]]}
                         for k in keys if ok(cpu[k]) != ok(warp[k]) or cpu[k]["status"] != warp[k]["status"]
                         or cpu[k]["collision"] != warp[k]["collision"]]}


def plans(args, warp: WarpConfig) -> None:
    from harness.arm.dataset import make_dataset
    from harness.arm.evaluate import evaluate_planner

    root = args.out / "clutter"
    if not (root / "dataset.json").exists():
        make_dataset(root, n_scenes=8, n_test=4, trajectories_per_scene=4, workers=args.workers, progress=False)
    report = {}
    for planner in args.planners.split(","):
        t = time.perf_counter()
        evaluate_planner(planner, root, "test", args.out / f"plans_cpu_{planner}", workers=args.workers,
                         progress=False)
        cpu_s = time.perf_counter() - t
        t = time.perf_counter()
        evaluate_planner(planner, root, "test", args.out / f"plans_warp_{planner}", warp=warp, progress=False)
        warp_s = time.perf_counter() - t
        rows = [{r["index"]: r for r in map(json.loads, (args.out / f"plans_{k}_{planner}" / "plans.jsonl")
                                            .read_text().splitlines())} for k in ("cpu", "warp")]
        report[planner] = compare_plans(*rows) | {"cpu_s": round(cpu_s, 1), "warp_s": round(warp_s, 1)}
        print(planner, json.dumps(report[planner]), flush=True)
    (args.out / "agreement_plans.json").write_text(json.dumps(report, indent=1))
    print("| planner | problems | status agree | collision agree | success agree | CPU success | Warp success | "
          "same steps | max |Δ path| (rad) | max |Δ contact steps| |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, r in report.items():
        print(f"| `{name}` | {r['n']} | {r['status_agree']:.3f} | {r['collision_agree']:.3f} | "
              f"{r['success_agree']:.3f} | {r['cpu_success']:.3f} | {r['warp_success']:.3f} | {r['steps_equal']:.3f} | "
              f"{r['path_diff_rad_max']:.4f} | {r['contact_steps_diff_max']} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--protocol", default="strict")
    ap.add_argument("--device", default="cuda", help="the Warp device: cuda, cuda:N or cpu")
    ap.add_argument("--worlds", type=int, default=4096)
    ap.add_argument("--workers", type=int, default=2, help="CPU evaluator workers")
    ap.add_argument("--out", type=Path, default=Path("results/warp_agreement"))
    ap.add_argument("--plans", action="store_true", help="plan-eval's agreement instead of grasp-eval's")
    ap.add_argument("--planners", default="l2,ompl,diffusion")
    args = ap.parse_args()
    try:
        protocol = get_protocol(args.protocol)
        warp = WarpConfig(device=args.device, worlds=args.worlds)
        warp.check()
    except ValueError as e:
        sys.exit(f"warp_agreement: {e}")
    args.out.mkdir(parents=True, exist_ok=True)
    if args.plans:
        plans(args, warp)
        return
    both, labels = grasp_sets(args.out, args.workers)
    wall = {}
    t = time.perf_counter()
    evaluate_file(both, args.out / f"cpu_{protocol.name}", protocol, workers=args.workers, progress=False)
    wall["cpu_s"] = round(time.perf_counter() - t, 1)
    t = time.perf_counter()
    evaluate_file(both, args.out / f"warp_{protocol.name}", protocol, warp=warp, progress=False)
    wall["warp_s"] = round(time.perf_counter() - t, 1)
    report = compare(_rows(args.out / f"cpu_{protocol.name}"), _rows(args.out / f"warp_{protocol.name}"), labels,
                     protocol.max_displacement_m * 1000)
    report["_wall"] = wall | {"device": args.device, "protocol": protocol.name}
    (args.out / f"agreement_{protocol.name}.json").write_text(json.dumps(report, indent=1))
    print("| set | grasps | verdicts agree | CPU success | Warp success | unstable (CPU, Warp) | "
          "|Δ displacement| p50 / p90 / p99 / max (mm) |")
    print("|---|---|---|---|---|---|---|")
    for name, r in report.items():
        if name.startswith("_"):
            continue
        d = r["disp_diff_mm"]
        print(f"| {name} | {r['n']} | {r['agree']:.3f} | {r['cpu_success']:.3f} | {r['warp_success']:.3f} | "
              f"{r['cpu_unstable']}, {r['warp_unstable']} | "
              f"{d['p50']:.3f} / {d['p90']:.3f} / {d['p99']:.3f} / {d['max']:.3f} |")
    print(f"\nwall: {wall} (this run, Warp device {args.device})")
    for name in ("good", *KINDS):
        for x in report.get(name, {}).get("disagree", []):
            print(f"{name}: row {x['index']} {x['object']}: CPU {x['cpu']} ({x['cpu_max_mm']} mm), "
                  f"Warp {x['warp']} ({x['warp_max_mm']} mm){' ' + x['warp_error'] if x['warp_error'] else ''}")


if __name__ == "__main__":
    main()
