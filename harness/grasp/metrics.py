"""Grasp benchmark metrics, computed from result rows alone.

success_rate            successes / all grasps (invalid and unstable rows count as failures)
success_rate_by_sigma   k in {1, 2, 3}: share of all grasps that succeed *and* have every
                        joint within k sigma of the training mean (SceneDiffuser, appendix);
                        "all" equals success_rate. None when no stats file was given.
diversity_rad           per object: the standard deviation of each joint over its successful
                        grasps, averaged over joints; then averaged over objects with at least
                        two successes. The root pose is ignored, as in the paper.
coupling_rad_mean       mean over evaluated grasps of how far the tendon-coupled joints
                        (Shadow J0 with J1) break their coupling at the grasp pose; the
                        tendon resolves it during settling, as in the original test.
penetration_mm_mean     mean over evaluated (non-invalid) grasps of the maximum depth of the
                        hand surface inside the object at the grasp pose.
"""

from __future__ import annotations

import numpy as np

from harness.results import mean_or_none


def _diversity(rows: list[dict]) -> float | None:
    q = [r["joints"] for r in rows if r["status"] == "success"]
    if len(q) < 2:
        return None
    return float(np.std(np.asarray(q), axis=0).mean())


def summarize(rows: list[dict], has_stats: bool) -> dict:
    n = len(rows)
    succ = [r for r in rows if r["status"] == "success"]
    evaluated = [r for r in rows if r["status"] != "invalid"]
    by_obj: dict[str, list[dict]] = {}
    for r in rows:
        by_obj.setdefault(r["object"], []).append(r)
    per_object = {}
    for name, rs in sorted(by_obj.items()):
        ok = [r for r in rs if r["status"] == "success"]
        per_object[name] = {
            "n_grasps": len(rs),
            "n_success": len(ok),
            "success_rate": len(ok) / len(rs),
            "penetration_mm_mean": mean_or_none(r.get("penetration_mm") for r in rs),
            "diversity_rad": _diversity(rs),
        }
    by_sigma: dict[str, float | None] = {}
    for k in (1, 2, 3):
        by_sigma[str(k)] = (
            sum(1 for r in succ if r.get("sigma_level") is not None and r["sigma_level"] <= k) / n
            if has_stats and n else None
        )
    by_sigma["all"] = len(succ) / n if n else None
    divs = [v["diversity_rad"] for v in per_object.values()]
    return {
        "n_grasps": n,
        "n_invalid": sum(1 for r in rows if r["status"] == "invalid"),
        "n_unstable": sum(1 for r in rows if r["status"] == "unstable"),
        "n_success": len(succ),
        "success_rate": len(succ) / n if n else None,
        "success_rate_by_sigma": by_sigma,
        "diversity_rad": mean_or_none(divs),
        "penetration_mm_mean": mean_or_none(r.get("penetration_mm") for r in evaluated),
        "coupling_rad_mean": mean_or_none(r.get("coupling_rad") for r in evaluated),
        "penetration_mm_mean_success": mean_or_none(r.get("penetration_mm") for r in succ),
        "per_object": per_object,
    }
