"""``GraspEnv``: the grasp benchmark as a one-step TorchRL environment.

Each episode presents one object; the policy answers with one grasp; the step runs the
push protocol through the same ``evaluate_grasp`` that ``harness grasp-eval`` uses.

Keys (batch dims B first):
    observation  cloud (B, N, 6) float32   surface points and outward normals, object frame
                 object_id (B,) int64       index into ``env.objects``
                 episode (B,) int64         global episode index (k * prod(B) + b)
                 hand                       the hand's name (non-tensor)
                 object                     the object's name or mesh path (non-tensor)
                 [pixels (B, H, W, 3) uint8 with from_pixels=True]
    action       action (B, 9 + J) float64  the grasp vector of ``harness.contract``
    reward       (B, 1): 1 for success, 0 otherwise; every step ends its episode
    info         penetration_mm (B, 1), displacement_mm (B, 6) in DIRECTIONS order (NaN
                 where the row has none: an invalid grasp), status (B,) int64, a code of ``STATUS``

``backend="warp"`` scores a step's grasps as MuJoCo Warp worlds, those of one object in one
batch (``harness.warp.push_test``), on the env's ``device`` (``cuda``, or ``cpu`` for checks);
the specs are the same.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
from tensordict import NonTensorData, NonTensorStack, TensorDict
from torchrl.data import Bounded, Categorical, Composite, NonTensor, Unbounded
from torchrl.envs import EnvBase

from harness.contract import validate_grasp
from harness.envs.pixels import RendererCache
from harness.grasp.evaluate import evaluate_grasp
from harness.grasp.protocol import DEFAULT, DIRECTIONS, PushProtocol, get_protocol
from harness.sim.hands import get_hand
from harness.sim.objects import object_names, resolve_object
from harness.sim.scene import scene_for

STATUS = {"pending": 0, "success": 1, "fail": 2, "invalid": 3, "unstable": 4}


def warp_config(backend: str, device: torch.device):
    """``backend="warp"``: the ``WarpConfig`` of an env on ``device``; ``"mujoco"``: None."""
    if backend not in ("mujoco", "warp"):
        raise ValueError(f"backend must be 'mujoco' or 'warp', not {backend!r}")
    if backend == "mujoco":
        return None
    from harness.warp.sim import WarpConfig

    config = WarpConfig(device=str(torch.device(device)) if device is not None else "cpu")
    config.check()
    return config


def done_spec(B: torch.Size) -> Composite:
    flag = lambda: Categorical(2, shape=(*B, 1), dtype=torch.bool)  # noqa: E731
    return Composite(done=flag(), terminated=flag(), truncated=flag(), shape=B)


class GraspEnv(EnvBase):
    def __init__(self, objects: str | list[str] = "test", hand: str = "shadow",
                 protocol: str | PushProtocol = DEFAULT, n_points: int = 2048,
                 batch_size=(), from_pixels: bool = False, pixels_shape: tuple[int, int] = (240, 320),
                 camera: str = "corner", seed: int | None = 0, device="cpu", backend: str = "mujoco"):
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        self.warp = warp_config(backend, self.device)
        self._scorer = None  # on Warp: a harness.warp.push_test.BatchScorer, made at the first step
        self.episode_objects = list(object_names(objects)) if isinstance(objects, str) else list(objects)
        if not self.episode_objects:
            raise ValueError("GraspEnv needs at least one object")
        self.objects = sorted(set(self.episode_objects), key=self.episode_objects.index)
        self.hand = get_hand(hand)
        self.protocol = get_protocol(protocol) if isinstance(protocol, str) else protocol
        self.from_pixels, self.pixels_shape, self.camera = from_pixels, pixels_shape, camera
        self._renderers = RendererCache(pixels_shape[1], pixels_shape[0])
        clouds = []
        for name in self.objects:
            p, n = resolve_object(name).point_cloud(n_points, seed=0)
            clouds.append(np.concatenate([p, n], axis=1).astype(np.float32))
        self._clouds = torch.from_numpy(np.stack(clouds))
        B = self.batch_size
        obs = {
            "cloud": Unbounded(shape=(*B, n_points, 6), dtype=torch.float32),
            "object_id": Categorical(len(self.objects), shape=B, dtype=torch.int64),
            "episode": Unbounded(shape=B, dtype=torch.int64),
            "hand": NonTensor(shape=B, example_data=self.hand.name),
            "object": NonTensor(shape=B, example_data=self.objects[0]),
            "penetration_mm": Unbounded(shape=(*B, 1), dtype=torch.float32),
            "displacement_mm": Unbounded(shape=(*B, len(DIRECTIONS)), dtype=torch.float32),
            "status": Categorical(len(STATUS), shape=B, dtype=torch.int64),
        }
        if from_pixels:
            obs["pixels"] = Bounded(0, 255, shape=(*B, *pixels_shape, 3), dtype=torch.uint8)
        self.observation_spec = Composite(obs, shape=B)
        self.action_spec = Unbounded(shape=(*B, self.hand.dim), dtype=torch.float64)
        self.reward_spec = Unbounded(shape=(*B, 1), dtype=torch.float32)
        self.done_spec = done_spec(B)
        self._episode = 0
        self._set_seed(seed)

    @property
    def n_envs(self) -> int:
        return int(np.prod(self.batch_size)) if len(self.batch_size) else 1

    def _set_seed(self, seed: int | None):
        self._episode = 0 if seed is None else int(seed) * self.n_envs
        return seed

    def _obs(self, episodes: np.ndarray, rows: list[dict] | None, q: np.ndarray | None) -> TensorDict:
        B = self.batch_size
        names = [self.episode_objects[e % len(self.episode_objects)] for e in episodes]
        ids = torch.tensor([self.objects.index(n) for n in names], dtype=torch.int64)
        pen = np.zeros((len(names), 1), np.float32)
        disp = np.zeros((len(names), len(DIRECTIONS)), np.float32)
        status = np.zeros(len(names), np.int64)
        for i, r in enumerate(rows or []):
            status[i] = STATUS[r["status"]]
            pen[i, 0] = np.nan if r.get("penetration_mm") is None else r["penetration_mm"]  # NaN: invalid
            disp[i] = [r.get("displacement_mm", {}).get(d, np.nan) for d in DIRECTIONS]
        out = {
            "cloud": self._clouds[ids].reshape(*B, *self._clouds.shape[1:]),
            "object_id": ids.reshape(B),
            "episode": torch.as_tensor(episodes, dtype=torch.int64).reshape(B),
            "hand": NonTensorData(self.hand.name, batch_size=B),
            "object": NonTensorStack.from_list(names) if len(B) else NonTensorData(names[0]),
            "penetration_mm": torch.from_numpy(pen).reshape(*B, 1),
            "displacement_mm": torch.from_numpy(disp).reshape(*B, len(DIRECTIONS)),
            "status": torch.from_numpy(status).reshape(B),
        }
        if self.from_pixels:
            out["pixels"] = torch.from_numpy(self._render(names, q)).reshape(*B, *self.pixels_shape, 3)
        return TensorDict(out, batch_size=B, device=self.device)

    def _render(self, names: list[str], q: np.ndarray | None) -> np.ndarray:
        from harness.sim.render import GRASP_CAMERAS, camera

        frames = []
        for i, name in enumerate(names):
            scene, data = scene_for(self.hand, name)
            if q is not None and validate_grasp(self.hand, q[i]) is None:
                scene.set_grasp(data, q[i])
            else:
                data.mocap_pos[:] = 10.0  # hand out of view
                mujoco.mj_forward(scene.model, data)
            frames.append(self._renderers.get(scene.model).render(data, camera(GRASP_CAMERAS[self.camera])))
        return np.stack(frames)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self._renderers.close()
        super().close(raise_if_closed=raise_if_closed)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        n = self.n_envs
        episodes = np.arange(self._episode, self._episode + n)
        self._episode += n
        self._current = episodes
        return self._obs(episodes, None, None)

    def _step(self, tensordict: TensorDict) -> TensorDict:
        if "action" not in tensordict.keys():
            raise KeyError(f"GraspEnv: the policy wrote no 'action' key (expected a ({self.hand.dim},) grasp vector)")
        a = tensordict["action"]
        if tuple(a.shape) != (*self.batch_size, self.hand.dim):
            raise ValueError(f"GraspEnv: 'action' has shape {tuple(a.shape)}, expected {(*self.batch_size, self.hand.dim)} "
                             f"(3 + 6 + {self.hand.n_joints} for hand {self.hand.name})")
        q = a.detach().cpu().double().numpy().reshape(self.n_envs, -1)
        names = [self.episode_objects[e % len(self.episode_objects)] for e in self._current]
        rows = self.score_batch(names, q)
        out = self._obs(self._current, rows, q)
        B = self.batch_size
        out["reward"] = torch.tensor([[float(r["status"] == "success")] for r in rows]).reshape(*B, 1)
        out["terminated"] = torch.ones(*B, 1, dtype=torch.bool)
        out["truncated"] = torch.zeros(*B, 1, dtype=torch.bool)
        out["done"] = torch.ones(*B, 1, dtype=torch.bool)
        return out

    def score_batch(self, objects: list[str], q: np.ndarray) -> list[dict]:
        """The rows of a step's grasps: one at a time, or on Warp each object's together."""
        if self.warp is None:
            return [self.score(name, qi) for name, qi in zip(objects, q)]
        from harness.warp.push_test import BatchScorer

        rows: list[dict | None] = [None] * len(objects)
        todo: dict[str, list[int]] = {}
        for i, (name, qi) in enumerate(zip(objects, q)):
            err = validate_grasp(self.hand, qi)
            if err is not None:
                rows[i] = {"status": "invalid", "error": err, "penetration_mm": None, "displacement_mm": {}}
            else:
                todo.setdefault(name, []).append(i)
        if self._scorer is None:
            self._scorer = BatchScorer(self.protocol, self.warp)
        for name, idx in todo.items():
            scene, _ = scene_for(self.hand, name, 1.0)
            got = [row for batch in self._scorer.batches(scene, [q[i] for i in idx]) for row in batch]
            for i, row in zip(idx, got):
                rows[i] = row
        return rows

    def score(self, obj: str, q: np.ndarray) -> dict:
        """One grasp through the evaluator's own path: validation, then the push test."""
        err = validate_grasp(self.hand, q)
        if err is not None:
            return {"status": "invalid", "error": err, "penetration_mm": None, "displacement_mm": {}}
        return evaluate_grasp(self.hand, obj, 1.0, q, self.protocol)
