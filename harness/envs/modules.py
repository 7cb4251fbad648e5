"""Policies as TensorDict modules, and TensorDict modules as policies.

``PlannerModule``   any planner (a registered name or a reset/act object) as a module for FrankaClutterEnv.
``NavPlannerModule`` any navigation planner (kind ``nav_planner``) as a module for NavEnv.
``GeneratorModule`` any grasp generator (a registered name or a generator object) as a module for GraspEnv.
``GraspFilePlayer`` plays a grasp file in GraspEnv: episode e gets row e.
``ModulePlanner``   any module that honours the arm contract, as a planner for plan-eval.
``grasp_policy``    a registered generator or ``module:factory`` -> a GraspEnv module.

Names resolve through ``harness.registry``; a factory returns a plain planner or generator
and these classes wrap it.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from harness import registry
from harness.arm.module_planner import ModulePlanner  # noqa: F401 - this module's API too
from harness.arm.planners import resolve_planner
from harness.contract import ARM_OBS_KEYS, NAV_OBS_KEYS, load_grasp_file
from harness.grasp.generators import object_seed
from harness.sim.hands import get_hand
from harness.sim.objects import resolve_object


def grasp_policy(spec: str, options: dict | None = None) -> TensorDictModuleBase:
    """A GraspEnv module from a registered generator name or ``module:factory``: the factory
    returns a TensorDict module (used as it is) or a generator (wrapped in ``GeneratorModule``)."""
    obj = registry.make("generator", spec, options)
    if isinstance(obj, TensorDictModuleBase):
        return obj
    if callable(getattr(obj, "generate", None)):
        return GeneratorModule(obj)
    raise registry.RegistryError(f"{spec!r} returned a {type(obj).__name__}: neither a TensorDict module nor a "
                                 "generator (hand, source, generate)")


def _require(td: TensorDict, keys, who: str) -> None:
    missing = [k for k in keys if k not in td.keys()]
    if missing:
        raise KeyError(f"{who}: the input has no key {missing[0]!r} (needs {list(keys)})")


class PlannerModule(TensorDictModuleBase):
    """Reads the arm observation keys and writes ``action``; batch-aware. Each sub-environment's
    episode gets its own copy of the planner, reset with the episode (``_episode``)."""

    obs_keys, action_dim = ARM_OBS_KEYS, 7

    def __init__(self, planner: str | object = "l2", scenes: str | Path | None = None, seed: int = 0,
                 options: dict | None = None):
        super().__init__()
        self.in_keys, self.out_keys = list(self.obs_keys) + ["scene_id", "problem_id"], ["action"]
        self._proto = self._resolve(planner, options) if isinstance(planner, str) else planner
        self.scenes, self.seed = scenes, seed
        self._planners: dict[int, object] = {}
        self._current: dict[int, tuple[int, int]] = {}
        self._episodes: dict[tuple[int, int], object] = {}

    @staticmethod
    def _resolve(planner: str, options: dict | None):
        return resolve_planner(planner, options)

    def _episode(self, sid: int, pid: int):
        from harness.arm.dataset import load_episodes
        from harness.arm.execute import Episode
        from harness.arm.problems import Problem
        from harness.arm.scene import make_scene

        key = (sid, pid)
        if key not in self._episodes:
            if self.scenes is not None:
                ep = load_episodes(self.scenes, sid, [pid])[0]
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
            obs = {k: flat[k][i].detach().cpu().numpy() for k in self.obs_keys}
            obs["step"] = obs["step"].reshape(())
            key = (int(flat["scene_id"][i]), int(flat["problem_id"][i]))
            if int(obs["step"]) == 0 or self._current.get(i) != key:
                self._planners[i] = copy.deepcopy(self._proto)
                self._planners[i].reset(self._episode(*key))
                self._current[i] = key
            actions.append(np.asarray(self._planners[i].act(obs), float))
        a = torch.as_tensor(np.stack(actions), dtype=torch.float64)
        td.set("action", a.reshape(*td.batch_size, self.action_dim))
        return td


class NavPlannerModule(PlannerModule):
    """``PlannerModule`` for NavEnv: its observation keys, a (B, 2) waypoint, a navigation planner
    (``scenes``: the env's nav-make dataset; None: the env's built-in scenes)."""

    obs_keys, action_dim = NAV_OBS_KEYS, 2

    @staticmethod
    def _resolve(planner: str, options: dict | None):
        from harness.nav.planners import resolve_nav_planner

        return resolve_nav_planner(planner, options)

    def _episode(self, sid: int, pid: int):
        if self.scenes is not None:
            from harness.nav.dataset import load_episodes

            return load_episodes(self.scenes, sid, [pid])[0]
        from harness.envs.nav_env import builtin_nav_episodes

        for ep in builtin_nav_episodes(seed=self.seed):
            if (ep.scene.scene_id, ep.problem.index) == (sid, pid):
                return ep
        raise KeyError(f"NavPlannerModule: no built-in episode {sid}/{pid}; give scenes=")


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


class GeneratorModule(TensorDictModuleBase):
    """A grasp generator (``harness.grasp.generators``) as a GraspEnv module.

    It reads ``cloud`` (the observation; a generator with ``generate_from_cloud`` samples
    from it), ``object`` (the object's name) and ``episode``, and writes ``action``, batched.
    The rows of one object in a batch are sampled together, from a generator seeded by
    (seed, the first episode of those rows), so the same batch of episodes gives the same
    grasps (a different batching of the same episodes may not). It samples for the
    generator's own hand at scale 1."""

    def __init__(self, generator: str | object, seed: int = 0, options: dict | None = None):
        super().__init__()
        self.generator = registry.make("generator", generator, options) if isinstance(generator, str) else generator
        self.seed = seed
        self.in_keys, self.out_keys = ["cloud", "object", "episode"], ["action"]

    def forward(self, td: TensorDict) -> TensorDict:
        names = td.get("object").tolist() if hasattr(td.get("object"), "tolist") else list(td.get("object"))
        if isinstance(names, str):
            names = [names]
        episodes = td["episode"].reshape(-1).tolist()
        clouds = td.get("cloud") if "cloud" in td.keys() else None
        if clouds is not None:
            if clouds.shape[-1] != 6:
                raise ValueError(f"td['cloud'] has shape {tuple(clouds.shape)}: the generators read points with "
                                 "normals, (..., N, 6)")
            clouds = clouds.reshape(len(names), -1, 6)
        out = np.zeros((len(names), get_hand(self.generator.hand).dim))
        for name in dict.fromkeys(names):
            rows = [i for i, n in enumerate(names) if n == name]
            seed = object_seed(self.seed, min(episodes[i] for i in rows))
            if clouds is not None and hasattr(self.generator, "generate_from_cloud"):
                obj = resolve_object(name) if getattr(self.generator, "penetration", "cloud") == "exact" else None
                out[rows] = self.generator.generate_from_cloud(clouds[rows[0]], len(rows), seed=seed, obj=obj)
            else:
                out[rows] = self.generator.generate(name, len(rows), seed=seed)
        td["action"] = torch.as_tensor(out).reshape(*td.batch_size, -1)
        return td
