"""Plug a policy into a TorchRL collector and log the benchmark's metrics.

    python scripts/collect_with_torchrl.py [--env clutter|grasp] [--frames N] [--workers 2]
        [--log-dir results/torchrl] [--ray]

``--env clutter`` (default) runs ``PlannerModule("l2")`` on ``FrankaClutterEnv``; ``--env
grasp`` runs the shipped guided diffusion generator (the registered ``diffusion``) on
``GraspEnv`` over the test objects, one frame an episode. The collector is
``MultiSyncCollector`` (``Collector`` with --workers 1; with ``--ray``, TorchRL's
``RayCollector`` with --workers remote collectors on a local Ray instance, in sync mode, ``pip
install -e ".[ray]"``); every batch holds each worker's share of its frames. Worker i of n starts
at episode seed + i x (episodes / n) of the (unbatched) env's list, set by its env factory. Reach rate, collision rate and mean reward per batch (grasp: success rate,
penetration and the invalid count) go to TorchRL's ``CSVLogger``. Swap in any TensorDict
module that honours the keys of ``harness.contract``.
"""

from __future__ import annotations

import argparse
import warnings
from functools import partial

from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.record.loggers import CSVLogger

from harness.envs import STATUS, FrankaClutterEnv, GraspEnv, PlannerModule


def spread(env, n_episodes: int, seed: int, worker: int, workers: int):
    """Start worker ``worker`` of ``workers`` at episode seed + worker x n_episodes / workers
    of the env's list, so the collector's workers run different episodes."""
    env.set_seed(seed + worker * n_episodes // workers, static_seed=True)
    return env


def make_clutter_env(seed: int = 0, worker: int = 0, workers: int = 1):
    env = FrankaClutterEnv()
    return spread(env, len(env.episodes), seed, worker, workers)


def make_clutter_policy():
    return PlannerModule("l2")


def make_grasp_env(seed: int = 0, worker: int = 0, workers: int = 1):
    env = GraspEnv(objects="test")
    return spread(env, len(env.episode_objects), seed, worker, workers)


def make_grasp_policy():
    from harness.envs import GeneratorModule

    return GeneratorModule("diffusion")


def clutter_metrics(batch) -> dict:
    nxt = batch["next"]
    ended = nxt["done"].squeeze(-1)
    reached = nxt["terminated"].squeeze(-1) & ~nxt["invalid"].squeeze(-1)  # (unstable ends are rare)
    return {"episodes_ended": int(ended.sum()),
            "reach_rate": float(reached[ended].float().mean()) if ended.any() else float("nan"),
            "collision_step_rate": float(nxt["collision"].float().mean()),
            "mean_reward": float(nxt["reward"].mean())}


def grasp_metrics(batch) -> dict:
    nxt = batch["next"]
    valid = nxt["status"] != STATUS["invalid"]
    return {"episodes_ended": int(nxt["done"].sum()),
            "success_rate": float(nxt["reward"].mean()),
            "mean_penetration_mm": float(nxt["penetration_mm"].squeeze(-1)[valid].mean()) if valid.any() else float("nan"),
            "invalid": int((~valid).sum()),
            "mean_reward": float(nxt["reward"].mean())}


def episode_ids(batch) -> list:
    if "scene_id" in batch.keys():
        return sorted({(int(s), int(p)) for s, p in zip(batch["scene_id"].reshape(-1), batch["problem_id"].reshape(-1))})
    return sorted(set(batch["episode"].reshape(-1).tolist()))


ENVS = {"clutter": (make_clutter_env, make_clutter_policy, clutter_metrics, 600),
        "grasp": (make_grasp_env, make_grasp_policy, grasp_metrics, 20)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", choices=sorted(ENVS), default="clutter")
    ap.add_argument("--frames", type=int, default=None, help="default: clutter 600, grasp 20")
    ap.add_argument("--frames-per-batch", type=int, default=None, help="default: a third of --frames (clutter), a half (grasp)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--log-dir", default="results/torchrl")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ray", action="store_true", help="collect with torchrl's RayCollector")
    args = ap.parse_args()
    make_env, make_policy, metrics, frames = ENVS[args.env]
    frames = args.frames or frames
    per_batch = args.frames_per_batch or max(1, frames // (3 if args.env == "clutter" else 2))
    logger = CSVLogger(f"{args.env}_{'ray' if args.ray else 'local'}", log_dir=args.log_dir)
    n = max(1, args.workers)
    # The harness's modules find episode starts from the "step" key, not from an InitTracker.
    kw = dict(frames_per_batch=per_batch, total_frames=frames, auto_register_policy_transforms=False)
    # Each worker's env factory sets its start (collector.set_seed would not spread
    # RayCollector's remote collectors).
    factories = [partial(make_env, seed=args.seed, worker=i, workers=n) for i in range(n)]
    # Workers build the policy from the factory: handing TorchRL 0.15 a module here makes
    # it start a weight-sync scheme that deadlocks at interpreter exit.
    if args.ray:
        try:
            import ray  # noqa: F401
            from torchrl.collectors.distributed import RayCollector
        except ImportError:
            raise SystemExit('--ray needs Ray: pip install -e ".[ray]"') from None
        # Each remote collector builds its own policy from the factory: no weights to sync.
        for text in ("The policy is not an nn.Module", "RayCollector iteration started before weight"):
            warnings.filterwarnings("ignore", message=text, category=UserWarning)
        if per_batch % n:
            raise SystemExit(f"--ray with {n} workers needs --frames-per-batch a multiple of {n}, not {per_batch}")
        # sync: every batch holds each remote collector's share, as MultiSyncCollector's does
        collector = RayCollector(factories, policy_factory=make_policy, num_collectors=n, sync=True,
                                 frames_per_batch=per_batch, total_frames=frames,
                                 ray_init_config={"num_cpus": n, "include_dashboard": False, "log_to_driver": False},
                                 remote_configs={"num_cpus": 1, "memory": 2 * 1024**3},
                                 collector_kwargs={"auto_register_policy_transforms": False})
    else:
        collector = (Collector(factories[0], make_policy(), **kw) if n == 1
                     else MultiSyncCollector(factories, policy_factory=make_policy, **kw))
    for i, batch in enumerate(collector):
        values = metrics(batch)
        for name, value in values.items():
            logger.log_scalar(name, value, step=i)
        ids = episode_ids(batch)
        print(f"batch {i}: episodes {ids[:6]}{' ...' if len(ids) > 6 else ''}; "
              + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in values.items()))
    collector.shutdown()
    print(f"logged to {logger.log_dir}")


if __name__ == "__main__":
    main()
