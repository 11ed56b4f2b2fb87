"""A full disk never kills a run silently: the replay file's space is reserved up front, a failed write is
one line naming the path (exit 4), temporaries are removed, the last intact checkpoint is kept, and the
resume after space is freed is bit-exact. Files get the umask's modes."""

import errno
import os
import stat

import numpy as np
import pytest
from conftest import small_flags

from coopac import buffer, checkpoint, rundir
from coopac.cli import main
from coopac.errors import StorageError

RUN = small_flags(steps=800, eval_episodes=1, hidden=[16, 16], buffer_size=2000)
ARGS = ["train", "--algo", "td3", "--env", "Pendulum-v1", *RUN]


def _full(*args):
    return OSError(errno.ENOSPC, "No space left on device", *args)


@pytest.mark.slow
def test_a_full_disk_during_a_checkpoint_then_a_bit_exact_resume(tmp_path, capsys, monkeypatch):
    assert main([*ARGS, "--out", str(tmp_path / "ref")]) == 0
    original = checkpoint._save

    def fails_at_600(root, tmp, step, *rest):
        if step == 600:
            with open(os.path.join(tmp, "state.npz"), "wb") as f:
                f.write(b"partial")  # what a full disk leaves: part of the checkpoint
            raise _full(os.path.join(tmp, "state.npz"))
        return original(root, tmp, step, *rest)

    monkeypatch.setattr(checkpoint, "_save", fails_at_600)
    capsys.readouterr()
    assert main([*ARGS, "--out", str(tmp_path / "run")]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    seed = tmp_path / "run" / "Pendulum-v1" / "td3" / "seed0"
    assert len(err) == 1 and err[0].startswith("coopac: storage error: cannot write checkpoint step-600 to ")
    assert "No space left on device; the last intact checkpoint, step-400, is kept" in err[0]
    assert f"coopac train --resume {seed}" in err[0]
    assert sorted(os.listdir(seed / "checkpoint")) == ["best", "latest", "step-200", "step-400"]  # no .tmp-step-*
    monkeypatch.setattr(checkpoint, "_save", original)  # space freed
    assert main(["train", "--resume", str(seed), "--no-progress", "--no-tensorboard"]) == 0
    ref = tmp_path / "ref" / "Pendulum-v1" / "td3" / "seed0"
    assert (seed / "metrics.csv").read_text() == (ref / "metrics.csv").read_text()
    got, _, _ = checkpoint.load(str(seed / "checkpoint"), 800)
    want, _, _ = checkpoint.load(str(ref / "checkpoint"), 800)
    assert all(np.array_equal(got[k], want[k]) for k in want)


def test_the_replay_file_is_refused_up_front_when_the_disk_cannot_hold_it(tmp_path, monkeypatch):
    monkeypatch.setattr(buffer.shutil, "disk_usage", lambda _: type("Usage", (), {"free": 1000})())
    with pytest.raises(StorageError) as info:
        buffer.ReplayBuffer(100_000, 17, 6, directory=str(tmp_path / "replay"))
    assert "the replay buffer needs 16.0 MB" in info.value.strerror and "1.0 KB free" in info.value.strerror
    assert not os.path.exists(tmp_path / "replay" / buffer.FILE)


def test_the_replay_files_blocks_are_reserved_and_a_failure_removes_it(tmp_path, monkeypatch):
    b = buffer.ReplayBuffer(1000, 3, 1, directory=str(tmp_path / "a"))
    path = tmp_path / "a" / buffer.FILE
    assert os.stat(path).st_blocks * 512 >= b.rows.nbytes  # allocated, not sparse
    b.close()

    def no_space(fd, offset, length):
        raise _full()

    monkeypatch.setattr(buffer.os, "posix_fallocate", no_space)
    with pytest.raises(StorageError, match="cannot write the replay buffer to .*No space left on device"):
        buffer.ReplayBuffer(1000, 3, 1, directory=str(tmp_path / "b"))
    assert not os.path.exists(tmp_path / "b" / buffer.FILE)


def test_a_failed_atomic_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "report.md"
    path.write_text("old")

    def replace(*args):
        raise _full()

    monkeypatch.setattr(rundir.os, "replace", replace)
    with pytest.raises(StorageError, match=f"cannot write a file to {path}: No space left on device"):
        rundir.atomic_write_text(str(path), "new")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["report.md"]


def test_a_log_row_that_cannot_be_written_is_a_storage_error(tmp_path, monkeypatch):
    log = rundir.CsvLog(str(tmp_path / "metrics.csv"), ["step"])

    def fsync(fd):
        raise _full()

    monkeypatch.setattr(rundir.os, "fsync", fsync)
    with pytest.raises(StorageError, match="cannot write a log row to .*metrics.csv"):
        log.append({"step": 1})


def test_run_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert main([*ARGS, "--steps", "400", "--out", str(tmp_path)]) == 0
    finally:
        os.umask(old)
    seed = tmp_path / "Pendulum-v1" / "td3" / "seed0"
    for name in ("config.json", "done.json", "metrics.csv"):
        assert stat.S_IMODE(os.stat(seed / name).st_mode) == 0o644, name
    for step in os.listdir(seed / "checkpoint"):
        if step.startswith("step-"):
            assert stat.S_IMODE(os.stat(seed / "checkpoint" / step).st_mode) == 0o755


def test_a_run_lock_on_a_full_disk_is_one_storage_error(tmp_path, monkeypatch):
    """The lock's PID cannot be written, and closing the file fails the same way: one StorageError naming
    the lock, not an OSError raised while handling the first."""
    import errno

    from coopac import rundir
    from coopac.errors import StorageError

    class FullDisk:  # a real file (flock needs its descriptor) whose writes cannot reach the full disk
        def __init__(self, path):
            self.real = open(path, "a+")

        def __getattr__(self, name):
            return getattr(self.real, name)

        def flush(self):
            raise OSError(errno.ENOSPC, "No space left on device")

        def close(self):
            self.real.close()
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(rundir, "open", lambda path, mode: FullDisk(path), raising=False)
    with pytest.raises(StorageError, match=r"cannot write the run lock to .*\.seed0\.lock: No space left on device"):
        rundir.RunLock(str(tmp_path / "runs" / "seed0"))


def test_a_full_disk_before_a_seeds_first_checkpoint_advises_what_works(tmp_path, capsys, monkeypatch):
    """Seed 1's first checkpoint fails (seed 0's was written): a resume would be refused (no step both seeds
    hold), so the message says --overwrite, and that does train the run."""
    original = checkpoint._save

    def seed1_fails(root, tmp, step, *rest):
        if step == 200 and os.sep + "seed1" + os.sep in root + os.sep:
            raise _full(os.path.join(tmp, "state.npz"))
        return original(root, tmp, step, *rest)

    monkeypatch.setattr(checkpoint, "_save", seed1_fails)
    args = [*ARGS, "--seeds", "0,1", "--steps", "400", "--out", str(tmp_path / "run")]
    assert main(args) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith(
        "free space, then: the same command with --overwrite (seed 1 has no checkpoint yet, so the run cannot be "
        "resumed)"
    )
    monkeypatch.setattr(checkpoint, "_save", original)
    seed0 = tmp_path / "run" / "Pendulum-v1" / "td3" / "seed0"
    assert main(["train", "--resume", str(seed0), "--no-progress"]) == 2  # what the message did not offer
    assert "no checkpoint that every seed has intact" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0
