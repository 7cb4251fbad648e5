"""Plug a policy into a TorchRL collector and log the benchmark's metrics.

    python scripts/collect_with_torchrl.py [--frames 600] [--workers 2] [--log-dir results/torchrl] [--ray]

Runs ``PlannerModule("l2")`` on ``FrankaClutterEnv`` through ``MultiSyncCollector`` (or
``Collector`` with --workers 1; with ``--ray``, TorchRL's ``RayCollector`` with --workers
collectors on a local Ray instance, ``pip install -e ".[ray]"``), and logs reach rate, collision rate and mean reward per
batch with TorchRL's ``CSVLogger``. Swap in any TensorDict module that honours the keys of
``harness.contract``.
"""

from __future__ import annotations

import argparse

from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.record.loggers import CSVLogger

from harness.envs import FrankaClutterEnv, PlannerModule


def make_env():
    return FrankaClutterEnv()


def make_policy():
    return PlannerModule("l2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--frames-per-batch", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--log-dir", default="results/torchrl")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ray", action="store_true", help="collect with torchrl's RayCollector")
    args = ap.parse_args()
    logger = CSVLogger("clutter_l2", log_dir=args.log_dir)
    # The harness's modules find episode starts from the "step" key, not from an InitTracker.
    kw = dict(frames_per_batch=args.frames_per_batch, total_frames=args.frames, auto_register_policy_transforms=False)
    # Workers build the policy from the factory: handing TorchRL 0.15 a module here makes
    # it start a weight-sync scheme that deadlocks at interpreter exit.
    if args.ray:
        try:
            from torchrl.collectors.distributed import RayCollector
            import ray  # noqa: F401
        except ImportError:
            raise SystemExit('--ray needs Ray: pip install -e ".[ray]"') from None
        n = max(1, args.workers)
        collector = RayCollector([make_env] * n, policy_factory=make_policy, num_collectors=n,
                                 frames_per_batch=args.frames_per_batch, total_frames=args.frames,
                                 ray_init_config={"num_cpus": n, "include_dashboard": False, "log_to_driver": False},
                                 remote_configs={"num_cpus": 1, "memory": 2 * 1024**3},
                                 collector_kwargs={"auto_register_policy_transforms": False})
    else:
        collector = (Collector(make_env, make_policy(), **kw) if args.workers <= 1
                     else MultiSyncCollector([make_env] * args.workers, policy_factory=make_policy, **kw))
    collector.set_seed(args.seed)  # each local worker then starts at its own place in the problem list
    for i, batch in enumerate(collector):
        nxt = batch["next"]
        ended = nxt["done"].squeeze(-1)
        n_ended = int(ended.sum())
        reached = nxt["terminated"].squeeze(-1) & ~nxt["invalid"].squeeze(-1)  # (unstable ends are rare)
        success = float(reached[ended].float().mean()) if n_ended else float("nan")
        collisions = float(nxt["collision"].float().mean())
        reward = float(nxt["reward"].mean())
        for name, value in (("episodes_ended", n_ended), ("reach_rate", success),
                            ("collision_step_rate", collisions), ("mean_reward", reward)):
            logger.log_scalar(name, value, step=i)
        ids = sorted({(int(s), int(p)) for s, p in zip(batch["scene_id"].reshape(-1), batch["problem_id"].reshape(-1))})
        print(f"batch {i}: problems {ids[:6]}{' ...' if len(ids) > 6 else ''}; {n_ended} episodes ended, reached {success:.2f}, "
              f"collision steps {collisions:.3f}, mean reward {reward:.3f}")
    collector.shutdown()
    print(f"logged to {logger.log_dir}")


if __name__ == "__main__":
    main()
