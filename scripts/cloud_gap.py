"""How far the cloud's penetration (what guidance, ranking and refinement read) is from the
metric's exact one, on the hand surface points of the grasps in a file.

For each grasp: the hand's surface points by torch forward kinematics, their depth under the
object's observed cloud (``policies.grasp.guidance.CloudDepth``, 2,048 points with normals, the
``GraspEnv`` observation) and their exact depth inside the object's convex parts
(``ObjectDepth``, the metric's geometry). Reports, in mm, the gap between the deepest point
by each, and the gap per point over the points inside by either.

    python scripts/cloud_gap.py GRASPS.npz [--max-grasps 400]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from harness.api import hand_description, load_grasp_file, resolve_object
from policies.common.kinematics import HandKinematics
from policies.grasp.generate import observation
from policies.grasp.guidance import CloudDepth, ObjectDepth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("grasps")
    ap.add_argument("--max-grasps", type=int, default=400)
    args = ap.parse_args()
    gf = load_grasp_file(args.grasps)
    fk = HandKinematics(hand_description(gf.hand))
    q, objects = np.asarray(gf.qpos)[: args.max_grasps], list(gf.objects)[: args.max_grasps]
    deepest_cloud, deepest_exact, point_gap = [], [], []
    for name in dict.fromkeys(objects):
        rows = [i for i, o in enumerate(objects) if o == name]
        obj = resolve_object(name)
        pts, _ = fk.surface(torch.as_tensor(q[rows]))
        cloud, exact = CloudDepth(observation(obj))(pts), ObjectDepth(obj)(pts)
        deepest_cloud += (torch.relu(cloud).amax(-1) * 1000).tolist()
        deepest_exact += (torch.relu(exact).amax(-1) * 1000).tolist()
        inside = (exact > 0) | (cloud > 0)
        point_gap.append(((cloud - exact)[inside].abs() * 1000).numpy())
    dc, de, pg = np.array(deepest_cloud), np.array(deepest_exact), np.concatenate(point_gap)
    gap = np.abs(dc - de)
    print(json.dumps({
        "grasps": len(dc), "deepest_mm_mean": {"cloud": round(float(dc.mean()), 3), "exact": round(float(de.mean()), 3)},
        "deepest_gap_mm": {"mean": round(float(gap.mean()), 3), "p90": round(float(np.percentile(gap, 90)), 3),
                           "max": round(float(gap.max()), 3)},
        "cloud_underestimates_share": round(float((dc < de - 0.5).mean()), 3),
        "point_gap_mm": {"points": int(pg.size), "median": round(float(np.median(pg)), 3),
                         "p90": round(float(np.percentile(pg, 90)), 3)},
    }, indent=1))


if __name__ == "__main__":
    main()
