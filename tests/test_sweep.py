"""Sweeps end to end: a small real grid, killed half-way and restarted, then reported; the Ray backend."""

import dataclasses
import glob
import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import jax_cache_dir, small_flags

from coopac.config import Config
from coopac.sweep import build_jobs

RUN = small_flags(False, steps=300, warmup=100, eval_every=100, eval_episodes=1, buffer_size=2000)
SMALL = [*RUN, "--seeds", "0-1"]
GRID = ["--envs", "Pendulum-v1", "--algos", "td3,darc", "--coop", "none,I"]


def sweep(out, extra=(), wait=True):
    cmd = [sys.executable, "-m", "coopac", "sweep", *GRID, *SMALL, "--out", out, "--no-progress", *extra]
    if not wait:
        return subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900)


def done_files(out):
    return sorted(glob.glob(os.path.join(out, "*", "*", "seed*", "done.json")))


def test_grid_of_jobs():
    jobs = build_jobs(Config(seeds=[0, 1, 2]), ["Hopper-v5", "Ant-v5"], ["darc", "sd3"], ["none", "I", "II"], False)
    assert len(jobs) == 12 and all(j.cfg.seeds == [0, 1, 2] for j in jobs)
    split = build_jobs(Config(seeds=[0, 1]), ["Hopper-v5"], ["td3"], ["none"], True)
    assert [j.cfg.seeds for j in split] == [[0], [1]]


@pytest.mark.slow
def test_sweep_killed_half_way_restarts_without_redoing(tmp_path):
    out = str(tmp_path / "runs")
    proc = sweep(out, wait=False)
    deadline = time.time() + 600
    while len(done_files(out)) < 4 and time.time() < deadline:  # 2 of the 4 jobs
        assert proc.poll() is None, proc.stdout.read()
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {p: os.stat(p).st_mtime_ns for p in done_files(out)}
    assert 4 <= len(finished) < 8

    res = sweep(out)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "already done" in res.stdout
    assert len(done_files(out)) == 8  # 2 algos x 2 coop x 2 seeds
    for path, mtime in finished.items():
        assert os.stat(path).st_mtime_ns == mtime, f"{path} was redone"
    for metrics in glob.glob(os.path.join(out, "*", "*", "seed*", "metrics.csv")):
        steps = [line.split(",")[0] for line in open(metrics).read().splitlines()[1:]]
        assert steps == ["100", "200", "300"], metrics

    again = sweep(out)
    assert again.returncode == 0 and " 8 to run" not in again.stdout
    assert "0 to run" in again.stdout

    rep = subprocess.run(
        [sys.executable, "-m", "coopac", "report", out, "--out", str(tmp_path / "rep"), "--reps", "200"],
        capture_output=True,
        text=True,
    )
    assert rep.returncode == 0, rep.stderr
    table = open(tmp_path / "rep" / "table1.md").read()
    for row in ("| TD3 |", "| Our TD3 (I) |", "| DARC |", "| Our DARC (I) |"):
        assert row in table
    assert os.path.exists(tmp_path / "rep" / "curves_darc.png")


@pytest.mark.slow
def test_ray_backend_on_a_local_instance(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'coopac[ray]')")
    out = str(tmp_path / "runs")
    cmd = [
        sys.executable,
        "-m",
        "coopac",
        "sweep",
        "--envs",
        "Pendulum-v1",
        "--algos",
        "td3",
        "--coop",
        "none,II",
        *SMALL,
        "--out",
        out,
        "--backend",
        "ray",
        "--threads",
        "1",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    assert len(done_files(out)) == 4
    for path in done_files(out):
        assert "final_return" in json.load(open(path))


def test_one_thread_job_environment_is_accepted_by_xla():
    """A 1-thread job's XLA_FLAGS holds only real flags (XLA aborts on an unknown one) and pins the BLAS pools;
    more threads leave the caller's XLA_FLAGS alone."""
    from coopac.sweep import thread_env

    env = thread_env(1)
    tokens = env["XLA_FLAGS"].split()
    assert tokens[-1] == "--xla_cpu_multi_thread_eigen=false"
    assert all(t.startswith("--") for t in tokens)
    assert env["OMP_NUM_THREADS"] == "1"
    out = subprocess.run(
        [sys.executable, "-c", "import jax.numpy as jnp; print(float((jnp.ones(4) @ jnp.ones(4))))"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "4.0"
    assert thread_env(2).get("XLA_FLAGS") == os.environ.get("XLA_FLAGS")


def test_a_local_ray_instance_gets_the_cpus_of_workers_times_threads(monkeypatch):
    """--backend ray without an address starts Ray with --workers x --threads CPUs, so at most --workers jobs
    run at once (every CPU when --workers is not given)."""
    ray = pytest.importorskip("ray")
    from coopac import sweep

    seen = {}
    monkeypatch.setattr(ray, "init", lambda **kw: seen.update(kw))
    monkeypatch.setattr(ray, "shutdown", lambda: None)
    monkeypatch.setattr(sweep, "_todo", lambda jobs, backend: ([], []))
    assert sweep.run_ray([], None, threads=1, retries=0, workers=1) == [] and seen["num_cpus"] == 1
    sweep.run_ray([], None, threads=2, retries=0, workers=3)
    assert seen["num_cpus"] == 6
    sweep.run_ray([], None, threads=1, retries=0)
    assert seen["num_cpus"] == os.cpu_count()


def test_cpu_slots_are_disjoint_and_only_where_they_fit(monkeypatch):
    from coopac import resources, sweep

    monkeypatch.setattr(resources, "allowed_cpus", lambda: {0, 1, 2, 3, 6})
    assert sweep.cpu_slots(2, 1) == ["0", "1"]
    assert sweep.cpu_slots(2, 2) == ["0-1", "2-3"]
    assert sweep.cpu_slots(1, 5) == ["0-3,6"]
    assert sweep.cpu_slots(3, 2) is None  # 6 CPUs asked, 5 allowed: the jobs run unbound


@pytest.mark.parametrize(
    "text, cpus", [("0", {0}), (" 0 ", {0}), ("0-2", {0, 1, 2}), ("0,2", {0, 2}), ("0-1,3", {0, 1, 3})]
)
def test_coopac_cpus_lists(monkeypatch, text, cpus):
    from coopac import resources

    monkeypatch.setattr(resources, "allowed_cpus", lambda: {0, 1, 2, 3})
    monkeypatch.setenv("COOPAC_CPUS", text)
    assert resources.job_cpus() == cpus
    assert resources.cpu_list(cpus) == text.strip()


def test_bound_run_keeps_the_numbers_and_its_core(tmp_path):
    """A job bound by COOPAC_CPUS (as a local sweep binds each worker) trains the same numbers as an unbound
    one, bit for bit (the binding comes after XLA has sized its thread pool), with every thread on that CPU."""
    from coopac.resources import allowed_cpus

    cpu = max(allowed_cpus())
    probe = (
        "import os, sys; from coopac.cli import main; rc = main(sys.argv[1:]); "
        "print('CPUS', sorted({c for t in os.listdir('/proc/self/task') for c in os.sched_getaffinity(int(t))}))"
    )
    outs = {}
    for name, value in (("unbound", ""), ("bound", str(cpu))):
        out = str(tmp_path / name)
        argv = ["train", "--algo", "sw", "--coop", "II", "--env", "Pendulum-v1", *RUN, "--seeds", "0"]
        env = dict(os.environ, COOPAC_CPUS=value)
        res = subprocess.run(
            [sys.executable, "-c", probe, *argv, "--out", out, "--no-progress", "--no-tensorboard"],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert res.returncode == 0, res.stderr
        outs[name] = res.stdout.split("CPUS")[-1].strip()
        metrics = glob.glob(os.path.join(out, "*", "*", "seed0", "metrics.csv"))
        outs[name + "_metrics"] = open(metrics[0]).read()
    assert outs["bound"] == f"[{cpu}]"
    assert outs["bound_metrics"] == outs["unbound_metrics"]
    assert outs["bound_metrics"].count("\n") == 4  # header and three evaluations


@pytest.mark.parametrize("pin, xla_cpus", [("bind", "all"), ("isolate", 1)])
def test_pin_modes_place_the_job_and_record_xla_s_cpus(tmp_path, monkeypatch, pin, xla_cpus):
    """bind: the job starts with every CPU (XLA's pool, recorded as versions.cpus, as unbound) and binds
    later; isolate: it starts on its CPU, so XLA sees one."""
    from coopac import sweep
    from coopac.resources import allowed_cpus

    if pin == "isolate":  # XLA sees one CPU: its programs compile differently, so a cache of their own
        monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", jax_cache_dir(cpus=1))

    cpu = str(max(allowed_cpus()))
    cfg = Config(env="Pendulum-v1", steps=300, warmup=100, eval_every=100, eval_episodes=1, batch_size=32)
    cfg = dataclasses.replace(cfg, hidden=[32, 32], buffer_size=2000, seeds=[0], out=str(tmp_path))
    job = sweep.Job(cfg, ("--no-tensorboard",))
    code, log, state, _ = sweep.run_job_process(job, 1, cpu, pin)
    assert code == 0 and state == "done", open(log).read()[-2000:]
    assert f"({pin} CPUs {cpu})" in open(log).read()
    record = json.load(open(os.path.join(job.dirs[0], "config.json")))
    assert record["versions"]["cpus"] == (len(allowed_cpus()) if xla_cpus == "all" else 1)


def test_a_ray_task_asks_for_its_threads_memory_and_gpu_share():
    """One task = one job: num_cpus its threads, memory the run's own estimate (so that Ray packs no more
    jobs on a node than it holds), num_gpus the --gpus-per-job fraction (left out at 0)."""
    from coopac import sweep
    from coopac.plan import resolve
    from coopac.resources import estimate_memory

    cfg = Config(env="Pendulum-v1", algo="td3", coop="II", seeds=[0, 1], buffer_size=3000, out="/nowhere")
    job = sweep.Job(cfg)
    p = resolve(cfg)
    want = estimate_memory(p.learner, cfg, 2, 3000, p.seeds.concurrent(2))["total"]
    assert sweep.job_resources(job, 2, 0.25) == {"num_cpus": 2, "memory": want, "num_gpus": 0.25}
    assert sweep.job_resources(job, 1, 0.0) == {"num_cpus": 1, "memory": want}
    assert want > 2 * 3000 * p.learner.layout.width * 4  # the two seeds' replay buffers, at least
