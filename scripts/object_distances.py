"""How far each held-out object is from the training objects, and the novel split it implies.

For every ``test`` and ``val`` object and every novel candidate, the nearest ``train`` object
by ``harness.sim.shape_distance`` (Chamfer distance in mm after aligning principal axes,
refined by ICP). The novel split keeps, family by family and in index order, up to
``NOVEL_PER_FAMILY`` candidates farther from every training object than the 90th percentile
of the ``test`` objects' distances (by 0.1 mm at least), all on the full search (every
training object); it also reports where ``nearest``'s quicker shortlist (what
``tests/test_objects.py`` uses) disagrees. Prints the tables and the ``NOVEL`` tuple that
``harness/sim/objects.py`` ships; writes every distance to OUT/distances.json.

    python scripts/object_distances.py [--out results/distances]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from harness.sim.objects import NOVEL_FAMILIES, NOVEL_PER_FAMILY, _novel_specs, builtin_objects, builtin_split
from harness.sim.shape_distance import ShapeCloud, nearest, novel_threshold_mm

HEADROOM_MM = 0.1  # so that a recomputation elsewhere (tests/test_objects.py) cannot flip a kept object


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("results/distances"))
    args = ap.parse_args()
    objs, split = builtin_objects(), builtin_split()
    train = [ShapeCloud.of(objs[n]) for n in tqdm(split["train"], desc="train clouds")]
    rows: dict[str, dict[str, list]] = {}
    candidates = [n for n, _ in _novel_specs()]
    mismatch = []
    for group, names in (("test", split["test"]), ("val", split["val"]), ("candidates", candidates)):
        rows[group] = {}
        for n in tqdm(names, desc=group):
            a = ShapeCloud.of(objs[n])
            full, quick = nearest(a, train, shortlist=len(train)), nearest(a, train)
            rows[group][n] = list(full)
            if quick != full:
                mismatch.append((n, full, quick))
    bar = novel_threshold_mm([d for _, d in rows["test"].values()])
    kept = []
    for fam in NOVEL_FAMILIES:
        far = [n for n in candidates if n.startswith(fam + "_") and rows["candidates"][n][1] > bar + HEADROOM_MM]
        kept += far[:NOVEL_PER_FAMILY]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "distances.json").write_text(json.dumps({"threshold_mm": bar, "novel": kept, **rows}, indent=1) + "\n")

    for group in ("test", "val"):
        d = np.array([v[1] for v in rows[group].values()])
        print(f"{group} -> train: median {np.median(d):.2f} mm, 90th percentile {np.percentile(d, 90):.2f} mm, "
              f"max {d.max():.2f} mm")
    print(f"\nnovel bar: {bar:.2f} mm (test's 90th percentile)\n")
    print("| candidate | nearest training object | distance (mm) | kept |")
    print("|---|---|---|---|")
    for n, (m, d) in rows["candidates"].items():
        print(f"| {n} | {m} | {d:.2f} | {'yes' if n in kept else ('far' if d > bar + HEADROOM_MM else 'no')} |")
    print(f"\nthe shortlist of harness.sim.shape_distance.nearest missed the nearest object for {len(mismatch)} of "
          f"{sum(map(len, rows.values()))} objects{': ' if mismatch else ''}{mismatch or ''}")
    print(f"\nNOVEL = {tuple(kept)!r}  # {len(kept)} objects")


if __name__ == "__main__":
    main()
