"""The navigation table of docs/results.md: every planner on the test split, and the fixed-frame ablation.

    python scripts/reproduce_nav_table.py --scenes data/nav --out results/nav_table [--workers 2]
        [--problems-per-scene 10] [--only l2,astar,bc,diffusion,diffusion_no_guidance] [--ablation]
    python scripts/reproduce_nav_table.py --scenes data/nav --out results/nav_tune --tune SETTINGS.json

``l2`` and ``astar`` run every test problem; the learned planners run the first
``--problems-per-scene`` problems of each test scene (they sample at every planning step), and
the table says how many. ``--ablation`` adds the diffusion planner with 1, 7, 15, 23 and 31 of
its 32 frames fixed. ``--tune`` scores each named setting of a learned planner (a JSON object of
name -> options; ``_planner``: diffusion, the default, or bc; ``_checkpoint``: the checkpoint
whose held-out scenes are used, and the one a setting without its own ``checkpoint`` runs) on the
validation scenes, the training scenes the checkpoint left out, and never on test. Every run resumes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from harness.nav.evaluate import evaluate_nav

KEYS = ("n_problems", "success_rate", "reach_rate", "spl", "mean_steps", "collision_rate", "planning_time_ms_per_step")


def _row(name: str, s: dict) -> str:
    cells = [f"{s[k]:.3f}" if isinstance(s[k], float) else str(s[k]) for k in KEYS]
    return f"| {name} | " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="data/nav")
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--problems-per-scene", type=int, default=10)
    ap.add_argument("--only", default="l2,astar,bc,diffusion,diffusion_no_guidance")
    ap.add_argument("--ablation", action="store_true")
    ap.add_argument("--tune", default=None, help="a JSON file: setting name -> diffusion planner options")
    args = ap.parse_args()
    out = Path(args.out)
    lines = ["| planner | " + " | ".join(KEYS) + " |", "|---" * (len(KEYS) + 1) + "|"]
    if args.tune:
        from policies.common import checkpoint
        from policies.shipped import default_checkpoint

        settings = json.loads(Path(args.tune).read_text())
        planner = settings.get("_planner", "diffusion")
        kind = {"diffusion": "nav-diffusion", "bc": "nav-bc"}[planner]
        ckpt = str(Path(settings.get("_checkpoint", default_checkpoint(f"nav_{planner}"))).resolve())
        ck = checkpoint.load(ckpt, kind)
        val = [int(x) for x in ck["val_scenes"]]
        for name, opts in settings.items():
            if name.startswith("_"):
                continue
            if "checkpoint" in opts and checkpoint.load(opts["checkpoint"], kind)["val_scenes"] != ck["val_scenes"]:
                raise SystemExit(f"{name}: its checkpoint holds out other validation scenes")
            s = evaluate_nav(planner, args.scenes, "train", out / name, workers=args.workers,
                             problems_per_scene=args.problems_per_scene, planner_options={"checkpoint": ckpt, **opts},
                             only_scenes=val)
            lines.append(_row(name, s))
        print("\n".join(lines))
        return
    for p in args.only.split(","):
        per = None if p in ("l2", "astar") else args.problems_per_scene
        s = evaluate_nav(p, args.scenes, "test", out / p, workers=args.workers, problems_per_scene=per)
        lines.append(_row(p, s))
    if args.ablation:
        for k in (1, 7, 15, 23, 31):
            s = evaluate_nav("diffusion", args.scenes, "test", out / f"fixed_{k}", workers=args.workers,
                             problems_per_scene=args.problems_per_scene, planner_options={"fixed_frames": k})
            lines.append(_row(f"diffusion, {k} of 32 frames fixed", s))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
