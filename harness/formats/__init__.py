"""The field's Shadow Hand grasp datasets, read into this harness's grasp files and written back.

    harness grasp-import --format F SRC... --out FILE.npz    (harness.formats.importer)
        each source file -> its format's reader -> SourceRows (this harness's frames and joint
        order, the source's joint values) -> the joint-limit policy -> one grasp file that
        grasp-eval, export-scene and render take unchanged
    harness grasp-export --format F FILE.npz --out DIR       (harness.formats.exporter)
        dexgraspnet and dexgraspbench only: the formats whose files describe their own objects

The conventions of each format are in ``conventions.py`` and in each reader's docstring.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Protocol

from harness.formats import bodex, dexgraspbench, dexgraspnet, multidex
from harness.formats.source import SourceRow


class Reader(Protocol):
    def __call__(self, path: Path, meshes: Path | None, stage: str,
                 skipped: dict[str, int] | None = None) -> Iterator[SourceRow]:
        """The rows of one source file (``FormatError`` if it cannot be read at all); rows of
        other hands are counted in ``skipped`` by reason."""


@dataclass(frozen=True)
class Format:
    """A dataset format: its reader, the files of a source directory it reads, the stages it
    stores, and what ``--meshes`` means for it."""

    name: str
    read: Reader
    pattern: str  # the files of a source directory it reads
    stages: tuple[str, ...]  # the first is the default
    meshes_hint: str  # what --meshes is for this format
    needs_meshes: bool = False
    writable: bool = False


FORMATS: dict[str, Format] = {f.name: f for f in (
    Format("dexgraspnet", dexgraspnet.read, dexgraspnet.PATTERN, dexgraspnet.STAGES,
           "the meshdata folder holding <code>/coacd/decomposed.obj (default: ../meshdata beside the npy files' folder)",
           writable=True),
    Format("multidex", multidex.read, multidex.PATTERN, multidex.STAGES,
           "the folder holding contactdb/<name>/<name>.stl and ycb/<name>/<name>.stl", needs_meshes=True),
    Format("multidex-ur", multidex.read_ur, multidex.PATTERN, multidex.STAGES,
           "the folder holding contactdb/<name>/<name>.stl and ycb/<name>/<name>.stl", needs_meshes=True),
    Format("dexgraspbench", dexgraspbench.read, dexgraspbench.PATTERN, dexgraspbench.STAGES,
           "the folder holding each obj_path's last folder, <code>/urdf/meshes (default: obj_path as written)",
           writable=True),
    Format("bodex", bodex.read, bodex.PATTERN, bodex.STAGES,
           "the folder holding each object's folder, <code>/urdf/meshes or <code>/mesh (default: the file_path written)"),
)}
