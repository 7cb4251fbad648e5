"""Schedule math against closed forms, the samplers against an oracle, and determinism."""

import math

import pytest
import torch

from policies.common.diffusion import (
    Guidance,
    cosine_schedule,
    eps_loss,
    linear_schedule,
    make_schedule,
    sample_ddim,
    sample_ddpm,
)


def test_linear_schedule_of_the_authors_leaves_signal_at_T():
    s = linear_schedule(100, 1e-4, 0.01)
    betas = [1e-4 + (0.01 - 1e-4) * k / 99 for k in range(100)]
    assert s.abar[-1].item() == pytest.approx(math.prod(1 - b for b in betas), rel=1e-12)
    assert 0.59 < s.abar[-1].item() < 0.61  # sqrt(0.60) of x_0 survives to x_T


def test_cosine_schedule_follows_its_formula_and_ends_near_zero():
    T, s_ = 100, 0.008
    s = cosine_schedule(T, s_)
    f = lambda t: math.cos((t / T + s_) / (1 + s_) * math.pi / 2) ** 2  # noqa: E731
    for t in (0, 10, 50, 90):
        assert s.abar[t].item() == pytest.approx(f(t + 1) / f(0), rel=1e-9)
    assert s.abar[-1].item() < 1e-4 and (s.betas <= 0.999).all()


@pytest.mark.parametrize("name", ["linear", "cosine"])
def test_posterior_is_the_gaussian_conditional(name):
    """q(x_{t-1} | x_t, x_0) by conditioning two Gaussians by hand, in one dimension."""
    s = make_schedule(name)
    for step in (1, 7, 50, 99):
        ab_prev, a, b = s.abar[step - 1].item(), s.alphas[step].item(), s.betas[step].item()
        x0, xt = 0.7, -0.3
        prec = 1 / (1 - ab_prev) + a / b  # prior N(sqrt(ab_prev) x0, 1 - ab_prev), likelihood N(sqrt(a) x, b)
        var = 1 / prec
        mean = var * (math.sqrt(ab_prev) * x0 / (1 - ab_prev) + math.sqrt(a) * xt / b)
        t = torch.tensor([step])
        m, v = s.posterior(torch.tensor([[xt]], dtype=torch.float64), torch.tensor([[x0]], dtype=torch.float64), t)
        assert m.item() == pytest.approx(mean, rel=1e-9) and v.item() == pytest.approx(var, rel=1e-9)


def test_q_sample_and_x0_from_eps_are_inverse():
    s = cosine_schedule()
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(5, 33, generator=g, dtype=torch.float64), torch.randn(5, 33, generator=g, dtype=torch.float64)
    t = torch.tensor([0, 3, 40, 80, 99])
    assert torch.allclose(s.x0_from_eps(s.q_sample(x0, t, eps), t, eps), x0, atol=1e-6)


def _oracle(sched, x0):
    def model(x, t):
        ab = sched.abar[t].to(x.dtype)[:, None]
        return (x - ab.sqrt() * x0) / (1 - ab).sqrt()
    return model


@pytest.mark.parametrize("name", ["linear", "cosine"])
def test_both_samplers_return_the_oracles_target(name):
    s = make_schedule(name)
    x0 = torch.linspace(-1, 1, 33, dtype=torch.float64).expand(4, 33)
    model = _oracle(s, x0)
    out = sample_ddpm(model, s, (4, 33), torch.Generator().manual_seed(1), dtype=torch.float64)
    assert torch.allclose(out, x0, atol=1e-9)
    out = sample_ddim(model, s, (4, 33), torch.Generator().manual_seed(1), steps=10, dtype=torch.float64)
    assert torch.allclose(out, x0, atol=1e-9)


def test_the_same_seed_gives_the_same_samples_and_guidance_lowers_phi():
    s = linear_schedule()
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(34, 32), torch.nn.Tanh(), torch.nn.Linear(32, 33))
    model = lambda x, t: net(torch.cat([x, t[:, None].float() / 100], 1))  # noqa: E731
    a = sample_ddpm(model, s, (8, 33), torch.Generator().manual_seed(3))
    b = sample_ddpm(model, s, (8, 33), torch.Generator().manual_seed(3))
    assert torch.equal(a, b)
    target = torch.full((33,), 2.0)
    phi = lambda x, t: ((x - target) ** 2).sum(-1)  # noqa: E731
    guided = sample_ddpm(model, s, (8, 33), torch.Generator().manual_seed(3), Guidance(phi, scale=5.0, clip=None))
    assert phi(guided, None).mean() < phi(a, None).mean()
    loss = eps_loss(model, s, torch.zeros(8, 33), torch.Generator().manual_seed(0))
    assert loss.ndim == 0 and loss.item() > 0


def test_the_appendix_form_shifts_by_the_clipped_scaled_gradient_whatever_the_variance():
    from policies.common.diffusion import _guided_shift

    x = torch.tensor([[0.0, 1.0, -3.0]])
    phi = lambda x, t: (x ** 2).sum(-1)  # noqa: E731  grad = 2x
    g = Guidance(phi, scale=0.1, clip=0.25, form="appendix")
    for var in (torch.tensor([[1e-4]]), torch.tensor([[0.5]])):
        assert torch.allclose(_guided_shift(g, x, None, var), torch.tensor([[0.0, -0.2, 0.25]]))
    paper = Guidance(phi, scale=2.0, clip=1.0)  # -lambda var grad / max(1, |grad|)
    grad = 2 * x
    assert torch.allclose(_guided_shift(paper, x, None, torch.tensor([[0.5]])), -1.0 * grad / grad.norm())


def test_clipping_the_x0_estimate_keeps_a_poor_model_inside_the_box():
    s = make_schedule("cosine")  # abar_T = 2.4e-7: x_0 from a wrong eps is 2,000 times too large
    poor = lambda x, t: torch.zeros_like(x)  # noqa: E731
    box = (torch.full((33,), -1.0), torch.full((33,), 1.0))
    free = sample_ddpm(poor, s, (8, 33), torch.Generator().manual_seed(0))
    clipped = sample_ddpm(poor, s, (8, 33), torch.Generator().manual_seed(0), x0_bounds=box)
    assert free.abs().max() > 10 and clipped.abs().max() <= 1.0 + 1e-4
    ddim = sample_ddim(poor, s, (8, 33), torch.Generator().manual_seed(0), steps=10, x0_bounds=box)
    assert ddim.abs().max() <= 1.0 + 1e-4
