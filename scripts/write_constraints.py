"""Write ``constraints.txt``: the exact versions of every package this project installs, as
tested here, so that a checkpoint or a data file rebuilt later is rebuilt on the same stack.

It walks the requirements of the installed ``scenediffuser-harness`` (with the extras asked
for) through ``importlib.metadata``, transitively, and pins each package found at the
version installed now. Use the file with every install:

    pip install torch==2.13.0
    pip install -c constraints.txt -e ".[test,ray,docs,warp]"

    python scripts/write_constraints.py --extras test,ray,docs,warp --out constraints.txt
"""

from __future__ import annotations

import argparse
import re
import sys
from importlib import metadata

from packaging.markers import default_environment
from packaging.requirements import Requirement

ROOT_DIST = "scenediffuser-harness"


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def closure(root: str, extras: set[str]) -> dict[str, str]:
    """name -> installed version, for ``root`` and everything it requires with ``extras``."""
    env = default_environment()
    seen: dict[str, str] = {}
    visited: set[tuple[str, frozenset]] = set()  # (package, extras) pairs already followed
    todo = [(root, frozenset(extras))]
    while todo:
        name, want = todo.pop()
        if (_norm(name), want) in visited:
            continue
        visited.add((_norm(name), want))
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue  # an optional requirement whose marker holds but which is not installed
        seen[_norm(dist.metadata["Name"])] = dist.version.split("+")[0]  # 2.13.0+cpu -> 2.13.0: any local build
        for line in dist.requires or []:
            req = Requirement(line)
            if any(req.marker is None or req.marker.evaluate({**env, "extra": e}) for e in ("", *want)):
                todo.append((req.name, frozenset(req.extras)))
    seen.pop(_norm(root), None)
    return dict(sorted(seen.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--extras", default="test,ray,docs", help="comma-separated extras of the project to include")
    ap.add_argument("--out", default="constraints.txt")
    args = ap.parse_args(argv)
    pins = closure(ROOT_DIST, {e for e in args.extras.split(",") if e})
    py = ".".join(sys.version.split()[0].split(".")[:2])
    head = (f"# The tested versions (python scripts/write_constraints.py --extras {args.extras}), for Python {py}\n"
            f"# (these numpy and scipy releases need Python >= 3.11). Install with:\n"
            f"#   pip install torch==2.13.0 && pip install -c constraints.txt -e \".[{args.extras}]\"\n")
    with open(args.out, "w") as f:
        f.write(head + "".join(f"{n}=={v}\n" for n, v in pins.items()))
    print(f"wrote {len(pins)} pins to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
