"""Choose the shipped generators' settings on ``val`` (or a slice of training objects), never on
test or novel.

The diffusion model's guidance (scale lambda, window of guided steps, form, the dimensions
it moves, the attraction term; ``DIFFUSION_GRID``), the cVAE
checkpoint (of a sweep of its KL weight beta, by plain success) and its test-time-adaptation
steps, are picked on every ``--every``-th object of ``--split`` (``val``, carved from the
training families, by default; the settings shipped before the observation-only generator were picked with
``--split train48 --every 6``), fresh samples, scored under ``strict``. The pick is the setting
with the highest success with penetration at most 3 mm (the headline number of docs/results.md), then
the highest success (for the cVAE, then the fewest adaptation steps); the first of equals
in the grid wins. Results are kept under ``--out`` by setting tag (a rerun resumes; use
one ``--out`` per checkpoint, since the cache is not keyed by it) and printed as a table; ``--write`` stores the picks in ``policies/checkpoints/defaults.json``.

    python scripts/tune_generators.py [--only diffusion|cvae] --diffusion CKPT --cvae CKPT [CKPT ...] [--n-per-object 16]
        [--split val] [--every 1] [--write]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from reproduce_grasp_table import held_out

from harness.api import evaluate_file, get_protocol, object_names

ALL_STEPS = (0, 10**9)
DIFFUSION_GRID = [  # (tag, label, DiffusionGenerator settings)
    *[(f"diffusion_l{lam:g}_w{'all' if w == ALL_STEPS else w[1]}",
       f"lambda {lam:g}, all dims, window {'all' if w == ALL_STEPS else list(w)}",
       {"guidance": lam, "window": w}) for lam in (0.0, 1.0, 10.0, 30.0, 100.0, 300.0)
      for w in ((ALL_STEPS, (0, 20)) if lam > 0 else (ALL_STEPS,))],
    ("diffusion_v1000_fingers_w20", "lambda 1000, fingers, window [0, 20]",
     {"guidance": 1000.0, "window": (0, 20), "dims": "fingers"}),
    *[(f"diffusion_app{lam:g}_c{clip:g}_fingers{'_at' + str(at) if at else ''}",
       f"appendix form, lambda {lam:g}, clip {clip:g}, fingers" + (f", attraction {at}" if at else ""),
       {"guidance": lam, "clip": clip, "form": "appendix", "dims": "fingers", "attraction": float(at)})
      for lam, clip, at in ((1.0, 0.1, 0), (10.0, 0.1, 0), (10.0, 0.3, 0), (10.0, 0.1, 1), (10.0, 0.1, 0.3),
                                (30.0, 0.1, 1))],
    *[(f"diffusion_app{lam:g}_c0.1_fingers{'_at' + str(at) if at else ''}{'_w20' if w else ''}",
       f"appendix form, lambda {lam:g}, clip 0.1, fingers" + (f", attraction {at}" if at else "")
       + (", window [0, 20]" if w else ""),
       {"guidance": lam, "clip": 0.1, "form": "appendix", "dims": "fingers", "attraction": float(at),
        **({"window": (0, 20)} if w else {})})
      for lam, at, w in ((3.0, 0, False), (1.0, 0, True), (3.0, 0, True), (10.0, 0, True), (10.0, 0.3, True),
                         (3.0, 0.3, True))],
]
TTA_STEPS = (0, 25, 100, 300)


def main() -> None:
    from harness.api import write_grasps
    from policies.grasp.generate import CVAEGenerator, DiffusionGenerator
    from policies.shipped import ROOT

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--diffusion", default=None)
    ap.add_argument("--cvae", default=None, nargs="+", help="one or more cVAE checkpoints (e.g. a beta sweep)")
    ap.add_argument("--n-per-object", type=int, default=16)
    ap.add_argument("--split", default="val", help="the objects to tune on (val, or train48 as for the earlier models)")
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("results/tune"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=["diffusion", "cvae"], default=None, help="tune one generator only")
    ap.add_argument("--settings", default=None,
                    help="comma-separated diffusion setting tags to run (default: the whole grid)")
    ap.add_argument("--write", action="store_true", help="store the picks in policies/checkpoints/defaults.json")
    args = ap.parse_args()
    objects = list(object_names(args.split))[:: args.every]
    if bad := held_out(objects):
        ap.error(f"--split {args.split!r} holds test or novel objects ({', '.join(bad[:3])}...); "
                 "tune on val or train48, and score test and novel once with scripts/reproduce_grasp_table.py")
    args.out.mkdir(parents=True, exist_ok=True)

    def score(tag: str, make) -> tuple[dict, dict]:
        path = args.out / f"{tag}.npz"
        rep_path = path.with_suffix(".json")
        if not rep_path.exists():
            rep_path.write_text(json.dumps(write_grasps(make(), objects, args.n_per_object, path, seed=1)) + "\n")
        s_path = args.out / tag / "summary.json"
        s = json.loads(s_path.read_text()) if s_path.exists() else evaluate_file(
            path, args.out / tag, get_protocol("strict"), workers=args.workers, progress=False)
        return s, json.loads(rep_path.read_text())

    print(f"objects: {', '.join(objects)}; {args.n_per_object} samples each, strict\n")
    print("| generator | setting | success | success, pen. ≤ 3 mm | pen. mean (mm) | samples/s |\n|---|---|---|---|---|---|")
    best: dict[str, tuple] = {}
    grid = DIFFUSION_GRID
    if args.settings:
        wanted = args.settings.split(",")
        unknown = sorted(set(wanted) - {t for t, _, _ in grid})
        if unknown:
            ap.error(f"unknown --settings {unknown}; the grid's tags: {', '.join(t for t, _, _ in grid)}")
        grid = [g for g in grid if g[0] in wanted]
    for tag, label, kw in grid if args.only != "cvae" else ():
        s, rep = score(tag, lambda: DiffusionGenerator(args.diffusion, **kw))
        print(f"| diffusion | {label} | {s['success_rate']:.3f} | {s['success_rate_pen_3mm']:.3f} | "
              f"{s['penetration_mm_mean']:.2f} | {rep['samples_per_s']:.1f} |", flush=True)
        key = (s["success_rate_pen_3mm"], s["success_rate"])
        if kw.get("guidance", 0) > 0 and key > best.get("diffusion", ((-1, 0),))[0]:
            best["diffusion"] = (key, {k: list(v) if isinstance(v, tuple) else v for k, v in kw.items()})
    cvae_keys: dict[tuple[str, int], tuple] = {}
    for ck in args.cvae if args.only != "diffusion" else ():
        for steps in TTA_STEPS:
            s, rep = score(f"cvae_{Path(ck).stem}_tta{steps}", lambda: CVAEGenerator(ck, tta_steps=steps))
            print(f"| cVAE {Path(ck).name} | TTA {steps} steps | {s['success_rate']:.3f} | "
                  f"{s['success_rate_pen_3mm']:.3f} | {s['penetration_mm_mean']:.2f} | {rep['samples_per_s']:.1f} |",
                  flush=True)
            cvae_keys[ck, steps] = (s["success_rate_pen_3mm"], s["success_rate"], -steps)
    if cvae_keys:  # the checkpoint: the best plain cVAE (success at 3 mm, then success); then its best TTA steps
        ck = max(args.cvae, key=lambda c: cvae_keys[c, 0])
        steps = max(TTA_STEPS[1:], key=lambda n: cvae_keys[ck, n])
        best["cvae"] = (cvae_keys[ck, steps], {"tta_steps": steps, "chosen_checkpoint": ck})
    picks = {k: v[1] for k, v in best.items()}
    print("\npicks:", json.dumps(picks))
    if args.write:
        path = ROOT / "defaults.json"
        current = json.loads(path.read_text()) if path.exists() else {}
        for k, v in picks.items():
            which = f"--diffusion {args.diffusion}" if k == "diffusion" else f"--cvae {' '.join(args.cvae)}"
            subset = f" --settings {args.settings}" if args.settings and k == "diffusion" else ""
            current[k] = dict(v, tuned_by=f"python scripts/tune_generators.py --only {k} {which} "
                                             f"--n-per-object {args.n_per_object} --split {args.split} --every {args.every}{subset}")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(current, indent=1) + "\n")


if __name__ == "__main__":
    main()
