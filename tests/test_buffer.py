"""Replay buffer: the row layout, sampling, the memory-mapped file and the migration of older run directories."""

import os

import jax.numpy as jnp
import numpy as np
import pytest

from coopac.buffer import FIELDS, Layout, ReplayBuffer
from coopac.errors import UserError

OBS, ACT = 3, 2


def transition(i: int):
    return (
        np.full(OBS, i, np.float32),
        np.full(ACT, -i, np.float32),
        0.5 * i,
        np.full(OBS, i + 100, np.float32),
        i % 3 == 0,
    )


def test_layout_columns():
    lay = Layout(OBS, ACT)
    assert lay.width == 2 * OBS + ACT + 2
    assert lay.columns == {"obs": (0, 3), "action": (3, 5), "reward": (5, 6), "next_obs": (6, 9), "terminated": (9, 10)}
    rows = np.arange(2 * 4 * lay.width, dtype=np.float32).reshape(2, 4, lay.width)
    np_parts, jnp_parts = lay.unpack(rows), lay.unpack(jnp.asarray(rows))
    assert np_parts["obs"].shape == (2, 4, OBS) and np_parts["reward"].shape == (2, 4)
    np.testing.assert_array_equal(np_parts["next_obs"][1, 2], rows[1, 2, 6:9])
    for name in FIELDS:
        np.testing.assert_array_equal(np.asarray(jnp_parts[name]), np_parts[name])


def test_add_stores_rows_and_wraps_around():
    buf = ReplayBuffer(4, OBS, ACT)
    for i in range(6):
        buf.add(*transition(i))
    assert len(buf) == 4 and buf.pos == 2
    # slots 0 and 1 were overwritten by transitions 4 and 5
    np.testing.assert_array_equal(buf.rows[0], [4, 4, 4, -4, -4, 2.0, 104, 104, 104, 0.0])
    np.testing.assert_array_equal(buf.rows[1], [5, 5, 5, -5, -5, 2.5, 105, 105, 105, 0.0])
    np.testing.assert_array_equal(buf.data["terminated"], [0.0, 0.0, 0.0, 1.0])  # 4, 5, 2, 3


def test_sample_draws_the_generators_indices():
    buf = ReplayBuffer(100, OBS, ACT)
    for i in range(10):
        buf.add(*transition(i))
    rows = buf.sample(np.random.default_rng(7), 3, 5)
    idx = np.random.default_rng(7).integers(0, 10, size=(3, 5))
    assert rows.shape == (3, 5, buf.layout.width)
    parts = buf.layout.unpack(rows)
    np.testing.assert_array_equal(parts["obs"][..., 0], idx)  # only the 10 stored rows can be drawn
    np.testing.assert_array_equal(parts["reward"], 0.5 * idx)
    np.testing.assert_array_equal(parts["terminated"], (idx % 3 == 0).astype(np.float32))


def test_memory_mapped_buffer_survives_reopening(tmp_path):
    d = str(tmp_path / "replay")
    buf = ReplayBuffer(8, OBS, ACT, directory=d)
    for i in range(5):
        buf.add(*transition(i))
    buf.flush()
    saved, state = buf.rows.copy(), buf.state()
    del buf
    again = ReplayBuffer(8, OBS, ACT, directory=d)
    again.restore(state)
    assert len(again) == 5 and again.pos == 5
    np.testing.assert_array_equal(again.rows, saved)
    with pytest.raises(UserError, match="holds 8 rows of 10, but the run's config.json asks for 8 of 12"):
        ReplayBuffer(8, OBS + 1, ACT, directory=d)


def test_field_files_of_older_runs_are_migrated(tmp_path):
    """Run directories checkpointed before the row layout hold one .npy per field; resuming must keep them."""
    d = tmp_path / "replay"
    d.mkdir()
    rng = np.random.default_rng(0)
    old = {
        "obs": rng.normal(size=(6, OBS)),
        "action": rng.normal(size=(6, ACT)),
        "reward": rng.normal(size=6),
        "next_obs": rng.normal(size=(6, OBS)),
        "terminated": (rng.random(6) < 0.5).astype(float),
    }
    for name, arr in old.items():
        np.save(d / f"{name}.npy", arr.astype(np.float32))
    buf = ReplayBuffer(6, OBS, ACT, directory=str(d))
    for name, arr in old.items():
        np.testing.assert_array_equal(buf.data[name], arr.astype(np.float32))
    assert sorted(os.listdir(d)) == ["transitions.npy", "undo.bin"]  # the per-field files are gone
