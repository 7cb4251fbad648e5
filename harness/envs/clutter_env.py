"""``FrankaClutterEnv``: the clutter benchmark as a TorchRL environment.

One planning step per env step, executed by the same ``Executor`` that ``harness
plan-eval`` uses. Episodes run through a problem list in order: the test split of a
``clutter-make`` dataset, or, with no dataset, a few built-in scenes made on the spot.

Keys (batch dims B first):
    observation  cloud (B, 4096, 3) float32, q (B, 7), q_goal (B, 7), goal_pose (B, 7),
                 history (B, H, 7), step (B, 1) int64, scene_id (B,) int64,
                 problem_id (B,) int64   [pixels (B, H, W, 3) uint8 with from_pixels=True]
    action       action (B, 7) float64: the next joint target, inside the joint limits
    reward       (B, 1): -||q - q_goal||_2 after the step
    done         terminated when the goal is reached (||q - q_goal|| < success_tol), when MuJoCo reports
                 a bad state (status ``unstable``), or when the action is invalid (wrong shape,
                 non-finite, outside the joint limits: ``invalid`` True, reward 0, status
                 ``invalid`` as plan-eval records it); truncated at max_steps. A finished
                 episode is not stepped further until it is reset; the other sub-environments
                 go on. Only a missing ``action`` key raises.
    info         collision (B, 1) bool: the arm touched the table, an obstacle or itself
                 at some physics step of this step (harness.arm.contacts); penetration_mm
                 (B, 1): the deepest penetration
Joint-valued keys are float64, so a module sees exactly what the direct evaluator's
planner sees.

``backend="warp"`` runs sub-environment i as world i of a MuJoCo Warp batch of its episode's
scene (``harness.warp.execute``), on the env's ``device`` (``cuda``, or ``cpu`` for checks): one
batch per scene that sub-environments are in, each stepping all its running worlds at once. The
specs are the same; ``from_pixels`` needs the CPU backend.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from harness.arm.dataset import load_episodes, scene_ids
from harness.arm.execute import Episode, ExecConfig, Executor, InvalidAction, check_action
from harness.arm.problems import make_problems
from harness.arm.scene import N_CLOUD, ArmModel, make_scene
from harness.envs.grasp_env import done_spec, warp_config
from harness.envs.pixels import RendererCache
from harness.sim.franka import arm_joint_limits

F64 = torch.float64


def joint_error(q: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
    """||q - q_goal||_2 over the last axis: the reward is its negative (also in ``harness.envs.dm``)."""
    return np.sqrt(((np.asarray(q) - np.asarray(q_goal)) ** 2).sum(axis=-1))


def builtin_episodes(n_scenes: int = 3, per_scene: int = 3, seed: int = 0) -> list[Episode]:
    """A few scenes of the generator with IK-solved problems, for an env built with no data
    (solved once per process: the IK takes seconds, and the same seed gives the same episodes)."""
    return list(_builtin_episodes(n_scenes, per_scene, seed))


@lru_cache(maxsize=4)
def _builtin_episodes(n_scenes: int, per_scene: int, seed: int) -> tuple[Episode, ...]:
    out = []
    for sid in range(n_scenes):
        scene = make_scene(sid, seed)
        problems, _ = make_problems(ArmModel.build(scene), per_scene, np.random.default_rng([seed, sid, 1]))
        cloud = scene.point_cloud()
        out += [Episode(scene, p, cloud) for p in problems]
    return tuple(out)


def dataset_episodes(root: str | Path, split: str = "test", problems_per_scene: int | None = None) -> list[Episode]:
    return [e for sid in scene_ids(root, split) for e in load_episodes(root, sid)[:problems_per_scene]]


class FrankaClutterEnv(EnvBase):
    def __init__(self, scenes: str | Path | None = None, split: str = "test", problems_per_scene: int | None = None,
                 config: ExecConfig = ExecConfig(), batch_size=(), from_pixels: bool = False,
                 pixels_shape: tuple[int, int] = (240, 320), camera: str = "corner", seed: int | None = 0,
                 device="cpu", backend: str = "mujoco"):
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        self.config = config
        self.warp = warp_config(backend, self.device)
        if self.warp is not None and from_pixels:
            raise ValueError("FrankaClutterEnv: from_pixels needs backend='mujoco' (the Warp worlds are not rendered)")
        self._batches: dict[int, object] = {}  # scene id -> its Warp batch, one world per sub-environment
        self._wmodels: dict[int, object] = {}
        self.episodes = (dataset_episodes(scenes, split, problems_per_scene) if scenes is not None
                         else builtin_episodes(seed=0))
        if not self.episodes:
            raise ValueError("FrankaClutterEnv has no problems to run")
        self.from_pixels, self.pixels_shape, self.camera = from_pixels, pixels_shape, camera
        self._arms: dict[int, ArmModel] = {}
        self._renderers = RendererCache(pixels_shape[1], pixels_shape[0])
        B, H = self.batch_size, config.history
        lim = torch.as_tensor(arm_joint_limits(), dtype=F64)
        obs = {
            "cloud": Unbounded(shape=(*B, N_CLOUD, 3), dtype=torch.float32),
            "q": Unbounded(shape=(*B, 7), dtype=F64),
            "q_goal": Unbounded(shape=(*B, 7), dtype=F64),
            "goal_pose": Unbounded(shape=(*B, 7), dtype=F64),
            "history": Unbounded(shape=(*B, H, 7), dtype=F64),
            "step": Unbounded(shape=(*B, 1), dtype=torch.int64),
            "scene_id": Unbounded(shape=B, dtype=torch.int64),
            "problem_id": Unbounded(shape=B, dtype=torch.int64),
            "collision": Unbounded(shape=(*B, 1), dtype=torch.bool),
            "penetration_mm": Unbounded(shape=(*B, 1), dtype=torch.float32),
            "invalid": Unbounded(shape=(*B, 1), dtype=torch.bool),
        }
        if from_pixels:
            obs["pixels"] = Bounded(0, 255, shape=(*B, *pixels_shape, 3), dtype=torch.uint8)
        self.observation_spec = Composite(obs, shape=B)
        self.action_spec = Bounded(lim[:, 0].expand(*B, 7), lim[:, 1].expand(*B, 7), shape=(*B, 7), dtype=F64)
        self.reward_spec = Unbounded(shape=(*B, 1), dtype=F64)
        self.done_spec = done_spec(B)
        n = int(np.prod(B)) if len(B) else 1
        self._execs: list = [None] * n  # an Executor, or on Warp a _World of its scene's batch
        self._eps: list[Episode | None] = [None] * n
        self._last_pen = np.zeros(n)
        self._last_hit = np.zeros(n, bool)
        self._targets = np.zeros((n, 7))  # on Warp: this step's target of each sub-environment
        self._set_seed(seed)

    @property
    def n_envs(self) -> int:
        return len(self._execs)

    def _set_seed(self, seed: int | None):
        self._next = 0 if seed is None else int(seed) * self.n_envs
        return seed

    def _arm(self, episode: Episode) -> ArmModel:
        sid = episode.scene.scene_id
        if sid not in self._arms:
            self._arms[sid] = ArmModel.build(episode.scene)
        return self._arms[sid]

    def _obs(self) -> TensorDict:
        B = self.batch_size
        rows = []
        for ex, ep in zip(self._execs, self._eps):
            o = ex.observation()
            rows.append(o)
        stack = lambda k, dt: torch.as_tensor(np.stack([r[k] for r in rows]), dtype=dt)  # noqa: E731
        out = {
            "cloud": stack("cloud", torch.float32).reshape(*B, N_CLOUD, 3),
            "q": stack("q", F64).reshape(*B, 7),
            "q_goal": stack("q_goal", F64).reshape(*B, 7),
            "goal_pose": stack("goal_pose", F64).reshape(*B, 7),
            "history": stack("history", F64).reshape(*B, self.config.history, 7),
            "step": stack("step", torch.int64).reshape(*B, 1),
            "scene_id": torch.tensor([e.scene.scene_id for e in self._eps]).reshape(B),
            "problem_id": torch.tensor([e.problem.index for e in self._eps]).reshape(B),
            "collision": torch.as_tensor(self._last_hit.copy()).reshape(*B, 1),
            "penetration_mm": torch.as_tensor(self._last_pen * 1000, dtype=torch.float32).reshape(*B, 1),
            "invalid": torch.as_tensor([ex.status == "invalid" for ex in self._execs]).reshape(*B, 1),
        }
        if self.from_pixels:
            out["pixels"] = torch.from_numpy(np.stack([self._render(i) for i in range(self.n_envs)])).reshape(
                *B, *self.pixels_shape, 3)
        return TensorDict(out, batch_size=B, device=self.device)

    def _render(self, i: int) -> np.ndarray:
        from harness.sim.render import ARM_CAMERAS, camera

        ex, ep = self._execs[i], self._eps[i]
        return self._renderers.get(ex.arm.model).render(
            ex.data, camera(ARM_CAMERAS[self.camera]),
            spheres=[(ep.problem.goal_pose[:3], 0.02, (0.1, 0.9, 0.2, 0.8))], text=[f"step {ex.steps}"])

    def close(self, *, raise_if_closed: bool = True) -> None:
        self._renderers.close()
        super().close(raise_if_closed=raise_if_closed)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(-1).cpu().numpy()
        starts: dict[int, list] = {}  # on Warp: the worlds to start, by scene
        for i in range(self.n_envs):
            if mask is not None and not mask[i] and self._execs[i] is not None:
                continue
            ep = self.episodes[self._next % len(self.episodes)]
            self._next += 1
            if self.warp is None:
                ex = Executor(self._arm(ep), self.config)
                ex.start(ep)
            else:
                if self._execs[i] is not None:
                    self._execs[i].leave()
                ex = _World(self._batch(ep), i)
                starts.setdefault(ep.scene.scene_id, []).append((i, ep))
            self._execs[i], self._eps[i] = ex, ep
            self._last_pen[i], self._last_hit[i] = 0.0, False
        for sid, pairs in starts.items():  # one start per batch, whatever the number of worlds
            self._batches[sid].start_worlds(np.array([i for i, _ in pairs]), [ep for _, ep in pairs])
        used = {id(getattr(e, "batch", None)) for e in self._execs}
        for sid in [s for s, b in self._batches.items() if id(b) not in used]:
            del self._batches[sid]  # no sub-environment is in that scene now: free its worlds
        return self._obs()

    def _step(self, tensordict: TensorDict) -> TensorDict:
        if "action" not in tensordict.keys():
            raise KeyError("FrankaClutterEnv: the policy wrote no 'action' key (expected a (7,) joint target)")
        a = tensordict["action"].detach().cpu().double().numpy()
        rows: list = [None] * self.n_envs
        if a.shape == (*self.batch_size, 7):
            rows = list(a.reshape(self.n_envs, 7))
        shape_error = f"'action' has shape {tuple(a.shape)}, expected {(*self.batch_size, 7)}"
        lim = arm_joint_limits()
        for i, ex in enumerate(self._execs):
            self._last_pen[i], self._last_hit[i] = 0.0, False
            if ex.status != "running":  # a finished episode waits for its reset
                continue
            try:
                if rows[i] is None:
                    raise InvalidAction(shape_error)
                target = check_action(rows[i], lim, self.config.limit_tol)
            except InvalidAction as e:  # this episode ends; the others, and a collector, go on
                ex.invalidate(f"action of env {i}: {e}")
                continue
            if self.warp is not None:
                self._targets[i] = target  # stepped below, with the rest of its scene's worlds
                continue
            got = ex.advance(target)
            self._last_pen[i], self._last_hit[i] = got.depth_m, got.steps > 0
        for batch in self._batches.values():
            if batch.running().any():
                got = batch.advance(self._targets)  # each batch reads the rows of its running worlds
                for i in np.flatnonzero(got["live"]):  # world i of this batch is sub-environment i's
                    self._last_pen[i], self._last_hit[i] = got["depth_m"][i], bool(got["collision"][i])
        out = self._obs()
        B = self.batch_size
        err = joint_error(out["q"].numpy(), out["q_goal"].numpy())  # the observed joints
        status = [ex.status for ex in self._execs]
        invalid = np.array([s == "invalid" for s in status])
        ended = np.array([s in ("reached", "unstable", "invalid") for s in status])  # the sim cannot go on
        trunc = np.array([s == "timeout" for s in status])  # the step limit
        out["reward"] = torch.as_tensor(np.where(invalid, 0.0, -err), dtype=F64).reshape(*B, 1)
        out["invalid"] = torch.as_tensor(invalid).reshape(*B, 1)
        out["terminated"] = torch.as_tensor(ended).reshape(*B, 1)
        out["truncated"] = torch.as_tensor(trunc).reshape(*B, 1)
        out["done"] = out["terminated"] | out["truncated"]
        return out

    def result(self, i: int = 0) -> dict:
        """The evaluator's row for env ``i``'s current episode."""
        return self._execs[i].result()

    def _batch(self, episode: Episode):
        from harness.warp.execute import BatchExecutor

        from harness.warp.sim import put_model

        sid = episode.scene.scene_id
        if sid not in self._batches:
            if sid not in self._wmodels:  # the scene's model on the device, kept for a return to it
                self._wmodels[sid] = put_model(self._arm(episode).model, self.warp)
            self._batches[sid] = BatchExecutor(self._arm(episode), self.n_envs, self.config, self.warp,
                                               wmodel=self._wmodels[sid])
        return self._batches[sid]


class _World:
    """Sub-environment ``w`` as world ``w`` of a ``BatchExecutor``: the ``Executor`` calls the env makes."""

    def __init__(self, batch, w: int):
        self.batch, self.w = batch, w

    @property
    def status(self) -> str:
        return self.batch.status[self.w]

    @property
    def steps(self) -> int:
        return int(self.batch.steps[self.w])

    def observation(self) -> dict[str, np.ndarray]:
        return self.batch.observation(self.w)

    def invalidate(self, error: str) -> None:
        self.batch.invalidate(self.w, error)

    def leave(self) -> None:
        """This sub-environment moves on: its world here stops counting."""
        self.batch.status[self.w] = "idle"

    def result(self) -> dict:
        return self.batch.result(self.w)
