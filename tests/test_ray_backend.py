"""The Ray backend: the same rows as the local pool, retried tasks, driver resume, the missing extra."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from harness.arm.dataset import make_dataset
from harness.arm.evaluate import evaluate_planner
from harness.cli import main
from harness.grasp.evaluate import evaluate_file
from harness.grasp.protocol import get_protocol
from harness.grasp.synth import synthesize
from harness.parallel import Backend

ray = pytest.importorskip("ray", reason='the Ray extra (pip install -e ".[ray]")')
RAY = Backend("ray")


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    from ray import cloudpickle

    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False,
             object_store_memory=80 * 2**20)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the killing task below runs in workers
    yield
    ray.shutdown()


def _rows(path, drop=("planning_time_ms_per_step",)):
    return [{k: v for k, v in json.loads(x).items() if k not in drop} for x in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def clutter(clutter_small):
    return clutter_small


def test_clutter_make_on_ray_writes_the_local_files_byte_for_byte(clutter, tmp_path):
    make_dataset(tmp_path / "ray", n_scenes=2, n_test=1, trajectories_per_scene=2, workers=2, progress=False,
                 backend=RAY)
    local = sorted(p.relative_to(clutter) for p in clutter.rglob("*") if p.is_file())
    assert local == sorted(p.relative_to(tmp_path / "ray") for p in (tmp_path / "ray").rglob("*") if p.is_file())
    for rel in local:
        assert (clutter / rel).read_bytes() == (tmp_path / "ray" / rel).read_bytes(), rel


@pytest.mark.parametrize("planner", ["l2", "ompl"])
def test_plan_eval_on_ray_gives_the_local_rows(clutter, tmp_path, planner):
    s_local = evaluate_planner(planner, clutter, "all", tmp_path / "local", workers=1, progress=False)
    s_ray = evaluate_planner(planner, clutter, "all", tmp_path / "ray", workers=2, progress=False, backend=RAY)
    assert _rows(tmp_path / "ray" / "plans.jsonl") == _rows(tmp_path / "local" / "plans.jsonl")
    strip = lambda s: {k: v for k, v in s.items() if "time" not in k}  # noqa: E731
    assert strip(s_ray) == strip(s_local) and s_ray["n_problems"] == 4


def test_grasp_synth_and_grasp_eval_on_ray_give_the_local_results(tmp_path):
    local = synthesize(["box_00", "union_03"], 6, tmp_path / "local.npz", progress=False)
    on_ray = synthesize(["box_00", "union_03"], 6, tmp_path / "ray.npz", workers=2, progress=False, backend=RAY)
    assert (tmp_path / "local.npz").read_bytes() == (tmp_path / "ray.npz").read_bytes()
    assert local["n_grasps"] == on_ray["n_grasps"] >= 2
    p = get_protocol()
    a = evaluate_file(tmp_path / "local.npz", tmp_path / "ev_local", p, progress=False)
    b = evaluate_file(tmp_path / "local.npz", tmp_path / "ev_ray", p, workers=2, progress=False,
                      backend=Backend("ray", task_size=2))
    assert (tmp_path / "ev_local" / "grasps.jsonl").read_bytes() == (tmp_path / "ev_ray" / "grasps.jsonl").read_bytes()
    assert a == b


def _logs_and_dies(args):
    """Notes each try in a log file, and kills its worker process on the first ``deaths[x]``
    tries of input x."""
    x, log, deaths = args
    with open(log, "a") as f:
        f.write(f"{x}\n")
    if open(log).read().split().count(str(x)) <= deaths.get(x, 0):
        os.kill(os.getpid(), signal.SIGKILL)
    return x


@pytest.mark.parametrize("fresh_process", [False, True])
def test_a_killed_worker_has_its_task_retried_with_no_row_lost_or_doubled(tmp_path, fresh_process):
    from harness.parallel import worker_pool

    log = tmp_path / "tries.log"
    with worker_pool(2, maxtasksperchild=1 if fresh_process else None, backend=RAY) as pool:
        out = sorted(pool.imap_unordered(_logs_and_dies, [(x, str(log), {2: 1}) for x in range(6)]))
    assert log.read_text().split().count("2") == 2  # input 2's worker did die, and it was tried again
    assert out == list(range(6))


def test_more_workers_than_cpus_run_on_the_cpus_there_are():
    from harness.ray_pool import RayPool

    with RayPool(3) as pool:  # the instance has 2 CPUs: the third actor is never placed
        assert sorted(pool.imap_unordered(abs, range(-8, 0))) == list(range(1, 9))


@pytest.mark.parametrize("fresh_process", [False, True])
def test_a_task_whose_worker_dies_on_every_try_is_a_named_error(tmp_path, fresh_process):
    from harness.ray_pool import RayPool, RayTaskFailed

    log = tmp_path / "tries.log"
    # one actor, so input 2 waits in its queue behind input 1 and dies with it, uncharged
    with RayPool(1 if not fresh_process else 2, fresh_process=fresh_process, max_retries=2) as pool, \
            pytest.raises(RayTaskFailed, match=r"died 3 times running the task of input \(1, "):
        list(pool.imap_unordered(_logs_and_dies, [(x, str(log), {1: 99}) for x in range(4)]))
    # max_retries + 1 tries of input 1; one more when the reply of input 0, sent just before input
    # 1 killed the actor, was lost with the process (Ray replies asynchronously): that death is
    # then charged to input 0, the oldest task with no result (ray_pool's docstring)
    assert log.read_text().split().count("1") in (3, 4)


# Slow: on a loaded machine the reply of a task that finished just before its worker was killed
# can be lost with the worker, and the pool then charges that task the death (seen once with two
# test workers on two cores); alone it passes every time.
@pytest.mark.slow
def test_a_death_is_charged_to_the_running_task_not_to_those_queued_behind_it(tmp_path):
    from harness.ray_pool import RayPool

    log = tmp_path / "tries.log"
    # One actor: input 2 waits behind input 1 through input 1's two deaths, then dies twice
    # itself. Charged to the running task only, each has 2 deaths, within max_retries=2.
    with RayPool(1, max_retries=2) as pool:
        assert sorted(pool.imap_unordered(_logs_and_dies, [(x, str(log), {1: 2, 2: 2}) for x in range(4)])) == [0, 1, 2, 3]
    tries = log.read_text().split()
    assert tries.count("1") == 3 and tries.count("0") == tries.count("3") == 1


def _fails_on_3(x):
    if x == 3:
        raise ValueError("input 3 is bad")
    return x


def test_a_task_that_fails_raises_its_own_error_in_the_driver():
    from harness.parallel import worker_pool

    with worker_pool(2, backend=RAY) as pool, pytest.raises(ValueError, match=r"^input 3 is bad$"):
        list(pool.imap_unordered(_fails_on_3, range(6)))


def test_a_killed_driver_resumes_to_the_local_rows(clutter, tmp_path):
    evaluate_planner("l2", clutter, "all", tmp_path / "local", workers=1, progress=False)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "harness.cli", "plan-eval", "--planner", "l2", "--scenes", str(clutter), "--split",
           "all", "--out", str(out), "--workers", "1", "--backend", "ray", "--ray-task-size", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "plans.jsonl").exists():
        time.sleep(0.02)
    while time.time() < deadline and (out / "plans.jsonl").read_text().count("\n") < 1:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = (out / "plans.jsonl").read_text().count("\n")
    assert 1 <= partial < 4, "the driver was not killed mid-way"
    evaluate_planner("l2", clutter, "all", out, workers=2, progress=False, backend=RAY)
    assert _rows(out / "plans.jsonl") == _rows(tmp_path / "local" / "plans.jsonl")


def test_without_ray_the_backend_exits_2_naming_the_extra(clutter, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails, as where it is not installed
    assert main(["plan-eval", "--planner", "l2", "--scenes", str(clutter), "--out", str(tmp_path / "x"),
                 "--backend", "ray", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and 'pip install -e ".[ray]"' in err
    assert not (tmp_path / "x").exists()  # refused before any work
    assert main(["plan-eval", "--planner", "l2", "--scenes", str(clutter), "--out", str(tmp_path / "y"),
                 "--ray-address", "auto", "--quiet"]) == 2
    assert "--backend ray" in capsys.readouterr().err


def test_a_cluster_address_where_nothing_listens_is_refused_at_once(clutter, tmp_path):
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{sock.getsockname()[1]}"  # free once closed: nothing listens there
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "harness.cli", "plan-eval", "--planner", "l2", "--scenes", str(clutter),
                        "--out", str(tmp_path / "x"), "--backend", "ray", "--ray-address", address, "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and time.perf_counter() - t < 30
    err = r.stderr.strip()
    assert err.count("\n") == 0 and address in err and "ray start --head" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow  # 30 s and 45 s: a Ray instance and two remote collectors; the local collectors are test_envs.py's
@pytest.mark.parametrize("env, frames, first_batch", [("clutter", 40, "[(0, 0), (1, 1)]"), ("grasp", 4, "[0, 5]")])
def test_the_collector_example_collects_both_envs_with_torchrls_ray_collector(tmp_path, env, frames, first_batch):
    from pathlib import Path

    script = Path(__file__).parents[1] / "scripts" / "collect_with_torchrl.py"
    r = subprocess.run([sys.executable, str(script), "--ray", "--env", env, "--frames", str(frames),
                        "--frames-per-batch", str(frames // 2), "--workers", "2", "--log-dir", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    batches = [line for line in r.stdout.splitlines() if line.startswith("batch ")]
    assert len(batches) == 2 and all("mean_reward" in b for b in batches)
    # a batch holds both remote collectors' frames; they start at different places of the list
    assert batches[0].startswith(f"batch 0: episodes {first_batch};"), batches[0]
    assert "UserWarning" not in r.stderr
