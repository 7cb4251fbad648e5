"""Every grasp-test preset on a good set and on its weak kinds; or a user's dataset under every preset.

The good set is the data engine's grasps on the 10 test objects (20 candidates each, the
default protocol), or ``--grasps FILE``. Its weak kinds (``harness.grasp.weak``) are the same
grasps with the fingers opened 0.1-0.3 rad, the root moved 1-3 cm back along the palm normal,
the hand turned 15-30 degrees about the palm normal, and a two-finger pinch kept. A preset that
separates good from weak passes the first and fails the rest; the separation column is the
good rate minus the highest weak rate.

    python scripts/grasp_presets.py [--grasps FILE] [--out results/presets] [--workers 2]

``--dataset FILE`` (repeatable) scores grasp files as they are, with no weak kinds: the
calibration table of what a published dataset (imported with ``harness grasp-import``) scores
under each preset.

    python scripts/grasp_presets.py --dataset imported.npz --out results/calibration

Every evaluation is a ``grasp-eval`` result folder under ``--out``, so a killed run resumes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from harness.contract import InputError, load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import PRESETS
from harness.grasp.synth import synthesize
from harness.grasp.weak import KINDS, has_pinch, weaken
from harness.results import ResumeMismatch
from harness.sim.hands import get_hand
from harness.sim.objects import object_names

DETAIL = ("success_rate", "success_rate_pen_ok", "penetration_mm_mean", "contact_links_mean", "n_invalid",
          "n_unstable")


def _fmt(v) -> str:
    if v is None:
        return "–"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def score(sets: dict[str, Path], out: Path, workers: int) -> dict[str, dict[str, dict]]:
    """summary[label][preset] of grasp-eval on each set under each preset."""
    summaries: dict[str, dict[str, dict]] = {}
    for label, path in sets.items():
        for name, protocol in PRESETS.items():
            print(f"{label} / {name}", flush=True)
            s = evaluate_file(path, out / f"{label}_{name}", protocol, workers=workers, progress=False)
            summaries.setdefault(label, {})[name] = {k: s.get(k) for k in DETAIL} | {"n_grasps": s["n_grasps"]}
    return summaries


def _labels(paths: list[Path]) -> dict[str, Path]:
    """One label per dataset: its file stem, numbered where two share one."""
    out: dict[str, Path] = {}
    for p in paths:
        label, k = p.stem, 2
        while label in out:
            label, k = f"{p.stem}_{k}", k + 1
        out[label] = p
    return out


def weak_sets(good: Path, out: Path) -> dict[str, Path]:
    """The weak kinds of ``good`` under ``out``, made again when ``good`` changed."""
    sha = hashlib.sha256(good.read_bytes()).hexdigest()
    stamp = out / "weak_source.sha256"
    fresh = stamp.exists() and stamp.read_text().strip() == sha
    hand = get_hand(load_grasp_file(good).hand or "shadow")
    sets = {}
    for kind in KINDS:
        if kind == "pinch" and not has_pinch(hand):
            print(f"no pinch: hand {hand.name!r} has {len(hand.fingers)} fingers", file=sys.stderr)
            continue
        target = out / f"{kind}_grasps.npz"
        if not (fresh and target.exists()):
            weaken(kind, good, target)
        sets[kind] = target
    stamp.write_text(sha + "\n")
    return sets


def run(args) -> None:
    args.out.mkdir(parents=True, exist_ok=True)
    if args.dataset:
        sets = _labels(args.dataset)
        summaries = score(sets, args.out, args.workers)
        head = ["dataset", "grasps", *(f"`{n}`" for n in PRESETS)]
        rows = [[label, str(next(iter(s.values()))["n_grasps"]), *(_fmt(s[n]["success_rate"]) for n in PRESETS)]
                for label, s in summaries.items()]
    else:
        good = args.grasps
        if good is None:
            good = args.out / "test_grasps.npz"
            if not good.exists():
                synthesize(list(object_names("test")), 20, good, workers=args.workers, progress=False)
        sets = {"good": good, **weak_sets(good, args.out)}
        summaries = score(sets, args.out, args.workers)
        weak = [k for k in sets if k != "good"]
        head = ["preset", *(f"{k} ({summaries[k][next(iter(PRESETS))]['n_grasps']})" for k in sets),
                "good − worst weak", "good − mean weak", "unstable rows (good, weak)"]
        rows = []
        for name in PRESETS:
            rates = {k: summaries[k][name]["success_rate"] for k in sets}
            worst = rates["good"] - max(rates[k] for k in weak)
            mean = rates["good"] - sum(rates[k] for k in weak) / len(weak)
            unstable = ", ".join(str(summaries[k][name]["n_unstable"]) for k in sets)
            rows.append([f"`{name}`", *(_fmt(rates[k]) for k in sets), _fmt(worst), _fmt(mean), unstable])
    (args.out / "presets.json").write_text(json.dumps(summaries, indent=1))
    print(_table(head, rows))
    print()
    detail = [[label, f"`{n}`", *(_fmt(s[n][k]) for k in DETAIL)] for label, s in summaries.items() for n in PRESETS]
    print(_table(["grasps", "preset", *DETAIL], detail))



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=Path, default=None, help="good grasps (default: the data engine on the test objects)")
    ap.add_argument("--dataset", type=Path, action="append", default=[], help="score this grasp file under every preset")
    ap.add_argument("--out", type=Path, default=Path("results/presets"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    for f in [args.grasps, *args.dataset]:
        if f is not None and not f.is_file():
            ap.error(f"no grasp file {str(f)!r}")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {str(args.out)!r} is a file, not a folder")
    try:
        run(args)
    except (InputError, ResumeMismatch, ValueError, OSError) as e:
        sys.exit(f"grasp_presets: {e}")


if __name__ == "__main__":
    main()
