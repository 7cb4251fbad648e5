"""DexGraspBench's analysis metrics of a grasp: contacts and force closure at the grasp pose.

    contacts           MuJoCo's hand-object contacts at the grasp pose (``mj_forward``, no
                       step), in a copy of the scene's model whose object geoms have margin =
                       gap = ``MARGIN_M``: every pair closer than 1 cm is reported and none acts.
                       Each contact has a hand body, a point, a unit normal from the hand into
                       the object and a distance (negative: penetration).
    contact_num        how many of the hand's contact bodies (palm and phalanges,
                       ``HandSpec.contact_bodies``) have a contact with |dist| < 2 mm
    contact_dist_mm    per finger f (``HandSpec.fingers``), d_f = min(10 mm, its closest
                       contact), 10 mm without one; the mean over fingers of max(d_f, 0)
    contact_consis_mm  max_f d_f - min_f d_f: how unevenly the fingers reach the object
    fc_contacts        the fingertip contacts the force-closure metrics use: contacts of the
                       fingertip bodies with |dist| <= 5 mm, one per tip (its points averaged,
                       its normals averaged and renormalised)
    q1, tdg, dfc, qp, qp_dfc
                       ``harness.grasp.force_closure`` on those, with mu = 0.3 and torsional
                       friction 0.01 (half of DexGraspBench's simulated 0.6 and 0.02, as it does)

DexGraspBench reports distances in metres and ``q1_metric`` = 2 - q1; this harness writes
millimetres and q1 itself (larger is better).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from harness.grasp import force_closure as fc
from harness.sim.scene import GraspScene

MARGIN_M = 0.01
CONTACT_NUM_M = 0.002
FC_CONTACT_M = 0.005
FC_MU = 0.3
FC_MU_TORSION = 0.01


def _model(scene: GraspScene) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The scene's model with the object's geoms reporting contacts within ``MARGIN_M`` (cached)."""
    key = "analysis"
    if key not in scene.protocol_models:
        m = copy.copy(scene.model)
        m.geom_margin[scene.object_geoms] = MARGIN_M
        m.geom_gap[scene.object_geoms] = MARGIN_M
        scene.protocol_models[key] = (m, mujoco.MjData(m))
    return scene.protocol_models[key]


def hand_object_contacts(scene: GraspScene, grasp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The hand-object contacts within ``MARGIN_M`` at the grasp pose: hand bodies (c,),
    points (c, 3) and normals from the hand into the object (c, 3), in the object frame,
    and distances (c,) in metres."""
    m, d = _model(scene)
    scene.set_grasp(d, grasp, model=m)
    n = d.ncon
    g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
    obj1, obj2 = np.isin(g1, scene.object_geoms), np.isin(g2, scene.object_geoms)
    keep = obj1 != obj2
    hand_geom = np.where(obj2, g1, g2)[keep]
    sign = np.where(obj2, 1.0, -1.0)[keep]  # MuJoCo's normal points from geom1 to geom2
    normals = d.contact.frame[:n, :3][keep] * sign[:, None]
    return (m.geom_bodyid[hand_geom].copy(), d.contact.pos[:n][keep].copy(), normals,
            d.contact.dist[:n][keep].copy())


def _tip_contacts(bodies: np.ndarray, points: np.ndarray, normals: np.ndarray, dist: np.ndarray,
                  tips: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """One point and unit normal per fingertip body with a contact within ``FC_CONTACT_M``."""
    P, N = [], []
    for tip in tips:
        sel = (bodies == tip) & (np.abs(dist) <= FC_CONTACT_M)
        if sel.any():
            P.append(points[sel].mean(axis=0))
            nrm = normals[sel].mean(axis=0)
            N.append(nrm / max(float(np.linalg.norm(nrm)), 1e-12))
    return np.asarray(P, float).reshape(-1, 3), np.asarray(N, float).reshape(-1, 3)


def analysis_metrics(scene: GraspScene, grasp: np.ndarray) -> dict:
    """Every metric of the module for one grasp vector, rounded as the rows store them."""
    m = scene.model
    bodies, points, normals, dist = hand_object_contacts(scene, grasp)
    hand = scene.hand
    counted = {m.body(b).id for b in hand.contact_bodies}
    touching = {int(b) for b, x in zip(bodies, dist) if abs(x) < CONTACT_NUM_M and int(b) in counted}
    per_finger = []
    for finger in hand.fingers:
        ids = [m.body(b).id for b in finger]
        sel = np.isin(bodies, ids)
        per_finger.append(min(MARGIN_M, float(dist[sel].min(initial=MARGIN_M))))
    d_f = np.asarray(per_finger)
    P, N = _tip_contacts(bodies, points, normals, dist, [m.body(b).id for b in hand.tip_bodies])
    return {
        "contact_num": len(touching),
        "contact_dist_mm": round(float(np.maximum(d_f, 0.0).mean()) * 1000, 4),
        "contact_consis_mm": round(float(d_f.max() - d_f.min()) * 1000, 4),
        "fc_contacts": int(len(P)),
        "q1": round(fc.q1(P, N, FC_MU), 6),
        "tdg": round(fc.tdg(P, N, FC_MU), 6),
        "dfc": round(fc.dfc(P, N), 6),
        "qp": round(fc.qp(P, N, FC_MU, FC_MU_TORSION), 6),
        "qp_dfc": round(fc.qp_dfc(P, N, FC_MU, FC_MU_TORSION), 6),
    }
