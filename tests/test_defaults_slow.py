"""The default data-engine runs the docs measure (minutes each): ``pytest -m slow``."""

import json
from pathlib import Path

import numpy as np
import pytest

from harness.arm.dataset import load_problems, make_dataset
from harness.grasp.synth import synthesize
from harness.sim.objects import object_names

pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]  # minutes each; the suite default is 300 s


def test_default_grasp_synth_gives_2000_grasps_on_the_training_objects(tmp_path):
    out = tmp_path / "shadow_train.npz"
    report = synthesize(list(object_names("train48")), 100, out, workers=2, progress=False)
    assert report["n_grasps"] >= 2000
    with np.load(out) as z:
        assert z["qpos"].shape == (report["n_grasps"], 33)
        assert set(z["object"]) <= set(object_names("train48"))
    stats = json.loads(out.with_name("shadow_train.stats.json").read_text())
    assert stats["n"] == report["n_grasps"]
    shipped = json.loads((Path(__file__).parents[1] / "harness" / "data" / "shadow_train.stats.json").read_text())
    assert stats["n"] == shipped["n"]  # the shipped stats are this run's
    for key in ("mean", "std"):
        assert np.allclose(stats[key], shipped[key], rtol=0, atol=1e-6), key


def test_default_clutter_make_gives_50_trajectories_per_scene(tmp_path):
    report = make_dataset(tmp_path / "clutter", workers=2, progress=False)
    assert report["n_scenes"] == 200 and report["scenes_short_of_target"] == []
    assert all(len(load_problems(tmp_path / "clutter", s)) == 50 for s in range(200))
