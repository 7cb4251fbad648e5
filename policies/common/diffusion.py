"""DDPM with epsilon-prediction: noise schedules, the forward process, the posterior, and the
DDPM and DDIM samplers, with a hook for guidance. Plain torch; seeded with a generator.

Index t runs 0 .. T-1; alpha_t = 1 - beta_t, abar_t = prod_{s <= t} alpha_s (abar_{-1} = 1).

    forward     q(x_t | x_0) = N(sqrt(abar_t) x_0, (1 - abar_t) I)
    posterior   q(x_{t-1} | x_t, x_0) = N(mu_t, var_t I),
                mu_t  = sqrt(abar_{t-1}) beta_t / (1 - abar_t) x_0 + sqrt(alpha_t) (1 - abar_{t-1}) / (1 - abar_t) x_t
                var_t = (1 - abar_{t-1}) / (1 - abar_t) beta_t
    x_0 from eps  x_0 = (x_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)
    DDPM step   x_{t-1} = mu_t(x_t, x_0(eps)) [+ lambda var_t grad phi] + sqrt(var_t) z   (no noise at t = 0)
    DDIM step   x_s = sqrt(abar_s) x_0 + sqrt(1 - abar_s) eps   (eta = 0; s < t on a sub-grid)

Schedules: ``linear`` (beta from beta_start to beta_end; the SceneDiffuser authors' 1e-4 to 0.01
at T = 100 leaves abar_T of about 0.60, so x_T still holds sqrt(0.60) = 0.78 of the signal and
sampling from pure noise does not match the forward process) and ``cosine`` (Nichol and
Dhariwal 2021, abar_t = f(t) / f(0), f(t) = cos^2((t / T + s) / (1 + s) pi / 2), beta clipped at
0.999), whose abar_T is near 0.

Guidance (SceneDiffuser's optimisation guidance): a function ``phi(x_0_hat or x_t, t)`` of the
batch, to be minimised; the step adds -lambda var_t grad phi to the mean, the gradient clipped
per sample to ``clip`` in norm, on the steps whose t lies in ``window``.

Inpainting (planning with a fixed history): ``fixed = (mask, values)`` holds the entries where
``mask`` (D,) is true at ``values`` (B, D), in x_T and after every step, so the model always
sees them clean and the sample keeps them exactly; guidance's phi reads them held too. ``eps_loss`` takes the same kind of mask per
sample, (B, D): those entries stay clean in x_t and are left out of the loss, so a model learns
to complete a partly known sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch


@dataclass(frozen=True)
class Schedule:
    betas: torch.Tensor  # (T,) float64

    @property
    def T(self) -> int:
        return len(self.betas)

    @property
    def alphas(self) -> torch.Tensor:
        return 1.0 - self.betas

    @property
    def abar(self) -> torch.Tensor:
        return torch.cumprod(self.alphas, 0)

    @property
    def abar_prev(self) -> torch.Tensor:
        return torch.cat([torch.ones(1, dtype=self.betas.dtype), self.abar[:-1]])

    def posterior(self, x_t: torch.Tensor, x_0: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance of q(x_{t-1} | x_t, x_0); ``t`` is (B,) long."""
        ab, abp, b, a = (v[t].to(x_t.dtype)[:, None] for v in (self.abar, self.abar_prev, self.betas, self.alphas))
        mean = (abp.sqrt() * b / (1 - ab)) * x_0 + (a.sqrt() * (1 - abp) / (1 - ab)) * x_t
        return mean, (1 - abp) / (1 - ab) * b

    def q_sample(self, x_0: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        ab = self.abar[t].to(x_0.dtype)[:, None]
        return ab.sqrt() * x_0 + (1 - ab).sqrt() * eps

    def x0_from_eps(self, x_t: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        ab = self.abar[t].to(x_t.dtype)[:, None]
        return (x_t - (1 - ab).sqrt() * eps) / ab.sqrt()


def linear_schedule(T: int = 100, beta_start: float = 1e-4, beta_end: float = 0.01) -> Schedule:
    return Schedule(torch.linspace(beta_start, beta_end, T, dtype=torch.float64))


def cosine_schedule(T: int = 100, s: float = 0.008, max_beta: float = 0.999) -> Schedule:
    f = lambda t: math.cos((t / T + s) / (1 + s) * math.pi / 2) ** 2  # noqa: E731
    abar = torch.tensor([f(t + 1) / f(0) for t in range(T)], dtype=torch.float64)
    abar_prev = torch.cat([torch.ones(1, dtype=torch.float64), abar[:-1]])
    return Schedule((1 - abar / abar_prev).clamp(max=max_beta))


SCHEDULES = {"linear": linear_schedule, "cosine": cosine_schedule}


def make_schedule(name: str, T: int = 100) -> Schedule:
    if name not in SCHEDULES:
        raise ValueError(f"unknown schedule {name!r}; use {', '.join(SCHEDULES)}")
    return SCHEDULES[name](T)


EpsModel = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t (B, D), t (B,)) -> eps (B, D)
Guide = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x (B, D), t (B,)) -> phi (B,)


@dataclass(frozen=True)
class Guidance:
    """The guided shift of a step's mean.

    ``form="variance"`` (the paper's equation): -lambda var_t clip_norm(grad phi), the gradient's
    norm capped per sample at ``clip``. ``form="appendix"`` (the appendix's "scale divided by
    Sigma", as the authors' code does it): -clip_value(lambda grad phi), each entry clipped
    to [-clip, clip], whatever the step's variance. ``mask`` limits the dimensions it moves
    (the authors' code moves the finger joints only, not the root pose or the wrist).
    """

    phi: Guide
    scale: float = 1.0  # lambda
    window: tuple[int, int] = (0, 10**9)  # guided steps: t in [lo, hi)
    clip: float | None = 1.0  # per-sample gradient norm cap, or per-entry cap (None: no clipping)
    form: str = "variance"
    mask: torch.Tensor | None = None  # (D,) 1 where guidance may move x, 0 where not (None: everywhere)


def _guided_shift(g: Guidance, x: torch.Tensor, t: torch.Tensor, var: torch.Tensor) -> torch.Tensor:
    with torch.enable_grad():
        x = x.detach().requires_grad_(True)
        grad, = torch.autograd.grad(g.phi(x, t).sum(), x)
    if g.mask is not None:
        grad = grad * g.mask.to(grad.dtype)
    if g.form == "appendix":
        shift = g.scale * grad
        return -(shift.clamp(-g.clip, g.clip) if g.clip is not None else shift)
    if g.form != "variance":
        raise ValueError(f"guidance form {g.form!r}: use variance or appendix")
    if g.clip is not None:
        norm = grad.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        grad = grad * (g.clip / norm).clamp(max=1.0)
    return -g.scale * var * grad


Bounds = tuple[torch.Tensor, torch.Tensor]  # (D,) lower and upper bounds of x_0


Fixed = tuple[torch.Tensor, torch.Tensor]  # (D,) bool mask and (B, D) values it holds


def _clip(x0: torch.Tensor, bounds: Bounds | None) -> torch.Tensor:
    return x0 if bounds is None else torch.maximum(torch.minimum(x0, bounds[1]), bounds[0])


def _hold(x: torch.Tensor, fixed: Fixed | None) -> torch.Tensor:
    return x if fixed is None else torch.where(fixed[0], fixed[1].to(x.dtype), x)


@torch.no_grad()
def sample_ddpm(model: EpsModel, sched: Schedule, shape: tuple[int, int], generator: torch.Generator,
                guidance: Guidance | None = None, dtype: torch.dtype = torch.float32,
                x0_bounds: Bounds | None = None, fixed: Fixed | None = None) -> torch.Tensor:
    """Ancestral sampling from N(0, I) over all T steps; ``x0_bounds`` clips each step's
    estimate of x_0 (Ho et al.'s clipping of the denoised sample, to a box); ``fixed`` holds
    entries (inpainting)."""
    x = _hold(torch.randn(shape, generator=generator, dtype=dtype), fixed)
    for step in reversed(range(sched.T)):
        t = torch.full((shape[0],), step, dtype=torch.long)
        eps = model(x, t)
        mean, var = sched.posterior(x, _clip(sched.x0_from_eps(x, t, eps), x0_bounds), t)
        if guidance is not None and guidance.window[0] <= step < guidance.window[1]:
            mean = _hold(mean, fixed)  # phi reads the held entries, not the model's guess of them
            mean = mean + _guided_shift(guidance, mean, t, var)
        x = _hold(mean + (var.sqrt() * torch.randn(shape, generator=generator, dtype=dtype) if step > 0 else 0.0),
                  fixed)
    return x


@torch.no_grad()
def sample_ddim(model: EpsModel, sched: Schedule, shape: tuple[int, int], generator: torch.Generator,
                steps: int = 10, guidance: Guidance | None = None, dtype: torch.dtype = torch.float32,
                x0_bounds: Bounds | None = None, fixed: Fixed | None = None) -> torch.Tensor:
    """Deterministic DDIM (eta = 0) on ``steps`` evenly spaced timesteps; a clipped x_0
    estimate gives the step its eps back, eps = (x_t - sqrt(abar_t) x_0) / sqrt(1 - abar_t).
    Guidance shifts the x_0 estimate, with 1 - abar_t in place of the posterior variance; the
    shifted x_0 is not clipped again. ``fixed`` holds entries (inpainting)."""
    grid = torch.linspace(sched.T - 1, 0, steps).round().long().unique_consecutive().tolist()
    x = _hold(torch.randn(shape, generator=generator, dtype=dtype), fixed)
    abar = sched.abar.to(dtype)
    for i, step in enumerate(grid):
        t = torch.full((shape[0],), step, dtype=torch.long)
        eps = model(x, t)
        x0 = sched.x0_from_eps(x, t, eps)
        if x0_bounds is not None:
            x0 = _clip(x0, x0_bounds)
            eps = (x - abar[step].sqrt() * x0) / (1 - abar[step]).sqrt()
        if guidance is not None and guidance.window[0] <= step < guidance.window[1]:
            var = (1 - abar[step]).expand(shape[0], 1)
            x0 = _hold(x0, fixed)
            x0 = x0 + _guided_shift(guidance, x0, t, var)
        if i + 1 < len(grid):
            s = grid[i + 1]
            x = _hold(abar[s].sqrt() * x0 + (1 - abar[s]).sqrt() * eps, fixed)
        else:
            x = _hold(x0, fixed)
    return x


def eps_loss(model: EpsModel, sched: Schedule, x_0: torch.Tensor, generator: torch.Generator,
             fixed_mask: torch.Tensor | None = None) -> torch.Tensor:
    """The DDPM training loss: E ||eps - model(q_sample(x_0, t, eps), t)||^2, t uniform; with
    ``fixed_mask`` (B, D), those entries of x_t are x_0's and the mean runs over the others."""
    t = torch.randint(0, sched.T, (x_0.shape[0],), generator=generator)
    eps = torch.randn(x_0.shape, generator=generator, dtype=x_0.dtype)
    x_t = sched.q_sample(x_0, t, eps)
    if fixed_mask is None:
        return ((model(x_t, t) - eps) ** 2).mean()
    err = (model(torch.where(fixed_mask, x_0, x_t), t) - eps) ** 2
    free = (~fixed_mask).to(err.dtype)
    return (err * free).sum() / free.sum().clamp_min(1.0)
