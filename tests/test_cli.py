"""Bad input: one line on stderr, exit status 2, no traceback, nothing written or damaged."""

import hashlib
import os
import subprocess
import sys

import pytest
from conftest import small_flags

from coopac.cli import main
from coopac.rundir import read_json

SMALL = small_flags(steps=400, eval_episodes=1, buffer_size=None)


def run_cli(capsys, args):
    rc = main(args)
    captured = capsys.readouterr()
    return rc, captured.err.strip()


def tree_digest(root):
    h = hashlib.sha256()
    for dirpath, _, files in sorted(os.walk(root)):
        for name in sorted(files):
            path = os.path.join(dirpath, name)
            h.update(path.encode())
            h.update(open(path, "rb").read())
    return h.hexdigest()


BAD = [
    (["--env", "HalfCheeta-v5"], "did you mean HalfCheetah-v5"),
    (["--env", "NoSuchThing-v0"], "unknown environment id"),
    (["--env", "coopac-test/Discrete-v0"], "Discrete action space"),
    (["--env", "coopac-test/Unbounded-v0"], "unbounded action space"),
    (["--algo", "td4"], "unknown --algo 'td4'"),
    (["--coop", "III"], "unknown --coop 'III'"),
    (["--steps", "0"], "--steps must be a positive integer"),
    (["--steps=-5"], "--steps must be a positive integer"),
    (["--lr-actor", "nan"], "expected a finite number"),
    (["--lr-critic=-1e-3"], "--lr-critic must be a positive finite number"),
    (["--tau", "0"], "--tau must be a positive finite number"),
    (["--gamma", "inf"], "expected a finite number"),
    (["--batch-size", "512", "--buffer-size", "256"], "larger than --buffer-size"),
    (["--warmup", "500"], "must be shorter than --steps"),
    (["--seeds", "0,1,0"], "lists a seed twice"),
    (["--seeds", "a-b"], "bad --seeds"),
    (["--pairs", "1", "--coop", "I"], "needs at least 2 pairs"),
    (["--method-arg", "lamda=0.3", "--algo", "darc"], "has no constant 'lamda'"),
    (["--method-arg", "lambda", "--algo", "darc"], "expected NAME=VALUE"),
    (["--hidden", "256,x"], "expected comma-separated integers"),
    (["--steps", "1.5"], "expected an integer"),
]


@pytest.mark.parametrize("extra,message", BAD, ids=[m for _, m in BAD])
def test_bad_input_one_line_exit_2_nothing_written(capsys, tmp_path, extra, message):
    out = tmp_path / "runs"
    args = ["train", "--env", "Pendulum-v1", *SMALL, "--out", str(out)]
    rc, err = run_cli(capsys, args + extra)
    assert rc == 2
    assert message in err
    assert err.startswith("coopac: error: ") and "\n" not in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("platform", ["nosuch", "cuda"])
def test_a_jax_platform_jax_cannot_start_is_one_line_exit_2(tmp_path, platform):
    """JAX_PLATFORMS naming a backend JAX cannot start (an unknown one; cuda without the CUDA plugin, where
    JAX fails with a bare AssertionError) is one line naming it, exit 2, nothing written (a fresh process:
    JAX starts its backend once)."""
    import importlib.util

    if platform == "cuda" and importlib.util.find_spec("jax_cuda12_plugin") is not None:
        pytest.skip("the CUDA plugin is installed: JAX may start cuda here")
    env = dict(os.environ, JAX_PLATFORMS=platform)
    argv = [
        sys.executable,
        "-m",
        "coopac",
        "train",
        "--env",
        "Pendulum-v1",
        *small_flags(),
        "--out",
        str(tmp_path / "r"),
    ]
    proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    err = proc.stderr.strip()
    assert proc.returncode == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(f"coopac: error: JAX cannot start a backend for JAX_PLATFORMS='{platform}' (")
    assert not (tmp_path / "r").exists()


def test_out_is_a_file(capsys, tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    rc, err = run_cli(capsys, ["train", "--env", "Pendulum-v1", *SMALL, "--out", str(path)])
    assert rc == 2 and "is a file" in err and path.read_text() == "x"


def test_out_not_creatable(capsys):
    rc, err = run_cli(capsys, ["train", "--env", "Pendulum-v1", *SMALL, "--out", "/proc/coopac-runs"])
    assert rc == 2 and "cannot create --out" in err


def test_existing_run_is_refused_and_undamaged(capsys, tmp_path):
    out = str(tmp_path / "runs")
    assert main(["train", "--env", "Pendulum-v1", *SMALL, "--out", out]) == 0
    capsys.readouterr()
    before = tree_digest(out)
    other = ["--warmup", "100"]  # another config with the same compiled programs
    rc, err = run_cli(capsys, ["train", "--env", "Pendulum-v1", *SMALL, *other, "--out", out])
    assert rc == 2 and "already holds a run" in err and "--resume" in err
    assert tree_digest(out) == before
    seed_dir = os.path.join(out, "Pendulum-v1", "td3", "seed0")
    rc, err = run_cli(capsys, ["train", "--resume", seed_dir, "--gamma", "0.9"])
    assert rc == 2 and "drop the other flags" in err
    assert tree_digest(out) == before
    rc, err = run_cli(capsys, ["train", "--resume", str(tmp_path / "nowhere")])
    assert rc == 2 and "no config.json" in err
    # --overwrite replaces it
    assert main(["train", "--env", "Pendulum-v1", *SMALL, *other, "--out", out, "--overwrite"]) == 0
    assert read_json(os.path.join(seed_dir, "config.json"))["config"]["warmup"] == 100


def test_python_m_coopac_help_and_error_line():
    res = subprocess.run([sys.executable, "-m", "coopac", "train", "--help"], capture_output=True, text=True)
    assert res.returncode == 0
    for flag in ("--algo", "--env", "--seeds", "--steps", "--out", "--coop", "--pairs", "--resume"):
        assert flag in res.stdout
    assert "target networks are updated every" in res.stdout
    res = subprocess.run([sys.executable, "-m", "coopac", "train", "--steps", "0"], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == ["coopac: error: --steps must be a positive integer, got 0"]


def test_a_closed_pipe_ends_quietly():
    """`coopac reproduce list | head -1`: the reader has gone before coopac writes; no traceback, exit 141."""
    p = subprocess.Popen(
        [sys.executable, "-m", "coopac", "reproduce", "list"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    p.stdout.close()  # long before the interpreter has started: the first write finds no reader
    assert p.wait(timeout=120) == 141
    assert p.stderr.read() == b""


def test_seed_ranges():
    from coopac.config import parse_seeds

    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,2-3,7") == [0, 2, 3, 7]


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--seeds", "0,,1"], "bad --seeds '0,,1'"),
        (["--hidden", "256,,256"], "expected comma-separated integers, got '256,,256'"),
        (["--stop-by", "2020-01-01T00:00"], "--stop-by '2020-01-01T00:00' has passed"),
        (["--stop-at", "99999"], "--stop-at 99999 is past the run's budget (--steps 400)"),
    ],
)
def test_empty_list_entries_and_a_past_deadline_are_refused(capsys, tmp_path, flags, message):
    rc, err = run_cli(capsys, ["train", "--env", "Pendulum-v1", *SMALL, "--out", str(tmp_path / "runs"), *flags])
    assert rc == 2 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "runs").exists()


def test_no_progress_bar_is_drawn_into_a_file(capsys, tmp_path):
    """stderr is not a terminal here (captured): the bar stays off without --no-progress."""
    flags = small_flags(quiet=False, steps=200, warmup=100, eval_every=100, eval_episodes=1, buffer_size=None)
    assert main(["train", "--env", "Pendulum-v1", *flags, "--no-tensorboard", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "step/s" not in err and "\r" not in err


def test_the_config_and_the_help_load_no_jax():
    """The plain configuration dataclass and `coopac --help` stay light: JAX (and matplotlib) load only
    where a command computes, and a subcommand's module (sweep, report, reproduce; numpy with the report's
    statistics) only where that command is run: not for `--help`, not for `coopac train`."""
    heavy = ("jax", "matplotlib", "ray", "numpy", "coopac.sweep", "coopac.report", "coopac.reproduce")
    code = (
        "import sys; import coopac.config; light = 'jax' not in sys.modules; "
        "from coopac.cli import build_parser; build_parser().format_help(); build_parser('train'); "
        f"print(light, sorted(m for m in {heavy!r} if m in sys.modules)); "
        "build_parser('report'); print(sorted(m for m in ('coopac.report', 'coopac.sweep') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split("\n")[:2] == ["True []", "['coopac.report']"]
