"""This project's own MJCF scene parts, which the code composes with the robots of the
gymnasium-robotics wheel: ``grasp_stage.xml`` (the object frame, the hand's mocap root,
lights and cameras) and ``clutter_table.xml`` (the Franka scenes' table)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent
GRASP_STAGE = ROOT / "grasp_stage.xml"
CLUTTER_TABLE = ROOT / "clutter_table.xml"
