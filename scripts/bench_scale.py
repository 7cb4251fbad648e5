"""The Ray backend against the local pool, in one run: throughput ratios and a 1 M-grasp projection.

    python scripts/bench_scale.py [--grasps FILE] [--n-grasps 240] [--scenes data/clutter]
        [--max-scenes 8] [--synth-objects 4] [--ray-task-size K] [--out results/bench_scale]

Workloads, each timed whole (pool start, every task, the driver's writes) into a fresh
directory: ``grasp-eval`` of ``--n-grasps`` rows (a data-engine file, its rows repeated), and
``plan-eval`` of ``l2`` on the first ``--max-scenes`` test scenes. Each runs on the local pool
and on a local Ray instance (started once, before the timings, with 2 CPUs), with 1 and 2
workers (``--ray-task-size``: inputs per Ray task, default the commands' own); the rows of every
run are checked equal to the first's. Then ``grasp-synth`` on
``--synth-objects`` training objects with one local worker gives grasps per second per core,
and the driver's write rate is timed on rows of the data engine's size; the projection of a
1 M-grasp ``grasp-synth`` on N nodes of C cores is 1e6 / (rate per core x C x N x the measured
Ray efficiency), unless the driver's write rate is lower. Results go to OUT/bench_scale.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.arm.evaluate import evaluate_planner
from harness.contract import load_grasp_file
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.grasp.synth import synthesize
from harness.parallel import Backend
from harness.ray_pool import connect
from harness.results import ResultStore
from harness.sim.objects import object_names


def _rows(path: Path) -> list[dict]:
    return [{k: v for k, v in json.loads(x).items() if "time" not in k} for x in path.read_text().splitlines()]


def _timed(fn, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    fn(out)
    return time.perf_counter() - t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=Path, default=None)
    ap.add_argument("--n-grasps", type=int, default=240)
    ap.add_argument("--scenes", default="data/clutter")
    ap.add_argument("--max-scenes", type=int, default=8)
    ap.add_argument("--synth-objects", type=int, default=4)
    ap.add_argument("--ray-task-size", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("results/bench_scale"))
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    src = args.grasps or work / "seed.npz"
    if args.grasps is None:
        synthesize(["box_00", "union_03", "convex_03"], 12, src, progress=False)
    gf = load_grasp_file(src)
    idx = [i % len(gf.qpos) for i in range(args.n_grasps)]
    grasps = work / "grasps.npz"
    np.savez(grasps, qpos=np.asarray(gf.qpos)[idx], object=np.asarray(gf.objects)[idx], hand=np.asarray(gf.hand or "shadow"))
    protocol = get_protocol()
    connect(None, 2)  # the Ray instance's start is not timed; its workers' start is
    ray = Backend("ray", task_size=args.ray_task_size)
    loads = {
        "grasp-eval": (args.n_grasps, "grasps.jsonl",
                       lambda w, b: lambda out: evaluate_file(grasps, out, protocol, workers=w, progress=False, backend=b)),
        "plan-eval l2": (None, "plans.jsonl",
                         lambda w, b: lambda out: evaluate_planner("l2", args.scenes, "test", out, workers=w,
                                                                   progress=False, max_scenes=args.max_scenes,
                                                                   backend=b)),
    }
    report: dict = {"ray_task_size": args.ray_task_size, "workloads": {}}
    for name, (n, rows_file, make) in loads.items():
        res, first = {}, None
        for label, w, b in (("local 1", 1, Backend()), ("ray 1", 1, ray), ("local 2", 2, Backend()), ("ray 2", 2, ray)):
            out = work / f"{name.replace(' ', '_')}_{label.replace(' ', '')}"
            seconds = _timed(make(w, b), out)
            rows = _rows(out / rows_file)
            first = first or rows
            assert rows == first, f"{name}: the rows of {label} differ from the first run's"
            res[label] = {"seconds": round(seconds, 2), "rows": len(rows), "rows_per_s": round(len(rows) / seconds, 3)}
            print(f"{name:14s} {label:8s} {len(rows):5d} rows {seconds:7.2f} s {len(rows) / seconds:8.2f} rows/s",
                  file=sys.stderr)
        res["ratio ray/local, 1 worker"] = round(res["ray 1"]["rows_per_s"] / res["local 1"]["rows_per_s"], 3)
        res["ratio ray/local, 2 workers"] = round(res["ray 2"]["rows_per_s"] / res["local 2"]["rows_per_s"], 3)
        report["workloads"][name] = res
    objs = list(object_names("train"))[:args.synth_objects]
    t = time.perf_counter()
    s = synthesize(objs, 100, work / "synth.npz", progress=False)
    per_core = s["n_grasps"] / (time.perf_counter() - t)
    store = ResultStore(work / "writes", "rows.jsonl", {"bench": "write rate"})
    row = {"object": "x", "qpos": np.random.default_rng(0).normal(size=(25, 33)).round(6).tolist()}  # 25 grasps a row
    t = time.perf_counter()
    for i in range(400):
        store.append({**row, "index": i})
    writes_per_s = 400 * 25 / (time.perf_counter() - t)
    eff = min(r["ratio ray/local, 2 workers"] for r in report["workloads"].values())
    proj = {}
    for nodes in (1, 10, 100):
        cores = 16 * nodes
        rate = min(per_core * cores * eff, writes_per_s)
        proj[f"{nodes} node(s) x 16 cores"] = {"hours": round(1e6 / rate / 3600, 2),
                                               "limited_by": "driver writes" if rate == writes_per_s else "cores"}
    report.update(synth_grasps_per_s_per_core=round(per_core, 3), driver_grasps_written_per_s=round(writes_per_s),
                  ray_efficiency_used=eff, projection_1M_grasps=proj)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_scale.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
