"""``coopac sweep``: the grid env x algo x coop (x seeds) as runs, locally or on a Ray cluster.

One *job* is one configuration with all its seeds in one process (``--split-seeds``: one job per seed). A job
whose seed directories all hold ``done.json`` is skipped; one with a run directory but no ``done.json`` is
resumed from its checkpoint (``coopac train --resume``); the others start fresh. Jobs run as separate
``python -m coopac train`` processes, so a crash of one never takes the grid down, and results land in the
ordinary run directories whatever the backend.

``--stop-by WHEN`` (or SIGTERM to the sweep) stops every job at a checkpoint (``coopac.stopping``) and starts
no more: the same command later resumes them.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import os
import queue
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed

from coopac import rundir, stopping
from coopac.config import Config
from coopac.errors import BUSY, UserError
from coopac.flags import add_command, add_config_flags, add_stop_by_flag, config_from_args, given_fields, strict_int

SWEEP_DIR = ".sweep"


@dataclasses.dataclass
class Job:
    cfg: Config
    train_flags: tuple = ()  # per-job train flags that are not config (--no-tensorboard, --track, ...)

    @property
    def name(self) -> str:
        c = self.cfg
        seeds = "-".join(map(str, c.seeds))
        return f"{c.env}__{rundir.method_label(c.algo, c.coop, c.pairs)}__s{seeds}"

    @property
    def dirs(self) -> list[str]:
        c = self.cfg
        return [rundir.run_path(c.out, c.env, c.algo, c.coop, c.pairs, s) for s in c.seeds]

    def status(self) -> str:
        if all(os.path.exists(os.path.join(d, "done.json")) for d in self.dirs):
            return "done"
        if any(rundir.lock_holder(d) for d in self.dirs):  # another process is training it right now
            return "busy"
        if all(os.path.exists(os.path.join(d, "config.json")) for d in self.dirs):
            return "resume"
        return "new"

    def argv(self, status: str | None = None) -> list[str]:
        """The train command for the job's ``status`` (its current one by default: decided when it starts,
        so a retry resumes). Work is never overwritten: ``--overwrite`` only replaces what a start killed
        before its first checkpoint left (some seeds' config.json)."""
        status = status or self.status()
        if status == "resume":
            return ["train", "--resume", self.dirs[0], "--no-progress", *self.train_flags]
        path = os.path.join(self.cfg.out, SWEEP_DIR, "configs", f"{self.name}.json")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        rundir.write_json(path, self.cfg.to_dict())
        started = [d for d in self.dirs if os.path.exists(os.path.join(d, "config.json"))]
        untrained = not any(os.path.isdir(os.path.join(d, "checkpoint")) for d in started)
        overwrite = ["--overwrite"] if started and untrained else []
        return ["train", "--config", path, *overwrite, "--no-progress", *self.train_flags]


def build_jobs(
    base: Config,
    envs: list[str],
    algos: list[str],
    coops: list[str],
    split_seeds: bool,
    train_flags: tuple = (),
    explicit: set | frozenset = frozenset(),
) -> list[Job]:
    """One job per (env, algo, coop) (and seed, with ``split_seeds``); each job's ``--preset`` values are
    those of its own algo, for the fields not in ``explicit``."""
    from coopac import presets

    jobs = []
    for env, algo, coop in itertools.product(envs, algos, coops):
        groups = [[s] for s in base.seeds] if split_seeds else [list(base.seeds)]
        for seeds in groups:
            cfg = dataclasses.replace(  # out resolved here, on the driver: never a node's working directory
                base,
                env=env,
                algo=algo,
                coop=coop,
                seeds=seeds,
                method_args=dict(base.method_args),
                out=os.path.abspath(base.out),
            )
            cfg = presets.apply(cfg, set(explicit))
            cfg.validate()
            check_constants(cfg)
            jobs.append(Job(cfg, tuple(train_flags)))
    return jobs


def check_constants(cfg: Config) -> None:
    """The method constants a job will resolve (``--method-arg`` values, choices), checked before any job
    runs; the per-env warnings are the job's to print."""
    import warnings

    from coopac import methods
    from coopac.methods.constants import resolve

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            method = methods.get(cfg.algo)
            resolve(method, cfg.env, cfg.method_args)
    except ValueError as exc:
        raise UserError(f"{cfg.algo} on {cfg.env}: {exc}") from None


def thread_env(threads: int) -> dict:
    """Environment of a job process limited to ``threads`` compute threads (XLA and BLAS)."""
    env = dict(os.environ)
    if threads == 1:  # XLA's CPU dots (Eigen and YNNPACK) then run on the calling thread only
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "COOPAC_SEED_THREADS"):
        env[var] = str(threads)
    return env


PIN_MODES = ("bind", "isolate", "off")


def run_job_process(
    job: Job,
    threads: int,
    cpus: str | None = None,
    pin: str = "bind",
    deadline: float | None = None,
    started=None,
) -> tuple[int, str]:
    """Run one job to completion in a child process on ``cpus`` (a ``COOPAC_CPUS`` list) if given: ``bind``
    binds its threads once JAX has started (an unbound run's numbers), ``isolate`` starts it on them (XLA
    then sizes its thread pool for them: faster, other last bits). ``deadline``: the job stops there
    (``--stop-by``); ``started(process)`` is called with the child once it runs. Returns (exit code, log
    path)."""
    log = os.path.join(job.cfg.out, SWEEP_DIR, "logs", f"{job.name}.log")
    os.makedirs(os.path.dirname(log), exist_ok=True)
    status = job.status()  # now, where it runs: a retry after a lost node finds what the first try left
    if status in ("done", "busy"):
        with open(log, "a") as f:
            f.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {status}: not started\n")
        return (0 if status == "done" else BUSY), log
    env, start = thread_env(threads), None
    if cpus is not None and pin == "bind":
        env["COOPAC_CPUS"] = cpus
    elif cpus is not None and pin == "isolate":
        from coopac.resources import parse_cpus

        start = functools.partial(os.sched_setaffinity, 0, parse_cpus(cpus))
    with open(log, "a") as f:
        where = "" if cpus is None or pin == "off" else f" ({pin} CPUs {cpus})"
        command = job.argv(status)
        f.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')}{where} {' '.join(command)}\n")
        f.flush()
        argv = [sys.executable, "-m", "coopac", *command]
        if deadline is not None:
            argv += ["--stop-by", stopping.iso(deadline)]
        with subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=env, preexec_fn=start) as child:
            if started is not None:
                started(child)
            code = child.wait()
    return code, log


def cpu_slots(workers: int, threads: int) -> list[str] | None:
    """One disjoint set of ``threads`` CPUs per worker (``COOPAC_CPUS`` lists), when they fit on the CPUs
    this process may use; None when they do not (the jobs then run unbound). Two one-thread jobs on a
    2-core machine each keep a core of their own instead of migrating between both."""
    from coopac.resources import allowed_cpus, cpu_list

    cpus = sorted(allowed_cpus())
    if not hasattr(os, "sched_setaffinity") or workers * threads > len(cpus):
        return None
    return [cpu_list(cpus[k * threads : (k + 1) * threads]) for k in range(workers)]


def default_workers() -> tuple[int, int]:
    """(workers, threads per worker) for this machine: one job per core, one thread each (measured faster
    than one two-thread job on the 2-core machine, see the README)."""
    cores = os.cpu_count() or 1
    return cores, 1


def _todo(jobs: list[Job], backend: str) -> list[Job]:
    """The jobs to launch: not done, and not being trained by another process (its run lock is held)."""
    status = {id(j): j.status() for j in jobs}
    busy = [j for j in jobs if status[id(j)] == "busy"]
    for j in busy:
        print(f"busy   {j.name}: another coopac process holds its run directory; left to it", flush=True)
    todo = [j for j in jobs if status[id(j)] not in ("done", "busy")]
    done = sum(status[id(j)] == "done" for j in jobs)
    print(
        f"coopac sweep{'' if backend == 'local' else f' ({backend})'}: {len(jobs)} jobs, {done} already done, "
        f"{len(busy)} busy elsewhere, {len(todo)} to run",
        flush=True,
    )
    return todo


def run_local(
    jobs: list[Job],
    workers: int,
    threads: int,
    progress: bool = True,
    on_done=None,
    pin: str = "bind",
    deadline: float | None = None,
) -> list[tuple[Job, int, str]]:
    """Run the jobs not done on ``workers`` parallel processes, each worker's on CPUs of its own where they
    fit (``cpu_slots``; ``pin``: see ``run_job_process``, or ``off``); ``on_done(job, code, log)`` after each.
    At ``deadline``, or on SIGTERM (passed on to the jobs running), the jobs checkpoint and stop and no job
    starts any more; a job not started is reported with exit code 0 and no log."""
    todo = _todo(jobs, "local")
    children: set = set()

    def forward() -> None:  # SIGTERM: the jobs running checkpoint and stop
        for child in list(children):
            child.send_signal(signal.SIGTERM)

    stop = stopping.Stop(deadline, on_term=forward)
    slots = cpu_slots(workers, threads) if pin != "off" else None
    free: queue.Queue[str | None] = queue.Queue()
    for slot in list(slots) if slots else [None] * workers:
        free.put(slot)
    where = f", {pin} CPUs {' | '.join(slots)}" if slots else ""
    print(f"coopac sweep: {workers} workers x {threads} threads{where}", flush=True)

    def run(job: Job) -> tuple[int, str]:
        slot = free.get()
        try:
            if stop.due():
                return 0, ""
            code, log = run_job_process(job, threads, slot, pin, deadline, children.add)
            if stop.reason == "SIGTERM" and code == -signal.SIGTERM:  # signalled before it could checkpoint
                code = 0  # it resumes from its last checkpoint like any stopped job
            return code, log
        finally:
            free.put(slot)

    results = []
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="job", file=sys.stderr)
    with stop, ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run, job): job for job in todo}
        for fut in as_completed(futures):
            job = futures[fut]
            code, log = fut.result()
            results.append((job, code, log))
            _report_job(job, code, log)
            if on_done is not None:
                on_done(job, code, log)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return results


def run_ray(
    jobs: list[Job],
    address: str | None,
    threads: int,
    retries: int,
    workers: int | None = None,
    on_done=None,
    deadline: float | None = None,
) -> list[tuple[Job, int, str]]:
    """The jobs as Ray tasks of ``threads`` CPUs each; without ``address`` a local Ray instance with
    ``workers * threads`` CPUs (default: every CPU), so at most ``workers`` jobs run at once. At
    ``deadline`` the jobs checkpoint and stop, and a task that starts after it returns at once."""
    try:
        import ray
    except ImportError:
        raise UserError("--backend ray needs Ray: pip install 'coopac[ray]'") from None
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        cpus = os.cpu_count() if workers is None else workers * threads
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)

    @ray.remote(num_cpus=threads, max_retries=retries, retry_exceptions=True)
    def trial(job: Job) -> tuple[int, str]:
        if stopping.passed(deadline):
            return 0, ""
        code, log = run_job_process(job, threads, deadline=deadline)
        if code not in (0, 2, BUSY):  # bad input, or the run is another process's: retrying cannot help
            raise RuntimeError(f"{job.name} exited with {code}; see {log}")
        return code, log

    todo = _todo(jobs, "ray")
    pending = {trial.remote(job): job for job in todo}
    results = []
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ready[0])
            try:
                code, log = ray.get(ready[0])
            except Exception as exc:  # retries exhausted
                code, log = 1, str(exc).splitlines()[-1] if str(exc) else "ray task failed"
            results.append((job, code, log))
            _report_job(job, code, log)
            if on_done is not None:
                on_done(job, code, log)
    finally:
        ray.shutdown()
    return results


def _report_job(job: Job, code: int, log: str) -> None:
    if code == 0 and not log:
        print(f"later  {job.name}: not started (--stop-by or SIGTERM)", flush=True)
    elif code == 0 and job.status() != "done":
        print(f"paused {job.name}: stopped at a checkpoint (--stop-by or SIGTERM); rerun to resume", flush=True)
    elif code == 0:
        finals = []
        for d in job.dirs:
            path = os.path.join(d, "done.json")
            if os.path.exists(path):
                finals.append(json.load(open(path))["final_return"])
        text = ", ".join(f"{x:.1f}" for x in finals)
        print(f"done   {job.name}: final return {text}", flush=True)
    elif code == BUSY:  # another process locked it between the check and the start: it is theirs
        print(f"busy   {job.name}: another coopac process took its run directory first; left to it", flush=True)
    else:
        print(f"FAILED {job.name} (exit {code}); log: {log}", flush=True)


def failures(results: list[tuple[Job, int, str]]) -> list:
    """The results of jobs that failed: a job another process trains (exit ``BUSY``) did not."""
    return [r for r in results if r[1] not in (0, BUSY)]


def summary(jobs: list[Job], results: list[tuple[Job, int, str]]) -> str:
    """``k/n jobs done, f failed`` (and how many another process holds, and are left to a later run)."""
    done = sum(j.status() == "done" for j in jobs)
    failed = failures(results)
    busy = sum(r[1] == BUSY for r in results)
    left = len(jobs) - done - len(failed) - busy
    return (
        f"{done}/{len(jobs)} jobs done, {len(failed)} failed"
        + (f", {busy} busy elsewhere" if busy else "")
        + (f", {left} to resume" if left else "")
    )


def parse_list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def add_parser(sub) -> None:
    p = add_command(sub, "sweep", "run a grid of envs x algos x coop variants x seeds", __doc__)
    p.add_argument("--envs", required=True, type=parse_list, help="comma-separated Gymnasium ids")
    p.add_argument("--algos", required=True, type=parse_list, help="comma-separated base methods")
    p.add_argument(
        "--coop", dest="coops", type=parse_list, default=["none"], help="comma-separated coop variants (default: none)"
    )
    p.add_argument("--split-seeds", action="store_true", help="one process per seed instead of per configuration")
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local processes (default) or Ray tasks (a running cluster with --ray-address)",
    )
    p.add_argument("--workers", type=int, default=None, help="local: parallel jobs (default: one per core)")
    p.add_argument("--threads", type=int, default=None, help="compute threads per job (default: 1)")
    p.add_argument(
        "--ray-address", default=None, help="ray: address of a running cluster (default: start a local Ray instance)"
    )
    p.add_argument("--retries", type=int, default=3, help="ray: retries of a failed trial (it resumes)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar over the jobs")
    add_stop_by_flag(p, "every job checkpoints and stops at WHEN, and no job starts after it")
    add_pin_flag(p)
    add_job_flags(p)
    add_config_flags(p, skip=("algo", "env", "coop"))
    p.set_defaults(handler=cmd_sweep)


def add_pin_flag(p) -> None:
    p.add_argument(
        "--pin",
        choices=PIN_MODES,
        default="bind",
        help="local: each worker's jobs on CPUs of their own, where workers x threads fit: bind (default) their "
        "threads once JAX has started (the numbers of an unbound run), isolate from the start (faster; XLA "
        "sizes its pool for them, so the last bits differ from an unbound run's), or off",
    )


def add_job_flags(p) -> None:
    """The train flags that are not config but make sense per job; passed on to every job's train."""
    p.add_argument("--no-tensorboard", action="store_true", help="jobs write no TensorBoard events")
    p.add_argument("--keep-checkpoints", type=strict_int, default=None, metavar="N", help="jobs keep N checkpoints")
    p.add_argument("--track", default=None, help="jobs also log to: none (default) or wandb")
    p.add_argument(
        "--video-every",
        type=strict_int,
        default=None,
        metavar="K",
        help="jobs film an evaluation episode every K steps (extra 'video')",
    )
    p.add_argument(
        "--max-memory",
        default=None,
        metavar="SIZE",
        help="jobs refuse to start above SIZE, e.g. 8G (default auto: 85%% of the machine's RAM)",
    )


def job_flags(args) -> tuple:
    flags = ["--no-tensorboard"] if args.no_tensorboard else []
    for name in ("track", "video_every", "max_memory", "keep_checkpoints"):
        value = getattr(args, name)
        if value is not None:
            flags += ["--" + name.replace("_", "-"), str(value)]
    if args.video_every is not None and args.video_every < 0:
        raise UserError(f"--video-every must be an integer >= 0, got {args.video_every}")
    if args.keep_checkpoints is not None and args.keep_checkpoints < 1:  # once, not as each job's failure
        raise UserError(f"--keep-checkpoints must be a positive integer, got {args.keep_checkpoints}")
    if args.max_memory not in (None, "auto", "none", "off"):
        from coopac.resources import parse_size

        parse_size(args.max_memory)  # one line now rather than in every job
    return tuple(flags)


def check_counts(**counts) -> None:
    """``--workers``, ``--threads`` (positive) and ``--retries`` (>= 0), where given: one line for a bad one."""
    for name, value in counts.items():
        low = 0 if name == "retries" else 1
        if value is not None and value < low:
            raise UserError(f"--{name} must be {'>= 0' if low == 0 else 'a positive integer'}, got {value}")


def cmd_sweep(args) -> int:
    base = config_from_args(args)
    for flag, values in (("--envs", args.envs), ("--algos", args.algos), ("--coop", args.coops)):
        if not values:
            raise UserError(f"{flag} is empty; give at least one, comma-separated")
    check_counts(workers=args.workers, threads=args.threads, retries=args.retries)
    for env in args.envs:
        from coopac.envs import make_env

        make_env(env).close()
    jobs = build_jobs(base, args.envs, args.algos, args.coops, args.split_seeds, job_flags(args), given_fields(args))
    rundir.check_out_dir(base.out)
    workers, threads = default_workers()
    workers = workers if args.workers is None else args.workers
    threads = threads if args.threads is None else args.threads
    if args.backend == "ray":
        results = run_ray(jobs, args.ray_address, threads, args.retries, workers=args.workers, deadline=args.stop_by)
    else:
        results = run_local(jobs, workers, threads, progress=not args.no_progress, pin=args.pin, deadline=args.stop_by)
    failed = failures(results)
    print(f"coopac sweep: {summary(jobs, results)}", flush=True)
    return 1 if failed else 0
