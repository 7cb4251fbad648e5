"""A TensorDict module as a nav-eval planner: the navigation contract (``harness.contract``) in reverse.

``NavModulePlanner(module)`` calls the module on one observation at a time, as a TensorDict with
the navigation observation keys plus ``scene_id`` and ``problem_id``, and reads its ``action``: a
(2,) waypoint, as every navigation planner returns.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from harness.nav.execute import InvalidWaypoint


class NavModulePlanner:
    def __init__(self, module):
        self.module = module

    def reset(self, episode) -> None:
        self._ids = (episode.scene.scene_id, episode.problem.index)

    def act(self, obs: dict) -> np.ndarray:
        td = TensorDict({k: torch.as_tensor(np.asarray(v)) for k, v in obs.items()}, batch_size=[])
        td["step"] = td["step"].reshape(1)
        td["scene_id"], td["problem_id"] = torch.tensor(self._ids[0]), torch.tensor(self._ids[1])
        out = self.module(td)
        if out is None or "action" not in out.keys():
            raise InvalidWaypoint("the policy wrote no 'action' key (expected a (2,) waypoint)")
        a = out["action"].detach().cpu().double().numpy()
        if a.shape != (2,):
            raise InvalidWaypoint(f"the policy's 'action' has shape {a.shape}, expected (2,)")
        return a
