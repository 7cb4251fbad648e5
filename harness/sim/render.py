"""Off-screen rendering: GL back-end choice, camera presets, overlays, video files.

``MUJOCO_GL`` is read when ``mujoco`` is first imported, and mujoco 4 then loads the
renderer's GL platform at once: with ``MUJOCO_GL=osmesa`` and no loadable libOSMesa,
``import mujoco`` itself fails. So ``harness`` sets it at import, unless the user did,
only to a back end whose library really loads (``ctypes.CDLL``): ``egl`` where a GPU
driver is present, otherwise ``osmesa``, otherwise ``egl`` (Mesa's software EGL), and
otherwise not at all, so that everything but rendering works with no GL library.
``check_gl`` fails with one line naming the package to install.
"""

from __future__ import annotations

import atexit
import ctypes
import ctypes.util
import os
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.errors import HarnessError

_LIBRARIES = {"osmesa": "OSMesa", "egl": "EGL"}
INSTALL = {"osmesa": "apt-get install -y libosmesa6", "egl": "apt-get install -y libegl1 libegl-mesa0"}


class RenderError(HarnessError, RuntimeError):
    """No GL library loads, or no context can be made: videos cannot be rendered."""


def loads(backend: str) -> bool:
    """Whether the GL library of ``backend`` (osmesa or egl) can actually be loaded."""
    name = ctypes.util.find_library(_LIBRARIES[backend])
    if name is None:
        return False
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def default_gl() -> str | None:
    """The back end to use where the user set none, or None when no GL library loads."""
    gpu = any(os.path.exists(p) for p in ("/dev/nvidia0", "/dev/dri/renderD128"))
    order = ("egl", "osmesa") if gpu else ("osmesa", "egl")
    return next((b for b in order if loads(b)), None)


def check_gl() -> str:
    """The back end in use; raises RenderError naming what to install when it cannot render."""
    gl = os.environ.get("MUJOCO_GL", "").lower()
    if not gl:
        raise RenderError(f"off-screen rendering needs OSMesa or EGL and neither loads: {INSTALL['osmesa']} "
                          f"(or {INSTALL['egl'][len('apt-get install -y '):]} with MUJOCO_GL=egl), then run again")
    if gl in _LIBRARIES and not loads(gl):
        raise RenderError(f"MUJOCO_GL={gl} needs lib{_LIBRARIES[gl]}, which does not load: {INSTALL[gl]}")
    return gl


@dataclass(frozen=True)
class CameraPreset:
    azimuth: float
    elevation: float
    distance: float
    lookat: tuple[float, float, float]


GRASP_CAMERAS = {
    "front": CameraPreset(90.0, -20.0, 0.45, (0.0, 0.0, 0.0)),
    "side": CameraPreset(0.0, -20.0, 0.45, (0.0, 0.0, 0.0)),
    "top": CameraPreset(90.0, -89.0, 0.5, (0.0, 0.0, 0.0)),
    "corner": CameraPreset(45.0, -30.0, 0.45, (0.0, 0.0, 0.0)),
}
ARM_CAMERAS = {
    "front": CameraPreset(180.0, -25.0, 2.0, (0.45, 0.0, 0.25)),
    "side": CameraPreset(90.0, -20.0, 2.0, (0.45, 0.0, 0.25)),
    "top": CameraPreset(180.0, -89.0, 2.2, (0.45, 0.0, 0.0)),
    "corner": CameraPreset(135.0, -30.0, 2.0, (0.45, 0.0, 0.25)),
}


def camera(preset: CameraPreset, lookat=None):
    import mujoco

    cam = mujoco.MjvCamera()
    cam.azimuth, cam.elevation, cam.distance = preset.azimuth, preset.elevation, preset.distance
    cam.lookat[:] = preset.lookat if lookat is None else lookat
    return cam


_LIVE: "weakref.WeakSet[Renderer]" = weakref.WeakSet()


@atexit.register
def _close_live() -> None:
    # Before interpreter teardown: a GL context freed from __del__ after it prints errors.
    for r in list(_LIVE):
        r.close()


class Renderer:
    """A ``mujoco.Renderer`` that is always closed, with marker and text overlays.

    Close it (or use ``with``); any still open at exit are closed by an ``atexit`` hook."""

    def __init__(self, model, width: int = 480, height: int = 360):
        self._r = None
        gl = check_gl()
        import mujoco

        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self._mujoco = mujoco
        try:
            self._r = mujoco.Renderer(model, height, width)
            _LIVE.add(self)
        except Exception as e:  # noqa: BLE001 - GL context failures come in several types
            raise RenderError(f"cannot make a {gl} GL context ({type(e).__name__}: {e}); MUJOCO_GL must "
                              "be set before mujoco is first imported (harness sets it at import)") from None
        self.width, self.height = width, height

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._r is not None:
            self._r.close()
            self._r = None

    def __del__(self) -> None:
        self.close()

    def _marker(self, kind, pos, size, rgba, mat=None) -> None:
        mj = self._mujoco
        scn = self._r.scene
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mj.mjv_initGeom(g, kind, np.asarray(size, float), np.asarray(pos, float),
                        (np.eye(3) if mat is None else mat).ravel(), np.asarray(rgba, np.float32))
        scn.ngeom += 1

    def render(self, data, cam, spheres=(), arrows=(), text: list[str] | None = None) -> np.ndarray:
        """One RGB frame (H, W, 3) uint8. ``spheres``: (pos, radius, rgba); ``arrows``: (start, vector, rgba)."""
        mj = self._mujoco
        self._r.update_scene(data, cam)
        for pos, radius, rgba in spheres:
            self._marker(mj.mjtGeom.mjGEOM_SPHERE, pos, [radius] * 3, rgba)
        for start, vec, rgba in arrows:
            length = float(np.linalg.norm(vec))
            if length < 1e-9:
                continue
            z = np.asarray(vec) / length
            x = np.cross(z, [0, 0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0, 0])
            x /= np.linalg.norm(x)
            mat = np.stack([x, np.cross(z, x), z], axis=1)
            self._marker(mj.mjtGeom.mjGEOM_ARROW, start, [0.006, 0.006, length], rgba, mat)
        frame = self._r.render().copy()
        return overlay_text(frame, text) if text else frame


def overlay_text(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    y = 4
    for line in lines:
        draw.text((6, y), line, fill=(255, 255, 255), stroke_width=2, stroke_fill=(0, 0, 0))
        y += 14
    return np.asarray(img)


VIDEO_SUFFIXES = (".mp4", ".gif")


def check_video_path(path: str | Path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise RenderError(f"video file {str(path)!r}: use .mp4 or .gif")
    return path


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = 20) -> Path:
    """MP4 (imageio-ffmpeg) or GIF, by the suffix of ``path``."""
    import imageio.v2 as imageio

    path = check_video_path(path)
    if not frames:
        raise RenderError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        imageio.mimwrite(path, frames, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1, quality=7)
    else:
        imageio.mimwrite(path, frames, duration=1000 / fps, loop=0)
    return path
