"""Reliability: resume never throws work away, one writer per run, wrap-around resume is exact, and every bad
value from any source (flags, --config, --method-arg, sweep, report, eval) is one line, exit 2, nothing written."""

import hashlib
import json
import os
import shutil
import signal
import time

import numpy as np
import pytest
from conftest import small_flags
from test_resume import ARGS, coopac, final_arrays, train_args

from coopac import checkpoint as ckpt
from coopac.cli import main
from coopac.errors import BUSY

SMALL = small_flags(hidden=[16, 16], buffer_size=None)


def tree_digest(root) -> dict:
    """{relative path: sha256} of every file below ``root`` (empty when it does not exist)."""
    out = {}
    for here, _, files in os.walk(root):
        for name in files:
            path = os.path.join(here, name)
            out[os.path.relpath(path, root)] = hashlib.sha256(open(path, "rb").read()).hexdigest()
    return out


def train(out, *extra):
    return main(["train", "--env", "Pendulum-v1", *SMALL, "--out", str(out), *extra])


# -- resume keeps every checkpointed step ---------------------------------------------------------------
def test_missing_seed_directory_is_refused_and_the_survivor_untouched(tmp_path, capsys):
    out = tmp_path / "runs"
    assert train(out, "--seeds", "0,1") == 0
    run = out / "Pendulum-v1" / "td3"
    shutil.rmtree(run / "seed1")
    before = tree_digest(run / "seed0")
    rc = main(["train", "--resume", str(run / "seed0"), "--no-progress", "--no-tensorboard"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "seed 1" in err and "is missing" in err and len(err.splitlines()) == 1
    assert tree_digest(run / "seed0") == before  # byte-identical: nothing retrained, nothing rewritten
    assert not (run / "seed1").exists()


def test_resume_refuses_to_train_over_rows_it_cannot_continue(tmp_path, capsys):
    """Rows with no checkpoint to continue from (committed evidence keeps its rows and done.json, no
    checkpoint; a run stopped before its first checkpoint) are refused by --resume and --resume --steps N, one
    line, every file byte-identical; the stop's advice and a sweep's retry use --overwrite instead. With no
    row yet, --resume starts again in place and gives the run's rows."""
    from coopac.config import Config
    from coopac.resume import how_to_continue
    from coopac.sweep import Job

    out = tmp_path / "runs"
    assert train(out) == 0
    run, seed = out / "Pendulum-v1" / "td3", out / "Pendulum-v1" / "td3" / "seed0"
    rows = open(seed / "metrics.csv").read()
    shutil.rmtree(seed / "checkpoint")
    resume = ["train", "--resume", str(seed), "--no-progress", "--no-tensorboard"]
    for state, extra in (("a finished run", []), ("a finished run", ["--steps", "800"]), ("a run", [])):
        if state == "a run":
            os.unlink(seed / "done.json")
        before = tree_digest(run)
        rc = main([*resume, *extra])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1, err
        assert f"{seed} holds {state} with 3 evaluation rows (to step 600) and no seed has a checkpoint" in err
        assert tree_digest(run) == before  # config.json keeps its budget too
    assert how_to_continue([0], [str(seed)]).startswith("the same command with --overwrite")
    job = Job(Config.from_record(json.load(open(seed / "config.json"))["config"]))
    assert job.dirs == [str(seed)] and job.status() == "resume"
    argv = job.argv()
    assert argv[:2] == ["train", "--config"] and "--overwrite" in argv and "--resume" not in argv
    header = rows.splitlines(keepends=True)[0]
    (seed / "metrics.csv").write_text(header)  # killed before its first evaluation: nothing to keep
    assert how_to_continue([0], [str(seed)]) == f"coopac train --resume {seed}"
    assert job.argv()[:3] == ["train", "--resume", str(seed)]
    assert main(resume) == 0
    assert open(seed / "metrics.csv").read() == rows  # started again in place: the same rows


def test_resume_refuses_a_run_whose_files_are_symbolic_links(tmp_path, capsys):
    """A seed directory whose own file (metrics.csv) or checkpoint is a link to elsewhere (a hostile or careless
    copy) is refused by --resume before anything is written: through the link its rows would be appended to,
    and old checkpoints removed from, the target."""
    out = tmp_path / "runs"
    assert train(out, "--steps", "400") == 0
    seed = out / "Pendulum-v1" / "td3" / "seed0"
    os.unlink(seed / "done.json")  # a run to continue
    outside = tmp_path / "outside"
    outside.mkdir()
    for name in ("metrics.csv", os.path.join("checkpoint", "step-400")):
        target = outside / os.path.basename(name)
        shutil.move(str(seed / name), str(target))
        os.symlink(target, seed / name)
        before, outside_before = tree_digest(seed), tree_digest(outside)
        rc = main(["train", "--resume", str(seed), "--steps", "600", "--no-progress", "--no-tensorboard"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and err == f"coopac: error: {seed / name} is a symbolic link: a run writes only its own " + (
            "files (copy the target in its place); nothing was changed"
        )
        assert tree_digest(seed) == before and tree_digest(outside) == outside_before
        os.unlink(seed / name)
        shutil.move(str(target), str(seed / name))  # put back: the next case
    metrics = (seed / "metrics.csv").read_bytes()  # rows that are not text: one line, nothing changed
    (seed / "metrics.csv").write_bytes(b"\x00\xff\xfe rows\n")
    before = tree_digest(seed)
    rc = main(["train", "--resume", str(seed), "--steps", "600", "--no-progress", "--no-tensorboard"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == f"coopac: error: cannot read {seed / 'metrics.csv'}: not UTF-8 text (byte 1)", err
    assert tree_digest(seed) == before
    (seed / "metrics.csv").write_bytes(metrics)
    # the seed directory itself a link: its lock would lie beside the link, not beside the run it continues
    linked = tmp_path / "elsewhere" / "Pendulum-v1" / "td3"
    linked.mkdir(parents=True)
    os.symlink(seed, linked / "seed0")
    before = tree_digest(seed)
    rc = main(["train", "--resume", str(linked / "seed0"), "--steps", "800", "--no-progress", "--no-tensorboard"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == (
        f"coopac: error: {linked / 'seed0'} is a symbolic link to {os.path.realpath(seed)}: resume the run where "
        f"it is (coopac train --resume {os.path.realpath(seed)}); nothing was changed"
    )
    assert tree_digest(seed) == before
    assert train(tmp_path / "elsewhere", "--overwrite") == 0  # --overwrite replaces the link, not its target
    assert not os.path.islink(linked / "seed0") and (linked / "seed0" / "done.json").exists()
    assert tree_digest(seed) == before
    assert main(["train", "--resume", str(seed), "--steps", "600", "--no-progress", "--no-tensorboard"]) == 0


def test_no_run_sweep_campaign_or_video_is_written_inside_a_run_directory(tmp_path, capsys):
    """A run directory (config.json beside its rows) is written by its own trainer only: train, sweep and
    reproduce roots, a campaign's evidence and an eval's video inside one (any depth, or through a symlink)
    are one line, exit 2, every file as it was."""
    seed = tmp_path / "evidence" / "HalfCheetah-v5" / "sw" / "seed0"  # as committed: rows, no checkpoint
    seed.mkdir(parents=True)
    (seed / "config.json").write_text(json.dumps({"config": {}, "seed": 0}))
    (seed / "metrics.csv").write_text("step,return_mean\n5000,-1.5\n")
    os.symlink(seed, tmp_path / "link")
    before = tree_digest(tmp_path / "evidence")
    commands = [
        ["train", "--env", "Pendulum-v1", *SMALL, "--out", str(seed / "inner")],
        ["train", "--env", "Pendulum-v1", *SMALL, "--out", str(tmp_path / "link" / "deep" / "er")],
        ["sweep", "--envs", "Pendulum-v1", "--algos", "td3", *SMALL, "--out", str(seed)],
        ["reproduce", "run", "paper", "--cells", "sw:HalfCheetah", "--coops", "none", "--seeds", "0", "--runs",
         str(seed / "runs"), "--results", str(tmp_path / "results")],
        ["reproduce", "collect", "paper", "--cells", "sw:HalfCheetah", "--runs", str(tmp_path), "--results",
         str(seed / "results")],
        ["eval", str(seed), "--video", str(seed / "videos" / "again.mp4")],
    ]  # fmt: skip
    for argv in commands:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"is inside the run directory {os.path.realpath(seed)}" in err, err
    assert tree_digest(tmp_path / "evidence") == before and not (tmp_path / "results").exists()


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("algo", "darc", "different config (algo)"),
        ("buffer_size", 4000, "config.json was edited after the run started"),
    ],
)
def test_edited_config_is_refused_not_started_elsewhere(tmp_path, capsys, key, value, message):
    """An edited config.json (another method; another buffer, whose replay file no longer fits) is one line,
    offers no --overwrite for a run that has results, and leaves every file as it was."""
    out = tmp_path / "runs"
    assert train(out, "--buffer-size", "3000") == 0
    seed_dir = out / "Pendulum-v1" / "td3" / "seed0"
    record = json.load(open(seed_dir / "config.json"))
    record["config"][key] = value
    json.dump(record, open(seed_dir / "config.json", "w"))
    os.unlink(seed_dir / "done.json")
    before = tree_digest(out)
    rc = main(["train", "--resume", str(seed_dir), "--no-progress", "--no-tensorboard"])
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("coopac: warning:")]
    assert rc == 2 and len(err) == 1 and message in err[0] and "--overwrite" not in err[0]
    assert tree_digest(out) == before and not (out / "Pendulum-v1" / "darc").exists()


@pytest.mark.slow
def test_moved_run_resumes_in_place(tmp_path):
    """A run killed mid-way and then moved out of <out>/<env>/<method>/ resumes where it now is, and ends as
    the uninterrupted run does."""
    ref_out, run_out = str(tmp_path / "ref"), str(tmp_path / "runs")
    rc, _, err = coopac(ARGS + ["--out", ref_out])
    assert rc == 0, err
    rc, _, _ = coopac(ARGS + ["--out", run_out], env={"COOPAC_FAULT_KILL_IN_CHECKPOINT": "600"})
    assert rc == -signal.SIGKILL
    elsewhere = tmp_path / "elsewhere" / "td3-moved"
    shutil.move(os.path.join(run_out, "Pendulum-v1", "td3"), str(elsewhere))
    rc, _, err = coopac(["train", "--resume", str(elsewhere / "seed0"), "--no-progress", "--no-tensorboard"])
    assert rc == 0, err
    assert not os.path.exists(os.path.join(run_out, "Pendulum-v1", "td3"))  # nothing recreated at the old place
    ref_dir = os.path.join(ref_out, "Pendulum-v1", "td3", "seed0")
    assert open(elsewhere / "seed0" / "metrics.csv").read() == open(os.path.join(ref_dir, "metrics.csv")).read()


@pytest.mark.slow
def test_wraparound_resume_is_bit_exact_under_sigkill(tmp_path):
    """A 300-transition buffer in a 1400-step run wraps four times; killed mid-training after it wrapped and
    resumed, the run equals an uninterrupted one bit for bit (the undo log restores overwritten rows)."""
    args = train_args(buffer_size=300)
    ref_out, run_out = str(tmp_path / "ref"), str(tmp_path / "killed")
    rc, _, err = coopac(args + ["--out", ref_out])
    assert rc == 0, err
    seed_dir = os.path.join(run_out, "Pendulum-v1", "td3", "seed0")
    proc = coopac(args + ["--out", run_out], wait=False)
    deadline = time.time() + 300
    while 800 not in ckpt.steps(os.path.join(seed_dir, "checkpoint")) and time.time() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.02)
    time.sleep(0.5)  # well past the checkpoint: rows it needs have been overwritten since
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert os.path.getsize(os.path.join(seed_dir, "replay", "undo.bin")) > 0
    rc, _, err = coopac(["train", "--resume", seed_dir, "--no-progress", "--no-tensorboard"])
    assert rc == 0, err
    ref_dir = os.path.join(ref_out, "Pendulum-v1", "td3", "seed0")
    assert open(os.path.join(seed_dir, "metrics.csv")).read() == open(os.path.join(ref_dir, "metrics.csv")).read()
    got, want = final_arrays(seed_dir), final_arrays(ref_dir)
    for name in want:
        assert np.array_equal(got[name], want[name]), name


def test_undo_log_restores_overwritten_rows(tmp_path):
    from coopac.buffer import ReplayBuffer

    buf = ReplayBuffer(4, 1, 1, str(tmp_path / "replay"))
    for i in range(6):
        buf.add([i], [0.0], float(i), [i + 1], False)
    buf.flush()
    state = buf.state()  # rows now 4, 5, 2, 3
    saved = buf.rows.copy()
    for i in range(6, 11):
        buf.add([i], [0.0], float(i), [i + 1], False)
    assert not np.array_equal(buf.rows, saved)
    again = ReplayBuffer(4, 1, 1, str(tmp_path / "replay"))  # a new process after a kill
    again.restore(state)
    np.testing.assert_array_equal(again.rows, saved)
    assert (again.size, again.pos, again.added) == (4, 2, 6)


# -- one writer per run -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_second_process_on_the_same_run_directory_is_refused(tmp_path):
    out = str(tmp_path / "runs")
    long_args = train_args(steps=20000) + ["--out", out]
    first = coopac(long_args, wait=False)
    seed_dir = os.path.join(out, "Pendulum-v1", "td3", "seed0")
    deadline = time.time() + 120
    while not os.path.exists(os.path.join(seed_dir, "metrics.csv")) and time.time() < deadline:
        assert first.poll() is None, first.stderr.read()
        time.sleep(0.05)
    try:
        for argv in (["train", "--resume", seed_dir, "--no-progress"], long_args + ["--overwrite"]):
            rc, _, err = coopac(argv)
            assert rc == BUSY, err  # 75: the input is fine, the run is another process's now
            assert f"coopac: busy: {seed_dir} is in use by another coopac process (pid {first.pid})" in err
        from coopac import rundir

        assert rundir.lock_holder(seed_dir) == str(first.pid)
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    from coopac import rundir

    assert rundir.lock_holder(seed_dir) is None  # the kernel dropped the lock with the process
    rc, _, err = coopac(["train", "--resume", seed_dir, "--no-progress", "--no-tensorboard", "--batch-size", "8"])
    assert rc == 2 and "drop the other flags" in err  # (refused for its flags, not for a stale lock)


def test_sweep_leaves_a_busy_job_alone(tmp_path, capsys):
    from coopac import rundir
    from coopac.config import Config
    from coopac.sweep import Job, _todo

    cfg = Config(env="Pendulum-v1", out=str(tmp_path / "runs"))
    job = Job(cfg)
    lock = rundir.RunLock(job.dirs[0])
    try:
        todo, skipped = _todo([job], "local")
        assert job.status() == "busy" and todo == [] and [out.state for _, out in skipped] == ["busy"]
        assert "busy elsewhere" in capsys.readouterr().out
    finally:
        lock.release()
    assert job.status() == "new"


def test_a_job_another_process_locks_after_the_check_is_busy_not_failed(tmp_path, capsys, monkeypatch):
    """Two sweeps (or `reproduce run`s) started at the same moment both find a job new; the one whose
    `coopac train` loses the run lock reports it busy (exit 75 from train), not FAILED, and exits 0."""
    from coopac import rundir, sweep

    taken = []
    original = sweep._todo

    def then_another_takes_it(jobs, backend):
        todo, skipped = original(jobs, backend)
        taken.extend(rundir.RunLock(d) for j in todo for d in j.dirs)  # the other process, after our check
        return todo, skipped

    monkeypatch.setattr(sweep, "_todo", then_another_takes_it)
    out = str(tmp_path / "runs")
    grid = ["--envs", "Pendulum-v1", "--algos", "td3", "--seeds", "0", *SMALL, "--out", out, "--workers", "1"]
    try:
        assert main(["sweep", *grid]) == 0
    finally:
        for lock in taken:
            lock.release()
    printed = capsys.readouterr().out
    assert "busy   Pendulum-v1__td3__s0: another coopac process took its run directory first; left to it" in printed
    assert "FAILED" not in printed and "0/1 jobs done, 0 failed, 1 busy elsewhere" in printed


def test_a_failed_job_is_reported_with_its_one_line_error(tmp_path, capsys, monkeypatch):
    """A sweep job whose train refuses to start (here a JAX_PLATFORMS its process cannot start) is FAILED with
    train's own line beside the log's path, and the sweep exits 1."""
    monkeypatch.setenv("JAX_PLATFORMS", "nosuch")  # read by the job's fresh process only: JAX runs here already
    out = str(tmp_path / "runs")
    grid = ["--envs", "Pendulum-v1", "--algos", "td3", "--seeds", "0", *SMALL, "--out", out, "--workers", "1"]
    assert main(["sweep", *grid, "--no-progress"]) == 1
    printed = capsys.readouterr().out
    log = os.path.join(out, ".sweep", "logs", "Pendulum-v1__td3__s0.log")
    (failed,) = [line for line in printed.splitlines() if line.startswith("FAILED")]
    why = "coopac: error: JAX cannot start a backend for JAX_PLATFORMS='nosuch'"
    assert failed.startswith(f"FAILED Pendulum-v1__td3__s0 (exit 2): {why}") and failed.endswith(f"; log: {log}")


def test_a_job_started_again_never_overwrites_work_and_resolves_its_paths_on_the_driver(tmp_path, monkeypatch):
    """A job's command is decided where and when it runs (a Ray retry after a lost node): a finished job is
    not started, a checkpointed one resumes, --overwrite only clears a start killed before its first
    checkpoint (a best policy saved at an evaluation is not one), and a relative --out is the driver's
    directory, not the node's."""
    from coopac import rundir
    from coopac.config import Config
    from coopac.sweep import build_jobs, run_job_process

    monkeypatch.chdir(tmp_path)
    (job,) = build_jobs(Config(env="Pendulum-v1", seeds=[0, 1], out="runs"), ["Pendulum-v1"], ["td3"], ["none"], False)
    assert job.cfg.out == os.path.join(str(tmp_path), "runs") and all(os.path.isabs(d) for d in job.dirs)
    assert "--overwrite" not in job.argv()  # new: nothing to clear
    os.makedirs(job.dirs[0])
    rundir.write_json(os.path.join(job.dirs[0], "config.json"), {"config": {}})  # killed while creating seeds
    assert job.status() == "new" and "--overwrite" in job.argv()
    os.makedirs(os.path.join(job.dirs[0], "checkpoint", "best"))  # a best policy alone: no step to resume
    assert "--overwrite" in job.argv()
    os.makedirs(os.path.join(job.dirs[0], "checkpoint", "step-200"))  # ... a checkpoint: never overwritten
    rundir.write_json(os.path.join(job.dirs[0], "checkpoint", "step-200", "meta.json"), {"t": 200})
    assert "--overwrite" not in job.argv()
    for d in job.dirs:
        os.makedirs(d, exist_ok=True)
        rundir.write_json(os.path.join(d, "config.json"), {"config": {}})
    assert job.argv()[:3] == ["train", "--resume", job.dirs[0]]
    for d in job.dirs:
        rundir.write_json(os.path.join(d, "done.json"), {"final_return": 0.0})
    before = tree_digest(str(tmp_path / "runs" / "Pendulum-v1"))
    out = run_job_process(job, 1)  # finished meanwhile (elsewhere): left as it is, not trained again
    assert out.code == 0 and out.state == "done" and open(out.log).read().rstrip().endswith("done: not started")
    assert tree_digest(str(tmp_path / "runs" / "Pendulum-v1")) == before


# -- one validation layer ---------------------------------------------------------------------------------
def _config_file(tmp_path, **fields):
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps(fields) if fields else "[1, 2")
    return str(path)


BAD_TRAIN = [  # (extra train argv, text the one line must contain)
    (["--algo", "foo"], "--algo"),
    (["--coop", "III"], "--coop"),
    (["--coop-reduction", "max"], "--coop-reduction"),
    (["--mirror", "/tmp/m", "--keep-checkpoints", "1"], "--mirror needs --keep-checkpoints of at least 2"),
    (["--value-net", "maybe"], "--value-net"),
    (["--steps", "0"], "--steps"),
    (["--steps", "abc"], "--steps"),
    (["--warmup", "-1"], "--warmup"),
    (["--warmup", "700"], "--warmup"),
    (["--batch-size", "0"], "--batch-size"),
    (["--buffer-size", "10"], "--batch-size"),
    (["--gamma", "1.5"], "--gamma must be below 1"),
    (["--tau", "2"], "--tau must be at most 1"),
    (["--lr-actor", "0"], "--lr-actor"),
    (["--lr-critic", "nan"], "--lr-critic"),
    (["--target-noise", "-0.1"], "--target-noise"),
    (["--coop", "I", "--pairs", "1"], "--pairs"),
    (["--pairs", "0"], "--pairs"),
    (["--actor-delay", "0"], "--actor-delay"),
    (["--checkpoint-every", "-1"], "--checkpoint-every"),
    (["--seed-batching", "fast"], "--seed-batching"),
    (["--seeds", "3-1"], "--seeds"),
    (["--seeds", "0,0"], "--seeds"),
    (["--hidden", "0,16"], "--hidden"),
    (["--value-hidden", "-1"], "--value-hidden"),
    (["--hidden", "abc"], "--hidden"),
    (["--algo", "darc", "--method-arg", "lambda=abc"], "lambda=abc"),
    (["--algo", "darc", "--method-arg", "foo=1"], "foo"),
    (["--algo", "gd3", "--method-arg", "activation=nope"], "activation"),
    (["--algo", "mc", "--method-arg", "combiner=nope"], "mc's combiner must be one of min, mean, redq, triplet"),
    (["--algo", "darc", "--method-arg", "lambda=5"], "darc's lambda must be in [0.0, 1.0]"),
    (["--algo", "mc", "--method-arg", "combiner=triplet", "--method-arg", "num_critics=2"], "needs num_critics=3"),
    (["--algo", "sd3", "--method-arg", "samples=0"], "sd3's samples must be >= 1"),  # was a traceback
    (["--algo", "pc", "--method-arg", "samples=-3"], "pc's samples must be >= 1"),
    (["--algo", "nstep", "--method-arg", "n=0"], "nstep's n must be in [1, 100000]"),  # was a traceback
    (["--algo", "nstep", "--method-arg", "lambda=1.5"], "nstep's lambda must be in [0.0, 1.0]"),
    (["--algo", "darc", "--method-arg", "nu=-1"], "darc's nu must be >= 0.0"),
    (["--method-arg", "noequals"], "NAME=VALUE"),
    (["--env", "HalfCheetah-v2"], "HalfCheetah-v5"),
    (["--env", "NoSuchEnv-v0"], "NoSuchEnv-v0"),
    (["--env", "coopac-test/Discrete-v0"], "Box"),
    (["--eval-every", "0"], "--eval-every"),
    (["--eval-episodes", "0"], "--eval-episodes"),
    (["--resume", "/nonexistent/seed0"], "--resume"),
    (["--seeds", "99999999999999999999"], "--seeds must be in [0, 2^32)"),
    (["--seeds", "0-100000000"], "names more than 1000 seeds"),  # refused before the range is expanded
    (["--max-memory", "inf"], "--max-memory must be a positive, finite size"),
    (["--max-memory", "1e400"], "--max-memory must be a positive, finite size"),
    (["--max-memory", "1M"], "more than --max-memory 1.0 MB"),
    (["--preset", "fast"], "--preset"),
    (["--import", "no_such_plugin_module"], "--import no_such_plugin_module"),
    (["--stop-at", "0"], "--stop-at"),
    (["--stop-at", "150"], "--stop-at 150 must be a multiple of the checkpoint period"),
]
BAD_CONFIG = [  # (config file fields, text)
    ({"hidden": "abc"}, "hidden"),
    ({"seeds": 3}, "seeds"),
    ({"env": None}, "env"),
    ({"bogus": 1}, "bogus"),
    ({}, "--config"),
    ({"gamma": "0.9"}, "gamma"),
    ({"method_args": {"lambda": [1]}}, "--method-arg"),
    ({"steps": True}, "steps"),
    ({"seeds": list(range(1001))}, "--seeds lists 1001 seeds; at most 1000"),
]
BAD_OTHER = [  # (full argv with {out} and {runs}, text)
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--workers", "0", "--out", "{out}"], "--workers"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--threads", "0", "--out", "{out}"], "--threads"),
    (["sweep", "--envs", "", "--algos", "td3", "--out", "{out}"], "--envs is empty"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", ",", "--out", "{out}"], "--algos is empty"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3,nope", "--out", "{out}"], "--algo"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", "darc", "--method-arg", "lambda=x", "--out", "{out}"], "lambda"),
    (  # a layout the constants cannot make: refused before any job, as train refuses it
        [
            "sweep",
            "--envs",
            "Pendulum-v1",
            "--algos",
            "mc",
            "--method-arg",
            "combiner=triplet",
            "--method-arg",
            "num_critics=2",
            "--out",
            "{out}",
        ],
        "mc on Pendulum-v1: mc: the triplet combiner needs num_critics=3, got 2",
    ),  # fmt: skip
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--retries", "-1", "--out", "{out}"], "--retries"),
    (["report", "{runs}", "--reps", "0", "--out", "{out}"], "--reps"),
    (["report", "{runs}", "--min-seeds", "0", "--out", "{out}"], "--min-seeds"),
    (["report", "{runs}", "--normalise", "zscore", "--out", "{out}"], "--normalise"),
    (["report", "{runs}/nothing-here", "--out", "{out}"], "nothing-here"),
    (["eval", "{runs}/nothing-here"], "nothing-here"),
    (["eval", "{runs}", "--episodes", "0"], "--episodes"),
    (["export", "{runs}", "--out", "{out}/p.txt"], ".npz"),
    (["eval", "{runs}", "--env-seed=-5"], "--env-seed must be run or an integer >= 0"),
    (["eval", "{runs}", "--seed", "0", "--video", "/proc/no/such/v.mp4"], "cannot create its directory"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--max-memory", "inf", "--out", "{out}"], "--max-memory"),
    (
        ["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--keep-checkpoints", "0", "--out", "{out}"],
        "--keep-checkpoints must be a positive integer, got 0",
    ),
    (["reproduce", "run", "paper", "--cells", "sw:Cheetah", "--runs", "{out}"], "METHOD:ENV"),
    (["reproduce", "status", "nope"], "unknown campaign 'nope'"),
    (["reproduce", "run", "paper", "--cells", "nosuch:HalfCheetah", "--runs", "{out}"], "has no method 'nosuch'"),
    (["reproduce", "status", "paper", "--runs", "{runs}/seed0/metrics.csv"], "is a file, not a directory"),
    (["reproduce", "status", "coop-darc-100k", "--workers", "0", "--runs", "{out}"], "--workers must be a positive"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--gpus-per-job", "-1", "--out", "{out}"], "--gpus-per-job"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--storage", "{out}", "--out", "{out}"], "replaces --out"),
    (["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--storage", "nosuch://x/y"], "--storage 'nosuch://x/y'"),
    (["report", "{runs}", "--storage", "{out}", "--out", "{out}"], "the runs' root or --storage URI"),
    (
        ["sweep", "--envs", "Pendulum-v1", "--algos", "td3", "--storage", "{runs}/seed0/st"],
        "is inside the run directory",
    ),
    (["reproduce", "run", "paper", "--smoke", "--storage", "{runs}/seed0/st"], "is inside the run directory"),
    (["reproduce", "status", "paper", "--runs", "{out}/paper", "--results", "{out}"], "overlap"),
    (["reproduce", "run", "paper", "--smoke", "--runs", "{out}", "--results", "{out}/evidence"], "overlap"),
]


@pytest.fixture(scope="module")
def a_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("a_run")
    assert train(out) == 0
    return str(out / "Pendulum-v1" / "td3")


def _assert_one_line_and_nothing_written(capsys, rc, message, root, before):
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert rc == 2, (message, err)
    assert len(err.splitlines()) == 1 and err.startswith("coopac: error:"), err
    assert "Traceback" not in err and message in err, (message, err)
    assert tree_digest(root) == before


@pytest.mark.parametrize("extra, message", BAD_TRAIN)
def test_bad_train_flag(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    rc = main(["train", "--env", "Pendulum-v1", *SMALL, "--out", str(out), *extra])
    _assert_one_line_and_nothing_written(capsys, rc, message, tmp_path, {})


@pytest.mark.parametrize("fields, message", BAD_CONFIG)
def test_bad_config_file(tmp_path, capsys, fields, message):
    path = _config_file(tmp_path, **fields)
    before = tree_digest(tmp_path)
    rc = main(["train", "--config", path, "--out", str(tmp_path / "out"), "--no-progress"])
    _assert_one_line_and_nothing_written(capsys, rc, message, tmp_path, before)


NOT_JSON_TEXT = [  # (bytes of a JSON file, text the one line must contain)
    (b"\xff\xfe\x00{}", "can't decode byte 0xff"),  # not UTF-8
    (b"[" * 100_000 + b"]" * 100_000, "JSON nested too deeply"),  # past the parser's recursion limit
    (b'{"hidden": ' + b"[" * 100_000 + b"]" * 100_000 + b"}", "JSON nested too deeply"),
]


@pytest.mark.parametrize("data, message", NOT_JSON_TEXT)
def test_a_json_file_that_is_not_json_text_is_one_line(tmp_path, capsys, a_run, data, message):
    """As a --config file, and as a run's config.json for --resume, eval and report."""
    path = tmp_path / "cfg.json"
    path.write_bytes(data)
    before = tree_digest(tmp_path)
    rc = main(["train", "--config", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    _assert_one_line_and_nothing_written(capsys, rc, message, tmp_path, before)
    run = tmp_path / "run"
    shutil.copytree(os.path.join(a_run, "seed0"), run / "Pendulum-v1" / "td3" / "seed0")
    (run / "Pendulum-v1" / "td3" / "seed0" / "config.json").write_bytes(data)
    before = tree_digest(tmp_path)
    for argv in (["train", "--resume", str(run / "Pendulum-v1" / "td3" / "seed0")], ["eval", str(run)]):
        _assert_one_line_and_nothing_written(capsys, main(argv), message, tmp_path, before)
    rc = main(["report", str(run), "--out", str(tmp_path / "rep")])
    _assert_one_line_and_nothing_written(capsys, rc, "unreadable config.json; run left out", tmp_path, before)


@pytest.mark.parametrize("argv, message", BAD_OTHER)
def test_bad_sweep_report_eval_input(tmp_path, capsys, a_run, argv, message):
    out = tmp_path / "out"
    argv = [a.replace("{out}", str(out)).replace("{runs}", a_run) for a in argv]
    before = tree_digest(a_run)
    rc = main(argv)
    _assert_one_line_and_nothing_written(capsys, rc, message, tmp_path, {})
    assert tree_digest(a_run) == before


@pytest.mark.parametrize("value", ["abc", "0", "-2"])
def test_bad_seed_threads_variable_is_one_line(tmp_path, capsys, monkeypatch, value):
    monkeypatch.setenv("COOPAC_SEED_THREADS", value)
    rc = main(["train", "--env", "Pendulum-v1", *SMALL, "--seeds", "0,1", "--out", str(tmp_path / "out")])
    _assert_one_line_and_nothing_written(capsys, rc, "COOPAC_SEED_THREADS must be a positive integer", tmp_path, {})


@pytest.mark.parametrize("value", ["abc", "1-", "99999", "0,,1", "0-100000000"])
def test_bad_coopac_cpus_variable_is_one_line(tmp_path, capsys, monkeypatch, value):
    monkeypatch.setenv("COOPAC_CPUS", value)
    rc = main(["train", "--env", "Pendulum-v1", *SMALL, "--out", str(tmp_path / "out")])
    _assert_one_line_and_nothing_written(capsys, rc, "COOPAC_CPUS must list CPUs this process may use", tmp_path, {})


def test_a_config_files_values_are_checked_even_where_a_flag_overrides_them(tmp_path, capsys):
    path = _config_file(tmp_path, steps="many")
    before = tree_digest(tmp_path)
    rc = main(["train", "--config", path, "--steps", "1200", "--out", str(tmp_path / "out"), "--no-progress"])
    _assert_one_line_and_nothing_written(capsys, rc, "steps", tmp_path, before)


def test_run_subdirectory_that_cannot_be_created(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "Pendulum-v1").write_text("a file where the env directory goes")
    rc = main(["train", "--env", "Pendulum-v1", *SMALL, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "cannot create the run directory" in err and len(err.splitlines()) == 1


def test_method_arg_on_an_env_without_constants_warns_with_the_values_used(tmp_path, capsys):
    from coopac import methods
    from coopac.methods.constants import resolve

    with pytest.warns(UserWarning, match=r"--method-arg sets lambda.*'lambda': 0\.3"):
        assert resolve(methods.get("darc"), "Pendulum-v1", {"lambda": "0.3"})["lambda"] == 0.3


def test_at_least_forty_bad_inputs():
    assert len(BAD_TRAIN) + len(BAD_CONFIG) + len(BAD_OTHER) >= 40


# -- memory estimate ------------------------------------------------------------------------------------
def test_memory_estimate_refuses_a_layout_past_the_limit(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["train", "--algo", "td3", "--coop", "II", "--pairs", "64", "--env", "HalfCheetah-v5", "--out", str(out)]
    rc = main(argv + ["--max-memory", "0.5G"])
    err = capsys.readouterr().err.strip()
    assert (
        rc == 2 and "needs about" in err and "replay" in err and "temporaries" in err and "--max-memory 0.5 GB" in err
    )
    lines = [line for line in err.splitlines() if "MuJoCo warning" not in line]  # printed once per process
    assert len(lines) == 1 and not out.exists()
    assert main(argv + ["--max-memory", "lots"]) == 2
    assert "--max-memory must be a size" in capsys.readouterr().err


def test_memory_estimate_grows_with_pairs_seeds_and_replay():
    from coopac import coop as variants
    from coopac import methods, seeds
    from coopac.config import Config
    from coopac.learner import Learner
    from coopac.methods.constants import resolve
    from coopac.resources import estimate_memory

    td3 = methods.get("td3")
    td3_consts = resolve(td3, "HalfCheetah-v5")

    def est(pairs, seeds=1, capacity=1000, coop="II"):
        cfg = Config(algo="td3", coop=coop, pairs=pairs, env="HalfCheetah-v5")
        lrn = Learner(td3, variants.get(coop), cfg, 17, 6, td3_consts)
        return estimate_memory(lrn, cfg, seeds, capacity)

    small, big = est(2), est(64)
    assert big["parameters"] == 32 * small["parameters"] and big["temporaries"] > 30 * small["temporaries"]
    assert est(2, capacity=10**6)["replay"] == 10**6 * 42 * 4  # HalfCheetah rows: 17 + 6 + 1 + 17 + 1 floats
    assert est(2, seeds=5)["parameters"] == 5 * small["parameters"]
    assert est(2, coop="I")["temporaries"] < small["temporaries"]
    # the seed runner says how many seeds' temporaries exist at once: vmap all, loop one
    cfg = Config(algo="td3", coop="II", env="HalfCheetah-v5")
    lrn = Learner(td3, variants.get("II"), cfg, 17, 6, td3_consts)
    vmap, loop = seeds.runner(lrn, "vmap"), seeds.runner(lrn, "loop")
    wide = estimate_memory(lrn, cfg, 5, 1000, vmap.concurrent(5))["temporaries"]
    assert wide == 5 * estimate_memory(lrn, cfg, 5, 1000, loop.concurrent(5))["temporaries"]
    # a trained V (--value-net train, II): its value, two Adam moments, and its fit's activations on a minibatch
    trained = Config(algo="td3", coop="II", env="HalfCheetah-v5", value_net="train", value_hidden=[10**6])
    lrn_v = Learner(td3, variants.get("II"), trained, 17, 6, td3_consts)
    with_v, without = estimate_memory(lrn_v, trained, 1, 1000), estimate_memory(lrn, cfg, 1, 1000)
    assert with_v["parameters"] - without["parameters"] == 3 * 4 * (17 * 10**6 + 10**6 + 10**6 + 1)
    assert with_v["temporaries"] - without["temporaries"] == 3 * 4 * 256 * (10**6 + 1)
    # SD3's target: each of its 2 pairs evaluates its 2 critics on K sampled actions of every minibatch row
    sd3 = {k: Config(algo="sd3", env="HalfCheetah-v5", method_args={"samples": k}) for k in (1, 50)}
    width = 256 + 256 + 6 + 1  # the hidden layers, the action and Q of one evaluation per row
    sd3_method = methods.get("sd3")
    est_sd3 = {
        k: estimate_memory(Learner(sd3_method, variants.get("none"), c, 17, 6,
                                   resolve(sd3_method, "HalfCheetah-v5", c.method_args)), c, 1, 1000)["temporaries"]
        for k, c in sd3.items()
    }  # fmt: skip
    assert est_sd3[50] - est_sd3[1] == 4 * 256 * 2 * width * 2 * 2 * 50  # 2 minibatches (one per pair), forward


def test_a_refused_train_leaves_the_lock_files_as_they_were(tmp_path, capsys):
    from coopac.rundir import lock_path

    out = tmp_path / "out"
    assert main(["train", "--env", "Pendulum-v1", *SMALL, "--out", str(out)]) == 0
    seed0 = out / "Pendulum-v1" / "td3" / "seed0"
    before = open(lock_path(str(seed0))).read()
    # refused (the run exists, no --resume): seed 0's lock keeps its PID, seed 1 gets no lock file
    assert main(["train", "--env", "Pendulum-v1", *SMALL, "--seeds", "0,1", "--out", str(out)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert open(lock_path(str(seed0))).read() == before
    assert not os.path.exists(lock_path(str(out / "Pendulum-v1" / "td3" / "seed1")))
