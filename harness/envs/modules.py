"""Policies as TensorDict modules, and TensorDict modules as policies.

``PlannerModule``   a built-in arm planner (l2, ompl, replay) as a module for FrankaClutterEnv.
``GraspFilePlayer`` plays a grasp file in GraspEnv: episode e gets row e.
``ModulePlanner``   any module that honours the arm contract, as a planner for plan-eval.
``load_factory``    ``module:factory`` -> the object the factory returns.
"""

from __future__ import annotations

import copy
import importlib
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from harness.arm.execute import InvalidAction
from harness.contract import ARM_OBS_KEYS, load_grasp_file


def load_factory(spec: str):
    if ":" not in spec:
        raise ValueError(f"--policy {spec!r}: expected module:factory")
    mod, fn = spec.split(":", 1)
    try:
        return getattr(importlib.import_module(mod), fn)()
    except (ImportError, AttributeError) as e:
        raise ValueError(f"cannot load {spec!r}: {e}") from None


def _require(td: TensorDict, keys, who: str) -> None:
    missing = [k for k in keys if k not in td.keys()]
    if missing:
        raise KeyError(f"{who}: the input has no key {missing[0]!r} (needs {list(keys)})")


class PlannerModule(TensorDictModuleBase):
    """Reads the arm observation keys and writes ``action``; batch-aware."""

    def __init__(self, planner: str | object = "l2", scenes: str | Path | None = None, seed: int = 0):
        super().__init__()
        from harness.arm.planners import make_planner

        self.in_keys, self.out_keys = list(ARM_OBS_KEYS) + ["scene_id", "problem_id"], ["action"]
        self._proto = make_planner(planner) if isinstance(planner, str) else planner
        self.scenes, self.seed = scenes, seed
        self._planners: dict[int, object] = {}
        self._current: dict[int, tuple[int, int]] = {}
        self._episodes: dict[tuple[int, int], object] = {}

    def _episode(self, sid: int, pid: int):
        from harness.arm.dataset import load_problems, load_scene, load_trajectories
        from harness.arm.execute import Episode
        from harness.arm.problems import Problem
        from harness.arm.scene import make_scene

        key = (sid, pid)
        if key not in self._episodes:
            if self.scenes is not None:
                scene, cloud = load_scene(self.scenes, sid)
                paths = load_trajectories(self.scenes, sid)
                ep = Episode(scene, load_problems(self.scenes, sid)[pid], cloud, paths[pid] if pid < len(paths) else None)
            else:  # the env's built-in scenes; the problem itself comes in the observation
                scene = make_scene(sid, self.seed)
                ep = Episode(scene, Problem(sid, pid, np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7)), None)
            self._episodes[key] = ep
        return self._episodes[key]

    def forward(self, td: TensorDict) -> TensorDict:
        _require(td, self.in_keys, type(self).__name__)
        flat = td.reshape(-1) if td.batch_dims else td.unsqueeze(0)
        actions = []
        for i in range(flat.shape[0]):
            obs = {k: flat[k][i].detach().cpu().numpy() for k in ARM_OBS_KEYS}
            obs["step"] = obs["step"].reshape(())
            key = (int(flat["scene_id"][i]), int(flat["problem_id"][i]))
            if int(obs["step"]) == 0 or self._current.get(i) != key:
                self._planners[i] = copy.deepcopy(self._proto)
                self._planners[i].reset(self._episode(*key))
                self._current[i] = key
            actions.append(np.asarray(self._planners[i].act(obs), float))
        a = torch.as_tensor(np.stack(actions), dtype=torch.float64)
        td.set("action", a.reshape(*td.batch_size, 7))
        return td


class GraspFilePlayer(TensorDictModuleBase):
    """Reads ``episode`` and writes that row of a grasp file as ``action``.

    Row k is meant for episode k of a ``GraspEnv(objects=player.episode_objects)``.
    Given ``env_objects`` (that env's ``objects``), it also reads ``object_id`` and
    refuses a row whose object is not the one the env presents."""

    def __init__(self, path: str | Path, env_objects: list[str] | None = None):
        super().__init__()
        gf = load_grasp_file(path)
        self.episode_objects = gf.objects
        self.env_objects = None if env_objects is None else list(env_objects)
        self.in_keys = ["episode"] + (["object_id"] if env_objects is not None else [])
        self.out_keys = ["action"]
        self.qpos = torch.as_tensor(np.stack(gf.qpos), dtype=torch.float64)

    def forward(self, td: TensorDict) -> TensorDict:
        _require(td, self.in_keys, type(self).__name__)
        idx = td["episode"].long() % len(self.qpos)
        if self.env_objects is not None:
            for i, o in zip(idx.reshape(-1).tolist(), td["object_id"].reshape(-1).tolist()):
                if self.episode_objects[i] != self.env_objects[o]:
                    raise ValueError(f"GraspFilePlayer: row {i} is a grasp of {self.episode_objects[i]!r}, "
                                     f"but the env presents {self.env_objects[o]!r}")
        td.set("action", self.qpos[idx])
        return td


class ModulePlanner:
    """A TensorDict module, called on one observation at a time, as a plan-eval planner."""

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
            raise InvalidAction("the policy wrote no 'action' key (expected a (7,) joint target)")
        a = out["action"].detach().cpu().double().numpy()
        if a.shape != (7,):
            raise InvalidAction(f"the policy's 'action' has shape {a.shape}, expected (7,)")
        return a
