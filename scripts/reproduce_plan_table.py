"""The arm-planning table of docs/results.md (the paper's Table 4, on our clutter benchmark).

    python scripts/reproduce_plan_table.py --scenes data/clutter --out results/plan_table \\
        [--problems-per-scene N] [--workers 2] [--only main|ablations] [--checkpoint P] [--bc-checkpoint P]

Runs ``plan-eval`` on the test split for each row (every row resumes from its own results
directory) and writes OUT/table.md with, per row: success_rate, reach_rate, mean steps
(failures as 300), collision rate, max penetration, mean path length, ms per planning step,
and the exact command that gives the row.

Main rows: BC, l2, the diffusion planner as shipped (planning and collision guidance), with
planning guidance only, without guidance, the goal planner, the OMPL expert. Ablations of the
shipped diffusion planner, one setting changed at a time: fixed history frames (1, 15, 31, 47,
63 of 64), planner scale (0.1 .. 0.4, and the shipped one), the five objectives, and the
sampler (DDPM over all T steps, DDIM on 10 and 5). An ablation row whose setting is the
shipped one is the shipped run (the same results directory).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from harness.arm.evaluate import evaluate_planner
from harness.arm.execute import ExecConfig

COLUMNS = ("success_rate", "reach_rate", "mean_steps", "collision_rate", "max_penetration_mm", "mean_path_length_rad",
           "planning_time_ms_per_step")


PLANNING_ONLY = {"collision_scale": 0.0, "guide_frames": None}


def rows(ablations: bool) -> list[tuple[str, str, str, dict]]:
    """(section, label, planner, options) per row; options that equal the shipped settings are
    dropped, so a row at the shipped setting is the shipped run."""
    main = [("main", "BC", "bc", {}), ("main", "L2", "l2", {}),
            ("main", "ours (planning + collision guidance, as shipped)", "diffusion", {}),
            ("main", "ours, planning guidance only", "diffusion", PLANNING_ONLY),
            ("main", "ours, no guidance", "diffusion_no_guidance", {}),
            ("main", "goal (blind)", "goal", {}), ("main", "OMPL expert", "ompl", {})]
    if not ablations:
        return main
    from policies.arm.guidance import OBJECTIVES
    from policies.shipped import settings

    shipped = settings("arm_diffusion")
    out = [("fixed frames", f"k = {k} of 64", "diffusion", {"fixed_frames": k}) for k in (1, 15, 31, 47, 63)]
    scales = sorted({0.1, 0.2, 0.3, 0.4, shipped.get("planning_scale", 0.2)})
    out += [("planner scale", f"scale {s}", "diffusion", {"planning_scale": s}) for s in scales]
    out += [("objective", name, "diffusion", {"objective": name}) for name in OBJECTIVES]
    out += [("sampler", "DDPM, all T steps", "diffusion", {"ddim_steps": None}),
            ("sampler", "DDIM, 10 steps", "diffusion", {"ddim_steps": 10}),
            ("sampler", "DDIM, 5 steps", "diffusion", {"ddim_steps": 5})]
    out = [(sec, label + (" (shipped)" if all(shipped.get(k, object()) == v for k, v in o.items()) else ""), pl,
            {k: v for k, v in o.items() if shipped.get(k, object()) != v}) for sec, label, pl, o in out]
    return main + out


def _tag(planner: str, options: dict) -> str:
    bits = [planner] + [f"{k}-{v}" for k, v in sorted(options.items()) if k != "checkpoint"]
    return "_".join(str(b).replace(".", "p").replace("/", "-") for b in bits)


def _command(args, planner: str, options: dict, out: Path) -> str:
    cmd = ["harness plan-eval", f"--planner {planner}", f"--scenes {args.scenes}", "--split test", f"--out {out}",
           f"--workers {args.workers}"]
    if args.problems_per_scene:
        cmd.append(f"--problems-per-scene {args.problems_per_scene}")
    cmd += [f"--param {k}={json.dumps(v)}" for k, v in sorted(options.items()) if k != "checkpoint"]
    if "checkpoint" in options:
        cmd.append(f"--checkpoint {options['checkpoint']}")
    return " ".join(cmd)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="data/clutter")
    ap.add_argument("--out", default="results/plan_table")
    ap.add_argument("--problems-per-scene", type=int, default=None)
    ap.add_argument("--ablation-problems-per-scene", type=int, default=None,
                    help="problems per scene for the ablation rows (default: --problems-per-scene)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=("main", "ablations"), default=None)
    ap.add_argument("--checkpoint", default=None, help="a diffusion checkpoint other than the shipped one")
    ap.add_argument("--bc-checkpoint", default=None, help="a BC checkpoint other than the shipped one")
    args = ap.parse_args(argv)
    out = Path(args.out)
    table = []
    for section, label, planner, options in rows(args.only != "main"):
        if args.only == "ablations" and section == "main":
            continue
        options = dict(options)
        if planner.startswith("diffusion") and args.checkpoint:
            options["checkpoint"] = str(Path(args.checkpoint).resolve())
        if planner == "bc" and args.bc_checkpoint:
            options["checkpoint"] = str(Path(args.bc_checkpoint).resolve())
        per_scene = args.problems_per_scene if section == "main" else (args.ablation_problems_per_scene
                                                                        or args.problems_per_scene)
        d = out / _tag(planner, options)
        if per_scene:
            d = d.with_name(d.name + f"_n{per_scene}")
        s = evaluate_planner(planner, args.scenes, "test", d, ExecConfig(), workers=args.workers,
                             problems_per_scene=per_scene, progress=True, planner_options=options)
        a = argparse.Namespace(**{**vars(args), "problems_per_scene": per_scene})
        table.append((section, label, s, _command(a, planner, options, d)))
        print(f"{section:14s} {label:40s} success {s['success_rate']:.3f} reach {s['reach_rate']:.3f}", file=sys.stderr)
    lines = []
    for section in dict.fromkeys(t[0] for t in table):
        lines += [f"### {section}", "", "| row | n | " + " | ".join(COLUMNS) + " | command |",
                  "|---|---|" + "---|" * len(COLUMNS) + "---|"]
        for sec, label, s, cmd in table:
            if sec == section:
                vals = ["–" if s.get(c) is None else f"{s[c]:.3f}" if isinstance(s[c], float) else str(s[c])
                        for c in COLUMNS]
                lines.append(f"| {label} | {s['n_problems']} | " + " | ".join(vals) + f" | `{cmd}` |")
        lines.append("")
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
