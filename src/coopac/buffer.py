"""Replay buffer: one preallocated NumPy array of transition rows for one seed, circular, ``terminated`` (not
``done``).

A row is ``obs | action | reward | next_obs | terminated`` (see ``Layout``). Keeping a transition in one row
makes sampling one gather instead of five (a TD3 HalfCheetah-v5 minibatch of 256 from 200k rows: 40 µs
instead of 107 µs on the 2-core CPU machine, ``benchmarks/replay_layout.py``) and hands the fused
update-and-act call one array, which it unpacks inside the compiled function. A whole learning step
(sample and call) was not measurably faster for it: median ratio 0.99 over 10 alternating rounds, inside
this machine's noise.

With ``directory`` the array is the memory-mapped file ``transitions.npy``, so a checkpoint only has to
record ``size`` and ``pos`` (plus a flush): the transitions are already on disk and are never rewritten.
"""
from __future__ import annotations

import os

import numpy as np

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")
SCALAR_FIELDS = ("reward", "terminated")  # one column each, unpacked without a trailing axis
FILE = "transitions.npy"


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
        return {name: rows[..., a] if name in SCALAR_FIELDS else rows[..., a:b]
                for name, (a, b) in self.columns.items()}


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, act_dim: int, directory: str | None = None):
        self.capacity, self.size, self.pos = int(capacity), 0, 0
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
            self.rows = np.lib.format.open_memmap(path, mode=mode, dtype=np.float32, shape=full)
            if self.rows.shape != full:
                raise ValueError(f"replay file {path} has shape {self.rows.shape}, expected {full}")
        self.data: dict[str, np.ndarray] = self.layout.unpack(self.rows)  # writable column views

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.pos
        d = self.data
        d["obs"][i] = obs
        d["action"][i] = action
        d["reward"][i] = reward
        d["next_obs"][i] = next_obs
        d["terminated"][i] = float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, count: int, batch_size: int) -> np.ndarray:
        """``count`` independent minibatches, uniform with replacement: rows [count, batch_size, width]
        (``layout.unpack`` names the fields)."""
        idx = rng.integers(0, self.size, size=(count, batch_size))
        return self.rows[idx]

    # -- persistence --------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"size": self.size, "pos": self.pos, "capacity": self.capacity}

    def flush(self) -> None:
        if isinstance(self.rows, np.memmap):
            self.rows.flush()

    def restore(self, state: dict) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"buffer capacity {state['capacity']} != {self.capacity}")
        self.size, self.pos = int(state["size"]), int(state["pos"])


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
            raise ValueError(f"replay file {directory}/{name}.npy has shape {old.shape}, expected "
                             f"{(full[0], *cols[name].shape[1:])}")
        cols[name][:] = old
    rows.flush()
    del rows, cols
    os.replace(tmp, os.path.join(directory, FILE))
    for name in FIELDS:
        os.unlink(os.path.join(directory, f"{name}.npy"))
