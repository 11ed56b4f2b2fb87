"""The run directory contract (see README): one directory per (env, method, coop, seed).

<out>/<env>/<method>[-<coop>][-p<n>]/seed<k>/
  config.json   resolved config, seed, versions (coopac, jax, gymnasium, mujoco, numpy, git, CPU kind and count)
  metrics.csv   one row per evaluation (deterministic: same seed, same file)
  timing.csv    steps/s and wall-clock time per evaluation (not deterministic, so kept apart)
  segments.jsonl one line per start or resume: its steps, commit, CPU kind and count, pinning, versions, times
  tb/           TensorBoard events
  checkpoint/   written atomically (temp dir + rename), loadable without pickle
  done.json     written last, with the final return
"""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import json
import os
import re
import subprocess
import tempfile

from coopac.errors import BusyError, UserError, storage_error


def final_window(steps: int, eval_every: int) -> int:
    """Final return = mean of the evaluations in the last 10% of training (the last 100k of 1M, spec A23)."""
    return max(steps // 10, eval_every)


NAME = re.compile(r"[A-Za-z0-9_]+")  # a method's or variant's name: a part of <method>[-<coop>][-p<n>]
ENV_ID = re.compile(r"[\w.:-]+(/[\w.:-]+)?")  # gymnasium's [namespace/]name[-vN] (the namespace a directory)


def check_name(name, what: str) -> None:
    """``name`` can name ``what`` (a method, a variant): letters, digits and ``_``, so that the run
    directory's label (``td3-II-p4``) is one directory that no other method, variant and pair count make."""
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ValueError(
            f"a {what}'s name is letters, digits and _ (it names run directories, joined by '-'), got {name!r}"
        )


def method_label(algo: str, coop: str, pairs: int | None) -> str:
    label = algo if coop == "none" else f"{algo}-{coop}"
    return label if pairs is None else f"{label}-p{pairs}"


def run_path(out: str, env: str, algo: str, coop: str, pairs: int | None, seed: int) -> str:
    return os.path.join(out, env, method_label(algo, coop, pairs), f"seed{seed}")


SEED_DIR = re.compile(r"seed\d+")  # a seed directory's name (run_path writes it)


def seed_dirs(root: str) -> list[str]:
    """The names of the seed directories of run root ``root`` (``seed<k>`` holding a config.json), by seed."""
    names = [
        d for d in os.listdir(root) if SEED_DIR.fullmatch(d) and os.path.isfile(os.path.join(root, d, "config.json"))
    ]
    return sorted(names, key=lambda d: int(d[4:]))


def run_roots(path: str) -> list[str]:
    """The run roots (``<out>/<env>/<method>``: directories with ``seed<k>/config.json``) at ``path`` or up to
    three levels below it, so that the ``--out`` directory or ``<out>/<env>`` names the runs they hold (an
    env id with a namespace, gymnasium's ``ns/Name-vN``, is two levels)."""
    found = []
    for depth in range(4):
        pattern = os.path.join(glob.escape(path), *["*"] * depth, "seed*", "config.json")
        for config in sorted(glob.glob(pattern)):
            seed = os.path.dirname(config)
            if SEED_DIR.fullmatch(os.path.basename(seed)):
                root = os.path.dirname(seed)
                if root not in found:
                    found.append(root)
        if found:
            return found
    return found


def one_run_root(path: str, what: str) -> str:
    """``path`` if it is a seed directory or a run root; else the one run root below it (an ``--out``
    directory of one run); several are a one-line error that lists them. ``what`` names the argument."""
    if not os.path.isdir(path) or os.path.isfile(os.path.join(path, "config.json")):
        return path
    roots = run_roots(path)
    if len(roots) > 1:
        shown = ", ".join(roots[:6]) + (f", ... ({len(roots)} in all)" if len(roots) > 6 else "")
        raise UserError(f"{what} {path!r} holds {len(roots)} runs; name one of: {shown}")
    return roots[0] if roots else path


def cpu_kind() -> str:
    """The class of CPU XLA compiles for here: ``x86_64-avx512``, ``x86_64-avx2`` or the machine's name. XLA's
    CPU kernels round differently across these (an AVX-512 and an AVX2 machine disagree in the last bits of
    a matmul), so a run reproduces bit for bit only on its own kind."""
    import platform

    machine = platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), [])
    except OSError:
        flags = []
    for feature, kind in (("avx512f", "avx512"), ("avx2", "avx2")):
        if feature in flags:
            return f"{machine}-{kind}"
    return machine


def versions() -> dict:
    """What a run's numbers depend on besides its configuration (recorded in its config.json)."""
    import gymnasium
    import jax
    import mujoco
    import numpy

    from coopac import resources
    from coopac._version import __version__

    return {
        "coopac": __version__,
        "git": git_revision(),
        "jax": jax.__version__,
        "gymnasium": gymnasium.__version__,
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "cpu": cpu_kind(),
        "cpus": resources.xla_cpus(),
    }


SEGMENTS = "segments.jsonl"


def pinning() -> dict:
    """How this process's threads sit on the CPUs: ``bind`` (``COOPAC_CPUS``: bound after JAX started, XLA
    sized for every CPU), ``isolate`` (started on fewer CPUs than the machine has: XLA sized for those) or
    ``off``; with the CPU lists. A run's last bits depend on the CPUs XLA was sized for (``cpus``)."""
    from coopac import resources

    bound = resources.job_cpus()
    xla = resources.xla_cpus()
    mode = "bind" if bound else "isolate" if xla < (os.cpu_count() or xla) else "off"
    return {"mode": mode, "bound": resources.cpu_list(bound) if bound else None, "machine_cpus": os.cpu_count()}


def read_segments(seed_dir: str) -> list[dict]:
    """The seed's segments (``segments.jsonl``), oldest first; lines that do not parse are left out."""
    path = os.path.join(seed_dir, SEGMENTS)
    if not os.path.exists(path):
        return []
    out = []
    with open(path, encoding="utf-8", errors="replace") as f:  # bytes that are not text: a line left out
        for line in f:
            try:
                record = json.loads(line)
            except (ValueError, RecursionError):
                continue
            if isinstance(record, dict):
                out.append(record)
    return out


def write_segments(seed_dir: str, records: list[dict]) -> None:
    atomic_write_text(os.path.join(seed_dir, SEGMENTS), "".join(json.dumps(r, sort_keys=True) + "\n" for r in records))


def open_segment(seed_dir: str, first_step: int) -> None:
    """Append this process's segment of the seed (it continues from ``first_step``; 0: from zero), its end
    still open: a process killed outright leaves it so, and the next segment's start says where it ended."""
    import platform
    import time as _time

    record = {
        "first_step": first_step,
        "last_step": None,
        "started": _time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "ended": None,
        "end": None,
        "versions": versions(),
        "pinning": pinning(),
        "node": os.environ.get("COOPAC_NODE") or platform.node(),  # the machine (a Ray job: its node's id)
    }
    write_segments(seed_dir, read_segments(seed_dir) + [record])


def note_segment(seed_dir: str, **fields) -> None:
    """Add ``fields`` to the seed's open segment (e.g. that its env's state is not saved)."""
    records = read_segments(seed_dir)
    if records and records[-1].get("ended") is None:
        records[-1].update(fields)
        write_segments(seed_dir, records)


def close_segment(seed_dir: str, last_step: int, end: str) -> None:
    """Close the seed's newest segment at ``last_step`` (``end``: finished, stopped, error)."""
    import time as _time

    records = read_segments(seed_dir)
    if not records or records[-1].get("ended") is not None:
        return
    records[-1].update(last_step=last_step, ended=_time.strftime("%Y-%m-%dT%H:%M:%S%z"), end=end)
    write_segments(seed_dir, records)


def git_revision() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def file_mode(directory: bool = False) -> int:
    """The mode ``open`` would give a new file (or ``mkdir`` a directory) under this process's umask."""
    umask = os.umask(0)
    os.umask(umask)
    return (0o777 if directory else 0o666) & ~umask


def atomic_write_text(path: str, text: str) -> None:
    """Write to a temp file in the same directory, fsync, rename: readers see the old or the new file. The
    file gets the umask's mode (a temp file would be 0600); a failed write removes the temp file and is a
    :class:`StorageError` naming the path."""
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.basename(path))
    except OSError as exc:
        raise storage_error(exc, path, "a file") from None
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise storage_error(exc, path, "a file") from None
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: str, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def read_json(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, ValueError) as exc:  # ValueError: not JSON, or not UTF-8 text
        raise UserError(f"cannot read {path}: {exc}") from None
    except RecursionError:
        raise UserError(f"cannot read {path}: JSON nested too deeply") from None
    if not isinstance(data, dict):
        raise UserError(f"{path} does not hold a JSON object")
    return data


class CsvLog:
    """Append-only CSV with a fixed header, flushed and fsynced after every row."""

    def __init__(self, path: str, columns: list[str]):
        self.path, self.columns = path, list(columns)
        new = not os.path.exists(path) or os.path.getsize(path) == 0
        self.file = open(path, "a", newline="")
        if new:
            self._write(self.columns)

    def _write(self, values) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        try:
            self.file.write(buf.getvalue())
            self.file.flush()
            os.fsync(self.file.fileno())
        except OSError as exc:  # a row cut short is dropped when read (read_csv) and on resume (truncate_csv)
            raise storage_error(exc, self.path, "a log row") from None

    def append(self, row: dict) -> None:
        self._write([_fmt(row.get(c, "")) for c in self.columns])

    def close(self) -> None:
        self.file.close()


def _fmt(value) -> str:
    if isinstance(value, float):
        return repr(value)  # shortest exact round trip: rows compare bit for bit
    return str(value)


def read_csv(path: str) -> list[dict]:
    """Rows of a CSV log; a last line without its newline (cut by a crash mid-write) is left out."""
    if not os.path.exists(path):
        return []
    text = _read_text(path)
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    try:
        return list(csv.DictReader(io.StringIO(text)))
    except csv.Error as exc:
        raise UserError(f"cannot read {path}: not a CSV log ({exc})") from None


def _read_text(path: str) -> str:
    """A log's text; one that is not UTF-8 (damaged, or not coopac's) is a UserError naming it."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            return f.read()
    except UnicodeDecodeError as exc:
        raise UserError(f"cannot read {path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:  # a directory, or no permission, in a file's place
        raise UserError(f"cannot read {path}: {exc.strerror}") from None


def truncate_csv(path: str, max_step: int) -> None:
    """Keep the header and the rows with ``step <= max_step`` (resume after a crash)."""
    if not os.path.exists(path):
        return
    lines = _read_text(path).splitlines(keepends=True)
    if not lines:
        return
    keep = [lines[0]]
    for line in lines[1:]:
        first = line.split(",", 1)[0]
        try:
            if int(first) <= max_step and line.endswith("\n"):
                keep.append(line)
        except ValueError:
            continue
    atomic_write_text(path, "".join(keep))


def enclosing_run(path: str) -> str | None:
    """The run directory that ``path`` (a file or directory to be written) lies in, at any depth and through
    symlinks (real paths), or None: the nearest ancestor holding a ``config.json`` beside a run's own files
    (``metrics.csv``, ``checkpoint/``, ``replay/``, ``done.json``). Only the run's own writer writes there."""
    here = os.path.realpath(path)
    while True:
        if os.path.isfile(os.path.join(here, "config.json")) and any(
            os.path.exists(os.path.join(here, name)) for name in ("metrics.csv", "checkpoint", "replay", "done.json")
        ):
            return here
        parent = os.path.dirname(here)
        if parent == here:
            return None
        here = parent


def refuse_inside_run(path: str, what: str, instead: str = "write elsewhere") -> None:
    """``path`` (what the flag ``what`` names) must lie outside every run directory: only a run's own writer
    writes there (a run, a sweep, evidence or a report inside another run would mix with its files)."""
    inside = enclosing_run(path)
    if inside is not None:
        raise UserError(f"{what} {path!r} is inside the run directory {inside}; {instead}")


def check_out_dir(out: str, what: str = "--out") -> None:
    """The output root must be a writable directory (created if missing), outside every run directory."""
    refuse_inside_run(out, what)
    if os.path.exists(out) and not os.path.isdir(out):
        raise UserError(f"--out {out!r} is a file, not a directory")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create --out {out!r}: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise UserError(f"--out {out!r} is not writable")


def lock_path(seed_dir: str) -> str:
    """``<method dir>/.seed<k>.lock``: beside the seed directory, so ``--overwrite`` can replace it."""
    seed_dir = os.path.abspath(seed_dir)
    return os.path.join(os.path.dirname(seed_dir), f".{os.path.basename(os.path.normpath(seed_dir))}.lock")


class RunLock:
    """An exclusive OS lock (``flock``) on a seed directory, held for a training process's life: a second
    writer is refused with the holder's PID, and the kernel releases it when the process ends however it
    ends, so a crash leaves no stale lock. The lock file is ``.seed<k>.lock`` beside the seed directory, so
    ``--overwrite`` can replace the directory while holding it."""

    def __init__(self, seed_dir: str):
        import fcntl

        self.path = lock_path(seed_dir)
        self.created = not os.path.exists(self.path)
        try:
            os.makedirs(os.path.dirname(self.path), exist_ok=True)
            self.file = open(self.path, "a+")
        except OSError as exc:
            raise UserError(f"cannot create the run directory {seed_dir!r}: {exc.strerror}") from None
        try:
            fcntl.flock(self.file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.file.seek(0)
            holder = self.file.read().strip() or "unknown"
            self.file.close()
            raise BusyError(
                f"{seed_dir} is in use by another coopac process (pid {holder}); wait for it to finish or stop it first"
            ) from None
        self.file.seek(0)
        self.previous = self.file.read()
        try:
            self.file.seek(0)
            self.file.truncate()
            self.file.write(f"{os.getpid()}\n")
            self.file.flush()
        except OSError as exc:
            with contextlib.suppress(OSError):  # closing flushes the unwritten PID again: a second ENOSPC
                self.file.close()
            raise storage_error(exc, self.path, "the run lock") from None

    def release(self) -> None:
        if not self.file.closed:
            self.file.close()  # closing the descriptor drops the flock

    def abandon(self) -> None:
        """Release a lock whose run was refused: the lock file as it was (removed if this process made it)."""
        if self.file.closed:
            return
        with contextlib.suppress(OSError):
            if self.created:
                os.remove(self.path)
            else:
                self.file.seek(0)
                self.file.truncate()
                self.file.write(self.previous)
                self.file.flush()
        self.file.close()


def lock_holder(seed_dir: str) -> str | None:
    """The PID holding ``seed_dir``'s run lock, or None when no process holds it (probes without keeping it)."""
    import fcntl

    path = lock_path(seed_dir)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return f.read().strip() or "unknown"
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    return None
