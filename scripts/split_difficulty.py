"""How hard the grasp test splits are: the data engine and the ``copy`` baseline on ``test``
and ``novel``.

The data engine's yield shows that each split has grasps to find; ``copy`` (the nearest
training object's grasps played unchanged, ``harness.grasp.copy``) shows how far a lookup
gets. A generator is worth something where it beats ``copy``. Every row reports success,
success with penetration at most 10 mm (the protocol's cap) and at most 3 mm (the engine's
bar), and mean penetration, under ``strict`` (the default) and ``scenediffuser``.

    python scripts/split_difficulty.py --train data/shadow_train.npz [--n-per-object 20] [--out results/splits]

``--train`` is the default data-engine run on the training objects
(``harness grasp-synth --objects train --n-per-object 100 --out data/shadow_train.npz``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from harness.grasp.copy import copy_grasps
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.grasp.synth import synthesize
from harness.sim.objects import object_names

PRESETS = ("strict", "scenediffuser")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=Path, required=True, help="data-engine grasps on the training objects")
    ap.add_argument("--n-per-object", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path("results/splits"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows, yields = [], {}
    for split in ("test", "novel"):
        objects = list(object_names(split))
        engine = args.out / f"engine_{split}.npz"
        rep = synthesize(objects, args.n_per_object, engine, workers=args.workers, progress=False)
        yields[split] = (rep["n_grasps"], rep["counts"]["candidates"])
        copied = args.out / f"copy_{split}.npz"
        neighbours = copy_grasps(args.train, objects, args.n_per_object, copied)["neighbours"]
        (args.out / f"copy_{split}_neighbours.json").write_text(json.dumps(neighbours, indent=1) + "\n")
        for gen, path in (("data engine", engine), ("copy", copied)):
            for preset in PRESETS:
                s = evaluate_file(path, args.out / f"{gen.replace(' ', '_')}_{split}_{preset}", get_protocol(preset),
                                  workers=args.workers, progress=False)
                rows.append((split, gen, preset, s))
    for split, (kept, n) in yields.items():
        print(f"data engine on {split}: {kept} of {n} candidates kept ({kept / n:.0%})")
    print("\n| split | generator | preset | grasps | success | success, pen. <= 10 mm | success, pen. <= 3 mm | "
          "mean penetration (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for split, gen, preset, s in rows:
        print(f"| {split} | {gen} | {preset} | {s['n_grasps']} | {s['success_rate']:.3f} | {s['success_rate_pen_ok']:.3f} | "
              f"{s['success_rate_pen_3mm']:.3f} | {s['penetration_mm_mean']:.2f} |")


if __name__ == "__main__":
    main()
