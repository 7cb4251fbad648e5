"""A TensorDict module as a plan-eval planner: the arm contract (``harness.contract``) in reverse.

``ModulePlanner(module)`` calls the module on one observation at a time, as a TensorDict with
the arm observation keys plus ``scene_id`` and ``problem_id``, and reads its ``action``: a (7,)
joint target, as every planner returns.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from harness.arm.execute import InvalidAction


class ModulePlanner:
    """A TensorDict module, called on one observation at a time, as a plan-eval planner.

    ``action_dim``, ``invalid`` and ``action_name`` say what the module's ``action`` must be, and
    what a wrong one raises; the navigation planner (``harness.nav.module_planner``) sets its own."""

    action_dim, invalid, action_name = 7, InvalidAction, "joint target"

    def __init__(self, module):
        self.module = module

    def reset(self, episode) -> None:
        self._ids = (episode.scene.scene_id, episode.problem.index)

    def act(self, obs: dict) -> np.ndarray:
        td = TensorDict({k: torch.as_tensor(np.asarray(v)) for k, v in obs.items()}, batch_size=[])
        td["step"] = td["step"].reshape(1)
        td["scene_id"], td["problem_id"] = torch.tensor(self._ids[0]), torch.tensor(self._ids[1])
        out = self.module(td)
        shape = (self.action_dim,)
        if out is None or "action" not in out.keys():
            raise self.invalid(f"the policy wrote no 'action' key (expected a {shape} {self.action_name})")
        a = out["action"].detach().cpu().double().numpy()
        if a.shape != shape:
            raise self.invalid(f"the policy's 'action' has shape {a.shape}, expected {shape}")
        return a
