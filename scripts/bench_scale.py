"""The Ray backend against the local pool, in one run: throughput ratios and a 1 M-grasp projection.

    python scripts/bench_scale.py [--grasps FILE] [--n-grasps 480] [--scenes data/clutter]
        [--max-scenes 40] [--repeats 3] [--synth-objects 4] [--ray-task-size K]
        [--workloads grasp-eval,plan-eval] [--workers 1,2] [--out results/bench_scale]

Workloads, each a ``harness`` command run as a fresh process and timed whole (the interpreter,
the pool's or the Ray workers' start, every task, the driver's writes; with 1 worker the local
command works in its own process, without a pool) into a fresh directory:
``grasp-eval`` of ``--n-grasps`` rows (a data-engine file, its rows repeated), and ``plan-eval``
of ``l2`` on the first ``--max-scenes`` test scenes. Each runs on the local pool and on a local
Ray instance that this script starts once, before the timings, with 2 CPUs (the command joins it
with ``--ray-address``, as a user joins a running cluster), with 1 and 2 workers
(``--ray-task-size``: inputs per Ray task, default the commands' own), ``--repeats`` times; the
local and the Ray run of a pair go back to back (which goes first alternates), so the machine's
drift hits both alike. A pair's ratio is Ray's rows per second over the local pool's; the report
gives each pair's ratio and their median. The rows of every run are checked equal to the first's.
Then ``grasp-synth`` on ``--synth-objects`` training objects with one local worker gives grasps
per second per core, and the driver's write rate is timed on rows of the data engine's size; the
projection of a 1 M-grasp ``grasp-synth`` on N nodes of C cores is 1e6 / (rate per core x C x N
x the lowest median ratio), unless the driver's write rate is lower. Results go to
OUT/bench_scale.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

import numpy as np

from harness.contract import load_grasp_file
from harness.grasp.synth import synthesize
from harness.results import ResultStore
from harness.sim.objects import object_names


def _rows(path: Path) -> list[dict]:
    return [{k: v for k, v in json.loads(x).items() if "time" not in k} for x in path.read_text().splitlines()]


def _timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr.strip()[-500:]}")
    return time.perf_counter() - t


def _wait_for_free_cpus(ray, n: int, timeout_s: float = 60.0) -> None:
    t = time.perf_counter()
    while ray.available_resources().get("CPU", 0) < n and time.perf_counter() - t < timeout_s:
        time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=Path, default=None)
    ap.add_argument("--n-grasps", type=int, default=480)
    ap.add_argument("--scenes", default="data/clutter")
    ap.add_argument("--max-scenes", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workloads", default="grasp-eval,plan-eval", help="a comma list: the cells to time")
    ap.add_argument("--workers", default="1,2", help="a comma list of worker counts")
    ap.add_argument("--synth-objects", type=int, default=4)
    ap.add_argument("--ray-task-size", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("results/bench_scale"))
    args = ap.parse_args(argv)
    import ray

    work = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    src = args.grasps or work / "seed.npz"
    if args.grasps is None:
        synthesize(["box_00", "union_03", "convex_03"], 12, src, progress=False)
    gf = load_grasp_file(src)
    idx = [i % len(gf.qpos) for i in range(args.n_grasps)]
    grasps = work / "grasps.npz"
    np.savez(grasps, qpos=np.asarray(gf.qpos)[idx], object=np.asarray(gf.objects)[idx], hand=np.asarray(gf.hand or "shadow"))
    ray.init(address="local", num_cpus=2, include_dashboard=False, configure_logging=False)
    address = ray.get_runtime_context().gcs_address
    backends = {"local": [], "ray": ["--backend", "ray", "--ray-address", address]
                + (["--ray-task-size", str(args.ray_task_size)] if args.ray_task_size else [])}
    harness = [sys.executable, "-m", "harness.cli"]
    loads = {
        "grasp-eval": ("grasps.jsonl", lambda out: [*harness, "grasp-eval", str(grasps), "--out", str(out), "--quiet"]),
        "plan-eval l2": ("plans.jsonl", lambda out: [*harness, "plan-eval", "--planner", "l2", "--scenes", args.scenes,
                                                    "--split", "test", "--max-scenes", str(args.max_scenes),
                                                    "--out", str(out), "--quiet"]),
    }
    chosen, counts = args.workloads.split(","), [int(x) for x in args.workers.split(",")]
    if unknown := [x for x in chosen if x not in ("grasp-eval", "plan-eval")]:
        raise SystemExit(f"--workloads: unknown {unknown}; use grasp-eval, plan-eval")
    loads = {k: v for k, v in loads.items() if k.split()[0] in chosen}
    report: dict = {"ray_task_size": args.ray_task_size, "repeats": args.repeats, "workloads": {}}
    for name, (rows_file, command) in loads.items():
        res, first = {}, None
        for w in counts:
            runs = {"local": [], "ray": []}
            for r in range(args.repeats):
                for label in (("local", "ray") if r % 2 == 0 else ("ray", "local")):
                    out = work / f"{name.replace(' ', '_')}_{label}{w}_{r}"
                    _wait_for_free_cpus(ray, 2)  # the last Ray run's workers gone
                    seconds = _timed([*command(out), "--workers", str(w), *backends[label]])
                    rows = _rows(out / rows_file)
                    first = first or rows
                    assert rows == first, f"{name}: the rows of {label}, {w} worker(s), differ from the first run's"
                    runs[label].append(len(rows) / seconds)
                    print(f"{name:14s} {label:5s} {w} worker(s) repeat {r}: {len(rows):5d} rows {seconds:7.2f} s "
                          f"{len(rows) / seconds:8.2f} rows/s", file=sys.stderr)
                    shutil.rmtree(out)
            ratios = [a / b for a, b in zip(runs["ray"], runs["local"])]
            res[f"{w} worker(s)"] = {"rows": len(first), "local_rows_per_s": [round(x, 3) for x in runs["local"]],
                                     "ray_rows_per_s": [round(x, 3) for x in runs["ray"]],
                                     "ratios": [round(x, 3) for x in ratios], "median_ratio": round(median(ratios), 3)}
        report["workloads"][name] = res
    ray.shutdown()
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
    eff = min(c["median_ratio"] for r in report["workloads"].values() for c in r.values())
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
