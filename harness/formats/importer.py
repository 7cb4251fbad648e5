"""``harness grasp-import``: source files of one format -> one grasp file of this harness.

    expand SRC (files, and the format's files in directories) -> read each file
    each row: converted (frames and joint order of harness.formats.conventions), its object
        checked on disk, its joints through the limit policy (harness.formats.limits)
    write qpos, object, object_scale, hand, clamped_rad, import_error, source_file,
        source_index, source_format, stage (harness.contract)

Every source row of a Shadow Hand becomes a row, so a dataset's success rate counts all of its
grasps: a row that cannot be converted keeps NaN joints and its ``import_error``, and
grasp-eval reports it ``invalid``; so it does a row with a joint beyond the tolerance, whose
values stay as the source gave them. Each such row gets one line on stderr naming its file and
index (a missing object gets one line, with the number of its rows).
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from harness.contract import InputError
from harness.formats import FORMATS, Format
from harness.formats import conventions as cv
from harness.formats.limits import DEFAULT_TOLERANCE_RAD, apply_limits
from harness.formats.source import FormatError, SourceRow
from harness.sim.hands import SHADOW
from harness.sim.meshes import is_mesh_ref


def source_files(fmt: Format, sources: list[str]) -> list[Path]:
    files: list[Path] = []
    for src in sources:
        p = Path(src).expanduser()
        if p.is_dir():
            found = sorted(f for f in p.glob(fmt.pattern) if f.is_file())
            if not found:
                raise InputError(f"directory {src!r} holds no {fmt.pattern} files of format {fmt.name}")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise InputError(f"source {src!r} does not exist")
    return list(dict.fromkeys(f.resolve() for f in files))


def _check(fmt: Format, stage: str, meshes: str | Path | None, tolerance_rad: float) -> Path | None:
    if not (math.isfinite(tolerance_rad) and tolerance_rad >= 0):
        raise InputError(f"--limit-tolerance must be a finite number >= 0, got {tolerance_rad}")
    if stage not in fmt.stages:
        raise InputError(f"--stage {stage!r}: format {fmt.name} stores {', '.join(fmt.stages)}")
    if meshes is None:
        if fmt.needs_meshes:
            raise InputError(f"format {fmt.name} needs --meshes DIR: {fmt.meshes_hint}")
        return None
    m = Path(meshes).expanduser()
    if not m.is_dir():
        raise InputError(f"--meshes {str(meshes)!r} is not a directory ({fmt.meshes_hint})")
    return m.resolve()


def import_grasps(fmt_name: str, sources: list[str], out: str | Path, meshes: str | Path | None = None,
                  tolerance_rad: float | None = None, stage: str | None = None, progress: bool = True) -> dict:
    """Convert every Shadow Hand row of ``sources`` into the grasp file ``out``; return a report."""
    if fmt_name not in FORMATS:
        raise InputError(f"unknown format {fmt_name!r}; formats: {', '.join(FORMATS)}")
    fmt = FORMATS[fmt_name]
    stage = stage or fmt.stages[0]
    tolerance_rad = DEFAULT_TOLERANCE_RAD if tolerance_rad is None else tolerance_rad
    mesh_dir = _check(fmt, stage, meshes, tolerance_rad)
    out = Path(out)
    if out.is_dir():
        raise InputError(f"--out {str(out)!r} is a directory; give the grasp file to write (.npz)")
    files = source_files(fmt, sources)
    limits = SHADOW.joint_limits
    rows: list[SourceRow] = []
    skipped_files: dict[str, str] = {}
    skipped: dict[str, int] = {}
    for f in tqdm(files, desc="grasp-import", unit="file", disable=not progress, file=sys.stderr):
        try:
            rows += list(fmt.read(f, mesh_dir, stage, skipped))
        except FormatError as e:
            skipped_files[str(f)] = " ".join(str(e).split())
            print(f"grasp-import: skipping {f}: {skipped_files[str(f)]}", file=sys.stderr)
    if files and len(skipped_files) == len(files):
        raise InputError(f"none of the {len(files)} source files could be read as {fmt.name} (each is named above)")
    if not rows:
        print(f"grasp-import: the {len(files)} source files hold no Shadow Hand grasps", file=sys.stderr)
    for r in rows:
        if r.error is not None:
            print(f"grasp-import: {r.file} row {r.index}: {r.error}", file=sys.stderr)
        elif not (np.isfinite(r.T_root).all() and np.isfinite(r.joints).all()):
            r.error = "non-finite pose or joints"
            print(f"grasp-import: {r.file} row {r.index}: {r.error}", file=sys.stderr)
    objects: dict[str, list[SourceRow]] = {}
    for r in rows:
        if r.error is None:
            objects.setdefault(r.object, []).append(r)
    for obj, rs in objects.items():
        if not (is_mesh_ref(obj) and os.path.exists(obj)):
            err = f"object {obj!r} does not exist (--meshes: {fmt.meshes_hint})"
            print(f"grasp-import: {err}; {len(rs)} rows, the first {rs[0].file} row {rs[0].index}", file=sys.stderr)
            for r in rs:
                r.error = err
    qpos = np.full((len(rows), 9 + len(cv.CANONICAL_JOINTS)), np.nan)
    clamped = np.zeros(len(rows))
    beyond = 0
    for k, r in enumerate(rows):
        if r.error is not None:
            continue
        q, clamped[k], problem = apply_limits(r.joints, limits, cv.CANONICAL_JOINTS, tolerance_rad)
        if problem:
            beyond += 1
            print(f"grasp-import: {r.file} row {r.index}: {problem}; kept unclamped, so grasp-eval reports it invalid",
                  file=sys.stderr)
        qpos[k] = cv.grasp_vector(r.T_root, q)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.npz")
    np.savez(tmp, qpos=qpos, object=np.asarray([str(Path(r.object).resolve()) if r.object else "" for r in rows], str),
             object_scale=np.asarray([r.scale for r in rows], float), hand=np.asarray("shadow"),
             clamped_rad=clamped, import_error=np.asarray([r.error or "" for r in rows], str),
             source_file=np.asarray([r.file for r in rows], str), source_index=np.asarray([r.index for r in rows], int),
             source_format=np.asarray(fmt.name), stage=np.asarray(stage))
    os.replace(tmp, out)
    n_bad = sum(r.error is not None for r in rows)
    return {"out": str(out), "format": fmt.name, "stage": stage, "limit_tolerance_rad": tolerance_rad,
            "n_files": len(files) - len(skipped_files), "n_rows": len(rows), "n_converted": len(rows) - n_bad,
            "n_unconverted": n_bad, "n_beyond_tolerance": beyond, "n_clamped": int((clamped > 0).sum()),
            "clamped_rad_max": float(clamped.max(initial=0.0)), "n_objects": len(objects),
            "skipped_files": skipped_files, "skipped": skipped}
