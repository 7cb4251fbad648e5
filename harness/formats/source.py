"""What every format reader yields, and safe readers for the files the datasets ship.

A ``SourceRow`` is one grasp of a source file in this harness's frames and joint order
(``harness.formats.conventions``), its joints as the source gave them, before the joint-limit
policy (``harness.formats.limits``); or, with ``error`` set, why it could not be converted.

The datasets store pickles: ``.npy`` files of Python dicts (DexGraspNet, DexGraspBench, BODex)
and ``torch.save`` files (MultiDex). Unpickling runs code named in the file, so these readers
allow only NumPy arrays, scalars and plain containers (``load_npy``), and torch's
``weights_only`` loader with NumPy arrays allowed (``load_torch``).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.errors import HarnessError


class FormatError(HarnessError, ValueError):
    """A source file that cannot be read at all (its rows are not converted)."""


@dataclass
class SourceRow:
    file: str
    index: int
    object: str  # the mesh file or pieces directory ('' when the row names none)
    scale: float
    T_root: np.ndarray | None  # (4, 4) this harness's root in the object frame
    joints: np.ndarray | None  # (24,) this harness's order and signs, not yet limited
    error: str | None = None


def failed(file: Path, index: int, err: Exception | str, obj: str = "", scale: float = float("nan")) -> SourceRow:
    if isinstance(err, str) or type(err) is ValueError:  # this package's own messages
        msg = str(err)
    elif isinstance(err, KeyError):
        msg = f"missing key {err}"
    else:
        msg = f"{type(err).__name__}: {err}"
    return SourceRow(str(file), index, obj, scale, None, None, " ".join(str(msg).split()))


_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("builtins", "complex"), ("builtins", "slice"), ("collections", "OrderedDict"),
}


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED or module.startswith("numpy.dtypes"):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"it asks to load {module}.{name}, which a grasp file has no need of")


def load_npy(path: Path):
    """The content of a ``.npy`` file: an array, or for a pickled object its Python value
    (a 0-d object array holding one dict comes back as the dict)."""
    try:
        with open(path, "rb") as f:
            major, _ = np.lib.format.read_magic(f)
            read_header = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            _, _, dtype = read_header(f)
            if not dtype.hasobject:
                f.seek(0)
                return np.load(f, allow_pickle=False)
            value = _Unpickler(f).load()
    except Exception as e:  # noqa: BLE001 - a corrupt pickle raises anything, MemoryError included
        raise FormatError(f"cannot read {str(path)!r}: {type(e).__name__}: {' '.join(str(e).split())[:200]}") from None
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype == object:
        return value.item()
    return value


def load_torch(path: Path):
    """The content of a ``torch.save`` file, through torch's weights-only loader (NumPy arrays allowed)."""
    import torch

    allowed = [np.ndarray, np.dtype]
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        try:
            m = __import__(mod, fromlist=["_reconstruct", "scalar"])
            allowed += [m._reconstruct, m.scalar]
        except (ImportError, AttributeError):
            pass
    try:
        with torch.serialization.safe_globals(allowed):
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds for a file it will not load
        raise FormatError(f"cannot read {str(path)!r}: {type(e).__name__}: {' '.join(str(e).split())[:300]}") from None


def as_array(x, shape: tuple | None = None, what: str = "value") -> np.ndarray:
    """``x`` (a list, array or torch tensor) as a float64 array of ``shape`` (-1 for any)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} is not an array of numbers") from None
    if shape is not None and (a.ndim != len(shape) or any(s not in (-1, t) for s, t in zip(shape, a.shape))):
        raise ValueError(f"{what} has shape {a.shape}, expected {tuple('N' if s == -1 else s for s in shape)}")
    return a


def joint_names(value, default: tuple[str, ...]) -> tuple[str, ...]:
    """A file's ``joint_names`` (a list of strings), or ``default`` where it has none."""
    if value is None:
        return default
    if isinstance(value, str) or not all(isinstance(n, (str, np.str_)) for n in value):
        raise ValueError("joint_names is not a list of joint names")
    return tuple(str(n) for n in value)
