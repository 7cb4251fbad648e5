"""The rigid-contact check behind the scenediffuser preset's contact model.

The closed form of the steady depth (equation (1) of ``harness.grasp.rigid_check``) is checked
against MuJoCo's simulation of the pads; then every contact parameter of the preset is shown to
be needed: with it back at the value it had before, the check fails.
"""

from __future__ import annotations

import dataclasses

import pytest

from harness.grasp.protocol import PRESETS, PushProtocol, get_protocol
from harness.grasp.rigid_check import MAX_DEPTH_MM, closed_form_depth_m, pad_check, preset_load
from harness.sim.hands import SHADOW

SCENEDIFFUSER = PRESETS["scenediffuser"]
ORIGINAL = PushProtocol()  # the authors' numbers with the MJCF's contacts: the preset before the rigid-contact check


@pytest.fixture(scope="module")
def load():
    return preset_load(SCENEDIFFUSER)


@pytest.mark.parametrize("force_n, box_kg, pad_kg, solref, solimp, dt", [
    (50.0, 0.1, 0.02, (0.004, 1.0), (0.99, 0.999, 0.0005, 0.5, 2.0), 0.002),
    (2000.0, 0.03, 0.005, (0.002, 1.0), (0.99, 0.999, 0.0005, 0.5, 2.0), 0.001),
    (5.0, 1.0, 0.5, (0.02, 1.0), (0.9, 0.95, 0.001, 0.5, 2.0), 0.002),
    (300.0, 0.2, 0.1, (0.001, 0.7), (0.95, 0.99, 0.002, 0.3, 3.0), 0.002),  # tau clamped to 2 steps
])
def test_the_closed_form_depth_is_what_mujoco_simulates(force_n, box_kg, pad_kg, solref, solimp, dt):
    p = get_protocol("scenediffuser", hand_solref=solref, hand_solimp=solimp, object_solref=solref,
                     object_solimp=solimp, timestep=dt)
    r = pad_check(p, force_n, box_kg, pad_kg)
    assert r.depth_mm > 0.01
    assert r.depth_mm == pytest.approx(r.depth_closed_form_mm, rel=1e-3)


def test_a_pairs_parameters_are_the_mean_of_its_two_geoms():
    stiff = (0.99, 0.999, 0.0005, 0.5, 2.0)
    p = get_protocol("scenediffuser", hand_solimp=stiff, object_solimp=stiff, hand_solref=(0.001, 1.0),
                     object_solref=(0.01, 1.0))
    r = pad_check(p, 500.0, 0.05, 0.5)
    assert r.depth_mm == pytest.approx(r.depth_closed_form_mm, rel=1e-3)  # solref (0.0055, 1)
    for own in ((0.001, 1.0), (0.01, 1.0)):  # neither geom's own solref alone
        A = 1 / 0.05 + 1 / 0.5
        assert abs(closed_form_depth_m(500.0, A, own, stiff, p.timestep) * 1000 - r.depth_mm) > 0.1 * r.depth_mm


def test_the_scenediffuser_contacts_are_rigid_at_its_own_load(load):
    force_n, box_kg, pad_kg = load
    assert force_n == pytest.approx(100.0 / 0.02)  # its 100 N m drive limit at a fingertip
    assert 0.02 < box_kg < 0.04  # the lightest test object at 1000 kg/m^3
    r = pad_check(SCENEDIFFUSER, *load)
    assert r.passed, r.failures
    assert r.slip_mm["1.2 y"] > 20  # it slides above the friction limit
    assert not pad_check(ORIGINAL, *load).passed


@pytest.mark.parametrize("field, reason", [
    ("hand_solref", "depth"), ("hand_solimp", "depth"), ("object_solref", "depth"), ("object_solimp", "depth"),
    ("timestep", "depth"),  # 2 ms: refsafe raises tau to 4 ms
    ("cone", "slips"), ("noslip_iterations", "slips"),
])
def test_every_contact_parameter_of_scenediffuser_is_needed(load, field, reason):
    assert getattr(SCENEDIFFUSER, field) != getattr(ORIGINAL, field)
    dropped = dataclasses.replace(SCENEDIFFUSER, **{field: getattr(ORIGINAL, field)})
    r = pad_check(dropped, *load)
    assert any(f.startswith(reason) for f in r.failures), (field, r.failures)


def test_the_evaluators_model_has_the_contacts_the_check_assumes(known_good):
    """The protocol's contact fields reach the compiled model push_test steps: each hand-object
    contact there has the pair parameters of the check, and the MJCF's own values are the
    defaults the check uses for fields the protocol leaves null."""
    import mujoco
    import numpy as np

    from harness.contract import load_grasp_file
    from harness.grasp.physics import protocol_model
    from harness.grasp.rigid_check import _MJCF_SOLIMP, _MJCF_SOLREF, pair_parameters
    from harness.sim.hands import SHADOW
    from harness.sim.scene import scene_for

    gf = load_grasp_file(known_good)
    scene, _ = scene_for(SHADOW, gf.objects[0], gf.scales[0])
    assert np.allclose(scene.model.geom_solref[scene.hand_geoms], _MJCF_SOLREF)
    assert np.allclose(scene.model.geom_solimp[scene.hand_geoms], _MJCF_SOLIMP)
    for p in (SCENEDIFFUSER, PRESETS["dexgraspbench"], PRESETS["strict"]):
        m, d = protocol_model(scene, p)
        scene.set_grasp(d, gf.qpos[0], model=m)
        obj = set(scene.object_geoms.tolist())
        pairs = [c for c in d.contact[:d.ncon] if (c.geom1 in obj) != (c.geom2 in obj)]
        assert pairs, p.name
        ref, imp = pair_parameters(p)
        for c in pairs:
            assert np.allclose(c.solref, ref) and np.allclose(c.solimp, imp), p.name
        assert m.opt.timestep == p.timestep
        assert (m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC) == (p.cone == "elliptic")


def test_the_good_grasps_contacts_stay_under_the_depth_limit_in_the_test_itself(known_good):
    from harness.contract import load_grasp_file
    from harness.grasp.rigid_check import end_of_hold_depth_mm
    from harness.sim.scene import scene_for

    gf = load_grasp_file(known_good)
    depths = []
    for q, obj, s in list(zip(gf.qpos, gf.objects, gf.scales))[:4]:
        scene, _ = scene_for(SHADOW, obj, s)
        depths.append(end_of_hold_depth_mm(scene, q, SCENEDIFFUSER))
    assert 0 < max(depths) < MAX_DEPTH_MM, depths
    soft = end_of_hold_depth_mm(scene, q, ORIGINAL)  # the MJCF's contacts sink far deeper
    assert soft > 3 * MAX_DEPTH_MM, soft
