"""``NavEnv``: the navigation benchmark as a TorchRL environment.

One planning step per env step, executed by the same ``NavExecutor`` that ``harness nav-eval``
uses. Episodes run through a problem list in order: a split of a ``nav-make`` dataset, or,
with no dataset, a few built-in scenes made on the spot.

Keys (batch dims B first):
    observation  cloud (B, 32768, 3) float32, position (B, 2), target (B, 2), history (B, H, 2),
                 step (B, 1) int64, scene_id (B,) int64, problem_id (B,) int64
                 [pixels (B, H, W, 3) uint8 with from_pixels=True: camera ``top`` (straight down)
                 or ``perspective`` (behind and above the robot, looking at the target)]
    action       action (B, 2) float64: the next waypoint, at most 0.08 m from ``position``
    reward       (B, 1): minus the distance to the target after the step
    done         terminated when the target is reached (within success_tol_m), when MuJoCo reports a
                 bad state, or when the action is invalid (wrong shape, non-finite, too far:
                 ``invalid`` True, reward 0, status ``invalid`` as nav-eval records it); truncated at
                 max_steps. A finished episode waits for its reset; the others go on.
    info         collision (B, 1) bool: the robot touched a wall or furniture at some physics step
                 of this step; penetration_mm (B, 1): the deepest penetration so far
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from harness.envs.grasp_env import done_spec
from harness.envs.pixels import RendererCache
from harness.nav.dataset import load_episodes, scene_ids
from harness.nav.execute import InvalidWaypoint, NavConfig, NavEpisode, NavExecutor, check_waypoint
from harness.nav.robot import NavModel

F64 = torch.float64
NAV_CAMERAS = ("top", "perspective")


def builtin_nav_episodes(n_scenes: int = 2, per_scene: int = 3, seed: int = 0) -> list[NavEpisode]:
    """A few generated scenes with expert-solved problems, for an env built with no data."""
    return list(_builtin(n_scenes, per_scene, seed))


@lru_cache(maxsize=4)
def _builtin(n_scenes: int, per_scene: int, seed: int) -> tuple[NavEpisode, ...]:
    from harness.nav.expert import GridGraph, make_problems
    from harness.nav.floorplan import make_scene
    from harness.nav.occupancy import Occupancy

    out = []
    for sid in range(n_scenes):
        scene = make_scene(sid, seed)
        problems, paths, _ = make_problems(GridGraph(Occupancy.of(scene)), per_scene,
                                           np.random.default_rng([seed, sid, 1]))
        cloud = scene.point_cloud()
        out += [NavEpisode(scene, p, cloud, path) for p, path in zip(problems, paths)]
    return tuple(out)


class NavEnv(EnvBase):
    def __init__(self, scenes: str | Path | None = None, split: str = "test", problems_per_scene: int | None = None,
                 config: NavConfig = NavConfig(), batch_size=(), from_pixels: bool = False,
                 pixels_shape: tuple[int, int] = (240, 320), camera: str = "top", seed: int | None = 0,
                 device="cpu"):
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        if camera not in NAV_CAMERAS:
            raise ValueError(f"NavEnv camera {camera!r}: use {' or '.join(NAV_CAMERAS)}")
        self.config = config
        self.episodes = ([e for sid in scene_ids(scenes, split) for e in load_episodes(scenes, sid)[:problems_per_scene]]
                         if scenes is not None else builtin_nav_episodes())
        if not self.episodes:
            raise ValueError("NavEnv has no problems to run")
        self.from_pixels, self.pixels_shape, self.camera = from_pixels, pixels_shape, camera
        self._models: dict[int, NavModel] = {}
        self._renderers = RendererCache(pixels_shape[1], pixels_shape[0])
        B, H = self.batch_size, config.history
        n_cloud = len(self.episodes[0].cloud)
        if any(len(e.cloud) != n_cloud for e in self.episodes):
            raise ValueError("NavEnv: every scene's cloud must have the same number of points")
        self.n_cloud = n_cloud
        obs = {
            "cloud": Unbounded(shape=(*B, n_cloud, 3), dtype=torch.float32),
            "position": Unbounded(shape=(*B, 2), dtype=F64),
            "target": Unbounded(shape=(*B, 2), dtype=F64),
            "history": Unbounded(shape=(*B, H, 2), dtype=F64),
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
        self.action_spec = Unbounded(shape=(*B, 2), dtype=F64)  # its bound moves with the robot: checked per step
        self.reward_spec = Unbounded(shape=(*B, 1), dtype=F64)
        self.done_spec = done_spec(B)
        n = int(np.prod(B)) if len(B) else 1
        self._execs: list[NavExecutor | None] = [None] * n
        self._eps: list[NavEpisode | None] = [None] * n
        self._last_hit = np.zeros(n, bool)
        self._set_seed(seed)

    @property
    def n_envs(self) -> int:
        return len(self._execs)

    def _set_seed(self, seed: int | None):
        self._next = 0 if seed is None else int(seed) * self.n_envs
        return seed

    def _model(self, episode: NavEpisode) -> NavModel:
        sid = episode.scene.scene_id
        if sid not in self._models:
            self._models[sid] = NavModel.build(episode.scene, self.config.physics_steps)
        return self._models[sid]

    def _obs(self) -> TensorDict:
        B = self.batch_size
        rows = [ex.observation() for ex in self._execs]
        stack = lambda k, dt: torch.as_tensor(np.stack([r[k] for r in rows]), dtype=dt)  # noqa: E731
        out = {
            "cloud": stack("cloud", torch.float32).reshape(*B, self.n_cloud, 3),
            "position": stack("position", F64).reshape(*B, 2),
            "target": stack("target", F64).reshape(*B, 2),
            "history": stack("history", F64).reshape(*B, self.config.history, 2),
            "step": stack("step", torch.int64).reshape(*B, 1),
            "scene_id": torch.tensor([e.scene.scene_id for e in self._eps]).reshape(B),
            "problem_id": torch.tensor([e.problem.index for e in self._eps]).reshape(B),
            "collision": torch.as_tensor(self._last_hit.copy()).reshape(*B, 1),
            "penetration_mm": torch.as_tensor([ex.deepest_m * 1000 for ex in self._execs],
                                              dtype=torch.float32).reshape(*B, 1),
            "invalid": torch.as_tensor([ex.status == "invalid" for ex in self._execs]).reshape(*B, 1),
        }
        if self.from_pixels:
            out["pixels"] = torch.from_numpy(np.stack([self._render(i) for i in range(self.n_envs)])).reshape(
                *B, *self.pixels_shape, 3)
        return TensorDict(out, batch_size=B, device=self.device)

    def _render(self, i: int) -> np.ndarray:
        return render_nav(self._renderers.get(self._execs[i].nav.model), self._execs[i], self.camera)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self._renderers.close()
        super().close(raise_if_closed=raise_if_closed)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(-1).cpu().numpy()
        for i in range(self.n_envs):
            if mask is not None and not mask[i] and self._execs[i] is not None:
                continue
            ep = self.episodes[self._next % len(self.episodes)]
            self._next += 1
            nav = self._model(ep)
            if self._execs[i] is None or self._execs[i].nav is not nav:
                self._execs[i] = NavExecutor(nav, self.config)
            self._execs[i].start(ep)
            self._eps[i] = ep
            self._last_hit[i] = False
        return self._obs()

    def _step(self, tensordict: TensorDict) -> TensorDict:
        if "action" not in tensordict.keys():
            raise KeyError("NavEnv: the policy wrote no 'action' key (expected a (2,) waypoint)")
        a = tensordict["action"].detach().cpu().double().numpy()
        rows: list = [None] * self.n_envs
        if a.shape == (*self.batch_size, 2):
            rows = list(a.reshape(self.n_envs, 2))
        for i, ex in enumerate(self._execs):
            self._last_hit[i] = False
            if ex.status != "running":
                continue
            try:
                if rows[i] is None:
                    raise InvalidWaypoint(f"'action' has shape {tuple(a.shape)}, expected {(*self.batch_size, 2)}")
                waypoint = check_waypoint(rows[i], ex.position(), self.config)
            except InvalidWaypoint as e:
                ex.invalidate(f"action of env {i}: {e}")
                continue
            self._last_hit[i] = ex.advance(waypoint) > 0
        out = self._obs()
        B = self.batch_size
        dist = np.hypot(*(out["position"].numpy() - out["target"].numpy()).reshape(-1, 2).T)
        status = [ex.status for ex in self._execs]
        invalid = np.array([s == "invalid" for s in status])
        out["reward"] = torch.as_tensor(np.where(invalid, 0.0, -dist), dtype=F64).reshape(*B, 1)
        out["terminated"] = torch.as_tensor([s in ("reached", "unstable", "invalid") for s in status]).reshape(*B, 1)
        out["truncated"] = torch.as_tensor([s == "timeout" for s in status]).reshape(*B, 1)
        out["done"] = out["terminated"] | out["truncated"]
        return out

    def result(self, i: int = 0) -> dict:
        """The evaluator's row for env ``i``'s current episode."""
        return self._execs[i].result()


def render_nav(renderer, ex: NavExecutor, camera: str) -> np.ndarray:
    """One frame of ``ex``'s episode: the target as a green ball, the path so far as red ones."""
    import mujoco

    w, d = ex.episode.scene.size_m
    target = np.asarray(ex.episode.problem.target_m)
    cam = mujoco.MjvCamera()
    if camera == "top":
        cam.lookat[:] = (w / 2, d / 2, 0.0)
        cam.azimuth, cam.elevation, cam.distance = 90.0, -89.9, 1.25 * max(w, d) + 1.0
    else:
        pos = ex.position()
        heading = np.degrees(np.arctan2(*(target - pos)[::-1])) if np.hypot(*(target - pos)) > 1e-6 else 0.0
        cam.lookat[:] = (*pos, 0.3)
        cam.azimuth, cam.elevation, cam.distance = heading, -60.0, 4.5  # above the 2.5 m walls
    trail = [((*p, 0.05), 0.03, (0.9, 0.2, 0.2, 0.7)) for p in ex.history[-8:]]
    return renderer.render(ex.data, cam, spheres=[((*target, 0.1), 0.08, (0.1, 0.9, 0.2, 0.8)), *trail],
                           text=[f"step {ex.steps}"])
