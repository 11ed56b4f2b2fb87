"""Replay buffer: one preallocated NumPy array of transition rows for one seed, circular, ``terminated`` (not
``done``).

A row is ``obs | action | reward | next_obs | terminated`` (see ``Layout``). Keeping a transition in one row
makes sampling one gather instead of five and hands the fused update-and-act call one array, which it
unpacks inside the compiled function (measured in docs/performance.md).

With ``directory`` the array is the memory-mapped file ``transitions.npy``, so a checkpoint only has to
record ``size``, ``pos`` and ``added`` (plus a flush): the transitions are already on disk.

Once the buffer is full, each new row overwrites an old one that a checkpoint may still need. Before the
overwrite, the old row is appended to an undo log (``undo.bin``: records of ``added``, index and the row);
restoring a checkpoint replays the log backwards down to that checkpoint's ``added``, so the buffer is
again exactly as it was, and resume stays bit-exact after wrap-around. ``prune_undo`` drops the records
no kept checkpoint can need.

A run whose budget was extended (``--resume RUN --steps N``) may need more rows than its file holds: with
``grown_from`` (the capacities of its earlier budgets) the file is grown, its rows kept, and a checkpoint of
the smaller buffer restores into the larger one. Growth only happens below ``--buffer-size``, where the
buffer never wrapped, so the grown buffer is exactly the one a run with the new budget from the start holds.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil

import numpy as np

from coopac.errors import StorageError, UserError, storage_error

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")
SCALAR_FIELDS = ("reward", "terminated")  # one column each, unpacked without a trailing axis
FILE = "transitions.npy"
UNDO_FILE = "undo.bin"


class Layout:
    """Column ranges of the fields in a transition row; ``unpack`` works on NumPy and JAX arrays alike."""

    def __init__(self, obs_dim: int, act_dim: int):
        widths = {"obs": obs_dim, "action": act_dim, "next_obs": obs_dim}
        self.columns: dict[str, tuple[int, int]] = {}
        start = 0
        for name in FIELDS:
            width = 1 if name in SCALAR_FIELDS else widths[name]
            self.columns[name] = (start, start + width)
            start += width
        self.width = start

    def unpack(self, rows) -> dict:
        """Rows ``[..., width]`` -> {field: [..., dim]} (``reward`` and ``terminated``: ``[...]``), as views."""
        return {
            name: rows[..., a] if name in SCALAR_FIELDS else rows[..., a:b] for name, (a, b) in self.columns.items()
        }


class ReplayBuffer:
    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        directory: str | None = None,
        grown_from: frozenset[int] = frozenset(),
    ):
        self.capacity, self.size, self.pos, self.added = int(capacity), 0, 0, 0
        self.grown_from = grown_from
        self.layout = Layout(obs_dim, act_dim)
        full = (self.capacity, self.layout.width)
        self.directory = directory
        if directory is None:
            self.rows = np.zeros(full, np.float32)
        else:
            os.makedirs(directory, exist_ok=True)
            path = os.path.join(directory, FILE)
            if not os.path.exists(path) and os.path.exists(os.path.join(directory, "obs.npy")):
                _migrate_field_files(directory, self.layout, full)
            mode = "r+" if os.path.exists(path) else "w+"
            if mode == "w+":
                _check_space(directory, path, full)
            try:
                if mode == "r+":
                    with open(path, "rb") as f:
                        if f.read(6) != b"\x93NUMPY":  # (numpy would take it for a pickle, and say so)
                            raise ValueError("not an .npy array")
                    _grow(path, full, grown_from)
                self.rows = np.lib.format.open_memmap(path, mode=mode, dtype=np.float32, shape=full)
            except ValueError as exc:  # not .npy, or a header that declares more rows than the file has
                raise UserError(
                    f"replay file {path} is damaged ({exc}); the run is left as it is: restore the file, or "
                    "start again with --overwrite"
                ) from None
            if self.rows.shape != full:
                shape = self.rows.shape
                del self.rows
                raise UserError(
                    f"replay file {path} holds {shape[0]} rows of {shape[1]}, but the run's config.json asks for "
                    f"{full[0]} of {full[1]}: config.json was edited after the run started (--buffer-size, the "
                    "env or the method); put it back to resume. The run is left as it is"
                )
            _reserve(path, created=mode == "w+")
        self.data: dict[str, np.ndarray] = self.layout.unpack(self.rows)  # writable column views
        # undo record: added (int64), index (int64), the overwritten row (float32)
        self.undo_dtype = np.dtype([("added", "<i8"), ("index", "<i8"), ("row", "<f4", (self.layout.width,))])
        # unbuffered: a record must reach the OS before the row it undoes is changed in the memory map,
        # or a SIGKILL could keep the new row (page cache) and lose the record (Python's buffer)
        self.undo = None if directory is None else open(os.path.join(directory, UNDO_FILE), "ab", buffering=0)

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.pos
        if self.undo is not None and self.size == self.capacity:  # row i is still a checkpoint's: log it first
            record = np.empty((), self.undo_dtype)
            record["added"], record["index"], record["row"] = self.added, i, self.rows[i]
            self.undo.write(record.tobytes())
        d = self.data
        d["obs"][i] = obs
        d["action"][i] = action
        d["reward"][i] = reward
        d["next_obs"][i] = next_obs
        d["terminated"][i] = float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.added += 1

    def sample(self, rng: np.random.Generator, count: int, batch_size: int) -> np.ndarray:
        """``count`` independent minibatches, uniform with replacement: rows [count, batch_size, width]
        (``layout.unpack`` names the fields)."""
        idx = rng.integers(0, self.size, size=(count, batch_size))
        return self.rows[idx]

    # -- persistence --------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"size": self.size, "pos": self.pos, "capacity": self.capacity, "added": self.added}

    def flush(self) -> None:
        if isinstance(self.rows, np.memmap):
            if self.undo is not None:  # the undo records reach the file before the rows they undo
                self.undo.flush()
                os.fsync(self.undo.fileno())
            self.rows.flush()

    def _undo_records(self) -> np.ndarray:
        assert self.directory is not None  # only a disk-backed buffer keeps undo records
        raw = open(os.path.join(self.directory, UNDO_FILE), "rb").read()
        usable = len(raw) - len(raw) % self.undo_dtype.itemsize  # a record torn by a kill is dropped
        return np.frombuffer(raw[:usable], self.undo_dtype)

    def _rewrite_undo(self, records: np.ndarray) -> None:
        assert self.directory is not None and self.undo is not None
        path = os.path.join(self.directory, UNDO_FILE)
        self.undo.close()
        with open(path + ".tmp", "wb") as f:
            f.write(records.tobytes())
            f.flush()
            os.fsync(f.fileno())
        os.replace(path + ".tmp", path)
        self.undo = open(path, "ab", buffering=0)

    def prune_undo(self, oldest_added: int) -> None:
        """Drop the undo records older than ``oldest_added`` (the oldest checkpoint kept)."""
        if self.undo is None:
            return
        records = self._undo_records()
        if len(records) and records["added"][0] < oldest_added:
            self._rewrite_undo(records[records["added"] >= oldest_added])

    def restore(self, state: dict) -> None:
        """Back to a checkpoint's buffer: its counters, and the rows overwritten since, from the undo log."""
        self.size, self.pos = int(state["size"]), int(state["pos"])
        self.added = int(state.get("added", self.size))  # checkpoints from before the log: never wrapped
        if state["capacity"] != self.capacity:
            if state["capacity"] not in self.grown_from or self.added > state["capacity"]:
                raise ValueError(f"buffer capacity {state['capacity']} != {self.capacity}")
            self.pos = self.added  # a full small buffer wrapped its position to 0; the grown one goes on
        if self.undo is None:
            return
        records = self._undo_records()
        later = records[records["added"] >= self.added]
        for record in later[::-1]:  # newest first: each row ends as it was when the checkpoint was taken
            self.rows[record["index"]] = record["row"]
        if len(later):
            self.flush()
            self._rewrite_undo(records[records["added"] < self.added])

    def close(self) -> None:
        if self.undo is not None and not self.undo.closed:
            self.undo.close()


def _grow(path: str, full: tuple[int, int], grown_from: frozenset[int]) -> None:
    """The replay file of an extended run, at an earlier budget's capacity: grown to ``full`` (a copy under a
    temporary name, so that a kill midway leaves the old file as it was)."""
    old = np.load(path, mmap_mode="r")
    if old.shape[0] >= full[0] or old.shape[0] not in grown_from or old.shape[1:] != full[1:]:
        return
    tmp = path + ".grown"
    _check_space(os.path.dirname(path), tmp, full)
    rows = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=full)
    rows[: old.shape[0]] = old
    rows.flush()
    del rows, old
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _check_space(directory: str, path: str, full: tuple[int, int]) -> None:
    """Refuse up front a replay file the disk cannot hold."""
    from coopac.resources import format_size

    needed = full[0] * full[1] * 4
    free = shutil.disk_usage(directory).free
    if free < needed:
        raise StorageError(
            errno.ENOSPC,
            f"the replay buffer needs {format_size(needed)} at {path} and the disk has {format_size(free)} free; "
            "free space or use a smaller --buffer-size",
        )


def _reserve(path: str, created: bool) -> None:
    """Allocate the memory-mapped file's blocks now (``posix_fallocate``): a sparse file on a disk that
    another writer fills would kill the run with SIGBUS on a later write; this way the run either has its
    space or stops at once with one line."""
    if not hasattr(os, "posix_fallocate"):
        return
    try:
        with open(path, "r+b") as f:
            os.posix_fallocate(f.fileno(), 0, os.path.getsize(path))
    except OSError as exc:
        if exc.errno in (errno.EOPNOTSUPP, errno.EINVAL):  # a file system without it: sparse, as before
            return
        if created:
            with contextlib.suppress(OSError):
                os.remove(path)
        raise storage_error(exc, path, "the replay buffer") from None


def _migrate_field_files(directory: str, layout: Layout, full: tuple[int, int]) -> None:
    """Runs checkpointed by coopac before the row layout kept one ``<field>.npy`` per field: copy them into
    ``transitions.npy`` (written under a temporary name, so a kill midway leaves the old files intact),
    then remove them."""
    tmp = os.path.join(directory, FILE + ".partial")
    rows = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=full)
    cols = layout.unpack(rows)
    for name in FIELDS:
        old = np.load(os.path.join(directory, f"{name}.npy"), mmap_mode="r")
        if old.shape[0] != full[0] or old.shape[1:] != cols[name].shape[1:]:
            raise ValueError(
                f"replay file {directory}/{name}.npy has shape {old.shape}, expected {(full[0], *cols[name].shape[1:])}"
            )
        cols[name][:] = old
    rows.flush()
    del rows, cols
    os.replace(tmp, os.path.join(directory, FILE))
    for name in FIELDS:
        os.unlink(os.path.join(directory, f"{name}.npy"))
