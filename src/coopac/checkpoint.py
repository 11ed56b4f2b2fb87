"""Checkpoints without pickle: arrays in ``.npz`` (loaded with ``allow_pickle=False``), the rest in JSON.

Layout inside ``<seed dir>/checkpoint/``::

    step-<N>/state.npz   learner state of this seed (parameters, optimiser states, PRNG key, counters)
    step-<N>/host.npz    host arrays (current observation, pending action, staged N-step episode, ...)
    step-<N>/meta.json   step, iteration, RNG states, buffer and env state, config key, coopac version
    latest               the name of the newest complete step directory

A step directory is written under a temporary name, fsynced and renamed; only then is ``latest`` replaced
(atomic rename). A crash at any moment leaves ``latest`` pointing at a complete checkpoint. The two newest
are kept, so a multi-seed run can always find a step that every seed has.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import tempfile
import zipfile

import jax
import numpy as np

from coopac import rundir
from coopac.errors import StorageError, UserError, storage_error

# 3: the auxiliary value nets live in ``.aux[name]`` (``coopac.value_net``); 2: II's V was ``.value`` /
# ``.value_opt`` and N-Step's V_N ``.extra['v' | 'v_target' | 'v_opt']``; 1: the learner state was a dict
# (``['actor']['w0']``). Older names are renamed on load (``migrate_state``), so every checkpoint written
# before still resumes and loads.
FORMAT = 3
READABLE_FORMATS = (1, 2, 3)
RENAMED_IN_3 = (  # format 2 prefix -> format 3 prefix
    (".extra['v_target']", ".aux['vn']['target']"),
    (".extra['v_opt']", ".aux['vn']['opt']"),
    (".extra['v']", ".aux['vn']['params']"),
    (".value_opt", ".aux['v']['opt']"),
    (".value[", ".aux['v']['params']["),
)
STEP_DIR = re.compile(r"^step-(\d+)$")


def flatten(tree) -> dict[str, np.ndarray]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {jax.tree_util.keystr(path): np.asarray(leaf) for path, leaf in leaves}


def unflatten_like(template, arrays: dict[str, np.ndarray], what: str):
    """Fill ``template``'s structure from ``arrays``, checking names, shapes and dtypes."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    out = []
    for path, leaf in leaves:
        name = jax.tree_util.keystr(path)
        if name not in arrays:
            raise UserError(f"{what}: checkpoint lacks {name}; it was written by a different config or version")
        value = arrays[name]
        if value.shape != np.shape(leaf) or value.dtype != np.asarray(leaf).dtype:
            raise UserError(
                f"{what}: {name} has shape {value.shape} {value.dtype}, expected "
                f"{np.shape(leaf)} {np.asarray(leaf).dtype}; different config or version"
            )
        out.append(value)
    extra = set(arrays) - {jax.tree_util.keystr(p) for p, _ in leaves}
    if extra:
        raise UserError(f"{what}: checkpoint has unexpected arrays {sorted(extra)[:3]}; different config")
    return jax.tree_util.tree_unflatten(treedef, out)


def migrate_state(arrays: dict[str, np.ndarray], fmt) -> dict[str, np.ndarray]:
    """A learner state written in checkpoint format ``fmt`` under format 3's names (1 -> 2: top-level dict
    keys ``['actor']`` become the ``TrainState`` field ``.actor``; 2 -> 3: ``RENAMED_IN_3``)."""
    if fmt == 1:
        arrays = {re.sub(r"^\['(\w+)'\]", r".\1", name): value for name, value in arrays.items()}
    if fmt in (1, 2):
        arrays = {rename_3(name): value for name, value in arrays.items()}
    return arrays


def rename_3(name: str) -> str:
    """A format-2 leaf name under format 3 (``RENAMED_IN_3``); other names are unchanged."""
    for old, new in RENAMED_IN_3:
        if name.startswith(old):
            return new + name[len(old) :]
    return name


def _fsync_dir(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _save_npz(path: str, arrays: dict) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())


def save(root: str, step: int, state: dict, host: dict, meta: dict, keep: int = 2) -> str:
    """Write checkpoint ``step-<step>`` in ``root`` (a temporary directory renamed into place, then
    ``latest``) and keep the ``keep`` newest. A failed write (full disk) removes the temporary directory,
    leaves every earlier checkpoint as it was and is a :class:`StorageError` naming the path."""
    tmp = None
    try:
        os.makedirs(root, exist_ok=True)
        tmp = tempfile.mkdtemp(dir=root, prefix=".tmp-step-")
        os.chmod(tmp, rundir.file_mode(directory=True))
        return _save(root, tmp, step, state, host, meta, keep)
    except OSError as exc:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        for name in (".latest.tmp",):
            with contextlib.suppress(OSError):
                os.remove(os.path.join(root, name))
        kept = steps(root)
        text = f"; the last intact checkpoint, step-{kept[-1]}, is kept" if kept else "; no earlier checkpoint"
        err = storage_error(exc, root, f"checkpoint step-{step}")
        raise StorageError(err.errno, f"{err.strerror}{text}") from None


def _save(root: str, tmp: str, step: int, state: dict, host: dict, meta: dict, keep: int) -> str:
    _save_npz(os.path.join(tmp, "state.npz"), state)
    if os.environ.get("COOPAC_FAULT_KILL_IN_CHECKPOINT") == str(step):  # fault injection for the tests
        os.kill(os.getpid(), signal.SIGKILL)
    _save_npz(os.path.join(tmp, "host.npz"), host)
    meta = dict(meta, format=FORMAT, step=step)
    with open(os.path.join(tmp, "meta.json"), "w") as f:
        json.dump(meta, f, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    name = f"step-{step}"
    final = os.path.join(root, name)
    if os.path.exists(final):
        shutil.rmtree(final)
    os.rename(tmp, final)
    _fsync_dir(root)
    latest_tmp = os.path.join(root, ".latest.tmp")
    with open(latest_tmp, "w") as f:
        f.write(name + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(latest_tmp, os.path.join(root, "latest"))
    _fsync_dir(root)
    for old in steps(root)[:-keep]:
        shutil.rmtree(os.path.join(root, f"step-{old}"), ignore_errors=True)
    return final


def steps(root: str) -> list[int]:
    """Complete checkpoint steps in ``root``, oldest first (temporary directories are ignored)."""
    if not os.path.isdir(root):
        return []
    found = []
    for name in os.listdir(root):
        match = STEP_DIR.match(name)
        if match and os.path.exists(os.path.join(root, name, "meta.json")):
            found.append(int(match.group(1)))
    return sorted(found)


def oldest_buffer_added(root: str) -> int:
    """The replay buffer's ``added`` count at the oldest checkpoint kept: undo records before it are dead."""
    for step in steps(root):
        try:
            with open(os.path.join(root, f"step-{step}", "meta.json")) as f:
                return int(json.load(f)["buffer"].get("added", 0))
        except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
            continue  # a damaged one: keep the records, the next readable checkpoint decides
    return 0


BEST = "best"
# The leaves a policy reads (TrainState.actor / .critic): all that checkpoint/best keeps, not a full state.
POLICY_LEAF = re.compile(r"^\.(actor|critic)\['(\w+)'\]$")


def save_best(root: str, state: dict, meta: dict) -> None:
    """The best evaluation's networks as ``<root>/best/`` (``state.npz``, ``meta.json`` with its step and
    return): written beside the old one under a temporary name, then swapped in, so a reader sees one or
    the other. Not a resume point (no host state)."""
    tmp = None
    final = os.path.join(root, BEST)
    try:
        os.makedirs(root, exist_ok=True)
        tmp = tempfile.mkdtemp(dir=root, prefix=".tmp-best-")
        os.chmod(tmp, rundir.file_mode(directory=True))
        _save_npz(os.path.join(tmp, "state.npz"), state)
        with open(os.path.join(tmp, "meta.json"), "w") as f:
            json.dump(dict(meta, format=FORMAT), f, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        old = final + ".old"
        if os.path.exists(final):
            os.rename(final, old)
        os.rename(tmp, final)
        tmp = None
        shutil.rmtree(old, ignore_errors=True)
        _fsync_dir(root)
    except OSError as exc:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise storage_error(exc, root, "the best checkpoint") from None


def load_best(root: str) -> tuple[dict, dict]:
    """(state arrays, meta) of ``<root>/best``; damage is a one-line :class:`UserError`."""
    directory = os.path.join(root, BEST)
    try:
        with open(os.path.join(directory, "meta.json")) as f:
            meta = json.load(f)
        state = load_npz(os.path.join(directory, "state.npz"))
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, RecursionError) as exc:
        raise UserError(f"checkpoint {directory} is missing or damaged ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") not in READABLE_FORMATS:
        raise UserError(f"checkpoint {directory} has an unknown format")
    return migrate_state(state, meta["format"]), meta


def clean_temporaries(root: str) -> None:
    if os.path.isdir(root):
        for name in os.listdir(root):
            if name.startswith(".tmp-") or name == ".latest.tmp":
                path = os.path.join(root, name)
                shutil.rmtree(path, ignore_errors=True) if os.path.isdir(path) else os.unlink(path)


def load(root: str, step: int) -> tuple[dict, dict, dict]:
    """(state arrays, host arrays, meta) of ``step``; any damage becomes a one-line :class:`UserError`."""
    directory = os.path.join(root, f"step-{step}")
    try:
        with open(os.path.join(directory, "meta.json")) as f:
            meta = json.load(f)
        state = load_npz(os.path.join(directory, "state.npz"))
        host = load_npz(os.path.join(directory, "host.npz"))
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, RecursionError) as exc:
        if "allow_pickle" in str(exc):  # NumPy's own text would advise loading it unsafely
            raise UserError(
                f"checkpoint {directory} holds a Python object (a pickle); coopac never loads one"
            ) from None
        raise UserError(f"checkpoint {directory} is corrupted or truncated ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") not in READABLE_FORMATS or meta.get("step") != step:
        raise UserError(f"checkpoint {directory} has an unknown format")
    if not _counters_hold(meta, step):
        raise UserError(
            f"checkpoint {directory} is damaged: its counters (t, iteration, eval_index, buffer "
            f"{meta.get('buffer')!r}) are not those of a run at step {step}"
        )
    return migrate_state(state, meta["format"]), host, meta


def _counters_hold(meta: dict, step: int) -> bool:
    """What ``save`` writes of a run at ``step`` holds: counts >= 0, and the replay buffer's size and position
    those of ``added`` rows in a ring of ``capacity`` (a buffer that says more rows than it holds would be
    sampled past its end, silently)."""

    def count(x) -> bool:
        return isinstance(x, int) and not isinstance(x, bool) and x >= 0

    buffer = meta.get("buffer")
    if meta.get("t") != step or not (count(meta.get("iteration")) and count(meta.get("eval_index"))):
        return False
    if not isinstance(buffer, dict):
        return False
    capacity, size, pos = buffer.get("capacity"), buffer.get("size"), buffer.get("pos")
    added = buffer.get("added", size)  # checkpoints from before the undo log: never wrapped
    if not (count(capacity) and count(size) and count(pos) and count(added)):
        return False
    assert isinstance(capacity, int) and isinstance(size, int) and isinstance(added, int)
    return capacity >= 1 and size == min(added, capacity) and pos == added % capacity


def load_npz(path: str) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` that coopac wrote (``np.savez``: members stored, not compressed), each read
    only after its header shows no more bytes than the file holds for it, so that a damaged or hostile header
    cannot make coopac allocate what the file does not hold; ``allow_pickle=False``: an object array (the
    only way an .npz can carry a pickle) raises ValueError. Damage raises ValueError or zipfile's errors."""
    size = os.path.getsize(path)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
                    raise ValueError(f"{info.filename} is compressed; coopac stores its arrays")
                if info.header_offset + info.file_size > size:
                    raise ValueError(f"{info.filename} ends past the end of the file")
                with z.open(info) as f:
                    _check_npy_header(f, info.file_size, info.filename)
    else:
        with open(path, "rb") as f:
            if f.read(6) == b"\x93NUMPY":  # a bare .npy in an .npz's place: np.load would read it
                f.seek(0)
                _check_npy_header(f, size, path)
    data = np.load(path, allow_pickle=False)
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path} is a single array, not an .npz archive")
    with data:
        return {name: data[name] for name in data.files}


def _check_npy_header(f, size: int, name: str) -> None:
    """The .npy header at ``f`` declares exactly the ``size`` bytes there are (an object array aside: its
    pickle is refused by np.load)."""
    version = np.lib.format.read_magic(f)
    if version not in ((1, 0), (2, 0)):
        raise ValueError(f"{name}: .npy format {version} is not one that numpy's savez writes")
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, _, dtype = read(f)
    declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if not dtype.hasobject and f.tell() + declared != size:
        raise ValueError(f"{name} declares {shape} {dtype} ({declared} bytes); the file holds {size - f.tell()}")
