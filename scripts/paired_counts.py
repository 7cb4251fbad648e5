"""Paired outcomes of two planners on the same episodes, with McNemar's exact test.

    python scripts/paired_counts.py results/plan_P results/plan_l2 [--field success] [--by family]

Reads two results folders of plan-eval or nav-eval (``plans.jsonl`` or ``episodes.jsonl``),
pairs their rows by ``index`` (scene/problem) and counts, over the episodes both hold: both
succeed, only the first, only the second, neither. A row succeeds by its ``success`` field
(nav-eval's) or, for plan-eval's rows, which have none, by plan-eval's own rule
(``harness.arm.evaluate.succeeded``: reached, with no collision). The two-sided exact McNemar p-value is the
binomial test of the discordant pairs, p = min(1, 2 sum_{i <= min(b, c)} C(b + c, i) / 2^(b + c)),
with b and c the two "only" counts. ``--by FIELD`` splits the counts by a row field (e.g. the
arm's ``family``).
"""

from __future__ import annotations

import argparse
import json
import sys
from math import comb
from pathlib import Path

from harness.arm.evaluate import succeeded


def load_rows(folder: str | Path) -> dict[str, dict]:
    folder = Path(folder)
    for name in ("plans.jsonl", "episodes.jsonl"):
        if (folder / name).exists():
            return {r["index"]: r for r in map(json.loads, (folder / name).read_text().splitlines()) if r}
    raise SystemExit(f"{folder}: no plans.jsonl or episodes.jsonl")


def mcnemar_p(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value of b and c discordant pairs."""
    n = b + c
    return 1.0 if n == 0 else min(1.0, 2 * sum(comb(n, i) for i in range(min(b, c) + 1)) / 2 ** n)


def outcome(row: dict, field: str = "success") -> bool:
    if field == "success" and "success" not in row:
        return succeeded(row)
    return bool(row[field])


def paired(a: dict[str, dict], b: dict[str, dict], field: str = "success") -> dict:
    keys = sorted(set(a) & set(b))
    x, y = ({k: outcome(r[k], field) for k in keys} for r in (a, b))
    both = sum(x[k] and y[k] for k in keys)
    only_a = sum(x[k] and not y[k] for k in keys)
    only_b = sum(not x[k] and y[k] for k in keys)
    return {"n": len(keys), "both": both, "only_first": only_a, "only_second": only_b,
            "neither": len(keys) - both - only_a - only_b,
            "first_rate": (both + only_a) / len(keys) if keys else None,
            "second_rate": (both + only_b) / len(keys) if keys else None, "mcnemar_p": mcnemar_p(only_a, only_b)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("first")
    ap.add_argument("second")
    ap.add_argument("--field", default="success")
    ap.add_argument("--by", default=None, help="a row field to split by (e.g. family)")
    args = ap.parse_args(argv)
    a, b = load_rows(args.first), load_rows(args.second)
    groups = {"all": (a, b)}
    if args.by:
        for v in sorted({str(r.get(args.by)) for r in a.values()}):
            groups[v] = ({k: r for k, r in a.items() if str(r.get(args.by)) == v}, b)
    print(f"| episodes | n | both | only {Path(args.first).name} | only {Path(args.second).name} | neither | "
          f"{Path(args.first).name} | {Path(args.second).name} | McNemar p |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, (x, y) in groups.items():
        s = paired(x, y, args.field)
        print(f"| {name} | {s['n']} | {s['both']} | {s['only_first']} | {s['only_second']} | {s['neither']} | "
              f"{s['first_rate']:.3f} | {s['second_rate']:.3f} | {s['mcnemar_p']:.2g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
