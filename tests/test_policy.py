"""A trained agent taken away: coopac eval reproduces the run's own evaluation, load_policy/export round trip,
videos are readable MP4s."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import declare_huge, small_config, small_flags

from coopac import load_policy
from coopac.cli import main
from coopac.errors import UserError
from coopac.rundir import read_csv
from coopac.train import Trainer

pytestmark = pytest.mark.xdist_group("trained")  # one worker trains the module's runs (--dist loadgroup)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Two runs on Pendulum: wrapped TD3 with 2 competing pairs (own-critic selection) and CAL (sum of
    critics), 600 steps, an evaluation of 3 episodes and a checkpoint every 200 steps."""

    tmp = tmp_path_factory.mktemp("policy")
    dirs = {}
    for algo, coop in (("td3", "I"), ("cal", "none")):
        cfg = small_config(tmp, algo=algo, coop=coop, eval_episodes=3)
        trainer = Trainer(cfg, progress=False, tensorboard=False)
        trainer.run()
        dirs[algo] = trainer.dirs[0]
    return dirs


@pytest.mark.parametrize("algo", ["td3", "cal"])
def test_eval_reproduces_the_runs_last_evaluation(trained, capsys, algo):
    d = trained[algo]
    last = read_csv(os.path.join(d, "metrics.csv"))[-1]
    assert main(["eval", d, "--episodes", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["step"] == int(last["step"]) == 600
    for key in ("return_mean", "return_std", "return_min", "return_max", "length_mean"):
        assert result[key] == float(last[key]), key
    for i, frac in enumerate(result["pick_fraction"]):
        assert frac == pytest.approx(float(last[f"pick_eval_{i}"]))
    # an earlier checkpoint reproduces its own evaluation too; the run root with --seed finds the seed
    earlier = read_csv(os.path.join(d, "metrics.csv"))[-2]
    assert (
        main(
            [
                "eval",
                os.path.dirname(d),
                "--seed",
                "0",
                "--checkpoint",
                f"step-{earlier['step']}",
                "--episodes",
                "3",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["return_mean"] == float(earlier["return_mean"])


def test_eval_text_output_and_bad_input(trained, capsys):
    d = trained["td3"]
    assert main(["eval", d, "--episodes", "2", "--env-seed", "7"]) == 0
    out = capsys.readouterr().out
    assert "over 2 episodes" in out and "pair 0:" in out and "pair 1:" in out
    for argv, message in (
        (["--checkpoint", "step-3"], "no checkpoint step-3"),
        (["--checkpoint", "newest"], "latest, best or step-N"),
        (["--episodes", "0"], "--episodes must be a positive integer"),
        (["--env-seed", "abc"], "--env-seed must be run or an integer"),
        (["--video", "x.gif"], ".mp4"),
        (["--seed", "4"], "another seed"),
    ):
        assert main(["eval", d, *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, (argv, err)


def own_actions(policy, obs):
    """The run's own actors and selection, computed op by op from the checkpoint's arrays."""
    from coopac import nets
    from coopac.coop import select_pair

    a = nets.actors_apply(policy.params, obs)
    pick = select_pair(policy.critic_params, obs, a, policy.selection)
    return np.asarray(a)[np.asarray(pick), np.arange(len(obs))]


@pytest.mark.optimized
@pytest.mark.parametrize("algo", ["td3", "cal"])
def test_a_loaded_policy_acts_as_the_runs_actors_and_selection_to_the_bit(trained, algo):
    policy = load_policy(trained[algo])
    obs = np.random.default_rng(0).normal(size=(64, 3)).astype(np.float32)
    np.testing.assert_array_equal(policy.act(obs)[0], own_actions(policy, obs))


@pytest.mark.parametrize("algo", ["td3", "cal"])
def test_load_policy_and_export_round_trip(trained, tmp_path, capsys, algo):
    import jax

    d = trained[algo]
    policy = load_policy(d)
    assert policy.env_id == "Pendulum-v1" and policy.act_dim == 1 and policy.n_pairs == 2
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 3)).astype(np.float32)
    expected = own_actions(policy, obs)  # to the bit where XLA optimises: the test above
    np.testing.assert_allclose(policy.act(obs)[0], expected, rtol=1e-6)
    one_action, one_pick = policy.act(obs[5])  # one observation: the same rule as policy(obs[5])
    row_action, row_pick = policy.act(obs[5:6])  # a batch of one computes the same, to the bit
    assert one_action.shape == (1,) and np.ndim(one_pick) == 0 and int(one_pick) == int(row_pick[0])
    np.testing.assert_array_equal(one_action, row_action[0])
    np.testing.assert_allclose(one_action, expected[5], rtol=1e-6)  # and, to rounding, the batch of 64's row
    batched = policy(obs)
    assert batched.shape == (64, 1) and batched.dtype == np.float32
    np.testing.assert_allclose(batched, 2.0 * np.clip(expected, -1, 1), rtol=1e-6)  # Pendulum: [-2, 2]
    # one observation in, one action out (a batch of 1 may round differently from a batch of 64 in XLA)
    assert policy(obs[0]).shape == (1,)
    np.testing.assert_allclose(policy(obs[0]), batched[0], rtol=1e-6)
    out = str(tmp_path / "policy.npz")
    assert main(["export", d, "--out", out]) == 0
    assert "wrote" in capsys.readouterr().out
    description = json.load(open(str(tmp_path / "policy.json")))
    assert description["env_id"] == "Pendulum-v1" and description["n_pairs"] == 2
    assert description["shapes"]["actor/w0"] == [2, 3, 32]
    if algo == "cal":  # CAL's sum of critics reads every critic
        assert description["selection"] == "critic_sum"
    exported = load_policy(out)
    np.testing.assert_array_equal(exported(obs), batched)
    assert jax.tree.structure(exported.params) == jax.tree.structure(policy.params)
    with np.load(out, allow_pickle=False) as data:  # nothing in it needs unpickling
        assert all(data[name].dtype != object for name in data.files)


def test_one_actor_policy_exports_no_critic(tmp_path, make_config):
    trainer = Trainer(make_config(steps=400, eval_every=200), progress=False, tensorboard=False)
    trainer.run()
    policy = load_policy(trainer.dirs[0])
    assert policy.n_pairs == 1 and policy.critic_params is None
    out = str(tmp_path / "td3.npz")
    policy.save(out)
    with np.load(out, allow_pickle=False) as data:
        assert not any(name.startswith("critic/") for name in data.files)


def test_exported_file_that_is_not_a_policy_is_refused(tmp_path):
    from coopac.errors import UserError

    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(UserError, match="not a coopac policy"):
        load_policy(str(bad))


def random_mujoco_policy(tmp_path):
    """An untrained 2-pair policy for InvertedPendulum-v5 (MuJoCo; obs 4, act 1), saved as a policy file."""
    import jax

    from coopac import nets
    from coopac.policy import Policy

    actor = nets.stacked_init(jax.random.PRNGKey(0), 2, nets.actor_sizes(4, 1, [8]))
    critic = nets.stacked_init(jax.random.PRNGKey(1), 2, nets.critic_sizes(4, 1, [8]))
    path = str(tmp_path / "inverted.npz")
    Policy(actor, critic, "own", "InvertedPendulum-v5", np.array([-3.0]), np.array([3.0]), {}).save(path)
    return path


def test_eval_writes_a_readable_video_of_a_mujoco_env(tmp_path, capsys, monkeypatch):
    """MuJoCo renders headless through Mesa's EGL (coopac picks MUJOCO_GL=egl when no display is set)."""
    imageio = pytest.importorskip("imageio.v2", reason="the 'video' extra is part of the test extras")
    monkeypatch.delenv("DISPLAY", raising=False)
    path = random_mujoco_policy(tmp_path)
    video = str(tmp_path / "inverted.mp4")
    assert main(["eval", path, "--episodes", "2", "--env-seed", "0", "--video", video, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    frames = imageio.mimread(video, memtest=False)
    assert result["video_frames"] == result["lengths"][0] + 1 == len(frames)  # the reset, then one frame a step
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3 and frames[0].std() > 0


def test_eval_of_an_exported_policy_needs_an_env_seed(tmp_path, capsys):
    assert main(["eval", random_mujoco_policy(tmp_path)]) == 2
    assert "--env-seed run needs a run directory" in capsys.readouterr().err


# gymnasium's OffScreenViewer.__del__ frees a GL context its failed __init__ never made (AttributeError
# 'opengl_context'): its own noise after coopac's one line, not coopac's error
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_missing_render_backend_is_one_clear_line(tmp_path, capsys, monkeypatch):
    """MuJoCo loaded, then a backend it cannot render with: eval --video says so in one line."""
    pytest.importorskip("imageio.v2")
    import mujoco  # noqa: F401  (loaded with this process's MUJOCO_GL, as in a run that renders later)

    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    assert main(["eval", random_mujoco_policy(tmp_path), "--env-seed", "0", "--video", str(tmp_path / "v.mp4")]) == 2
    err = capsys.readouterr().err
    assert "cannot render" in err and "MUJOCO_GL" in err and len(err.strip().splitlines()) == 1


def test_a_mujoco_gl_that_mujoco_refuses_is_one_line_and_spares_other_envs(tmp_path):
    """MuJoCo raises on import for a MUJOCO_GL it does not know: a MuJoCo env is then one line, exit 2, before
    anything is written; an env without MuJoCo is made as usual (fresh processes: MuJoCo reads it once)."""
    env = dict(os.environ, MUJOCO_GL="no-such-backend")
    train = [sys.executable, "-m", "coopac", "train", "--env", "InvertedPendulum-v5", "--out", str(tmp_path / "r")]
    proc = subprocess.run(train, env=env, capture_output=True, text=True, timeout=300)
    err = proc.stderr.strip()
    assert proc.returncode == 2 and len(err.splitlines()) == 1, err
    assert "MuJoCo does not load (invalid value for environment variable MUJOCO_GL: no-such-backend)" in err
    assert not (tmp_path / "r").exists()
    probe = "from coopac.envs import make_env; e = make_env('Pendulum-v1'); print(e.observation_space.shape)"
    other = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=300)
    assert other.returncode == 0 and other.stdout.strip() == "(3,)", other.stderr


def test_train_films_an_evaluation_episode_every_k_steps(tmp_path, monkeypatch):
    """--video-every K: an MP4 of the evaluation's first episode at every K-th step, metrics unchanged."""
    imageio = pytest.importorskip("imageio.v2")
    monkeypatch.delenv("DISPLAY", raising=False)
    run = small_flags(steps=400, batch_size=16, hidden=[8, 8], buffer_size=None)
    args = ["train", "--env", "InvertedPendulum-v5", *run]
    assert main(args + ["--out", str(tmp_path / "plain")]) == 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(args + ["--out", str(tmp_path / "filmed"), "--video-every", "400"]) == 0
    assert not [w for w in caught if "os.fork()" in str(w.message)]  # ffmpeg's fork + exec is no thread hazard
    seed_dir = tmp_path / "filmed" / "InvertedPendulum-v5" / "td3" / "seed0"
    assert sorted(os.listdir(seed_dir / "videos")) == ["step-400.mp4"]
    last = read_csv(str(seed_dir / "metrics.csv"))[-1]
    frames = imageio.mimread(str(seed_dir / "videos" / "step-400.mp4"), memtest=False)
    assert 2 <= len(frames) <= 1 + 1000 and frames[0].ndim == 3  # the reset, then one frame per step
    assert float(last["return_min"]) <= len(frames) - 1  # the filmed episode is one of the evaluated ones
    plain = open(tmp_path / "plain" / "InvertedPendulum-v5" / "td3" / "seed0" / "metrics.csv").read()
    assert open(seed_dir / "metrics.csv").read() == plain


def test_run_episodes_steps_every_env_until_it_ends_and_counts_the_acting_pairs():
    """The one episode loop (training's evaluation, its videos, coopac eval): every env is reset with its own
    seed, stepped until it ends and never after, and each step's acting pair is counted for its group."""
    import gymnasium as gym

    from coopac.envs import run_episodes

    lengths_wanted = [[3, 7], [5, 2]]  # S = 2 groups of E = 2 envs, each pays 1 per step
    envs = [[gym.make("coopac-test/ConstantReward-v0", max_episode_steps=k) for k in row] for row in lengths_wanted]
    calls = []

    def act(obs):
        assert obs.shape == (2, 2, 2) and obs.dtype == np.float32
        calls.append(len(calls))
        pick = np.full((2, 2), len(calls) % 2)  # pair 1 on odd calls, pair 0 on even ones
        return np.zeros((2, 2, 1), np.float32), pick

    returns, lengths, picks, frames = run_episodes(act, envs, [[10, 11], [12, 13]], lambda a: a, 3)
    assert [env.np_random_seed for row in envs for env in row] == [10, 11, 12, 13]
    np.testing.assert_array_equal(lengths, lengths_wanted)
    np.testing.assert_array_equal(returns, lengths_wanted)
    assert len(calls) == 7  # the longest episode
    # group 0: env (0,0) acts on calls 1-3 (pair 1 twice, pair 0 once), env (0,1) on 1-7 (4 and 3);
    # group 1: env (1,0) on calls 1-5 (3 and 2), env (1,1) on 1-2 (1 and 1)
    np.testing.assert_array_equal(picks, [[4, 6, 0], [3, 4, 0]])
    assert frames == {}


def test_eval_defaults_to_the_runs_own_episodes(trained, capsys):
    d = trained["td3"]
    last = read_csv(os.path.join(d, "metrics.csv"))[-1]
    assert main(["eval", d, "--json"]) == 0  # the run evaluated 3 episodes: so does eval, and agrees with it
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 3 and result["return_mean"] == float(last["return_mean"])


def test_policy_checks_its_input_and_has_a_short_repr(trained):
    from coopac import load_policy

    pol = load_policy(trained["td3"])
    assert repr(pol).startswith("Policy(td3, coop I, 2 pair(s), Pendulum-v1") and "\n" not in repr(pol)
    good = np.zeros(3, np.float32)
    assert pol(good).shape == (1,)
    for bad, message in (
        (np.array([0.0, np.nan, 0.0]), "non-finite value \\(nan\\) at index 1"),
        (np.array([[0.0, 0.0, np.inf]]), "observation 0 holds a non-finite value \\(inf\\)"),
        (np.zeros(4), "expected an observation of shape \\[3\\] or \\[N, 3\\], got \\(4,\\)"),
        (np.zeros((2, 2, 3)), "got \\(2, 2, 3\\)"),
    ):
        with pytest.raises(ValueError, match=message):
            pol(bad)
    assert np.isnan(pol(np.array([np.nan, 0, 0]), check=False)).all()  # the opt-out for speed


def tree_bytes(root) -> dict:
    return {
        os.path.relpath(os.path.join(here, n), root): open(os.path.join(here, n), "rb").read()
        for here, _, files in os.walk(root)
        for n in files
    }


def test_export_never_replaces_a_run_and_writes_both_files_or_neither(trained, tmp_path, capsys):
    d = trained["td3"]
    before = {
        name: open(os.path.join(d, name), "rb").read()
        for name in os.listdir(d)
        if os.path.isfile(os.path.join(d, name))
    }
    step = sorted(os.listdir(os.path.join(d, "checkpoint")))[0]
    link = tmp_path / "link-to-run"
    link.symlink_to(d)
    deep = [os.path.join(d, t) for t in ("config.npz", "done.npz", "metrics.npz", "x.npz")]  # the run directory
    deep += [os.path.join(d, "checkpoint", step, "state.npz"), os.path.join(d, "checkpoint", "best", "state.npz")]
    deep += [os.path.join(d, "replay", "a", "b", "p.npz"), str(link / "checkpoint" / "x.npz")]  # any depth, links
    checkpoint = tree_bytes(os.path.join(d, "checkpoint"))
    for target in deep:
        assert main(["export", d, "--out", target, "--overwrite"]) == 2, target
        assert "inside a run directory" in capsys.readouterr().err
    assert {n: open(os.path.join(d, n), "rb").read() for n in before} == before
    assert tree_bytes(os.path.join(d, "checkpoint")) == checkpoint and not os.path.exists(
        os.path.join(d, "replay", "a")
    )
    out = tmp_path / "new" / "dir" / "p.npz"  # the parent is created
    assert main(["export", d, "--out", str(out)]) == 0
    assert out.exists() and (tmp_path / "new" / "dir" / "p.json").exists()
    capsys.readouterr()
    assert main(["export", d, "--out", str(out)]) == 2  # exists: refused without --overwrite
    assert "exists; pass --overwrite" in capsys.readouterr().err
    (tmp_path / "q.json").write_text("unrelated")
    assert (
        main(["export", d, "--out", str(tmp_path / "q.npz")]) == 2 and (tmp_path / "q.json").read_text() == "unrelated"
    )
    assert main(["export", d, "--out", str(out), "--overwrite"]) == 0
    (tmp_path / "adir.npz").mkdir()
    assert main(["export", d, "--out", str(tmp_path / "adir.npz")]) == 2
    assert "is a directory" in capsys.readouterr().err
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        if not os.access(ro, os.W_OK):  # root can write anywhere: the read-only case needs an unprivileged user
            assert main(["export", d, "--out", str(ro / "p.npz")]) == 2
            assert "cannot write" in capsys.readouterr().err
    finally:
        os.chmod(ro, 0o700)
    assert not [p for p in tmp_path.rglob("*.tmp*")]


def test_a_truncated_policy_file_is_one_line(trained, tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["export", trained["td3"], "--out", str(out)]) == 0
    whole = out.read_bytes()
    out.write_bytes(whole[:200])
    assert main(["eval", str(out), "--env-seed", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a coopac policy file" in err[0]
    out.write_bytes(whole)
    declare_huge(str(out))  # a header claiming 4 TB: refused before anything is allocated
    assert main(["eval", str(out), "--env-seed", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a coopac policy file" in err[0] and "the file holds 64" in err[0]


def test_export_on_a_full_disk_is_one_line_and_leaves_nothing(trained, tmp_path, capsys, monkeypatch):
    import errno

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "p.npz.tmp.npz"))

    monkeypatch.setattr(np, "savez", full)
    assert main(["export", trained["td3"], "--out", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0]
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("algo", ["td3", "cal"])
def test_the_best_evaluation_is_kept_and_eval_reproduces_it(trained, capsys, algo):
    d = trained[algo]
    rows = read_csv(os.path.join(d, "metrics.csv"))
    best = max(rows, key=lambda r: float(r["return_mean"]))  # ties: the first, as the trainer keeps the first
    meta = json.load(open(os.path.join(d, "checkpoint", "best", "meta.json")))
    assert meta["step"] == int(best["step"]) and meta["return_mean"] == float(best["return_mean"])
    assert main(["eval", d, "--checkpoint", "best", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["step"] == int(best["step"]) and result["return_mean"] == float(best["return_mean"])
    # best keeps the networks a policy reads, not a third full state (no optimisers, no replay undo)
    with np.load(os.path.join(d, "checkpoint", "best", "state.npz")) as kept:
        names = set(kept.files)
    assert names and all(n.startswith((".actor[", ".critic[")) for n in names)
    step = max(int(p.split("-")[1]) for p in os.listdir(os.path.join(d, "checkpoint")) if p.startswith("step-"))
    with np.load(os.path.join(d, "checkpoint", f"step-{step}", "state.npz")) as full:
        assert names < set(full.files) and any("opt" in n for n in full.files)


def test_keep_checkpoints(tmp_path, make_config):
    trainer = Trainer(make_config(steps=800, eval_every=200), progress=False, tensorboard=False, keep_checkpoints=3)
    trainer.run()
    assert sorted(os.listdir(os.path.join(trainer.dirs[0], "checkpoint"))) == [
        "best",
        "latest",
        "step-400",
        "step-600",
        "step-800",
    ]
    with pytest.raises(UserError, match="--keep-checkpoints must be a positive integer"):
        Trainer(make_config(steps=800, eval_every=200), keep_checkpoints=0)


def test_a_run_or_policy_file_cannot_make_coopac_import_code(trained, tmp_path, monkeypatch, capsys):
    """A config.json or an exported policy that names a module (a plugin, or the ``module:`` of an env id,
    which gymnasium would import) makes eval, export, report and load_policy say which --import it needs
    and import nothing: a module in the current directory that only the file names never runs."""
    import shutil

    marker = tmp_path / "ran"
    (tmp_path / "payload.py").write_text(f"import pathlib\npathlib.Path({str(marker)!r}).touch()\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))  # where an import would find it
    monkeypatch.delitem(sys.modules, "payload", raising=False)
    run = tmp_path / "runs" / "Pendulum-v1" / "td3-I" / "seed0"
    shutil.copytree(trained["td3"], run, ignore=shutil.ignore_patterns("replay"))
    record = json.loads((run / "config.json").read_text())
    record["config"]["imports"] = ["payload"]
    (run / "config.json").write_text(json.dumps(record))
    load_policy(trained["td3"]).save(str(tmp_path / "p.npz"))
    with np.load(tmp_path / "p.npz") as data:
        arrays = {k: data[k] for k in data.files}
    files = {}
    for name, change in (("imports", {"imports": ["payload"]}), ("env", {"env_id": "payload:Pendulum-v1"})):
        meta = {**json.loads(bytes(arrays["meta"]).decode()), **change}
        files[name] = str(tmp_path / f"{name}.npz")
        np.savez(files[name], **{**arrays, "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8)})
    needs = "was made with --import payload: coopac imports no module a file names"
    for argv in (
        ["eval", str(run), "--episodes", "1"],
        ["export", str(run), "--out", str(tmp_path / "out.npz")],
        ["eval", files["imports"], "--episodes", "1"],
        ["eval", files["env"], "--episodes", "1"],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("coopac: error: ") and needs in err and err.count("\n") == 1, (argv, err)
    for path in (str(run), *files.values()):
        with pytest.raises(UserError, match=needs):
            load_policy(path)
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "rep"), "--reps", "10"]) == 2
    assert needs in capsys.readouterr().err
    assert not marker.exists() and "payload" not in sys.modules
    assert main(["eval", str(run), "--import", "payload", "--episodes", "1"]) == 0  # trusted: imported, evaluated
    assert marker.exists()
