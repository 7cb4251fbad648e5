"""The three grasp-test presets side by side, on good grasps and on deliberately weak ones.

The good set is the data engine's grasps on the 10 test objects (20 candidates each, the
default protocol); the weak set is the same grasps with every closing joint opened by a
seeded uniform 0.1-0.3 rad (clipped to the joint limits). A preset that separates good
from bad passes the first and fails the second.

    python scripts/grasp_presets.py [--grasps FILE] [--out results/presets] [--workers 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from harness.contract import joint_limits, load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import PRESETS
from harness.grasp.synth import synthesize
from harness.sim.hands import get_hand
from harness.sim.objects import object_names

KEYS = ("success_rate", "success_rate_pen_ok", "penetration_mm_mean", "self_penetration_mm_mean",
        "contact_links_mean", "diversity_rad")


def weaken(src: Path, out: Path, seed: int = 0) -> Path:
    """``src`` with every closing joint opened by U(0.1, 0.3) rad."""
    gf = load_grasp_file(src)
    hand = get_hand(gf.hand or "shadow")
    lim = joint_limits(hand.name)
    q = np.array(gf.qpos)
    opened = np.random.default_rng(seed).uniform(0.1, 0.3, (len(q), hand.n_joints))
    q[:, 9:] = np.clip(q[:, 9:] - np.asarray(hand.close_direction) * opened, lim[:, 0], lim[:, 1])
    np.savez(out, qpos=q, object=np.asarray(gf.objects), hand=np.asarray(hand.name))
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=Path, default=None, help="good grasps (default: the data engine on the test objects)")
    ap.add_argument("--out", type=Path, default=Path("results/presets"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    good = args.grasps
    if good is None:
        good = args.out / "test_grasps.npz"
        synthesize(list(object_names("test")), 20, good, workers=args.workers, progress=False)
    sets = {"good": good, "weak": weaken(good, args.out / "weak_grasps.npz")}
    table = []
    for label, path in sets.items():
        for name, protocol in PRESETS.items():
            s = evaluate_file(path, args.out / f"{label}_{name}", protocol, workers=args.workers, progress=False)
            within = s["success_rate_within_sigma"]
            table.append([f"{label} ({s['n_grasps']})", name] + [_fmt(s[k]) for k in KEYS]
                         + [_fmt(within["2"]), _fmt(within["3"])])
    head = ["grasps", "preset", *KEYS, "success within 2 sigma", "within 3 sigma"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in table:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
