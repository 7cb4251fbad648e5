"""Scoring a user's TensorDict module on the grasp benchmark.

The module sees GraspEnv observations and writes grasps; those go to a grasp file,
which ``grasp-eval`` scores with its parallel, resumable evaluator. The file is kept,
with what made it, so a rerun of the same policy scores the same grasps even when the
module samples, and a rerun of anything else into the same place is refused.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from harness.contract import InputError
from harness.envs.grasp_env import GraspEnv


def grasps_from_policy(module, objects: list[str], n_per_object: int, out: str | Path, hand: str = "shadow",
                       chunk: int = 64, source: str = "") -> Path:
    """Write the module's grasps for ``n_per_object`` episodes of each object to ``out``.

    ``source`` names the module (the CLI passes ``module:factory``); it is stored with
    the objects, count and hand, and an existing ``out`` is reused only when they match."""
    out = Path(out)
    made_by = json.dumps({"policy": source, "objects": list(objects), "n_per_object": n_per_object,
                          "hand": hand}, sort_keys=True)
    if out.exists():
        with np.load(out, allow_pickle=False) as z:
            before = str(z["made_by"]) if "made_by" in z.files else None
        if before != made_by:
            raise InputError(f"{out} holds grasps made by {before}, not by {made_by}; "
                             "score into a new --out")
        return out
    episodes = [o for o in objects for _ in range(n_per_object)]
    # One env over the whole list, so ``episode`` and ``object_id`` keep one meaning across
    # chunks; the last chunk wraps and its extra rows are dropped.
    env = GraspEnv(objects=episodes, hand=hand, batch_size=(min(chunk, len(episodes)),))
    n = env.n_envs
    qpos = []
    for k in range(0, len(episodes), n):
        env.set_seed(k // n)  # episodes k .. k + n - 1
        td = module(env.reset())
        if td is None or "action" not in td.keys():
            raise ValueError("the policy wrote no 'action' key (expected (N, 9 + J) grasp vectors)")
        a = td["action"]
        if tuple(a.shape) != (n, env.hand.dim):
            raise ValueError(f"the policy's 'action' has shape {tuple(a.shape)}, expected {(n, env.hand.dim)}")
        qpos.append(a.detach().cpu().to(torch.float64).numpy()[: len(episodes) - k])
    env.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.npz")
    np.savez(tmp, qpos=np.concatenate(qpos), object=np.asarray(episodes, dtype=str), hand=np.asarray(hand),
             made_by=np.asarray(made_by))
    tmp.replace(out)
    return out
