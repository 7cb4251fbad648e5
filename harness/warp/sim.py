"""N worlds of one compiled MuJoCo model on a Warp device, with NumPy in and out.

    WarpConfig(device, worlds)      where the worlds run, and at most how many at once
    BatchSim(model, n, config)      put the model on the device, make n worlds' data
        set(qpos=..., ctrl=...)     (n, ...) NumPy arrays into the worlds, then forward
        step(k)                     k physics steps of every world (k launches of mjw.step)
        get("qvel", ...)            (n, ...) NumPy copies back

Every world shares the model (its options, masses, gains); each has its own state, controls,
mocap poses and applied forces. Contacts and constraint rows live in buffers sized when the
data is made: ``contacts_per_world`` and ``rows_per_world``. A step that needs more sets a
capacity bit of ``mjw.Data.overflow`` and drops what did not fit, so ``step`` raises
``Overflow`` and ``with_room`` runs the batch again with ``grow()``-n buffers. A world whose
acceleration turned non-finite or huge (MuJoCo's ``mjWARN_BADQACC``) is reported by
``bad_qacc()``. The model runs with ``opt.deterministic = ALL`` (stable contact order,
canonical rows, order-invariant reductions), so the same inputs give the same rows.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass

import mujoco
import numpy as np

from harness.errors import HarnessError

INSTALL = "pip install 'scenediffuser-harness[warp]' (or: pip install mujoco-warp)"
DEVICES = ("cpu", "cuda")


class WarpMissing(HarnessError, ImportError):
    """``--backend warp`` without mujoco-warp installed."""


class WarpUnsupported(HarnessError, ValueError):
    """A model or protocol that uses a MuJoCo feature MuJoCo Warp does not have."""


class Overflow(HarnessError, RuntimeError):
    """A step needed more contact or constraint buffer than the batch was made with."""


@contextmanager
def _no_cuda_driver_noise():
    """On a machine with no CUDA device, drop the lines Warp's native layer writes to stderr
    about the driver it cannot find (``WarpConfig.check`` says it in one line instead); with a
    GPU, every line is kept."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as f:
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            f.seek(0)
            lines = [x for x in f.read().decode(errors="replace").splitlines() if x.strip()]
            if _initialised or sys.modules.get("warp") is not None:
                import warp

                try:
                    no_gpu = warp.get_cuda_device_count() == 0
                except Exception:  # noqa: BLE001 - Warp itself failed to start: keep every line
                    no_gpu = False
                if no_gpu:
                    lines = [x for x in lines if not x.startswith("Warp CUDA")]
            for line in lines:
                print(line, file=sys.stderr)


_initialised = False


def load():
    """``(warp, mujoco_warp)``, imported and initialised on first use; ``WarpMissing`` names the install."""
    try:
        import warp

        warp.config.log_level = warp.LOG_WARNING  # no banner or kernel-load lines on stdout
        import mujoco_warp
    except ImportError as e:
        raise WarpMissing(f"--backend warp needs MuJoCo Warp ({e.name} is not installed): {INSTALL}") from None
    global _initialised
    if not _initialised:
        with _no_cuda_driver_noise():
            warp.init()
        _initialised = True
    return warp, mujoco_warp


@dataclass(frozen=True)
class WarpConfig:
    """``device``: ``cuda`` (an NVIDIA GPU; ``cuda:1`` picks one) or ``cpu`` (slow; for checks);
    ``worlds``: at most this many worlds per batch."""

    device: str = "cuda"
    worlds: int = 4096
    contacts_per_world: int = 64
    rows_per_world: int = 400

    def __post_init__(self):
        if self.device.split(":")[0] not in DEVICES:
            raise ValueError(f"--warp-device must be cuda, cuda:N or cpu, not {self.device!r}")
        if self.worlds < 1:
            raise ValueError(f"--warp-worlds must be at least 1, not {self.worlds}")

    def grow(self) -> "WarpConfig":
        return dataclasses.replace(self, contacts_per_world=2 * self.contacts_per_world,
                                   rows_per_world=2 * self.rows_per_world)

    def check(self) -> str:
        """Import Warp and check the device exists; return its name. One line on failure."""
        wp, _ = load()
        try:
            with _no_cuda_driver_noise():
                return str(wp.get_device(self.device))
        except (RuntimeError, ValueError) as e:
            no_gpu = self.device.startswith("cuda") and wp.get_cuda_device_count() == 0
            raise WarpUnsupported(f"--warp-device {self.device}: {' '.join(str(e).split())}"
                                  + (" (no NVIDIA GPU here; --warp-device cpu runs slowly)" if no_gpu else "")) from None

    def to_dict(self) -> dict:
        load()
        from importlib.metadata import version

        return {"name": "warp", "device": self.device, "mujoco_warp": version("mujoco-warp")}


GROW = 4  # times a batch is run again with twice the room before giving up


def with_room(config: WarpConfig, attempt):
    """``attempt(config)``, run again from its start with twice the buffers while it overflows
    (up to ``GROW`` times); returns its result and the config that was enough."""
    for _ in range(GROW + 1):
        try:
            return attempt(config), config
        except Overflow:
            tried, config = config, config.grow()
    raise Overflow(f"contacts or constraint rows past {tried.contacts_per_world} / {tried.rows_per_world} "
                   "per world even after growing the buffers")


_CAPACITY = ("NEFC", "NJMAX_NNZ", "BROADPHASE", "NARROWPHASE", "CCD", "EPA_HORIZON")


def put_model(model: mujoco.MjModel, config: WarpConfig):
    """The model on the device, deterministic and quiet; ``WarpUnsupported`` names a missing feature."""
    wp, mjw = load()
    try:
        with wp.ScopedDevice(config.device):
            wm = mjw.put_model(model)
    except NotImplementedError as e:
        raise WarpUnsupported(f"MuJoCo Warp cannot run this model: {e}") from None
    wm.opt.deterministic = int(mjw.DeterminismType.ALL)
    wm.opt.warn_overflow = 0
    return wm


class BatchSim:
    """``n`` worlds of ``model`` on ``config.device``; ``wmodel``: a ``put_model`` of it to share."""

    def __init__(self, model: mujoco.MjModel, n: int, config: WarpConfig, wmodel=None):
        self.wp, self.mjw = load()
        self.model, self.n, self.config = model, n, config
        self.device = config.device
        self.wm = put_model(model, config) if wmodel is None else wmodel
        with self.wp.ScopedDevice(self.device):
            self.wd = self.mjw.make_data(model, nworld=n, nconmax=config.contacts_per_world,
                                         njmax=config.rows_per_world)
        mask = 0
        for name in _CAPACITY:
            mask |= int(getattr(self.mjw.OverflowType, name))
        self._capacity = mask
        self._badqacc = int(self.mjw.OverflowType.BADQACC)

    def set(self, forward: bool = True, **arrays: np.ndarray) -> None:
        """Write (n, ...) arrays into the named ``mjw.Data`` fields; then ``forward`` unless told not to."""
        for name, a in arrays.items():
            getattr(self.wd, name).assign(np.ascontiguousarray(a, dtype=np.float32))
        if forward:
            self.forward()

    def forward(self) -> None:
        with self.wp.ScopedDevice(self.device):
            self.mjw.forward(self.wm, self.wd)
        self._check()

    def get(self, *names: str) -> list[np.ndarray]:
        return [getattr(self.wd, name).numpy().astype(float) for name in names]

    def state(self) -> dict[str, np.ndarray]:
        """What a step reads (MuJoCo's ``mjSTATE_INTEGRATION``): a copy to ``set`` back."""
        names = ("qpos", "qvel", "act", "qacc_warmstart", "ctrl", "mocap_pos", "mocap_quat", "xfrc_applied",
                 "time")
        return dict(zip(names, self.get(*names)))

    def step(self, k: int = 1, after=None) -> None:
        """``k`` physics steps; ``after(self)``, if given, runs after each (a device-side reduction)."""
        with self.wp.ScopedDevice(self.device):
            for _ in range(k):
                self.mjw.step(self.wm, self.wd)
                if after is not None:
                    after(self)
        self._check()

    def _check(self) -> None:
        flags = self.wd.overflow.numpy()
        if (flags & self._capacity).any():
            raise Overflow(f"a step needed more than {self.config.contacts_per_world} contacts or "
                           f"{self.config.rows_per_world} constraint rows per world")

    def bad_qacc(self) -> np.ndarray:
        """(n,) worlds whose acceleration turned non-finite or huge at some step so far."""
        return (self.wd.overflow.numpy() & self._badqacc) != 0
