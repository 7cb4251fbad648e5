"""Grasp benchmark metrics, computed from result rows alone.

Let N be all grasps, S the successes, W_k the grasps whose joints all lie within k sigma
of the training mean (every joint j: |q_j - mu_j| <= k sigma_j; a row's ``sigma_level`` is
the smallest such k), and P the grasps whose penetration is at most ``max_penetration_mm``.

success_rate                 |S| / |N| (invalid and unstable rows count as failures)
success_rate_pen_ok          |S and P| / |N|: success with penetration at most the cap
success_rate_pen_3mm         the same at 3 mm, the data engine's bar for the grasps it keeps
success_rate_within_sigma    k in {1, 2, 3}: |S and W_k| / |W_k|, the success rate among the
                             grasps within k sigma (None where W_k is empty); "all": |S|/|N|.
                             SceneDiffuser's Table 3 fits this reading: its sigma columns
                             need not rise with k and can exceed "all".
share_within_sigma           k in {1, 2, 3}: |W_k| / |N|
share_success_within_sigma   k in {1, 2, 3}: |S and W_k| / |N|, the share of all grasps that
                             succeed within k sigma (never above "all"); "all": |S| / |N|.
                             It equals success_rate_within_sigma x share_within_sigma.
                             All three are None when no stats file was given.
diversity_rad                per object: the standard deviation of each joint over its successful
                             grasps, averaged over joints; then averaged over objects with at least
                             two successes. The root pose is ignored, as in the paper.
penetration_mm_mean          mean over evaluated (non-invalid) grasps of the maximum depth of the
                             hand surface inside the object at the grasp pose (and over S).
self_penetration_mm_mean     mean over evaluated grasps of the deepest overlap of two hand links.
contact_links_mean           mean over evaluated grasps of the hand links within 2 mm of the object.
coupling_rad_mean            mean over evaluated grasps of how far the tendon-coupled joints
                             (Shadow J0 with J1) break their coupling at the grasp pose; the
                             tendon resolves it during the test, as in the original test.
contact_num_mean, contact_dist_mm_mean, contact_consis_mm_mean, fc_contacts_mean, q1_mean,
tdg_mean, dfc_mean, qp_mean, qp_dfc_mean
                             means over evaluated grasps of DexGraspBench's analysis metrics
                             (harness.grasp.analysis), each also over S (``..._mean_success``)
n_clamped, clamped_rad_max   rows whose joints ``grasp-import`` moved onto their limits, and the
                             largest such move (0 and None for files that were not imported)
"""

from __future__ import annotations

import numpy as np

from harness.results import mean_or_none

SIGMA_LEVELS = (1, 2, 3)
ANALYSIS_KEYS = ("contact_num", "contact_dist_mm", "contact_consis_mm", "fc_contacts", "q1", "tdg", "dfc", "qp", "qp_dfc")
ENGINE_PENETRATION_MM = 3.0  # the data engine's own bar for the grasps it keeps


def _diversity(rows: list[dict]) -> float | None:
    q = [r["joints"] for r in rows if r["status"] == "success"]
    if len(q) < 2:
        return None
    return float(np.std(np.asarray(q), axis=0).mean())


def _within(r: dict, k: int) -> bool:
    return r.get("sigma_level") is not None and r["sigma_level"] <= k


def _pen_ok(r: dict, cap_mm: float) -> bool:
    return r["status"] == "success" and r.get("penetration_mm") is not None and r["penetration_mm"] <= cap_mm


def summarize(rows: list[dict], has_stats: bool, max_penetration_mm: float) -> dict:
    n = len(rows)
    succ = [r for r in rows if r["status"] == "success"]
    evaluated = [r for r in rows if r["status"] != "invalid"]
    rate = lambda k: k / n if n else None  # noqa: E731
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
            "success_rate_pen_ok": sum(_pen_ok(r, max_penetration_mm) for r in rs) / len(rs),
            "penetration_mm_mean": mean_or_none(r.get("penetration_mm") for r in rs),
            "self_penetration_mm_mean": mean_or_none(r.get("self_penetration_mm") for r in rs),
            "contact_links_mean": mean_or_none(r.get("contact_links") for r in rs),
            "diversity_rad": _diversity(rs),
        }
    within: dict[str, float | None] = {}
    share: dict[str, float | None] = {}
    share_succ: dict[str, float | None] = {}
    for k in SIGMA_LEVELS:
        w = [r for r in rows if _within(r, k)]
        within[str(k)] = (sum(r["status"] == "success" for r in w) / len(w)) if has_stats and w else None
        share[str(k)] = rate(len(w)) if has_stats else None
        share_succ[str(k)] = rate(sum(r["status"] == "success" for r in w)) if has_stats else None
    within["all"] = share_succ["all"] = rate(len(succ))
    divs = [v["diversity_rad"] for v in per_object.values()]
    return {
        "n_grasps": n,
        "n_invalid": sum(1 for r in rows if r["status"] == "invalid"),
        "n_unstable": sum(1 for r in rows if r["status"] == "unstable"),
        "n_success": len(succ),
        "success_rate": rate(len(succ)),
        "success_rate_pen_ok": rate(sum(_pen_ok(r, max_penetration_mm) for r in rows)),
        "penetration_cap_mm": max_penetration_mm,
        "success_rate_pen_3mm": rate(sum(_pen_ok(r, ENGINE_PENETRATION_MM) for r in rows)),
        "success_rate_within_sigma": within,
        "share_within_sigma": share,
        "share_success_within_sigma": share_succ,
        "diversity_rad": mean_or_none(divs),
        "penetration_mm_mean": mean_or_none(r.get("penetration_mm") for r in evaluated),
        "penetration_mm_mean_success": mean_or_none(r.get("penetration_mm") for r in succ),
        "self_penetration_mm_mean": mean_or_none(r.get("self_penetration_mm") for r in evaluated),
        "contact_links_mean": mean_or_none(r.get("contact_links") for r in evaluated),
        "coupling_rad_mean": mean_or_none(r.get("coupling_rad") for r in evaluated),
        **{f"{k}_mean": mean_or_none(r.get(k) for r in evaluated) for k in ANALYSIS_KEYS},
        **{f"{k}_mean_success": mean_or_none(r.get(k) for r in succ) for k in ANALYSIS_KEYS},
        "n_clamped": sum(1 for r in rows if (r.get("clamped_rad") or 0.0) > 0),
        "clamped_rad_max": max((r["clamped_rad"] for r in rows if r.get("clamped_rad") is not None), default=None),
        "per_object": per_object,
    }
