"""One off-screen renderer per model, kept for an environment's life and closed with it."""

from __future__ import annotations

from harness.sim.render import Renderer


class RendererCache:
    def __init__(self, width: int, height: int):
        self.width, self.height = width, height
        self._by_model: dict[int, tuple[object, Renderer]] = {}

    def get(self, model) -> Renderer:
        hit = self._by_model.get(id(model))
        if hit is None or hit[0] is not model:
            hit = self._by_model[id(model)] = (model, Renderer(model, self.width, self.height))
        return hit[1]

    def close(self) -> None:
        for _, r in self._by_model.values():
            r.close()
        self._by_model.clear()
