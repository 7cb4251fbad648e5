"""harness.registry: names from the built-ins, from installed distributions' entry points, and
module:factory; clashes, unknown names and bad options fail in one line."""

from __future__ import annotations

import numpy as np
import pytest

from harness import registry
from harness.cli import main
from harness.errors import HarnessError

PLUGIN = '''
import numpy as np


class Still:
    """Holds the start: a planner that never reaches a far goal."""

    def __init__(self, wobble=0.0):
        self.wobble = wobble

    def reset(self, episode):
        self.q0 = None

    def act(self, obs):
        if self.q0 is None:
            self.q0 = np.asarray(obs["q"], float).copy()
        return self.q0 + self.wobble


def make(**options):
    return Still(**options)
'''


def _install(root, dist: str, group: str, lines: dict[str, str], module: str | None = None) -> None:
    """A real installed distribution: a dist-info folder with entry_points.txt, as pip writes it."""
    info = root / f"{dist}-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in lines.items()))
    if module:
        (root / f"{module}.py").write_text(PLUGIN)


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    _install(tmp_path, "still_planner", "harness.planners", {"still": "still_mod:make"}, module="still_mod")
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_the_built_ins_and_this_projects_models_are_registered():
    planners, generators = registry.registered("planner"), registry.registered("generator")
    assert {"l2", "goal", "ompl", "replay"} <= set(planners) and planners["l2"].origin == registry.ORIGIN_BUILTIN
    assert generators["copy"].target == "harness.grasp.copy:CopyGenerator"
    # the learned models come in through pyproject.toml's entry points, like anyone's
    assert planners["diffusion"].target == "policies.shipped:arm_diffusion"
    assert planners["bc"].origin.startswith("scenediffuser-harness")
    assert {"diffusion", "diffusion_no_guidance", "cvae", "cvae_tta"} <= set(generators)


def test_an_installed_distributions_entry_point_resolves_and_takes_options(plugin):
    entry = registry.find("planner", "still")
    assert (entry.target, entry.origin) == ("still_mod:make", "still_planner 1.0")
    planner = registry.make("planner", "still", {"wobble": 0.5})
    assert planner.wobble == 0.5
    planner.reset(None)
    assert np.allclose(planner.act({"q": np.zeros(7)}), 0.5)


def test_a_name_registered_twice_is_refused_until_named_by_module_factory(plugin, tmp_path, monkeypatch):
    other = tmp_path / "other"
    _install(other, "another_still", "harness.planners", {"still": "still_mod:Still", "l2": "still_mod:Still"})
    monkeypatch.syspath_prepend(str(other))
    with pytest.raises(registry.RegistryError, match="registered more than once") as e:
        registry.find("planner", "still")
    assert "\n" not in str(e.value) and "still_planner 1.0" in str(e.value) and "another_still 1.0" in str(e.value)
    with pytest.raises(registry.RegistryError, match="registered more than once"):
        registry.find("planner", "l2")  # a plug-in cannot quietly replace a built-in either
    assert set(registry.clashes("planner")) == {"still", "l2"}
    assert registry.make("planner", "still_mod:Still").wobble == 0.0


def test_unknown_names_bad_options_and_bad_targets_fail_in_one_line(capsys):
    with pytest.raises(registry.RegistryError) as e:
        registry.find("planner", "l3")
    msg = str(e.value)
    assert "unknown planner 'l3'" in msg and "l2" in msg and "diffusion" in msg and "\n" not in msg
    assert isinstance(e.value, HarnessError) and isinstance(e.value, ValueError)
    with pytest.raises(registry.RegistryError, match=r"does not take the options given \(speed\)"):
        registry.make("planner", "l2", {"speed": 1.0})
    with pytest.raises(registry.RegistryError, match=r"with the options given \(guidance\).*unexpected keyword"):
        registry.make("generator", "cvae", {"guidance": 1.0})  # a factory that forwards **options
    with pytest.raises(registry.RegistryError, match="cannot be loaded"):
        registry.make("planner", "no_such_module_here:make")
    with pytest.raises(registry.RegistryError, match="unknown kind"):
        registry.registered("navigator")
    assert registry.make("planner", "l2", {"max_step": 0.05}).max_step == 0.05
    assert main(["plan-eval", "--planner", "l3", "--scenes", "nowhere", "--out", "x"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("harness plan-eval: error: unknown planner 'l3'") and "\n" not in err
    # a value of the wrong type (not JSON, so kept as a string) fails in one line too, not in a traceback
    assert main(["grasp-gen", "--generator", "diffusion", "--param", "rank=4x", "--objects", "box_04",
                 "--out", "x.npz"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("harness grasp-gen: error: generator 'diffusion' with the options given") and "\n" not in err


def test_harness_plugins_lists_every_name_and_where_it_comes_from(plugin, capsys):
    assert main(["plugins"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()]
    by_name = {(r[0], r[1]): r for r in rows}
    assert by_name[("planner", "l2")][2:] == ["harness.arm.planners:L2Planner", "harness", "(built", "in)"]
    assert by_name[("planner", "still")][2:] == ["still_mod:make", "still_planner", "1.0"]
    assert by_name[("generator", "cvae")][2] == "policies.shipped:grasp_cvae"


def test_plan_eval_scores_an_installed_plugin_by_name(plugin, clutter_small, tmp_path, capsys):
    out = tmp_path / "still"
    assert main(["plan-eval", "--planner", "still", "--scenes", str(clutter_small), "--split", "test", "--out", str(out),
                 "--problems-per-scene", "1", "--param", "max_steps=20", "--quiet"]) == 0
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["planner"] == "still" and summary["n_problems"] == 1 and summary["reach_rate"] == 0.0
    row = json.loads((out / "plans.jsonl").read_text().splitlines()[0])
    assert row["path_length_rad"] < 1e-3  # it held still
