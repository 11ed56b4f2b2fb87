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

import contextlib
import dataclasses
import functools
import hashlib
import itertools
import json
import os
import posixpath
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import NamedTuple

from coopac import plugins, rundir, stopping
from coopac.config import Config
from coopac.errors import BUSY, UserError
from coopac.flags import add_config_flags, add_stop_by_flag, config_from_args, given_fields, strict_int

SWEEP_DIR = ".sweep"


@dataclasses.dataclass
class Job:
    cfg: Config
    train_flags: tuple = ()  # per-job train flags that are not config (--no-tensorboard, --track, ...)
    storage: str | None = None  # a storage URI (coopac.mirror): the job trains in node-local scratch, runs live there

    @property
    def name(self) -> str:
        c = self.cfg
        seeds = "-".join(map(str, c.seeds))
        return f"{c.env}__{rundir.method_label(c.algo, c.coop, c.pairs)}__s{seeds}"

    @property
    def dirs(self) -> list[str]:
        c = self.cfg
        return [rundir.run_path(c.out, c.env, c.algo, c.coop, c.pairs, s) for s in c.seeds]

    @property
    def rel_dirs(self) -> list[str]:
        """The seed directories relative to ``--out``: their place on storage."""
        return [os.path.relpath(d, self.cfg.out).replace(os.sep, "/") for d in self.dirs]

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
        before its first checkpoint left (some seeds' config.json, the rows of its first evaluations), which
        ``--resume`` refuses to train over."""
        from coopac.checkpoint import steps
        from coopac.resume import work_without_checkpoint

        status = status or self.status()
        if status == "resume" and not work_without_checkpoint(self.dirs):
            return ["train", "--resume", self.dirs[0], "--no-progress", *self.train_flags]
        path = os.path.join(self.cfg.out, SWEEP_DIR, "configs", f"{self.name}.json")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        rundir.write_json(path, self.cfg.to_dict())
        started = [d for d in self.dirs if os.path.exists(os.path.join(d, "config.json"))]
        untrained = not any(steps(os.path.join(d, "checkpoint")) for d in started)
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
            plugins.settle(cfg)
            check_constants(cfg)
            jobs.append(Job(cfg, tuple(train_flags)))
    return jobs


def check_constants(cfg: Config) -> None:
    """The method a job will resolve (``--method-arg`` values, choices, the layout they set), checked before any
    job runs; the per-env warnings are the job's to print."""
    import warnings

    from coopac import methods
    from coopac.methods.constants import resolve_method

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            resolve_method(methods.get(cfg.algo), cfg.env, cfg.method_args)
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


class Outcome(NamedTuple):
    """How one job's process ended, decided where it ran: ``state`` is done, stopped (at a checkpoint: it
    resumes), later (not started: a deadline), busy (another process holds it) or failed; ``finals``: the
    final return of each seed when done."""

    code: int
    log: str
    state: str
    finals: tuple = ()


def _outcome(job: Job, code: int, log: str) -> Outcome:
    if code == BUSY:
        return Outcome(code, log, "busy")
    if code != 0:
        return Outcome(code, log, "failed")
    if job.status() != "done":
        return Outcome(code, log, "stopped")
    finals = tuple(json.load(open(os.path.join(d, "done.json")))["final_return"] for d in job.dirs)
    return Outcome(code, log, "done", finals)


def scratch_root(storage: str) -> str:
    """Where a job of ``storage`` trains on this node: ``$COOPAC_SCRATCH`` (default: the temporary
    directory's ``coopac-scratch``), one directory per storage."""
    base = os.environ.get("COOPAC_SCRATCH") or os.path.join(tempfile.gettempdir(), "coopac-scratch")
    return os.path.join(base, hashlib.sha1(storage.encode()).hexdigest()[:12])


def _die_with_parent() -> None:
    """In the child, before exec: SIGKILL when the process that started it dies (a Ray worker whose node
    died), so that no orphan keeps writing to storage beside the retry."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def run_from_storage(
    job: Job, threads: int, cpus=None, pin="off", deadline=None, started=None, before_exec=None
) -> Outcome:
    """Run ``job`` in this node's scratch directory: its seed directories restored from storage first
    (``mirror.pull``), then trained with ``--mirror`` (each checkpoint and the end pushed), its log appended
    to storage's. A job done there is not run; once done, its scratch copy is removed."""
    from coopac import mirror

    store = mirror.Storage(job.storage)
    scratch = scratch_root(store.uri)
    here = Job(dataclasses.replace(job.cfg, out=scratch), job.train_flags)
    for d, rel in zip(here.dirs, job.rel_dirs):
        mirror.pull(store, rel, d)
    log_rel = f"{SWEEP_DIR}/logs/{job.name}.log"
    log = os.path.join(scratch, SWEEP_DIR, "logs", f"{job.name}.log")
    if os.path.exists(log):
        os.unlink(log)
    if store.exists(log_rel):  # the log of earlier tries goes on
        store.get(log_rel, log)
    root = store.join(posixpath.dirname(job.rel_dirs[0]))
    here = dataclasses.replace(here, train_flags=(*job.train_flags, "--mirror", root))
    out = _run_process(here, threads, cpus, pin, deadline, started, before_exec)
    store.put(out.log, log_rel)
    if out.state == "done":  # all of it is on storage: nothing stays only on scratch
        for d in here.dirs:
            shutil.rmtree(d, ignore_errors=True)
            with contextlib.suppress(OSError):
                os.unlink(rundir.lock_path(d))
    return out._replace(log=store.join(log_rel))


def run_job_process(
    job: Job,
    threads: int,
    cpus: str | None = None,
    pin: str = "bind",
    deadline: float | None = None,
    started=None,
    before_exec=None,
) -> Outcome:
    """Run one job to completion in a child process on ``cpus`` (a ``COOPAC_CPUS`` list) if given: ``bind``
    binds its threads once JAX has started (an unbound run's numbers), ``isolate`` starts it on them (XLA
    then sizes its thread pool for them: faster, other last bits). ``deadline``: the job stops there
    (``--stop-by``); ``started(process)`` is called with the child once it runs, ``before_exec()`` in the
    child before it starts. A job with ``storage`` runs from it (``run_from_storage``)."""
    if job.storage is not None:
        return run_from_storage(job, threads, cpus, pin, deadline, started, before_exec)
    return _run_process(job, threads, cpus, pin, deadline, started, before_exec)


def _run_process(job, threads, cpus, pin, deadline, started, before_exec=None) -> Outcome:
    log = os.path.join(job.cfg.out, SWEEP_DIR, "logs", f"{job.name}.log")
    os.makedirs(os.path.dirname(log), exist_ok=True)
    status = job.status()  # now, where it runs: a retry after a lost node finds what the first try left
    if status in ("done", "busy"):
        with open(log, "a") as f:
            f.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {status}: not started\n")
        return _outcome(job, 0 if status == "done" else BUSY, log)
    env, hooks = thread_env(threads), [before_exec] if before_exec else []
    if cpus is not None and pin == "bind":
        env["COOPAC_CPUS"] = cpus
    elif cpus is not None and pin == "isolate":
        from coopac.resources import parse_cpus

        hooks.append(functools.partial(os.sched_setaffinity, 0, parse_cpus(cpus)))
    start = (lambda: [hook() for hook in hooks]) if hooks else None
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
    return _outcome(job, code, log)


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


def _todo(jobs: list[Job], backend: str) -> tuple[list[Job], list[tuple[Job, Outcome]]]:
    """The jobs to launch (not done, and not being trained by another process: its run lock is held), and
    the outcomes of the others."""
    status = {id(j): j.status() for j in jobs}
    busy = [j for j in jobs if status[id(j)] == "busy"]
    for j in busy:
        print(f"busy   {j.name}: another coopac process holds its run directory; left to it", flush=True)
    todo = [j for j in jobs if status[id(j)] not in ("done", "busy")]
    skipped = [(j, Outcome(0 if status[id(j)] == "done" else BUSY, "", status[id(j)])) for j in jobs if j not in todo]
    done = sum(status[id(j)] == "done" for j in jobs)
    print(
        f"coopac sweep{'' if backend == 'local' else f' ({backend})'}: {len(jobs)} jobs, {done} already done, "
        f"{len(busy)} busy elsewhere, {len(todo)} to run",
        flush=True,
    )
    return todo, skipped


def run_local(
    jobs: list[Job],
    workers: int,
    threads: int,
    progress: bool = True,
    on_done=None,
    pin: str = "bind",
    deadline: float | None = None,
) -> list[tuple[Job, Outcome]]:
    """Run the jobs not done on ``workers`` parallel processes, each worker's on CPUs of its own where they
    fit (``cpu_slots``; ``pin``: see ``run_job_process``, or ``off``); ``on_done(job, outcome)`` after each.
    At ``deadline``, or on SIGTERM (passed on to the jobs running), the jobs checkpoint and stop and no job
    starts any more. Returns every job's outcome (those not run: done, busy, or later)."""
    todo, results = _todo(jobs, "local")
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

    def run(job: Job) -> Outcome:
        slot = free.get()
        try:
            if stop.due():
                return Outcome(0, "", "later")
            out = run_job_process(job, threads, slot, pin, deadline, children.add)
            if stop.reason == "SIGTERM" and out.code == -signal.SIGTERM:  # signalled before it could checkpoint
                out = out._replace(code=0, state="stopped")  # it resumes from its last checkpoint
            return out
        finally:
            free.put(slot)

    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="job", file=sys.stderr)
    with stop, ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run, job): job for job in todo}
        for fut in as_completed(futures):
            job = futures[fut]
            _finished(job, fut.result(), results, on_done)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return results


def _finished(job: Job, out: Outcome, results: list, on_done) -> None:
    results.append((job, out))
    _report_job(job, out)
    if on_done is not None:
        on_done(job, out)


class Preempted(RuntimeError):
    """The task's worker got SIGTERM (its node is going away): the job stopped at a checkpoint, synced,
    and is retried on another node."""


def ray_task(job: Job, threads: int, deadline: float | None) -> Outcome:
    """One job as the body of a Ray task: SIGTERM (a node drained or preempted) is passed on to the job,
    which checkpoints and pushes, then the task fails so that Ray runs it again elsewhere; the job's
    process dies with the worker (``_die_with_parent``); the segment records the Ray node."""
    import ray

    if stopping.passed(deadline):
        return Outcome(0, "", "later")
    os.environ["COOPAC_NODE"] = ray.get_runtime_context().get_node_id()
    children: set = set()
    stop = stopping.Stop(None, on_term=lambda: [c.send_signal(signal.SIGTERM) for c in list(children)])
    with stop:
        out = run_job_process(job, threads, deadline=deadline, started=children.add, before_exec=_die_with_parent)
    if stop.reason == "SIGTERM" and out.state != "done":
        raise Preempted(f"{job.name}: SIGTERM at its node; stopped at a checkpoint, to be retried")
    if out.state == "failed" and out.code != 2:  # exit 2 is bad input: retrying cannot help
        raise RuntimeError(f"{job.name} exited with {out.code}; see {out.log}")
    return out


def job_resources(job: Job, threads: int, gpus: float) -> dict:
    """What one job asks of Ray: ``threads`` CPUs, the memory ``resources.estimate_memory`` gives for it
    (so that a node is not packed with more jobs than it holds) and ``gpus`` (a fraction: jobs share one)."""
    from coopac.plan import resolve

    need = {"num_cpus": threads, "memory": int(resolve(job.cfg).memory["total"])}
    if gpus:
        need["num_gpus"] = gpus
    return need


def run_ray(
    jobs: list[Job],
    address: str | None,
    threads: int,
    retries: int,
    workers: int | None = None,
    on_done=None,
    deadline: float | None = None,
    gpus: float = 0.0,
) -> list[tuple[Job, Outcome]]:
    """The jobs as Ray tasks (``job_resources``); without ``address`` a local Ray instance with
    ``workers * threads`` CPUs (default: every CPU), so at most ``workers`` jobs run at once. A failed or
    preempted task is retried ``retries`` times, from what its run directory (or storage) holds. At
    ``deadline`` the jobs checkpoint and stop, and a task that starts after it returns at once."""
    try:
        import ray
    except ImportError:
        raise UserError("--backend ray needs Ray: pip install 'coopac[ray]'") from None
    todo, results = _todo(jobs, "ray")
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        cpus = os.cpu_count() if workers is None else workers * threads
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
    trial = ray.remote(max_retries=retries, retry_exceptions=True)(ray_task)
    pending = {trial.options(**job_resources(j, threads, gpus)).remote(j, threads, deadline): j for j in todo}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ready[0])
            try:
                out = ray.get(ready[0])
            except Exception as exc:  # retries exhausted
                out = Outcome(1, str(exc).splitlines()[-1] if str(exc) else "ray task failed", "failed")
            _finished(job, out, results, on_done)
    finally:
        ray.shutdown()
    return results


def _report_job(job: Job, out: Outcome) -> None:
    if out.state == "later":
        print(f"later  {job.name}: not started (--stop-by or SIGTERM)", flush=True)
    elif out.state == "stopped":
        print(f"paused {job.name}: stopped at a checkpoint (--stop-by or SIGTERM); rerun to resume", flush=True)
    elif out.state == "done":
        print(f"done   {job.name}: final return {', '.join(f'{x:.1f}' for x in out.finals)}", flush=True)
    elif out.state == "busy":  # another process locked it between the check and the start: it is theirs
        print(f"busy   {job.name}: another coopac process took its run directory first; left to it", flush=True)
    else:
        why = _last_error(out.log)
        print(f"FAILED {job.name} (exit {out.code}){': ' + why if why else ''}; log: {out.log}", flush=True)


def _last_error(log: str) -> str:
    """The last one-line error of a job's log (``coopac: error: ...``, ``coopac: storage error: ...``), where
    the log is a local file."""
    last = ""
    try:
        with open(log, errors="replace") as f:
            for line in f:
                if re.match(r"coopac: (\w+ )?error: ", line):
                    last = line.strip()
    except OSError:  # on storage, or gone
        return ""
    return last


def failures(results: list[tuple[Job, Outcome]]) -> list:
    """The results of jobs that failed: a job another process trains (exit ``BUSY``) did not."""
    return [r for r in results if r[1].state == "failed"]


def summary(jobs: list[Job], results: list[tuple[Job, Outcome]]) -> str:
    """``k/n jobs done, f failed`` (and how many another process holds, and are left to a later run), from
    each job's outcome where it ran."""
    states = [out.state for _, out in results]
    done, failed, busy = states.count("done"), states.count("failed"), states.count("busy")
    left = len(jobs) - done - failed - busy
    return (
        f"{done}/{len(jobs)} jobs done, {failed} failed"
        + (f", {busy} busy elsewhere" if busy else "")
        + (f", {left} to resume" if left else "")
    )


def parse_list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def add_arguments(p) -> None:
    """``coopac sweep``'s flags, on the parser ``coopac.cli`` made for it."""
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
    add_storage_flags(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar over the jobs")
    add_stop_by_flag(p, "every job checkpoints and stops at WHEN, and no job starts after it")
    add_pin_flag(p)
    add_job_flags(p)
    add_config_flags(p, skip=("algo", "env", "coop"))
    p.set_defaults(handler=cmd_sweep)


def add_storage_flags(p, gpus: bool = True) -> None:
    p.add_argument(
        "--storage",
        default=None,
        metavar="URI",
        help="the runs live on storage: a path every node sees, or a pyarrow.fs URI (s3://, gs://, hdfs://); "
        "each job trains in node-local scratch ($COOPAC_SCRATCH) and syncs its run there at every checkpoint "
        "(docs/cluster.md); replaces --out",
    )
    if gpus:
        p.add_argument(
            "--gpus-per-job",
            type=float,
            default=0.0,
            metavar="G",
            help="ray: GPUs each job asks for (a fraction shares one GPU among jobs; default 0)",
        )


def storage_jobs(jobs: list[Job], storage) -> list[Job]:
    """The jobs with their runs on ``storage`` (a ``mirror.Storage``; None: as they are)."""
    return jobs if storage is None else [dataclasses.replace(j, storage=storage.uri) for j in jobs]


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


def with_storage(args, field: str, body) -> int:
    """``body(args, storage)``. With ``--storage`` (a ``mirror.Storage`` then; else None) the runs' root,
    ``args.<field>`` (``out`` or ``runs``), is a local copy of storage's rows for the command's life: the
    driver's view of the runs."""
    if args.storage is None:
        return body(args, None)
    from coopac import mirror

    if getattr(args, field) is not None:
        raise UserError(f"--storage replaces --{field}: the runs live on storage; give one of them")
    local = mirror.Storage(args.storage)
    if local.fs.type_name == "local":  # a run directory is written by its own run only
        rundir.refuse_inside_run(local.base, "--storage", "keep the runs on a storage of their own")
    with mirror.rows_view(args.storage) as (storage, rows):
        setattr(args, field, rows)
        return body(args, storage)


def cmd_sweep(args) -> int:
    return with_storage(args, "out", _sweep)


def _sweep(args, storage) -> int:
    base = config_from_args(args)
    for flag, values in (("--envs", args.envs), ("--algos", args.algos), ("--coop", args.coops)):
        if not values:
            raise UserError(f"{flag} is empty; give at least one, comma-separated")
    check_counts(workers=args.workers, threads=args.threads, retries=args.retries)
    if args.gpus_per_job < 0:
        raise UserError(f"--gpus-per-job must be >= 0, got {args.gpus_per_job}")
    for env in args.envs:
        from coopac.envs import make_env

        make_env(env).close()
    jobs = build_jobs(base, args.envs, args.algos, args.coops, args.split_seeds, job_flags(args), given_fields(args))
    jobs = storage_jobs(jobs, storage)
    rundir.check_out_dir(base.out)
    workers, threads = default_workers()
    workers = workers if args.workers is None else args.workers
    threads = threads if args.threads is None else args.threads
    if args.backend == "ray":
        results = run_ray(
            jobs, args.ray_address, threads, args.retries, args.workers, None, args.stop_by, args.gpus_per_job
        )
    else:
        results = run_local(jobs, workers, threads, progress=not args.no_progress, pin=args.pin, deadline=args.stop_by)
    failed = failures(results)
    print(f"coopac sweep: {summary(jobs, results)}", flush=True)
    return 1 if failed else 0
