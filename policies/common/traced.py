"""A module run through TorchScript traces: the same operations without the Python of the modules.

``Traced(module)(*tensors)`` calls ``torch.jit.trace(module, tensors)`` the first time it sees
the inputs' shapes, dtypes and ``requires_grad``, and that trace after. A trace replays the
operations it recorded, so a module whose Python branches on anything but those shapes (or on
the module's own structure) must not be traced. The trace holds the module's parameter
tensors: in-place updates reach it, a replaced parameter does not, so trace a model whose
weights are final (``sampling_eps``: eval mode), and a copy (``copy.deepcopy``, pickling)
starts with no traces.

Without autograd the results are bit-identical to the eager call (checked in
``tests/test_planners.py``); with it they are not always (TorchScript's own gradient formulas
round differently: traced, the arm's sphere-cost gradient changed one of 8 episodes), so only
the samplers' ``eps`` is traced, and only under ``torch.no_grad``. What is saved is the
per-operation overhead of ``nn.Module`` calls and of ``nn.MultiheadAttention``'s checks, which
dominates small networks at batch one on a CPU. TorchScript's profiling executor optimises a
trace over its first two calls (a few hundred ms), so a trace pays off over many calls: one
per model, shared by the planners copied from it.

``torch.jit.trace`` is deprecated from torch 2.13 on (still there, and pinned in
``constraints.txt``); where it is gone or fails, the module runs eagerly, with one warning:
slower, the same results. The tracer's own warnings (about shapes read as constants) are
silenced, since shapes are part of the key.
"""

from __future__ import annotations

import copy
import warnings

import torch


class Traced:
    def __init__(self, module: torch.nn.Module):
        self.module = module
        self._traces: dict[tuple, torch.nn.Module] = {}

    def __call__(self, *args: torch.Tensor) -> torch.Tensor:
        key = tuple((tuple(a.shape), a.dtype, a.requires_grad) for a in args)
        if key not in self._traces:
            self._traces[key] = self._trace(args)
        return self._traces[key](*args)

    def _trace(self, args: tuple[torch.Tensor, ...]) -> torch.nn.Module:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                warnings.simplefilter("ignore", DeprecationWarning)
                return torch.jit.trace(self.module, args, check_trace=False)
        except (AttributeError, RuntimeError) as e:
            warnings.warn(f"torch.jit.trace failed ({e}); running {type(self.module).__name__} eagerly", stacklevel=3)
            return self.module

    def __getstate__(self) -> dict:
        return {"module": self.module, "_traces": {}}

    def __deepcopy__(self, memo: dict) -> "Traced":
        return Traced(copy.deepcopy(self.module, memo))


class _Eps(torch.nn.Module):
    """A diffusion model's ``eps(x, t, goal, context, fixed)`` as a module's forward."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x, t, goal, context, fixed):
        return self.model.eps(x, t, goal, context, fixed)


def sampling_eps(model: torch.nn.Module):
    """``model.eps`` for a sampler: through ``Traced`` (one, kept on the model) in eval mode
    under ``torch.no_grad``; the eager method otherwise."""
    if model.training or torch.is_grad_enabled():
        return model.eps
    if "_traced_eps" not in model.__dict__:
        model.__dict__["_traced_eps"] = Traced(_Eps(model))
    return model.__dict__["_traced_eps"]


class SharesModelOnCopy:
    """A planner whose ``copy.deepcopy`` shares ``self.model`` (read-only in eval, and its traces
    with it) and copies the rest: harness copies a planner per episode (``NavEnv``'s and
    ``FrankaClutterEnv``'s policy modules) or per world (the Warp executor)."""

    model: torch.nn.Module

    def __deepcopy__(self, memo: dict):
        memo[id(self.model)] = self.model
        new = self.__class__.__new__(self.__class__)
        memo[id(self)] = new
        new.__dict__.update(copy.deepcopy(self.__dict__, memo))
        return new
