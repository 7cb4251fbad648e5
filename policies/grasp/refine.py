"""A sample's last steps: descend a grasp cost, and keep the cheapest of several samples.

``descend(g, cost, steps, lr, output_map)``: Adam on the grasp vectors (B, D) in the object
frame, minimising sum_b cost(g_b) for ``steps`` steps at rate ``lr``, then ``output_map``
(orthonormal rot6d, joints within limits). It is the cVAE's test-time adaptation and the
diffusion generator's final refinement.

``cheapest(g, cost, n)``: the ``n`` rows of g with the lowest cost, in the order drawn
(ties broken by row), so a seeded run repeats.
"""

from __future__ import annotations

from typing import Callable

import torch

Cost = Callable[[torch.Tensor], torch.Tensor]


def descend(g: torch.Tensor, cost: Cost, steps: int, lr: float, output_map: Callable[[torch.Tensor], torch.Tensor]
            ) -> torch.Tensor:
    dtype = g.dtype
    with torch.enable_grad():  # also when called under torch.no_grad (a collector's policy)
        g = g.detach().clone().requires_grad_(True)
        opt = torch.optim.Adam([g], lr=lr)
        for _ in range(steps):
            opt.zero_grad()
            cost(g).sum().backward()
            opt.step()
    with torch.no_grad():
        return output_map(g).to(dtype)


@torch.no_grad()
def cheapest(g: torch.Tensor, cost: Cost, n: int) -> torch.Tensor:
    c = cost(g)
    keep = torch.sort(torch.argsort(c, stable=True)[:n]).values
    return g[keep]
