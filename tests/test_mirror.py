"""Run directories on storage (coopac.mirror): what a push copies and in which order, a pull's round trip, and
a run resumed from a copy whose push stopped at the worst file, bit for bit."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from coopac import checkpoint as ckpt
from coopac import mirror

pytest.importorskip("pyarrow")


def _seed_dir(root, step=200, done=False):
    files = {
        "config.json": "{}",
        "metrics.csv": "step\n100\n200\n",
        "segments.jsonl": "{}\n",
        f"checkpoint/step-{step}/state.npz": "s",
        f"checkpoint/step-{step}/meta.json": "m",
        "checkpoint/latest": f"step-{step}\n",
        "replay/transitions.npy": "t" * 10,
        "replay/undo.bin": "u",
    }
    if done:
        files["done.json"] = "{}"
    for rel, text in files.items():
        path = os.path.join(root, *rel.split("/"))
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            f.write(text)
    return root


def _tree(root):
    out = {}
    for r, _, files in os.walk(root):
        for name in files:
            if name != mirror.MANIFEST:
                path = os.path.join(r, name)
                out[os.path.relpath(path, root)] = open(path, "rb").read()
    return out


def test_push_uploads_in_the_resumable_order_then_only_what_changed(tmp_path, monkeypatch):
    seed = _seed_dir(str(tmp_path / "local" / "seed0"), done=True)
    store = mirror.Storage(str(tmp_path / "store"))
    sent = []
    put = mirror.Storage.put
    monkeypatch.setattr(mirror.Storage, "put", lambda self, local, rel: (sent.append(rel), put(self, local, rel)))
    assert mirror.push(store, seed, "run/seed0") == 9
    order = [r.split("/", 2)[2] for r in sent]
    assert order[0] == "config.json" and order[-1] == "done.json" and order[-2] == "checkpoint/latest"
    assert order[1:3] == ["replay/undo.bin", "replay/transitions.npy"]
    assert order.index("metrics.csv") < min(order.index(r) for r in order if r.startswith("checkpoint/step-"))
    sent.clear()
    assert mirror.push(store, seed, "run/seed0") == 0 and sent == []  # nothing changed
    with open(os.path.join(seed, "metrics.csv"), "a") as f:
        f.write("300\n")
    assert mirror.push(store, seed, "run/seed0") == 1 and sent == ["run/seed0/metrics.csv"]
    shutil.rmtree(os.path.join(seed, "checkpoint", "step-200"))  # a newer checkpoint replaced it
    _seed_dir(seed, step=400)
    os.unlink(os.path.join(seed, "done.json"))  # an extended budget: no longer done
    mirror.push(store, seed, "run/seed0")
    back = str(tmp_path / "back" / "seed0")
    assert mirror.pull(store, "run/seed0", back)
    assert _tree(back) == _tree(seed)  # stale step-200 and done.json are gone from storage too
    assert not os.path.exists(os.path.join(str(tmp_path / "store"), "run", "seed0", "checkpoint", "step-200"))
    assert not mirror.pull(store, "run/seed9", str(tmp_path / "back" / "seed9"))


def test_a_pull_replaces_the_local_copy_and_rows_leave_the_heavy_files(tmp_path):
    store = mirror.Storage("file://" + str(tmp_path / "store"))  # a URI goes through pyarrow's filesystem
    mirror.push(store, _seed_dir(str(tmp_path / "a" / "seed0"), done=True), "env/m/seed0")
    stale = _seed_dir(str(tmp_path / "b" / "seed0"), step=999)
    assert mirror.pull(store, "env/m/seed0", stale)
    assert _tree(stale) == _tree(str(tmp_path / "a" / "seed0"))
    assert mirror.fetch_rows(store, str(tmp_path / "rows")) == 4
    assert sorted(_tree(str(tmp_path / "rows"))) == [
        os.path.join("env", "m", "seed0", n) for n in ("config.json", "done.json", "metrics.csv", "segments.jsonl")
    ]


def test_a_mirror_holds_this_runs_copy_or_nothing(tmp_path, capsys):
    """--mirror never takes another run's copy: a new run onto a copy is refused (nothing written, here or
    there), --overwrite replaces it, a resume continues only its own (any budget, same seed and settings),
    and a local mirror is a tree of its own (not in a run directory, not around or inside the run)."""
    import dataclasses

    from conftest import small_config, small_flags

    from coopac import plan
    from coopac.cli import main
    from coopac.errors import UserError
    from coopac.resume import check_mirror

    def files(root):
        return {str(p): p.read_bytes() for p in root.rglob("*") if p.is_file()}

    other = tmp_path / "other" / "Pendulum-v1" / "td3"  # another run's copy on storage
    _seed_dir(other / "seed0")
    before = files(tmp_path / "other")
    new = tmp_path / "new"
    rc = main(["train", *small_flags(), "--env", "Pendulum-v1", "--out", str(new), "--mirror", str(other)])
    assert rc == 2 and f"--mirror: {other / 'seed0'} already holds a run's files" in capsys.readouterr().err
    assert not new.exists() and files(tmp_path / "other") == before

    cfg = small_config(tmp_path)
    p = plan.resolve(cfg)
    check_mirror(str(other), cfg, p.dirs, resume=False, overwrite=True)  # --overwrite: its pushes replace it
    with pytest.raises(UserError, match="holds files that are not this run's copy"):
        check_mirror(str(other), cfg, p.dirs, resume=True, overwrite=False)  # config.json "{}": not this run
    own = tmp_path / "own"
    (own / "seed0").mkdir(parents=True)
    (own / "seed0" / "config.json").write_text(json.dumps(p.records[0]))  # what a push of this run copied
    check_mirror(str(own), cfg, p.dirs, resume=True, overwrite=False)
    check_mirror(str(own), dataclasses.replace(cfg, steps=1200), p.dirs, resume=True, overwrite=False)  # --steps N
    for changed in (dataclasses.replace(cfg, gamma=0.9), dataclasses.replace(cfg, seeds=[1])):
        dirs = [d.replace("seed0", f"seed{changed.seeds[0]}") for d in p.dirs]
        (own / f"seed{changed.seeds[0]}").mkdir(exist_ok=True)
        (own / f"seed{changed.seeds[0]}" / "config.json").write_text(json.dumps(p.records[0]))  # seed 0's
        with pytest.raises(UserError, match="not this run's copy"):
            check_mirror(str(own), changed, dirs, resume=True, overwrite=False)

    run_root = os.path.dirname(p.dirs[0])
    for where, why in (
        (run_root, "overlaps the run's directory"),  # the run's copy would be the run itself
        (os.path.join(cfg.out, "mirror"), "overlaps the run's directory"),  # a report of --out: the run twice
        (os.path.dirname(cfg.out), "overlaps the run's directory"),
        (str(other / "seed0" / "copy"), "is inside the run directory"),
    ):
        with pytest.raises(UserError, match=why):
            check_mirror(where, cfg, p.dirs, resume=False, overwrite=False)
    assert files(tmp_path / "other") == before


@pytest.mark.slow
def test_a_push_stopped_inside_the_new_checkpoint_resumes_bit_exactly_after_the_buffer_wrapped(tmp_path):
    """The worst moment to lose a node: a push that copied the new undo log, replay file (overwritten rows
    included: the 500-row buffer wrapped) and rows, and half of the new checkpoint. The copy resumes from the
    previous checkpoint and ends with the rows and arrays of an uninterrupted run."""
    from test_resume import coopac, final_arrays, train_args

    args = train_args(buffer_size=500)
    rc, _, err = coopac([*args, "--out", str(tmp_path / "ref")])
    assert rc == 0, err
    store = str(tmp_path / "store")
    chunk = [*args, "--out", str(tmp_path / "run"), "--mirror", os.path.join(store, "Pendulum-v1", "td3")]
    rc, _, err = coopac([*chunk, "--stop-at", "800"])
    assert rc == 0, err
    seed_rel = os.path.join("Pendulum-v1", "td3", "seed0")
    shutil.copytree(store, tmp_path / "at800")
    rc, _, err = coopac(["train", "--resume", str(tmp_path / "run" / seed_rel), "--stop-at", "1000", "--no-progress",
                         "--no-tensorboard", "--mirror", os.path.join(store, "Pendulum-v1", "td3")])  # fmt: skip
    assert rc == 0, err
    torn = tmp_path / "torn"
    shutil.copytree(tmp_path / "at800", torn)
    newer = os.path.join(store, seed_rel)
    for rel in mirror.upload_order(mirror.Storage(newer).files("")):
        if rel.startswith("checkpoint/step-1000/"):
            break  # the push of step 1000 stopped here
        os.makedirs(os.path.dirname(torn / seed_rel / rel), exist_ok=True)
        shutil.copy(os.path.join(newer, rel), torn / seed_rel / rel)
    assert ckpt.steps(str(torn / seed_rel / "checkpoint")) == [600, 800]
    resumed = str(tmp_path / "pulled" / "seed0")
    assert mirror.pull(mirror.Storage(str(torn)), seed_rel, resumed)
    rc, _, err = coopac(["train", "--resume", resumed, "--no-progress", "--no-tensorboard"])
    assert rc == 0, err
    ref = str(tmp_path / "ref" / seed_rel)
    assert open(os.path.join(resumed, "metrics.csv")).read() == open(os.path.join(ref, "metrics.csv")).read()
    got, want = final_arrays(resumed), final_arrays(ref)
    assert all((got[k] == want[k]).all() for k in want)


def test_status_reads_a_campaign_from_storage(tmp_path, capsys):
    """`reproduce status --storage` reads the seeds' rows from storage (none here: every job is new), and
    --storage replaces --runs."""
    from coopac.cli import main

    store = str(tmp_path / "store")
    os.makedirs(store)
    assert main(["reproduce", "status", "paper", "--cells", "sw:HalfCheetah", "--seeds", "0", "--storage", store]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("HalfCheetah-v5__sw")]
    assert len(lines) == 3 and all(" new " in ln for ln in lines), lines
    assert main(["reproduce", "status", "paper", "--runs", "x", "--storage", store]) == 2
    assert "--storage replaces --runs" in capsys.readouterr().err


PREEMPTED_TASK = """
import sys, ray
from coopac import sweep
from coopac.config import Config
ray.get_runtime_context = lambda: type("Context", (), {"get_node_id": lambda self: "node-a"})()
cfg = Config(env="Pendulum-v1", algo="td3", seeds=[0], out="/nowhere", **dict(%s))
try:
    sweep.ray_task(sweep.Job(cfg, ("--no-tensorboard",), storage=sys.argv[1]), 1, None)
except sweep.Preempted as exc:
    print("PREEMPTED", exc)
    sys.exit(3)
"""


@pytest.mark.slow
def test_a_preempted_ray_task_pushes_its_checkpoint_and_the_campaign_finishes_from_storage(tmp_path):
    """SIGTERM to a Ray task (its node is being preempted) reaches the job, which checkpoints and pushes to
    storage before it exits; the task then fails (``Preempted``) so that Ray retries it. The same sweep
    command finishes it from storage, and `report --storage` reads the runs from there: the driver's own
    directory never holds a run."""
    import signal
    import subprocess
    import sys
    import time

    from conftest import SMALL_RUN
    from test_resume import train_args

    store = tmp_path / "store"
    env = dict(os.environ, COOPAC_SCRATCH=str(tmp_path / "scratch"))
    fields = {**SMALL_RUN, "steps": 1400, "buffer_size": 5000}
    task = subprocess.Popen(
        [sys.executable, "-c", PREEMPTED_TASK % fields, str(store)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    seed = store / "Pendulum-v1" / "td3" / "seed0"
    deadline = time.time() + 300
    while not (seed / "checkpoint" / "latest").exists() and time.time() < deadline:
        time.sleep(0.05)
    task.send_signal(signal.SIGTERM)
    out, _ = task.communicate(timeout=300)
    assert task.returncode == 3 and "PREEMPTED Pendulum-v1__td3__s0: SIGTERM at its node" in out, out
    stopped = max(ckpt.steps(str(seed / "checkpoint")))
    rows = open(seed / "metrics.csv").read().splitlines()
    assert 200 <= int(rows[-1].split(",")[0]) <= stopped < 1400 and not (seed / "done.json").exists()
    flags = [a for a in train_args() if a not in ("train", "--coop", "none")]
    flags = ["--envs" if a == "--env" else "--algos" if a == "--algo" else a for a in flags]
    sweep = [sys.executable, "-m", "coopac", "sweep", *flags, "--storage", str(store), "--workers", "1"]
    again = subprocess.run(sweep, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "1/1 jobs done, 0 failed" in again.stdout, again.stdout + again.stderr
    segments = [json.loads(x) for x in open(seed / "segments.jsonl")]
    assert [(g["first_step"], g["end"]) for g in segments] == [(0, "stopped"), (stopped, "finished")]
    assert segments[0]["node"] == "node-a"
    report = subprocess.run(
        [sys.executable, "-m", "coopac", "report", "--storage", str(store), "--out", "rep", "--reps", "50"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    final = json.load(open(seed / "done.json"))["final_return"]
    assert report.returncode == 0 and f"{final:.2f}" in open(tmp_path / "rep" / "table1.md").read(), report.stderr
    assert sorted(os.listdir(tmp_path)) == ["rep", "scratch", "store"]
