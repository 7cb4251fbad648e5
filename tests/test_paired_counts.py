"""scripts/paired_counts.py against hand-computed rows and the closed form of the exact test."""

import importlib.util
import json
from pathlib import Path

spec = importlib.util.spec_from_file_location("paired_counts", Path(__file__).parents[1] / "scripts" / "paired_counts.py")
pc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pc)


def test_paired_counts_and_mcnemar_by_hand(tmp_path):
    # 20 shared episodes: 3 both, 15 only the first, 2 only the second, 0 neither; one row unpaired
    a = [{"index": f"{i:03d}", "success": i < 18, "family": "open" if i < 10 else "beside"} for i in range(21)]
    b = [{"index": f"{i:03d}", "success": i < 3 or i >= 18} for i in range(20)]
    for name, rows in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "plans.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    s = pc.paired(pc.load_rows(tmp_path / "a"), pc.load_rows(tmp_path / "b"))
    assert (s["n"], s["both"], s["only_first"], s["only_second"], s["neither"]) == (20, 3, 15, 2, 0)
    assert s["first_rate"] == 18 / 20 and s["second_rate"] == 5 / 20
    # two-sided exact: 2 (C(17,0) + C(17,1) + C(17,2)) / 2^17 = 308 / 131072
    assert abs(s["mcnemar_p"] - 308 / 131072) < 1e-15
    assert pc.mcnemar_p(0, 0) == 1.0 and pc.mcnemar_p(3, 3) == 1.0


def test_plan_eval_rows_succeed_when_reached_without_collision():
    assert pc.outcome({"status": "reached", "collision": False})
    assert not pc.outcome({"status": "reached", "collision": True})
    assert not pc.outcome({"status": "timeout", "collision": False})
    assert pc.outcome({"success": True, "status": "timeout"})  # nav-eval's own field wins
