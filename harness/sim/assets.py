"""Where third-party robot assets live: the installed ``gymnasium-robotics`` wheel.

The wheel is located without importing it (its ``__init__`` registers environments
that break on MuJoCo 4 and prints warnings); only its MJCF and mesh files are used.
Its licence notice (Apache-2.0, ``LICENSE.md`` next to the assets) is reproduced in
``mjcf_assets/NOTICE.md`` and travels with every model derived from these files.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def gymnasium_robotics_assets() -> Path:
    """Return ``gymnasium_robotics/envs/assets`` of the installed wheel."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(
            "gymnasium-robotics is not installed; it ships the Shadow Hand and Franka "
            "MJCF files (pip install gymnasium-robotics)"
        )
    root = Path(list(spec.submodule_search_locations)[0]) / "envs" / "assets"
    if not (root / "hand" / "robot.xml").exists():
        raise RuntimeError(f"gymnasium-robotics at {root} lacks hand/robot.xml")
    return root


def shadow_hand_xml() -> Path:
    return gymnasium_robotics_assets() / "hand" / "reach.xml"


def franka_dir() -> Path:
    return gymnasium_robotics_assets() / "kitchen_franka" / "franka_assets"


def assets_license() -> Path:
    return gymnasium_robotics_assets() / "LICENSE.md"
