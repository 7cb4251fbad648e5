import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")
if os.environ.get("PYTEST_XDIST_WORKER"):  # two test workers on two cores: one thread each, not two each
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session", autouse=True)
def _cache(tmp_path_factory):
    os.environ["HARNESS_CACHE"] = str(tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="session")
def known_good(tmp_path_factory):
    """Shadow Hand grasps made by the data engine on a training and a test object."""
    from harness.grasp.synth import synthesize

    out = tmp_path_factory.mktemp("synth") / "good.npz"
    report = synthesize(["box_00", "union_03"], 8, out, progress=False)
    assert report["n_grasps"] >= 3, report
    return out


def write_grasps(path, qpos, objects, hand=None):
    kw = {"hand": np.asarray(hand)} if hand else {}
    np.savez(path, qpos=np.asarray(qpos, float), object=np.asarray(objects, dtype=str), **kw)
    return path


@pytest.fixture(scope="session")
def clutter_small(tmp_path_factory):
    """Two seeded clutter scenes (one test, one train), two solved problems each; shared by the test files."""
    from harness.arm.dataset import make_dataset

    root = tmp_path_factory.mktemp("clutter_small") / "ds"
    make_dataset(root, n_scenes=2, n_test=1, trajectories_per_scene=2, workers=1, progress=False)
    return root
