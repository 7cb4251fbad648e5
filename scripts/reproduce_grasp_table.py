"""The SceneDiffuser grasp table (its Table 3), reproduced in MuJoCo under fixed protocols.

Rows: the cVAE, the cVAE with test-time adaptation, the diffusion model without and with
optimisation guidance (the shipped checkpoints and their tuned settings, ``policies.shipped``),
``copy`` (the nearest training object's grasps, unchanged) and the data engine itself. Each
row samples 64 grasps per object on ``test`` and on ``novel`` and is scored under ``strict``
(the default), ``scenediffuser`` and ``dexgraspbench``. Columns: success among the grasps
within 1, 2 and 3 sigma of the training grasps' joints (``--train``'s stats file) and over
all, success with penetration at most the cap (10 mm) and at most 3 mm, mean penetration (over all and over successes), diversity,
and samples/s on this CPU.

    python scripts/reproduce_grasp_table.py --train data/train400.npz [--out results/grasp_table]
        [--n-per-object 64] [--splits test,novel] [--presets strict,scenediffuser,dexgraspbench]
        [--ablations] [--schedules COSINE_CKPT LINEAR_CKPT] [--previous-diffusion CKPT]

``--previous-diffusion`` adds an earlier diffusion model's rows (unguided, and guided by the
object's exact parts at its own tuned setting, ``PREVIOUS_GUIDANCE``) beside the shipped one's.

``--ablations`` adds, on ``test`` under ``strict``, changes to the tuned guided setting: the
scale lambda in {0.1, 0.5, 1, 10}, DDIM with 10 and 30 steps against the 100 DDPM steps (and
unguided), the extra guidance terms (fingertip attraction, self-penetration), guidance on all
33 dimensions, and the paper's equation form of the step (mu + lambda var grad, norm-clipped).
``--schedules`` adds two models trained alike for the same steps, with the cosine schedule and
with the authors' linear one. Every file is kept under ``--out``: a rerun skips
what is done, so a killed run resumes. The markdown tables go to ``OUT/table.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from harness.api import evaluate_file, get_protocol, object_names

SIGMAS = ("1", "2", "3", "all")
PREVIOUS_GUIDANCE = {"guidance": 10.0, "clip": 0.1, "form": "appendix", "dims": "fingers", "attraction": 0.3,
                     "window": (0, 20), "penetration": "exact"}  # the second model's tuned setting


def _generate(name: str, make, objects: list[str], n: int, path: Path, seed: int) -> dict:
    """Make ``path`` with ``make`` unless it exists; the report (samples/s) is kept beside it."""
    report = path.with_suffix(".json")
    if path.exists() and report.exists():
        return json.loads(report.read_text())
    t = time.perf_counter()
    rep = make(objects, n, path, seed)
    rep.setdefault("samples_per_s", round(rep["n_grasps"] / (time.perf_counter() - t), 2))
    rep["row"] = name
    report.write_text(json.dumps(rep, indent=1, default=str) + "\n")
    return rep


def _score(path: Path, out: Path, preset: str, workers: int, stats: Path) -> dict:
    done = out / "summary.json"
    if done.exists():
        return json.loads(done.read_text())
    return evaluate_file(path, out, get_protocol(preset), workers=workers, stats=stats, progress=False)


def _makers(args) -> dict:
    from harness.api import write_grasps
    from harness.grasp.copy import copy_grasps
    from harness.grasp.synth import synthesize
    from policies.grasp.generate import CVAEGenerator, DiffusionGenerator
    from policies.shipped import settings

    tuned = settings("diffusion")
    tta = settings("cvae")["tta_steps"]

    def gen(factory):
        return lambda objs, n, out, seed: write_grasps(factory(), objs, n, out, seed)

    def engine(objs, n, out, seed):
        t = time.perf_counter()
        rep = synthesize(objs, n, out, workers=args.workers, seed=seed, progress=False)
        return {"n_grasps": rep["n_grasps"], "candidates": rep["counts"]["candidates"],
                "samples_per_s": round(rep["n_grasps"] / (time.perf_counter() - t), 2)}

    rows = {
        "cVAE": gen(lambda: CVAEGenerator(args.cvae)),
        "cVAE + TTA": gen(lambda: CVAEGenerator(args.cvae, tta_steps=tta)),
        "diffusion (no guidance)": gen(lambda: DiffusionGenerator(args.diffusion)),
        "diffusion (shipped setting)": gen(lambda: DiffusionGenerator(args.diffusion, **tuned)),
        "copy": lambda objs, n, out, seed: copy_grasps(args.train, objs, n, out, seed) | {"n_grasps": n * len(objs)},
        "data engine": engine,
    }
    if args.previous_diffusion:
        rows["previous diffusion (no guidance)"] = gen(lambda: DiffusionGenerator(args.previous_diffusion))
        rows["previous diffusion (guided, exact parts)"] = gen(lambda: DiffusionGenerator(args.previous_diffusion,
                                                                                         **PREVIOUS_GUIDANCE))
    ablations = {}

    def guided(**change):
        kw = {**tuned, **change}
        return gen(lambda: DiffusionGenerator(args.diffusion, **kw))

    if args.ablations:
        for x in (0.1, 0.5, 1.0, 10.0):
            ablations[f"guided, lambda = {x:g}"] = guided(guidance=x)
        for steps in (10, 30):
            ablations[f"no guidance, DDIM {steps} steps"] = gen(lambda s=steps: DiffusionGenerator(args.diffusion,
                                                                                                 ddim_steps=s))
            ablations[f"guided, DDIM {steps} steps"] = guided(ddim_steps=steps)
        ablations["guided + attraction 1"] = guided(attraction=1.0)
        ablations["guided + self-penetration 1"] = guided(self_penetration=1.0)
        ablations["guided, all 33 dims"] = guided(dims="all")
        ablations["paper's equation form (lambda var grad, norm-clipped), lambda = 100, last 20 steps"] = gen(
            lambda: DiffusionGenerator(args.diffusion, guidance=100.0, window=(0, 20)))
    if args.schedules:
        for sched, path in zip(("cosine", "linear"), args.schedules):
            ablations[f"{sched} schedule, same steps, no guidance"] = gen(lambda p=path: DiffusionGenerator(p))
            ablations[f"{sched} schedule, same steps, guided"] = gen(lambda p=path: DiffusionGenerator(p, **tuned))
    return {"rows": rows, "ablations": ablations}


def held_out(objects: list[str]) -> list[str]:
    """The ``test`` and ``novel`` objects among ``objects``: selection and tuning must not read them."""
    return sorted(set(objects) & (set(object_names("test")) | set(object_names("novel"))))


def _slug(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name.replace("+", "plus")).strip("_")


def _fmt(v, digits=3) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _line(split: str, name: str, preset: str, s: dict, rep: dict) -> str:
    sig = s["success_rate_within_sigma"]
    return (f"| {split} | {name} | {preset} | {s['n_grasps']} | " + " | ".join(_fmt(sig.get(k)) for k in SIGMAS)
            + f" | {_fmt(s['success_rate_pen_ok'])} | **{_fmt(s['success_rate_pen_3mm'])}** | "
            f"{_fmt(s['penetration_mm_mean'], 2)} | {_fmt(s['penetration_mm_mean_success'], 2)} | "
            f"{_fmt(s['diversity_rad'])} | {rep['samples_per_s']:.1f} |")


HEADER = ("| split | generator | preset | grasps | success σ | 2σ | 3σ | all | success, pen. ≤ 10 mm | "
          "success, pen. ≤ 3 mm | pen. mean (mm) | pen. mean, successes (mm) | diversity (rad) | samples/s |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")


def main() -> None:
    from policies.shipped import default_checkpoint

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True, help="the data-engine training grasps (for copy)")
    ap.add_argument("--diffusion", default=None, help="diffusion checkpoint (default: the shipped one)")
    ap.add_argument("--cvae", default=None, help="cVAE checkpoint (default: the shipped one)")
    ap.add_argument("--previous-diffusion", default=None, metavar="CKPT",
                    help="an earlier diffusion checkpoint whose rows go beside the shipped model's")
    ap.add_argument("--schedules", nargs=2, default=None, metavar=("COSINE", "LINEAR"),
                    help="two diffusion checkpoints trained alike but for the schedule (cosine, linear)")
    ap.add_argument("--out", type=Path, default=Path("results/grasp_table"))
    ap.add_argument("--n-per-object", type=int, default=64)
    ap.add_argument("--splits", default="test,novel")
    ap.add_argument("--presets", default="strict,scenediffuser,dexgraspbench")
    ap.add_argument("--rows", default=None, help="row names to run, separated by ';' (default: all)")
    ap.add_argument("--ablations", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    args.diffusion = args.diffusion or default_checkpoint("diffusion")
    args.cvae = args.cvae or default_checkpoint("cvae")
    args.out.mkdir(parents=True, exist_ok=True)
    makers = _makers(args)
    stats = Path(args.train).with_suffix(".stats.json")  # sigma levels: the models' own training grasps
    if not stats.exists():
        raise SystemExit(f"reproduce_grasp_table: {stats} is missing (grasp-synth writes it beside --train)")
    wanted = {r.strip() for r in args.rows.split(";")} if args.rows else None
    unknown = (wanted or set()) - set(makers["rows"])
    if unknown:
        raise SystemExit(f"reproduce_grasp_table: unknown --rows {sorted(unknown)}; rows are {list(makers['rows'])}")
    presets = args.presets.split(",")
    lines, ablation_lines = [], []
    for split in args.splits.split(","):
        objects = list(object_names(split))
        for name, make in makers["rows"].items():
            if wanted and name not in wanted:
                continue
            slug = f"{split}_{_slug(name)}"
            rep = _generate(name, make, objects, args.n_per_object, args.out / f"{slug}.npz", args.seed)
            for preset in presets:
                s = _score(args.out / f"{slug}.npz", args.out / f"{slug}_{preset}", preset, args.workers, stats)
                lines.append(_line(split, name, preset, s, rep))
                print(lines[-1], flush=True)
    for name, make in makers["ablations"].items():
        slug = "ablation_test_" + _slug(name)
        rep = _generate(name, make, list(object_names("test")), args.n_per_object, args.out / f"{slug}.npz",
                        args.seed)
        s = _score(args.out / f"{slug}.npz", args.out / f"{slug}_strict", "strict", args.workers, stats)
        ablation_lines.append(_line("test", name, "strict", s, rep))
        print(ablation_lines[-1], flush=True)
    text = HEADER + "\n" + "\n".join(lines) + "\n"
    if ablation_lines:
        text += "\nAblations\n\n" + HEADER + "\n" + "\n".join(ablation_lines) + "\n"
    (args.out / "table.md").write_text(text)
    print(f"\nwritten {args.out / 'table.md'}")


if __name__ == "__main__":
    main()
