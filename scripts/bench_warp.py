"""MuJoCo Warp throughput against the CPU pool, measured in the same run (docs/warp.md).

Grasps: the data engine's grasps on one object (``--object``), repeated to N rows, scored end to
end by ``evaluate_file`` under the strict preset: on the CPU pool (``--workers`` processes, a
fixed ``--cpu-grasps`` rows: its rate does not depend on N) and on Warp with all N rows as the
worlds of one batch, for each N of ``--worlds``. Plans: the ``l2`` planner on the problems of one
clutter scene, repeated to N episodes: the CPU ``Executor`` on the pool against one
``BatchExecutor`` of N worlds. Each Warp size runs once after a small warm-up batch (kernel
compile and load are not timed). A size that does not fit in the device's memory is reported as
such and ends the sweep.

    python scripts/bench_warp.py --device cuda --worlds 64,256,1024,4096,8192
    python scripts/bench_warp.py --device cpu --worlds 16,64 --cpu-grasps 32   # no GPU: a check

Writes ``--out``/bench.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.arm.dataset import load_episodes, make_dataset, scene_ids
from harness.arm.execute import ExecConfig, Executor
from harness.arm.planners import L2Planner
from harness.arm.scene import ArmModel
from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.grasp.synth import synthesize
from harness.parallel import worker_pool
from harness.warp.execute import BatchExecutor
from harness.warp.sim import WarpConfig, put_model


def _tiled(src: Path, obj: str, n: int, out: Path) -> Path:
    gf = load_grasp_file(src)
    rows = np.asarray([q for q, o in zip(gf.qpos, gf.objects) if o == obj])
    if not len(rows):
        raise SystemExit(f"bench_warp: {src} has no grasps of {obj!r}")
    np.savez(out, qpos=np.resize(rows, (n, rows.shape[1])), object=np.asarray([obj] * n), hand=np.asarray("shadow"))
    return out


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _plan_chunk(args) -> int:
    root, sid, repeats, cfg = args
    episodes = load_episodes(root, sid)
    ex = Executor(ArmModel.build(episodes[0].scene), ExecConfig(**cfg))
    for _ in range(repeats):
        for ep in episodes:
            ex.run(ep, L2Planner())
    return repeats * len(episodes)


def _oom(e: Exception) -> bool:
    return "out of memory" in str(e).lower() or "cudaErrorMemoryAllocation" in str(e)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--worlds", default="64,256,1024,4096,8192")
    ap.add_argument("--object", default="box_04")
    ap.add_argument("--grasps", type=Path, default=Path("results/warp_agreement/test_grasps.npz"),
                    help="grasps to repeat (default: the agreement set's good grasps; made if missing)")
    ap.add_argument("--cpu-grasps", type=int, default=128, help="rows the CPU pool scores")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-plans", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("results/bench_warp"))
    args = ap.parse_args()
    sizes = [int(x) for x in args.worlds.split(",")]
    warp = WarpConfig(device=args.device, worlds=max(sizes))
    try:
        device_name = warp.check()
    except ValueError as e:
        sys.exit(f"bench_warp: {e}")
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.grasps.exists():
        synthesize([args.object], 20, args.grasps, workers=args.workers, progress=False)
    p = get_protocol("strict")
    report: dict = {"device": device_name, "protocol": p.name, "object": args.object, "workers": args.workers,
                    "grasps": [], "plans": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        f = _tiled(args.grasps, args.object, args.cpu_grasps, tmp / "cpu.npz")
        cpu_s = _timed(lambda: evaluate_file(f, tmp / "cpu", p, workers=args.workers, progress=False))
        cpu_rate = args.cpu_grasps / cpu_s
        report["cpu_grasps_per_s"] = cpu_rate
        print(f"CPU pool ({args.workers} workers): {args.cpu_grasps} grasps in {cpu_s:.1f} s = {cpu_rate:.2f} grasps/s",
              flush=True)
        warm = _tiled(args.grasps, args.object, 2, tmp / "warm.npz")
        evaluate_file(warm, tmp / "warm", get_protocol("strict", settle_s=0.01, push_s=0.01), warp=warp, progress=False)
        for n in sizes:
            f = _tiled(args.grasps, args.object, n, tmp / f"w{n}.npz")
            try:
                s = _timed(lambda: evaluate_file(f, tmp / f"w{n}", p, warp=warp, progress=False))
            except Exception as e:  # noqa: BLE001 - the device's memory ends the sweep
                if not _oom(e):
                    raise
                report["grasps"].append({"worlds": n, "fits": False})
                print(f"Warp {n} worlds: does not fit ({' '.join(str(e).split())[:120]})", flush=True)
                break
            report["grasps"].append({"worlds": n, "fits": True, "s": s, "grasps_per_s": n / s,
                                     "vs_cpu_pool": n / s / cpu_rate})
            print(f"Warp {n} worlds: {s:.1f} s = {n / s:.2f} grasps/s = {n / s / cpu_rate:.2f}x the CPU pool",
                  flush=True)
        if not args.skip_plans:
            root = tmp / "scenes"
            make_dataset(root, n_scenes=2, n_test=1, trajectories_per_scene=4, workers=1, progress=False)
            sid = scene_ids(root, "test")[0]
            cfg = ExecConfig()
            repeats = 2
            with worker_pool(args.workers) as pool:
                t = time.perf_counter()
                done = sum(pool.imap_unordered(_plan_chunk, [(str(root), sid, repeats, cfg.to_dict())] * args.workers))
                plan_cpu = done / (time.perf_counter() - t)
            report["cpu_plans_per_s"] = plan_cpu
            print(f"CPU pool: {plan_cpu:.2f} plans/s (l2)", flush=True)
            episodes = load_episodes(root, sid)
            arm = ArmModel.build(episodes[0].scene)
            wmodel = put_model(arm.model, warp)
            BatchExecutor(arm, 1, ExecConfig(max_steps=1), warp, wmodel=wmodel).run(episodes[:1], L2Planner())
            for n in sizes:
                eps = [episodes[i % len(episodes)] for i in range(n)]
                try:
                    ex = BatchExecutor(arm, n, cfg, warp, wmodel=wmodel)
                    s = _timed(lambda: ex.run(eps, L2Planner()))
                except Exception as e:  # noqa: BLE001
                    if not _oom(e):
                        raise
                    report["plans"].append({"worlds": n, "fits": False})
                    break
                report["plans"].append({"worlds": n, "fits": True, "s": s, "plans_per_s": n / s,
                                        "vs_cpu_pool": n / s / plan_cpu})
                print(f"Warp {n} worlds: {n / s:.2f} plans/s = {n / s / plan_cpu:.2f}x the CPU pool", flush=True)
    (args.out / "bench.json").write_text(json.dumps(report, indent=1))
    print(f"\n| worlds | grasps/s | × CPU pool ({cpu_rate:.2f}/s) |" + (" plans/s | × CPU pool |" if report["plans"] else ""))
    print("|---|---|---|" + ("---|---|" if report["plans"] else ""))
    for i, g in enumerate(report["grasps"]):
        pl = report["plans"][i] if i < len(report["plans"]) else None
        cells = [str(g["worlds"]), f"{g['grasps_per_s']:.2f}" if g["fits"] else "does not fit",
                 f"{g['vs_cpu_pool']:.2f}" if g["fits"] else "–"]
        if report["plans"]:
            cells += [f"{pl['plans_per_s']:.2f}", f"{pl['vs_cpu_pool']:.2f}"] if pl and pl["fits"] else ["–", "–"]
        print("| " + " | ".join(cells) + " |")
    print(f"\ndevice: {device_name}")


if __name__ == "__main__":
    main()
