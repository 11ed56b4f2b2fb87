"""Crash safety: SIGKILL at several points (one inside a checkpoint write), resume in a new process, and
the final metrics and parameters equal an uninterrupted run bit for bit. Safe loading of checkpoints."""

import io
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
from conftest import declare_huge, small_flags

from coopac import checkpoint as ckpt
from coopac import rundir
from coopac.cli import main


def train_args(**kw) -> list[str]:
    """`coopac train` of TD3 on Pendulum-v1 for 1400 steps with a 5000-row buffer; ``kw`` as small_flags'."""
    run = {"steps": 1400, "buffer_size": 5000, **kw}
    return ["train", "--algo", "td3", "--coop", "none", "--env", "Pendulum-v1", *small_flags(**run)]


ARGS = train_args()


def coopac(args, env=None, wait=True):
    full_env = dict(os.environ, **(env or {}))
    proc = subprocess.Popen(
        [sys.executable, "-m", "coopac", *args], env=full_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    if wait:
        out, err = proc.communicate(timeout=600)
        return proc.returncode, out, err
    return proc


def final_arrays(seed_dir):
    root = os.path.join(seed_dir, "checkpoint")
    state, _, _ = ckpt.load(root, max(ckpt.steps(root)))
    return state


@pytest.mark.slow
def test_sigkill_and_resume_is_bit_exact(tmp_path):
    ref_out, run_out = str(tmp_path / "ref"), str(tmp_path / "killed")
    rc, _, err = coopac(ARGS + ["--out", ref_out])
    assert rc == 0, err
    seed_dir = os.path.join(run_out, "Pendulum-v1", "td3", "seed0")

    # 1. killed inside the checkpoint write at step 600 (fault injection after state.npz is written)
    rc, _, _ = coopac(ARGS + ["--out", run_out], env={"COOPAC_FAULT_KILL_IN_CHECKPOINT": "600"})
    assert rc == -signal.SIGKILL
    assert ckpt.steps(os.path.join(seed_dir, "checkpoint")) == [200, 400]
    assert open(os.path.join(seed_dir, "checkpoint", "latest")).read().strip() == "step-400"

    # 2. resumed, then killed from outside once the step-1000 checkpoint exists (mid-training)
    proc = coopac(["train", "--resume", seed_dir, "--no-progress", "--no-tensorboard"], wait=False)
    deadline = time.time() + 300
    while 1000 not in ckpt.steps(os.path.join(seed_dir, "checkpoint")) and time.time() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()

    # 3. resumed to the end
    rc, _, err = coopac(["train", "--resume", seed_dir, "--no-progress", "--no-tensorboard"])
    assert rc == 0, err
    ref_dir = os.path.join(ref_out, "Pendulum-v1", "td3", "seed0")
    assert open(os.path.join(seed_dir, "metrics.csv")).read() == open(os.path.join(ref_dir, "metrics.csv")).read()
    got, want = final_arrays(seed_dir), final_arrays(ref_dir)
    assert got.keys() == want.keys()
    for name in want:
        assert np.array_equal(got[name], want[name]), name
    assert os.path.exists(os.path.join(seed_dir, "done.json"))


@pytest.mark.slow
def test_resume_in_process_with_nstep_staging(make_config, tmp_path):
    """N-Step keeps a half-finished episode outside the buffer: it must survive the checkpoint too."""
    from coopac.train import Trainer

    kw = dict(
        algo="nstep",
        coop="II",
        env="Hopper-v5",
        steps=800,
        warmup=200,
        eval_every=200,
        eval_episodes=1,
        method_args={"n": 5},
    )
    ref = Trainer(make_config(out=str(tmp_path / "ref"), **kw), progress=False, tensorboard=False)
    ref.run()
    first = Trainer(make_config(out=str(tmp_path / "cut"), **dict(kw, steps=800)), progress=False, tensorboard=False)

    class Stop(Exception):
        pass

    original = first.save_checkpoint

    def save_then_stop():
        original()
        if first.t == 400:
            raise Stop

    first.save_checkpoint = save_then_stop  # stop early, as if killed right after the step-400 checkpoint
    with pytest.raises(Stop):
        first.run()
    again = Trainer(make_config(out=str(tmp_path / "cut"), **kw), resume=True, progress=False, tensorboard=False)
    again.run()
    a = open(os.path.join(ref.dirs[0], "metrics.csv")).read()
    b = open(os.path.join(again.dirs[0], "metrics.csv")).read()
    assert a == b


def _resume_error(capsys, seed_dir):
    rc = main(["train", "--resume", seed_dir, "--no-progress", "--no-tensorboard"])
    return rc, capsys.readouterr().err.strip()


@pytest.fixture
def finished_run(tmp_path):
    out = str(tmp_path / "runs")
    args = train_args(steps=400)
    assert main(args + ["--out", out]) == 0
    return os.path.join(out, "Pendulum-v1", "td3", "seed0")


def test_pickle_in_place_of_checkpoint_is_rejected_without_running(finished_run, capsys, tmp_path):
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    for step in (200, 400):  # every checkpoint replaced: nothing to fall back to
        step_dir = os.path.join(finished_run, "checkpoint", f"step-{step}")
        for name in ("state.npz", "host.npz"):
            with open(os.path.join(step_dir, name), "wb") as f:
                pickle.dump(Exploit(), f)
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 2 and "holds a Python object (a pickle); coopac never loads one" in err
    assert "no checkpoint that every seed has intact" in err and "allow_pickle" not in err  # no advice to unpickle
    assert err.splitlines()[-1].startswith("coopac: error:")
    assert not marker.exists()
    # an .npz holding an object array (a pickle inside the zip) is refused as well
    for step in (200, 400):
        np.savez(
            os.path.join(finished_run, "checkpoint", f"step-{step}", "state.npz"),
            evil=np.array([Exploit()], dtype=object),
        )
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 2 and not marker.exists() and "a pickle" in err and "allow_pickle" not in err


def test_truncated_newest_checkpoint_falls_back_to_the_older_one(finished_run, capsys):
    """The two newest checkpoints are kept for this: a torn newest one is reported and the older one used;
    the run then re-reaches the newest step and ends as it did."""
    metrics = open(os.path.join(finished_run, "metrics.csv")).read()
    path = os.path.join(finished_run, "checkpoint", "step-400", "state.npz")
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 0, err
    assert "seed 0: checkpoint" in err and "corrupted or truncated" in err and "falling back" in err
    assert open(os.path.join(finished_run, "metrics.csv")).read() == metrics
    ckpt.load(os.path.join(finished_run, "checkpoint"), 400)  # rewritten whole
    # a header that declares more than the file holds is damage, never an allocation (was a MemoryError)
    for step in (200, 400):
        declare_huge(os.path.join(finished_run, "checkpoint", f"step-{step}", "state.npz"))
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 2 and "declares (1000000000000,) float32 (4000000000000 bytes); the file holds 64" in err
    # both torn: refused, nothing changed
    for step in (200, 400):
        p = os.path.join(finished_run, "checkpoint", f"step-{step}", "state.npz")
        open(p, "wb").write(open(p, "rb").read()[:100])
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 2 and "no checkpoint that every seed has intact" in err


def test_a_damaged_replay_file_is_one_line_and_leaves_the_run(finished_run, capsys):
    """The replay file is part of what a resume continues: one that is not an .npy array (which numpy would
    take for a pickle), or whose header declares more rows than it holds, is one line, the run unchanged."""
    os.remove(os.path.join(finished_run, "done.json"))  # as if stopped after its last checkpoint
    path = os.path.join(finished_run, "replay", "transitions.npy")
    whole = open(path, "rb").read()
    files = {n: open(os.path.join(finished_run, n), "rb").read() for n in ("metrics.csv", "segments.jsonl")}
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False, "shape": (10**9, 9)})
    for damaged, why in ((b"garbage\n", "not an .npy array"), (header.getvalue(), "mmap length is greater")):
        open(path, "wb").write(damaged)
        rc, err = _resume_error(capsys, finished_run)
        assert rc == 2 and len(err.splitlines()) == 1 and f"replay file {path} is damaged ({why}" in err, err
        assert "pickle" not in err
        assert all(open(os.path.join(finished_run, n), "rb").read() == b for n, b in files.items())
    open(path, "wb").write(whole)
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 0, err


def test_a_checkpoint_whose_counters_do_not_hold_is_damage(finished_run, capsys):
    """meta.json's counters are what the resumed run samples with: a replay buffer that says more rows than
    it holds (once sampled past its end, silently) or a step that is not the checkpoint's is damage, so the
    older checkpoint is resumed and the run ends as it did."""
    metrics = open(os.path.join(finished_run, "metrics.csv")).read()
    os.remove(os.path.join(finished_run, "done.json"))
    path = os.path.join(finished_run, "checkpoint", "step-400", "meta.json")
    whole = json.load(open(path))
    for change in ({"buffer": {**whole["buffer"], "size": 10**9}}, {"buffer": {**whole["buffer"], "pos": -1}},
                   {"t": 200}, {"iteration": True}, {"buffer": None}):  # fmt: skip
        json.dump({**whole, **change}, open(path, "w"))
        rc, err = _resume_error(capsys, finished_run)
        assert rc == 0 and "step-400 is damaged: its counters" in err and "falling back" in err, (change, err)
        assert open(os.path.join(finished_run, "metrics.csv")).read() == metrics
        assert json.load(open(path)) == whole  # the run re-reached step 400 and wrote it whole
        os.remove(os.path.join(finished_run, "done.json"))
    # the count of evaluations seeds the evaluation episodes: one the run did not make is refused
    json.dump({**whole, "eval_index": 7}, open(path, "w"))
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 2 and "is damaged: it counts 7 evaluations at step 400, where the run made 2" in err
    assert open(os.path.join(finished_run, "metrics.csv")).read() == metrics
    # an RNG or env state that does not restore (another MuJoCo attribute than its fields: refused) is one line
    for change in ({"rng": {"bit_generator": "PCG64", "state": {"state": "x", "inc": 1}}}, {"env": {"state": 1}},
                   {"env": {**whole["env"], "mujoco": {"__class__": 0}}}):  # fmt: skip
        json.dump({**whole, **change}, open(path, "w"))
        rc, err = _resume_error(capsys, finished_run)
        assert rc == 2 and len(err.splitlines()) == 1 and "is damaged: its host state does not restore" in err, err
        assert open(os.path.join(finished_run, "metrics.csv")).read() == metrics
    json.dump(whole, open(path, "w"))
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 0 and open(os.path.join(finished_run, "metrics.csv")).read() == metrics


def test_checkpoint_of_another_config_is_refused(finished_run, capsys):
    import json

    meta_path = os.path.join(finished_run, "checkpoint", "step-400", "meta.json")
    meta = json.load(open(meta_path))
    meta["config"]["gamma"] = 0.5
    json.dump(meta, open(meta_path, "w"))
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 2 and "different config" in err


def test_run_recorded_before_a_config_field_existed_resumes(finished_run, capsys):
    """Runs written before ``coop_reduction`` existed hold no such key; it means its default, so they resume.
    A key this version does not know is a different run."""
    import json

    config_path = os.path.join(finished_run, "config.json")
    meta_path = os.path.join(finished_run, "checkpoint", "step-400", "meta.json")
    for path, field in ((config_path, "config"), (meta_path, "config")):
        with open(path) as f:
            record = json.load(f)
        del record[field]["coop_reduction"]
        with open(path, "w") as f:
            json.dump(record, f)
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 0, err
    with open(meta_path) as f:
        record = json.load(f)
    record["config"]["from_the_future"] = 1
    with open(meta_path, "w") as f:
        json.dump(record, f)
    rc, err = _resume_error(capsys, finished_run)
    assert rc == 2 and "different config" in err


def test_implementation_two_run_recorded_before_value_net_existed_resumes_with_its_value_net():
    """Before --value-net, II always trained V: a record without the key means ``train`` (its checkpoint holds
    V), not today's default ``skip``."""
    from coopac.config import Config

    record = Config(algo="td3", coop="II", env="Pendulum-v1").to_dict()
    del record["value_net"]
    assert Config.from_record(record).value_net == "train"
    assert Config.stored_run_key(record)["value_net"] == "train"
    assert Config.from_record({**record, "value_net": "skip"}).value_net == "skip"


@pytest.mark.slow
def test_a_run_in_chunks_with_stop_at_equals_one_run(tmp_path):
    """--stop-at ends a run at a checkpoint step, resumable; three chunks equal one uninterrupted run."""
    ref_out, run_out = str(tmp_path / "ref"), str(tmp_path / "chunks")
    rc, _, err = coopac(ARGS + ["--out", ref_out])
    assert rc == 0, err
    seed_dir = os.path.join(run_out, "Pendulum-v1", "td3", "seed0")
    rc, out, err = coopac(ARGS + ["--out", run_out, "--stop-at", "600"], env={"COOPAC_CPUS": "0"})  # bound
    assert rc == 0 and f"stopped at step 600 of 1400; continue with: coopac train --resume {seed_dir}" in out, err
    assert not os.path.exists(os.path.join(seed_dir, "done.json"))
    rc, _, err = coopac(["train", "--resume", seed_dir, "--stop-at", "1000", "--no-progress", "--no-tensorboard"])
    assert rc == 0 and max(ckpt.steps(os.path.join(seed_dir, "checkpoint"))) == 1000, err
    rc, _, err = coopac(["train", "--resume", seed_dir, "--no-progress", "--no-tensorboard"])
    assert rc == 0, err
    ref_dir = os.path.join(ref_out, "Pendulum-v1", "td3", "seed0")
    assert open(os.path.join(seed_dir, "metrics.csv")).read() == open(os.path.join(ref_dir, "metrics.csv")).read()
    got, want = final_arrays(seed_dir), final_arrays(ref_dir)
    for name in want:
        assert np.array_equal(got[name], want[name]), name
    # every process that trained the seed left one segment: its steps, how it ended, its machine and pinning
    segments = rundir.read_segments(seed_dir)
    assert [(g["first_step"], g["last_step"], g["end"]) for g in segments] == [
        (0, 600, "stopped"),
        (600, 1000, "stopped"),
        (1000, 1400, "finished"),
    ]
    assert segments[0]["pinning"]["mode"] == "bind" and segments[0]["pinning"]["bound"] == "0"
    assert segments[1]["pinning"]["mode"] != "bind" and segments[1]["pinning"]["bound"] is None
    assert {g["versions"]["cpu"] for g in segments} == {rundir.cpu_kind()}
    assert [g["first_step"] for g in rundir.read_segments(ref_dir)] == [0]
    rc, _, err = coopac(ARGS + ["--out", str(tmp_path / "x"), "--stop-at", "500"])
    assert rc == 2 and "must be a multiple of the checkpoint period (200)" in err


def test_resume_takes_the_run_root_as_eval_does(finished_run, capsys, tmp_path):
    metrics = open(os.path.join(finished_run, "metrics.csv")).read()
    os.remove(os.path.join(finished_run, "done.json"))  # as if stopped after its last checkpoint
    assert main(["train", "--resume", os.path.dirname(finished_run), "--no-progress", "--no-tensorboard"]) == 0
    assert open(os.path.join(finished_run, "metrics.csv")).read() == metrics
    assert os.path.exists(os.path.join(finished_run, "done.json"))
    # a root holding seeds trained separately (a split-seeds sweep) is ambiguous: the error lists them
    other = os.path.join(os.path.dirname(finished_run), "seed1")
    os.makedirs(other)
    record = json.load(open(os.path.join(finished_run, "config.json")))
    record["config"]["seeds"], record["seed"] = [1], 1
    json.dump(record, open(os.path.join(other, "config.json"), "w"))
    capsys.readouterr()
    rc, err = _resume_error(capsys, os.path.dirname(finished_run))
    assert rc == 2 and "holds 2 separately trained runs; resume one of:" in err and finished_run in err


def test_the_out_directory_of_one_run_names_it(finished_run, capsys, tmp_path):
    """``--out`` is what a user typed: eval, export, load_policy and --resume take it (or ``<out>/<env>``) for
    the one run below it, and list the runs where there are several."""
    from coopac import load_policy

    out = os.path.dirname(os.path.dirname(os.path.dirname(finished_run)))
    for path in (out, os.path.dirname(os.path.dirname(finished_run))):
        assert main(["eval", path, "--episodes", "1"]) == 0
        assert finished_run in capsys.readouterr().out
        assert repr(load_policy(path)) == repr(load_policy(finished_run))
    metrics = open(os.path.join(finished_run, "metrics.csv")).read()
    os.remove(os.path.join(finished_run, "done.json"))
    assert main(["train", "--resume", out, "--no-progress", "--no-tensorboard"]) == 0
    assert open(os.path.join(finished_run, "metrics.csv")).read() == metrics
    nested = tmp_path / "nested"  # an env id with a namespace (gymnasium's "ns/Name-vN") is two levels
    shutil.copytree(os.path.dirname(finished_run), nested / "myns" / "Pendulum-v1" / "td3")
    for path in (nested, nested / "myns"):
        assert main(["eval", str(path), "--episodes", "1"]) == 0
        assert str(nested / "myns" / "Pendulum-v1" / "td3" / "seed0") in capsys.readouterr().out
    shutil.copytree(os.path.dirname(finished_run), os.path.join(out, "Pendulum-v1", "td3-copy"))
    capsys.readouterr()
    for argv in (["eval", out], ["export", out, "--out", str(tmp_path / "p.npz")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "holds 2 runs; name one of:" in err and os.path.dirname(finished_run) in err
    rc, err = _resume_error(capsys, out)
    assert rc == 2 and "--resume" in err and "holds 2 runs" in err


def test_video_every_is_checked_before_anything_is_written(tmp_path, capsys):
    rc = main(ARGS + ["--out", str(tmp_path / "v"), "--video-every", "300"])
    err = capsys.readouterr().err
    assert rc == 2 and "--video-every 300 must be a multiple of --eval-every (200)" in err
    assert not (tmp_path / "v").exists()


def spy_on_restore(monkeypatch) -> dict:
    """A dict that ``Trainer._restore`` fills with the flattened state it restored (seed 0)."""
    import jax

    from coopac.train import Trainer

    restored: dict = {}
    real = Trainer._restore

    def spy(self, *args):
        real(self, *args)
        restored.update(ckpt.flatten(jax.device_get(self.seeds.trees(self.states)[0])))

    monkeypatch.setattr(Trainer, "_restore", spy)
    return restored


FORMAT_1_RUN = os.path.join(os.path.dirname(__file__), "data", "checkpoint-format-1", "Pendulum-v1", "td3-II", "seed0")


def test_a_format_1_checkpoint_loads_and_resumes_to_the_end_with_every_array_in_place(tmp_path, monkeypatch):
    """A run written when the learner state was a dict (checkpoint format 1, names like ``['actor']['w0']``;
    Our TD3 (II) with a trained V on Pendulum, tiny networks, stopped at step 300 of 600 by the code of
    that day): ``load_policy`` reads its checkpoints, ``--resume`` restores every array unchanged into the
    ``TrainState`` (its V under ``.aux['v']``) and trains to the end, and what it writes from then on is the
    current format."""

    from coopac import nets
    from coopac.policy import load_policy

    run = tmp_path / "Pendulum-v1" / "td3-II" / "seed0"
    import shutil

    shutil.copytree(FORMAT_1_RUN, run)
    with np.load(run / "checkpoint" / "step-300" / "state.npz") as f:
        old = {k: f[k] for k in f.files}
    assert old and all(k.startswith("['") for k in old)  # format 1's names
    migrated = ckpt.migrate_state(old, 1)
    assert "['value']['w0']" in old and ".aux['v']['params']['w0']" in migrated
    assert "['value_opt'][0].count" in old and ".aux['v']['opt'][0].count" in migrated
    obs = np.array([[0.3, -0.9, 0.5], [-1.0, 0.0, 2.0]], np.float32)
    for which in ("latest", "best"):
        policy = load_policy(str(run), checkpoint=which)
        actor = {k[len(".actor['") : -2]: v for k, v in migrated.items() if k.startswith(".actor[")}
        own = [np.asarray(nets.actor_apply(nets.index(actor, i), obs)) for i in range(2)]
        action, pick = policy.act(obs)
        assert policy.info["step"] == 300
        for j in range(len(obs)):  # the acting pair's own action, in [-1, 1]
            np.testing.assert_allclose(action[j], own[pick[j]][j], rtol=1e-6)

    restored = spy_on_restore(monkeypatch)
    before = (run / "metrics.csv").read_text().splitlines()
    assert main(["train", "--resume", str(run), "--no-progress", "--no-tensorboard"]) == 0
    assert sorted(restored) == sorted(migrated)
    for name, value in migrated.items():
        np.testing.assert_array_equal(restored[name], value, err_msg=name)
    after = (run / "metrics.csv").read_text().splitlines()
    assert after[: len(before)] == before and [r.split(",")[0] for r in after[1:]] == ["300", "600"]
    assert json.loads((run / "done.json").read_text())["steps"] == 600
    meta = json.loads((run / "checkpoint" / "step-600" / "meta.json").read_text())
    assert meta["format"] == ckpt.FORMAT == 3
    with np.load(run / "checkpoint" / "step-600" / "state.npz") as f:
        assert sorted(f.files) == sorted(migrated)


FORMAT_2_RUN = os.path.join(os.path.dirname(__file__), "data", "checkpoint-format-2", "Pendulum-v1", "nstep-I", "seed0")


def test_a_format_2_nstep_checkpoint_resumes_with_v_n_under_aux(tmp_path, monkeypatch):
    """A run written when N-Step's V_N was the method's ``extra`` (checkpoint format 2, ``.extra['v']``,
    ``['v_target']``, ``['v_opt']``; Our N-Step (I) on Pendulum, tiny networks, N = 5, stopped at step 300 of
    600 by the code of that day): ``--resume`` restores every array unchanged under ``.aux['vn']`` and
    trains to the end."""

    run = tmp_path / "Pendulum-v1" / "nstep-I" / "seed0"
    shutil.copytree(FORMAT_2_RUN, run)
    with np.load(run / "checkpoint" / "step-300" / "state.npz") as f:
        old = {k: f[k] for k in f.files}
    migrated = ckpt.migrate_state(old, 2)
    renamed = {
        ".extra['v']['w0']": ".aux['vn']['params']['w0']",
        ".extra['v_target']['b2']": ".aux['vn']['target']['b2']",
        ".extra['v_opt'][0].mu['w1']": ".aux['vn']['opt'][0].mu['w1']",
    }
    for a, b in renamed.items():
        np.testing.assert_array_equal(old[a], migrated[b])
    assert len(migrated) == len(old) and not any("extra" in k for k in migrated)
    restored = spy_on_restore(monkeypatch)
    assert main(["train", "--resume", str(run), "--no-progress", "--no-tensorboard"]) == 0
    assert sorted(restored) == sorted(migrated)
    for name, value in migrated.items():
        np.testing.assert_array_equal(restored[name], value, err_msg=name)
    rows = rundir.read_csv(str(run / "metrics.csv"))
    assert [int(r["step"]) for r in rows] == [300, 600] and np.isfinite(float(rows[-1]["critic_loss"]))


class DriftEnv(gym.Env):
    """A plugin env that keeps its state in attributes of its own (``pos``, ``vel``), no ``.state``."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.vel = float(self.np_random.uniform(-1, 1)), 0.0
        return np.array([self.pos, self.vel], np.float32), {}

    def step(self, action):
        self.vel = 0.9 * self.vel + 0.1 * float(action[0]) + 0.01 * float(self.np_random.normal())
        self.pos += self.vel
        return np.array([self.pos, self.vel], np.float32), -(self.pos**2), False, False, {}


class HookedDriftEnv(DriftEnv):
    """The same env with coopac's state hook (envs.STATE_HOOK)."""

    def get_coopac_state(self):
        return {"pos": np.array(self.pos), "vel": np.array(self.vel)}

    def set_coopac_state(self, state):
        self.pos, self.vel = float(state["pos"]), float(state["vel"])


@pytest.mark.parametrize("hooked", [True, False])
def test_an_env_with_its_own_state_resumes_bit_exactly_through_the_hook(tmp_path, capsys, hooked):
    """With get/set_coopac_state a chunked run equals one run (metrics.csv byte for byte); without, coopac
    says at the first checkpoint that the resume will not be bit-exact, records it in the segment, and it
    is not (the rows after the resume differ)."""
    from conftest import small_config

    from coopac.train import Trainer

    env_id = f"coopac-test/{'Hooked' if hooked else ''}Drift-v0"
    if env_id not in gym.envs.registry:
        gym.register(env_id, entry_point=HookedDriftEnv if hooked else DriftEnv, max_episode_steps=70)
    run = dict(env=env_id, steps=400, warmup=100, eval_every=100, eval_episodes=1, batch_size=16, hidden=[16, 16])
    one = Trainer(small_config(tmp_path / "one", **run), progress=False, tensorboard=False)
    one.run()
    cfg = small_config(tmp_path / "chunks", **run)
    Trainer(cfg, progress=False, tensorboard=False, stop_at=200).run()  # mid-episode: 200 is not a multiple of 70
    Trainer(small_config(tmp_path / "chunks", **run), resume=True, progress=False, tensorboard=False).run()
    read = lambda t: open(os.path.join(t, "metrics.csv")).read()  # noqa: E731
    chunked = os.path.join(str(tmp_path / "chunks" / "runs"), env_id, "td3", "seed0")
    warned = "keeps its state where coopac cannot save it" in capsys.readouterr().err
    segments = rundir.read_segments(chunked)
    if hooked:
        assert read(chunked) == read(one.dirs[0]) and not warned
        assert all("env_state" not in g for g in segments)
    else:
        assert read(chunked) != read(one.dirs[0]) and warned
        assert segments[0]["env_state"] == "not saved: resume not bit-exact"


def _files(root):
    return {os.path.join(d, f): open(os.path.join(d, f), "rb").read() for d, _, names in os.walk(root) for f in names}


@pytest.mark.parametrize("buffer_size", [5000, 300])  # the replay file grows (5000 > 400) / it had wrapped
def test_resume_with_steps_extends_the_budget_as_if_trained_to_it(tmp_path, capsys, buffer_size):
    """--resume RUN --steps N of a finished 400-step run trains on to N: the rows, the checkpoint's arrays and
    the replay file equal those of a run trained to N from the start; config.json keeps the old budget."""
    run, ref = str(tmp_path / "run"), str(tmp_path / "ref")
    assert main(train_args(steps=400, buffer_size=buffer_size) + ["--out", run]) == 0
    assert main(train_args(steps=800, buffer_size=buffer_size) + ["--out", ref]) == 0
    seed_dir, ref_dir = (os.path.join(o, "Pendulum-v1", "td3", "seed0") for o in (run, ref))
    before = _files(seed_dir)
    for argv, message in [
        (["--steps", "200"], "--steps 200 is below the run's budget (400): a budget can only grow"),
        (["--steps", "800", "--batch-size", "8"], "drop the other flags (--steps N alone extends the budget)"),
    ]:
        assert main(["train", "--resume", seed_dir, *argv, "--no-progress"]) == 2
        assert message in capsys.readouterr().err
        assert _files(seed_dir) == before  # a refusal changes nothing
    assert main(["train", "--resume", seed_dir, "--steps", "800", "--no-progress", "--no-tensorboard"]) == 0
    assert open(os.path.join(seed_dir, "metrics.csv")).read() == open(os.path.join(ref_dir, "metrics.csv")).read()
    got, want = final_arrays(seed_dir), final_arrays(ref_dir)
    assert set(got) == set(want) and all(np.array_equal(got[k], want[k]) for k in want)
    replay = [np.load(os.path.join(d, "replay", "transitions.npy")) for d in (seed_dir, ref_dir)]
    assert replay[0].shape == (min(buffer_size, 800), replay[0].shape[1]) and np.array_equal(*replay)
    record = rundir.read_json(os.path.join(seed_dir, "config.json"))
    assert record["config"]["steps"] == 800 and [(e["from"], e["to"]) for e in record["extended"]] == [(400, 800)]
    assert rundir.read_json(os.path.join(seed_dir, "done.json"))["steps"] == 800


def test_a_method_whose_update_reads_the_budget_is_not_extended(tmp_path, capsys):
    out = str(tmp_path / "runs")
    args = ["train", "--algo", "sw", "--env", "Pendulum-v1", *small_flags(steps=400, buffer_size=1000)]
    assert main(args + ["--out", out]) == 0
    seed_dir = os.path.join(out, "Pendulum-v1", "sw", "seed0")
    before = _files(seed_dir)
    assert main(["train", "--resume", seed_dir, "--steps", "800", "--no-progress"]) == 2
    assert "SW's update reads the budget (--steps 400): an extended run would not be the run trained to 800" in (
        capsys.readouterr().err
    )
    assert _files(seed_dir) == before


def test_a_run_root_s_seeds_are_its_seed_k_directories_in_seed_order(tmp_path):
    """``seed<k>`` directories holding a config.json, by seed: a copy named otherwise (``seed_old``) or one
    without its config.json is none; ``--resume`` takes the run's first seed, ``eval`` lists them by seed."""
    from coopac import policy, resume
    from coopac.errors import UserError

    root = tmp_path / "run"
    for name in ("seed10", "seed2", "seed_old", "seedling", "seed3"):
        (root / name).mkdir(parents=True)
        if name != "seed3":
            (root / name / "config.json").write_text(json.dumps({"config": {"seeds": [2, 10]}, "seed": None}))
    assert rundir.seed_dirs(str(root)) == ["seed2", "seed10"]
    assert resume.seed_dir(str(root)) == str(root / "seed2")
    with pytest.raises(UserError, match=r"holds 2 seeds \(seed2, seed10\); choose one with --seed"):
        policy.seed_dir(str(root))
