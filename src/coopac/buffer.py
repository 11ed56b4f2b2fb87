"""Replay buffer: preallocated NumPy arrays for one seed, circular, ``terminated`` (not ``done``).

With ``directory`` the arrays are memory-mapped ``.npy`` files, so a checkpoint only has to record ``size``
and ``pos`` (plus a flush): the transitions are already on disk and are never rewritten.
"""
from __future__ import annotations

import os

import numpy as np

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, act_dim: int, directory: str | None = None):
        self.capacity, self.size, self.pos = int(capacity), 0, 0
        shapes = {"obs": (obs_dim,), "action": (act_dim,), "reward": (), "next_obs": (obs_dim,),
                  "terminated": ()}
        self.directory = directory
        self.data: dict[str, np.ndarray] = {}
        for name, shape in shapes.items():
            full = (self.capacity, *shape)
            if directory is None:
                self.data[name] = np.zeros(full, np.float32)
            else:
                os.makedirs(directory, exist_ok=True)
                path = os.path.join(directory, f"{name}.npy")
                mode = "r+" if os.path.exists(path) else "w+"
                arr = np.lib.format.open_memmap(path, mode=mode, dtype=np.float32, shape=full)
                if arr.shape != full:
                    raise ValueError(f"replay file {path} has shape {arr.shape}, expected {full}")
                self.data[name] = arr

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

    def sample(self, rng: np.random.Generator, count: int, batch_size: int) -> dict[str, np.ndarray]:
        """``count`` independent minibatches, uniform with replacement: arrays [count, batch_size, ...]."""
        idx = rng.integers(0, self.size, size=(count, batch_size))
        return {name: arr[idx] for name, arr in self.data.items()}

    # -- persistence --------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"size": self.size, "pos": self.pos, "capacity": self.capacity}

    def flush(self) -> None:
        for arr in self.data.values():
            if isinstance(arr, np.memmap):
                arr.flush()

    def restore(self, state: dict) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"buffer capacity {state['capacity']} != {self.capacity}")
        self.size, self.pos = int(state["size"]), int(state["pos"])
