"""How S seeds of one run are stepped: one runner per ``--seed-batching`` choice, all with one interface.

* ``loop``: a list of per-seed states, each stepped by the same single-seed executable (S dispatches per
  env step). On the CPU a batched matmul or reduction rounds differently from an unbatched one, so only
  ``loop`` (and ``threads``) keep a seed's numbers bit-identical whatever other seeds share the process.
* ``threads``: ``loop``'s calls from a pool of ``seed_threads()`` threads, each waiting for its own result,
  so XLA runs several seeds' updates at once (it releases the GIL while computing). Each seed's numbers are
  ``loop``'s: the same program on the same inputs.
* ``vmap``: one tree whose leaves have a leading seed axis, one batched call per env step (the fast choice
  on a GPU).

Interface: ``init(seeds)``, ``step(states, rows, obs, iteration)`` (update every seed, then act),
``act``, ``act_eval``, ``trees``/``from_trees`` (per-seed trees, for checkpoints), ``stats``/``reset_stats``
(the running sums of the update metrics) and ``concurrent(S)`` (how many seeds' temporaries exist at once).
The update itself is the Learner's, of one seed.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from coopac.config import SEED_BATCHING, one_of
from coopac.learner import STAT_KEYS, Learner
from coopac.resources import jax_backend, seed_threads


def choose(choice: str) -> str:
    """The runner ``choice`` names; ``auto``: ``vmap`` on an accelerator, else ``threads`` with more than one
    core (it gives loop's numbers) and ``loop`` with one."""
    if choice == "auto":
        if jax_backend() != "cpu":
            return "vmap"
        return "threads" if seed_threads() > 1 else "loop"
    if choice not in SEED_BATCHING:
        raise ValueError(f"seed_batching must be {one_of(SEED_BATCHING)}, got {choice!r}")
    return choice


@contextlib.contextmanager
def _interruptible():
    """XLA compiles without returning to Python, so a KeyboardInterrupt would wait for the compilation (minutes
    for a large layout). During it, SIGINT takes its default action and ends the process at once; nothing is
    lost that the last checkpoint does not hold."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class Loop:
    """Per-seed states in a list, one single-seed executable for all."""

    name = "loop"

    def __init__(self, learner: Learner):
        self.learner = learner
        self._steps: dict = {}
        self._act = jax.jit(self._batched(partial(learner.act, explore=True)), donate_argnums=0)
        self._act_eval = jax.jit(self._batched(partial(learner.act, explore=False)))

    def _batched(self, fn):
        return fn

    def concurrent(self, seeds: int) -> int:
        return 1

    def jitted_step(self, flags):
        """The jitted fused step ``(state, rows, obs) -> (state, action, pick)`` for (actor?, target?) flags
        (``.lower(...)`` gives XLA's cost analysis; benchmarks use it)."""
        lrn = self.learner

        def step(state, rows, obs):  # the replay rows are unpacked inside: one transfer per call
            return lrn.train_step(state, lrn.layout.unpack(rows), obs, flags[0], flags[1])

        return jax.jit(self._batched(step), donate_argnums=0)

    def step_fn(self, flags):
        """The compiled step of ``flags``, compiled on its first call (with Ctrl-C ending the process)."""
        fn = self._steps.get(flags)
        if fn is None:
            jitted = self.jitted_step(flags)

            def fn(*args, jitted=jitted):
                with _interruptible():
                    out = jitted(*args)
                self._steps[flags] = jitted
                return out

            self._steps[flags] = fn
        return fn

    def init(self, seeds) -> list:
        return self.from_trees([self.learner.init(jax.random.PRNGKey(s)) for s in seeds])

    def step(self, states, rows, obs, iteration: int):
        """Update every seed on its minibatches, replay rows ``[S, n_batches, B, layout.width]``, then act on
        ``obs [S, o]``. Returns (states, action [S, m], pick [S]) with NumPy outputs."""
        fn = self.step_fn(self.learner.schedule(iteration))
        outs = self._each(fn, states, rows, obs)
        return [o[0] for o in outs], np.stack([np.asarray(o[1]) for o in outs]), np.array([int(o[2]) for o in outs])

    def _each(self, fn, states, rows, obs):
        return [fn(st, rows[s], obs[s]) for s, st in enumerate(states)]

    def act(self, states, obs):
        """Exploratory action for one observation per seed: obs [S, o] -> (states, action [S, m], pick [S])."""
        outs = [self._act(st, obs[s][None]) for s, st in enumerate(states)]
        actions = np.stack([np.asarray(o[1][0]) for o in outs])
        return [o[0] for o in outs], actions, np.array([int(o[2][0]) for o in outs])

    def act_eval(self, states, obs):
        """Greedy actions for obs [S, N, o] -> (action [S, N, m], pick [S, N]); the states are unchanged."""
        outs = [self._act_eval(st, obs[s]) for s, st in enumerate(states)]
        return np.stack([np.asarray(o[1]) for o in outs]), np.stack([np.asarray(o[2]) for o in outs])

    def trees(self, states) -> list:
        """The states as a list of per-seed trees."""
        return list(states)

    def from_trees(self, trees: list):
        return [jax.tree.map(jnp.asarray, t) for t in trees]

    def stats(self, states) -> dict:
        """Running sums of the update metrics, per seed: {name: array [S]}."""
        per = [jax.device_get(st.stats) for st in states]
        return {k: np.array([p[k] for p in per]) for k in STAT_KEYS}

    def reset_stats(self, states):
        return [_zero_stats(st) for st in states]


def _zero_stats(st):
    return st._replace(stats=jax.tree.map(jnp.zeros_like, st.stats))


class Threads(Loop):
    """``loop``'s calls from a thread pool (made on the first multi-seed step)."""

    name = "threads"

    def __init__(self, learner: Learner):
        super().__init__(learner)
        self._pool: ThreadPoolExecutor | None = None

    def concurrent(self, seeds: int) -> int:
        return min(seeds, seed_threads())

    def _each(self, fn, states, rows, obs):
        if len(states) == 1:
            return super()._each(fn, states, rows, obs)
        if self._pool is None:
            self._pool = ThreadPoolExecutor(
                max_workers=max(1, min(len(states), seed_threads())), thread_name_prefix="coopac-seed"
            )
        first = fn(states[0], rows[0], obs[0])  # seed 0 from this thread: a first call compiles here

        def run(s):
            return jax.block_until_ready(fn(states[s], rows[s], obs[s]))

        rest = list(self._pool.map(run, range(1, len(states))))
        return [jax.block_until_ready(first)] + rest


class Vmap(Loop):
    """One tree with a leading seed axis, one batched call per step."""

    name = "vmap"

    def _batched(self, fn):
        return jax.vmap(fn)

    def concurrent(self, seeds: int) -> int:
        return seeds

    def step(self, states, rows, obs, iteration: int):
        states, action, pick = self.step_fn(self.learner.schedule(iteration))(states, rows, obs)
        return states, np.asarray(action), np.asarray(pick)

    def act(self, states, obs):
        states, action, pick = self._act(states, obs[:, None])
        return states, np.asarray(action[:, 0]), np.asarray(pick[:, 0])

    def act_eval(self, states, obs):
        _, action, pick = self._act_eval(states, obs)
        return np.asarray(action), np.asarray(pick)

    def trees(self, states) -> list:
        n = jax.tree.leaves(states)[0].shape[0]
        return [jax.tree.map(lambda x: x[s], states) for s in range(n)]

    def from_trees(self, trees: list):
        return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)

    def stats(self, states) -> dict:
        return {k: np.asarray(v) for k, v in jax.device_get(states.stats).items()}

    def reset_stats(self, states):
        return _zero_stats(states)


RUNNERS = {"loop": Loop, "threads": Threads, "vmap": Vmap}


def runner(learner: Learner, choice: str = "auto") -> Loop:
    """The seed runner for ``--seed-batching choice`` around ``learner``."""
    return RUNNERS[choose(choice)](learner)
