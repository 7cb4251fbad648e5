"""Compare grasp-generator candidates on ``val``, the split carved from the training families
for model selection; ``test`` and ``novel`` are scored once per shipped model, by
``scripts/reproduce_grasp_table.py``.

Each ``--model NAME=CKPT`` (a diffusion checkpoint) is sampled at every setting of
``SAMPLING`` (the shipped guidance with the cloud's penetration, then the last steps of
``policies.grasp.refine``: ranking, refinement, both), and ``copy`` (``--train``'s grasps) is the
reference. Every row draws ``--n-per-object`` grasps per object (seed 0) and is scored under
``strict``. The pick is the row with the highest success with penetration at most 3 mm, then
the highest success. Files are kept under ``--out`` by row, so a rerun skips what is done.

    python scripts/select_generator.py --train data/train200.npz --model principal=results/ck3/principal.pt \\
        [--model ...] [--split val] [--n-per-object 16] [--settings none,guided] [--out results/select]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from reproduce_grasp_table import _generate, _score, _slug, held_out

from harness.api import object_names

RANK_REFINE = {"rank": 4, "refine_steps": 30, "refine_lr": 1e-3}
SAMPLING = {  # name -> DiffusionGenerator settings on top of the shipped guidance (cloud penetration)
    "none": None,
    "guided": {},
    "guided + rank 4": {"rank": 4},
    "guided + refine 30": {"refine_steps": 30, "refine_lr": 1e-3},
    "guided + rank 4 + refine 30": RANK_REFINE,
    "rank 4 + refine 30 unguided": {**RANK_REFINE, "guidance": 0.0},
    "refine 30 unguided": {"refine_steps": 30, "refine_lr": 1e-3, "guidance": 0.0},
}


def main() -> None:
    from harness.api import write_grasps
    from harness.grasp.copy import copy_grasps
    from policies.grasp.generate import DiffusionGenerator
    from policies.shipped import guidance_settings

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True, help="the data-engine training grasps (copy, and the sigma stats)")
    ap.add_argument("--model", action="append", default=[], metavar="NAME=CKPT", help="a candidate checkpoint")
    ap.add_argument("--split", default="val")
    ap.add_argument("--n-per-object", type=int, default=16)
    ap.add_argument("--settings", default=None, help=f"comma-separated names of {list(SAMPLING)} (default: all)")
    ap.add_argument("--out", type=Path, default=Path("results/select"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    models = {}
    for item in args.model:
        name, sep, path = item.partition("=")
        if not sep or not Path(path).is_file():
            ap.error(f"--model {item!r}: give NAME=CKPT with an existing checkpoint file")
        models[name] = path
    sampling = SAMPLING if args.settings is None else {k: SAMPLING[k] for k in args.settings.split(",") if k in SAMPLING}
    if args.settings and len(sampling) != len(args.settings.split(",")):
        ap.error(f"--settings {args.settings!r}: names are {list(SAMPLING)}")
    stats = Path(args.train).with_suffix(".stats.json")
    if not stats.exists():
        ap.error(f"{stats} is missing (grasp-synth writes it beside --train)")
    if args.n_per_object < 1:
        ap.error(f"--n-per-object {args.n_per_object}: give at least 1")
    objects = list(object_names(args.split))
    if bad := held_out(objects):
        ap.error(f"--split {args.split!r} holds test or novel objects ({', '.join(bad[:3])}...); "
                 "select on val, and score test and novel once with scripts/reproduce_grasp_table.py")
    guided = {**guidance_settings(), "penetration": "cloud"}
    rows = {"copy": lambda objs, n, out, seed: copy_grasps(args.train, objs, n, out, seed) | {"n_grasps": n * len(objs)}}
    for name, ck in models.items():
        for label, extra in sampling.items():
            kw = {} if extra is None else {**guided, **extra}
            rows[f"{name}, {label}"] = (lambda objs, n, out, seed, ck=ck, kw=kw:
                                        write_grasps(DiffusionGenerator(ck, **kw), objs, n, out, seed))
    args.out.mkdir(parents=True, exist_ok=True)
    lines, best = [], None
    head = ("| row | grasps | success | success, pen. ≤ 3 mm | pen. mean (mm) | diversity (rad) | samples/s |\n"
            "|---|---|---|---|---|---|---|")
    print(f"{args.split}: {len(objects)} objects x {args.n_per_object}, strict\n\n{head}", flush=True)
    for name, make in rows.items():
        slug = f"{args.split}_{_slug(name)}"
        rep = _generate(name, make, objects, args.n_per_object, args.out / f"{slug}.npz", 0)
        s = _score(args.out / f"{slug}.npz", args.out / f"{slug}_strict", "strict", args.workers, stats)
        lines.append(f"| {name} | {s['n_grasps']} | {s['success_rate']:.3f} | {s['success_rate_pen_3mm']:.3f} | "
                     f"{s['penetration_mm_mean']:.2f} | {s['diversity_rad']:.3f} | {rep['samples_per_s']:.1f} |")
        print(lines[-1], flush=True)
        key = (s["success_rate_pen_3mm"], s["success_rate"])
        if name != "copy" and (best is None or key > best[0]):
            best = (key, name)
    (args.out / "table.md").write_text(head + "\n" + "\n".join(lines) + "\n")
    if best:
        print(f"\npick: {best[1]}")


if __name__ == "__main__":
    main()
