"""A module run through TorchScript traces: the same operations without the Python of the modules.

``Traced(module)(*tensors)`` calls ``torch.jit.trace(module, tensors)`` the first time it sees
the inputs' shapes and dtypes, and that trace after. A trace replays the operations it
recorded, so a module whose Python branches on anything but those shapes must not be traced.
Without autograd the results are bit-identical to the eager call (checked in
``tests/test_planners.py``); with it they are not always (TorchScript's own gradient formulas
round differently: traced, the arm's sphere-cost gradient changed one of 8 episodes), so only
the samplers' ``eps`` is traced. What is saved is the per-operation overhead of ``nn.Module``
calls and of ``nn.MultiheadAttention``'s checks, which dominates small networks at batch one
on a CPU.
TorchScript's profiling executor optimises a trace over its first two calls (a few hundred
ms), so a trace pays off over many calls: make one per planner, not per episode.

``torch.jit.trace`` is deprecated from torch 2.13 on (still there, and pinned in
``constraints.txt``); where it is gone or fails, the module runs eagerly: slower, the same
results. Its warnings are silenced: shapes are part of the key, so a trace is never replayed on
inputs of other shapes.
"""

from __future__ import annotations

import warnings

import torch


class Traced:
    def __init__(self, module: torch.nn.Module):
        self.module = module
        self._traces: dict[tuple, torch.jit.ScriptModule] = {}

    def __call__(self, *args: torch.Tensor) -> torch.Tensor:
        key = tuple((tuple(a.shape), a.dtype, a.requires_grad) for a in args)
        if key not in self._traces:
            self._traces[key] = self._trace(args)
        return self._traces[key](*args)

    def _trace(self, args: tuple[torch.Tensor, ...]):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return torch.jit.trace(self.module, args, check_trace=False)
        except (AttributeError, RuntimeError):
            return self.module


class _Eps(torch.nn.Module):
    """A diffusion model's ``eps(x, t, goal, context, fixed)`` as a module's forward."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x, t, goal, context, fixed):
        return self.model.eps(x, t, goal, context, fixed)


def sampling_eps(model: torch.nn.Module):
    """``model.eps`` for a sampler: through ``Traced`` (one, kept on the model) in eval mode,
    the eager method in training mode."""
    if model.training:
        return model.eps
    if "_traced_eps" not in model.__dict__:
        model.__dict__["_traced_eps"] = Traced(_Eps(model))
    return model.__dict__["_traced_eps"]
