"""How hard each clutter problem family is: the built-in planners on a small set per family.

For each family, ``clutter-make`` makes ``--n-scenes`` scenes of that family alone (seed
``--seed``, the default scene generator), and ``plan-eval`` runs ``l2``, ``goal``, ``ompl`` and
``replay`` on all of them. Printed: a markdown table of success (reached with no
collision), reach rate and collision rate per family and planner, the share of problems
whose straight joint-space line is blocked (checked every 0.02 rad with the benchmark's
collision checker, its 1 cm clearance), the dataset's wall time and its rejection reasons.
These rates are what the default mix (``harness/arm/problems.py``) was chosen from.

    python scripts/problem_families.py [--families open,beside,between,across] [--n-scenes 12]
        [--per-scene 10] [--out results/families] [--workers 2]

Every dataset and result is kept under ``--out``; a rerun resumes.
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import numpy as np

from harness.arm.collision import CollisionChecker
from harness.arm.dataset import load_problems, load_scene, make_dataset, scene_dir, scene_ids
from harness.arm.evaluate import evaluate_planner
from harness.arm.expert import path_is_valid
from harness.arm.problems import ProblemConfig, parse_mix
from harness.arm.scene import ArmModel

PLANNERS = ("l2", "goal", "ompl", "replay")


def line_blocked_share(root: Path, step_rad: float = 0.02) -> float:
    blocked = total = 0
    for sid in scene_ids(root, "all"):
        checker = CollisionChecker(ArmModel.build(load_scene(root, sid)[0]))
        for p in load_problems(root, sid):
            blocked += not path_is_valid(checker, np.stack([p.q_start, p.q_goal]), step_rad)
            total += 1
    return blocked / total if total else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", default="open,beside,between,across")
    ap.add_argument("--n-scenes", type=int, default=12)
    ap.add_argument("--per-scene", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/families"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    print("| family | planner | success | reach rate | collision rate | problems |\n|---|---|---|---|---|---|")
    notes = []
    for family, _ in parse_mix(args.families):
        root = args.out / family / "scenes"
        timing = args.out / family / "made.json"  # the first (making) run's wall time, kept for reruns
        t = time.perf_counter()
        make_dataset(root, n_scenes=args.n_scenes, seed=args.seed, n_test=0, trajectories_per_scene=args.per_scene,
                     workers=args.workers, progress=False, problem_config=ProblemConfig(mix=((family, 1.0),)))
        if not timing.exists():
            timing.write_text(json.dumps({"seconds": round(time.perf_counter() - t, 1)}) + "\n")
        made_s = json.loads(timing.read_text())["seconds"]
        for planner in PLANNERS:
            s = evaluate_planner(planner, root, "all", args.out / family / planner, workers=args.workers,
                                 progress=False)
            print(f"| {family} | `{planner}` | {s['success_rate']:.3f} | {s['reach_rate']:.3f} | "
                  f"{s['collision_rate']:.3f} | {s['n_problems']} |", flush=True)
        reasons = collections.Counter()
        for sid in scene_ids(root, "all"):
            doc = json.loads((scene_dir(root, sid) / "problems.json").read_text())
            reasons.update(r.split(":")[0] + ": " + " ".join(r.split(":")[1].split()[:2]) if ":" in r else r
                           for r in doc["rejected"])
        notes.append(f"- {family}: straight line blocked in {line_blocked_share(root):.1%} of problems; "
                     f"dataset made in {made_s:.0f} s; rejections: {dict(reasons.most_common())}")
    print("\n" + "\n".join(notes))


if __name__ == "__main__":
    main()
