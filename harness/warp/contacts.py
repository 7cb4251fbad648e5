"""The arm's contacts of every world, reduced on the device after each physics step.

The CPU evaluator reads them from MuJoCo contact sensors (``harness.arm.contacts``); here
three kernels read ``mjw.Data.contact`` after each ``mjw.step`` (the contacts of the state
that step began at, as the sensors see them) with the same rule: a contact between a geom of
the arm and one of the world body, or between two arm geoms, is a collision; its depth is
max(0, -dist) and its force the normal force (for a pyramidal cone the sum of the pyramid's
edge forces, as ``mj_contactForce`` decodes it). Per world and since the last ``clear``:

    depth_m, force_n    the deepest penetration and the largest normal force
    steps               physics steps that began in contact
    self_contact        one of those contacts joined two arm links
    first               (geom1, geom2) of the deepest contact at the first such step, or (-1, -1)

and, since the last ``window()``, the deepest penetration, largest force and self-contact
(``window_*``: one planning step's, for the TorchRL env).
"""

from __future__ import annotations

import numpy as np

from harness.warp.sim import BatchSim, load

wp, _ = load()


@wp.kernel
def _per_contact(nacon: wp.array(dtype=int), geom: wp.array(dtype=wp.vec2i), dist: wp.array(dtype=float),
                 dim: wp.array(dtype=int), efc_address: wp.array2d(dtype=int), worldid: wp.array(dtype=int),
                 efc_force: wp.array2d(dtype=float), is_arm: wp.array(dtype=int), is_world: wp.array(dtype=int),
                 pyramidal: int, step_min: wp.array(dtype=float), step_hits: wp.array(dtype=int),
                 force_n: wp.array(dtype=float), self_contact: wp.array(dtype=int),
                 window_force_n: wp.array(dtype=float), window_self: wp.array(dtype=int)):
    c = wp.tid()
    if c >= nacon[0]:
        return
    g = geom[c]
    a1, a2 = is_arm[g[0]], is_arm[g[1]]
    hit_self = a1 != 0 and a2 != 0
    if not ((a1 != 0 and is_world[g[1]] != 0) or (a2 != 0 and is_world[g[0]] != 0) or hit_self):
        return
    w = worldid[c]
    wp.atomic_min(step_min, w, dist[c])
    wp.atomic_add(step_hits, w, 1)
    if hit_self:
        wp.atomic_max(self_contact, w, 1)
        wp.atomic_max(window_self, w, 1)
    adr = efc_address[c, 0]
    if adr >= 0:
        f = efc_force[w, adr]
        if pyramidal != 0 and dim[c] > 1:  # the rows of a pyramid need not be adjacent
            f = float(0.0)
            for j in range(2 * (dim[c] - 1)):
                f += efc_force[w, efc_address[c, j]]
        wp.atomic_max(force_n, w, f)
        wp.atomic_max(window_force_n, w, f)


@wp.kernel
def _deepest(nacon: wp.array(dtype=int), geom: wp.array(dtype=wp.vec2i), dist: wp.array(dtype=float),
             worldid: wp.array(dtype=int), is_arm: wp.array(dtype=int), is_world: wp.array(dtype=int),
             step_min: wp.array(dtype=float), step_hits: wp.array(dtype=int), first: wp.array(dtype=wp.vec2i),
             candidate: wp.array(dtype=int)):
    c = wp.tid()
    if c >= nacon[0]:
        return
    w = worldid[c]
    if step_hits[w] == 0 or first[w][0] >= 0 or dist[c] != step_min[w]:
        return
    g = geom[c]
    a1, a2 = is_arm[g[0]], is_arm[g[1]]
    if (a1 != 0 and is_world[g[1]] != 0) or (a2 != 0 and is_world[g[0]] != 0) or (a1 != 0 and a2 != 0):
        wp.atomic_min(candidate, w, c)  # the lowest-numbered of equally deep contacts


@wp.kernel
def _per_world(geom: wp.array(dtype=wp.vec2i), step_min: wp.array(dtype=float), step_hits: wp.array(dtype=int),
               candidate: wp.array(dtype=int), depth_m: wp.array(dtype=float), steps: wp.array(dtype=int),
               first: wp.array(dtype=wp.vec2i), window_depth_m: wp.array(dtype=float)):
    w = wp.tid()
    if step_hits[w] > 0:
        steps[w] += 1
        depth_m[w] = wp.max(depth_m[w], -wp.min(step_min[w], 0.0))
        window_depth_m[w] = wp.max(window_depth_m[w], -wp.min(step_min[w], 0.0))
        if first[w][0] < 0 and candidate[w] < 2147483647:
            first[w] = geom[candidate[w]]
    step_min[w] = 1.0e10
    step_hits[w] = 0
    candidate[w] = 2147483647


class ContactReducer:
    """Accumulates the arm contacts of ``sim``'s worlds; call it after each physics step."""

    def __init__(self, sim: BatchSim, is_arm: np.ndarray, is_world: np.ndarray):
        self.sim = sim
        n, dev = sim.n, sim.device
        self._is_arm = wp.array(np.asarray(is_arm, np.int32), dtype=int, device=dev)
        self._is_world = wp.array(np.asarray(is_world, np.int32), dtype=int, device=dev)
        self._pyramidal = int(sim.model.opt.cone == 0)
        self._step_min = wp.full(n, 1.0e10, dtype=float, device=dev)
        self._step_hits = wp.zeros(n, dtype=int, device=dev)
        self._candidate = wp.full(n, 2147483647, dtype=int, device=dev)
        self.depth_m = wp.zeros(n, dtype=float, device=dev)
        self.force_n = wp.zeros(n, dtype=float, device=dev)
        self.self_contact = wp.zeros(n, dtype=int, device=dev)
        self.steps = wp.zeros(n, dtype=int, device=dev)
        self.first = wp.full(n, wp.vec2i(-1, -1), dtype=wp.vec2i, device=dev)
        self.window_depth_m = wp.zeros(n, dtype=float, device=dev)
        self.window_force_n = wp.zeros(n, dtype=float, device=dev)
        self.window_self = wp.zeros(n, dtype=int, device=dev)

    def window(self) -> None:
        """Start a new window (one planning step)."""
        for a in (self.window_depth_m, self.window_force_n, self.window_self):
            a.zero_()

    def clear(self, worlds: np.ndarray | None = None) -> None:
        """Start counting again, in every world or in ``worlds``."""
        if worlds is None:
            for a in (self.depth_m, self.force_n, self.self_contact, self.steps):
                a.zero_()
            self.first.fill_(wp.vec2i(-1, -1))
            return
        for a in (self.depth_m, self.force_n, self.self_contact, self.steps, self.first):
            v = a.numpy()
            v[worlds] = -1 if a is self.first else 0
            a.assign(v)

    def __call__(self, sim: BatchSim) -> None:
        d, c = sim.wd, sim.wd.contact
        dev = sim.device
        wp.launch(_per_contact, dim=d.naconmax, device=dev,
                  inputs=[d.nacon, c.geom, c.dist, c.dim, c.efc_address, c.worldid, d.efc.force, self._is_arm,
                          self._is_world, self._pyramidal, self._step_min, self._step_hits, self.force_n,
                          self.self_contact, self.window_force_n, self.window_self])
        wp.launch(_deepest, dim=d.naconmax, device=dev,
                  inputs=[d.nacon, c.geom, c.dist, c.worldid, self._is_arm, self._is_world, self._step_min,
                          self._step_hits, self.first, self._candidate])
        wp.launch(_per_world, dim=sim.n, device=dev,
                  inputs=[c.geom, self._step_min, self._step_hits, self._candidate, self.depth_m, self.steps,
                          self.first, self.window_depth_m])

    def read(self) -> dict[str, np.ndarray]:
        return {"depth_m": self.depth_m.numpy().astype(float), "force_n": self.force_n.numpy().astype(float),
                "steps": self.steps.numpy().copy(), "self_contact": self.self_contact.numpy() > 0,
                "first": self.first.numpy().copy(), "window_depth_m": self.window_depth_m.numpy().astype(float),
                "window_force_n": self.window_force_n.numpy().astype(float),
                "window_self_contact": self.window_self.numpy() > 0}
