"""Compare two results folders row by row: the same grasp files and the same grasp-eval and
plan-eval rows, wall-clock fields aside. For checking that a refactor changed no result.

Each folder holds grasp files (``*.npz``: their ``qpos`` and ``object`` arrays are compared
byte for byte) and results directories (each one ``*.jsonl`` of rows, compared as JSON with
``planning_time_ms_per_step`` dropped, and also byte for byte). Exits 1 on any difference.

    python scripts/compare_rows.py results/before results/after
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

WALL_CLOCK = {"planning_time_ms_per_step"}


def _rows(path: Path) -> list[dict]:
    return [{k: v for k, v in json.loads(x).items() if k not in WALL_CLOCK} for x in path.read_text().splitlines()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("before")
    ap.add_argument("after")
    args = ap.parse_args(argv)
    a, b = Path(args.before), Path(args.after)
    same = True
    for f in sorted(a.glob("*.npz")):
        with np.load(f) as x, np.load(b / f.name) as y:
            ok = x["qpos"].tobytes() == y["qpos"].tobytes() and (x["object"] == y["object"]).all()
        print(f"{f.name:32s} qpos and object identical: {ok}")
        same &= bool(ok)
    for d in sorted(p for p in a.iterdir() if p.is_dir()):
        rows = next(d.glob("*.jsonl"))
        other = b / d.name / rows.name
        ok = _rows(rows) == _rows(other)
        print(f"{d.name:32s} {len(_rows(rows)):4d} rows identical (wall clock aside): {ok}; "
              f"byte for byte: {rows.read_bytes() == other.read_bytes()}")
        same &= ok
    print("the same" if same else "DIFFERENT")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
