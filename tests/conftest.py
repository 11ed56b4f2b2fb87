import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import tempfile

import gymnasium as gym
import jax
import numpy as np
import pytest

from coopac.config import Config


class ConstantRewardEnv(gym.Env):
    """One unobserved clock: the observation never changes, every step pays 1, nothing terminates; a
    TimeLimit truncates. Bootstrapping through truncation gives Q = 1 / (1 - gamma)."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.array([0.5, -0.5], np.float32), {}

    def step(self, action):
        return np.array([0.5, -0.5], np.float32), 1.0, False, False, {}


class DiscreteEnv(gym.Env):
    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Discrete(3)


class UnboundedEnv(ConstantRewardEnv):
    def __init__(self):
        super().__init__()
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)


def jax_cache_dir(cpus: int | None = None) -> str:
    """The tests' persistent JAX compilation cache: one per JAX version, CPU kind and CPU count (this
    process's, unless ``cpus``; an executable is reused only where it would compile the same), kept between
    runs for the edit-test loop."""
    from coopac import rundir

    key = f"jax{jax.__version__}-{rundir.cpu_kind()}-{cpus or len(os.sched_getaffinity(0))}cpus"
    return os.path.join(tempfile.gettempdir(), "coopac-test-jax-cache", key)


def pytest_configure(config):
    # Many tests compile the same small learners: share compiled executables across tests, xdist workers and
    # the `coopac` subprocesses the tests start (JAX reads the variables), within a run and between runs.
    cache = os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", jax_cache_dir())
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    # Ray runs task workers at nice 15: beside the other xdist worker's tests they would get a few % of a core
    os.environ.setdefault("RAY_worker_niceness", "0")
    if "coopac-test/ConstantReward-v0" not in gym.envs.registry:
        gym.register("coopac-test/ConstantReward-v0", entry_point=ConstantRewardEnv, max_episode_steps=20)
        gym.register("coopac-test/Discrete-v0", entry_point=DiscreteEnv, max_episode_steps=20)
        gym.register("coopac-test/Unbounded-v0", entry_point=UnboundedEnv, max_episode_steps=20)


def pytest_collection_modifyitems(config, items):
    # Without most of XLA's optimisations (./scripts/test.sh --fast) the programs may round differently from
    # those a run compiles: a test of the optimised programs' bit-identity waits for the full suite.
    if jax.config.read("jax_disable_most_optimizations"):
        skip = pytest.mark.skip(reason="JAX_DISABLE_MOST_OPTIMIZATIONS: checks XLA's optimised programs")
        for item in items:
            if "optimized" in item.keywords:
                item.add_marker(skip)


# A short, cheap run: tiny networks and few steps (tests override what they need).
SMALL_RUN = dict(
    steps=600, warmup=200, eval_every=200, eval_episodes=2, batch_size=32, buffer_size=10_000, hidden=[32, 32]
)


# A tinier one, for subprocesses and sweeps of several jobs.
TINY_RUN = dict(
    steps=300, warmup=100, eval_every=100, eval_episodes=1, batch_size=16, buffer_size=1000, hidden=[16, 16]
)


def small_config(tmp_path, **kw) -> Config:
    """SMALL_RUN as a Config of TD3 on Pendulum-v1, written below ``tmp_path``."""
    base = dict(SMALL_RUN, algo="td3", env="Pendulum-v1", value_hidden=[32, 32], out=str(tmp_path / "runs"))
    base.update(kw)
    return Config(**base)


def small_flags(quiet: bool = True, **kw) -> list[str]:
    """SMALL_RUN, updated by ``kw`` (Config field names; None leaves a flag out, to its default), as
    command-line flags; ``quiet`` adds --no-progress --no-tensorboard."""
    argv = []
    for field, value in {**SMALL_RUN, **kw}.items():
        if value is not None:
            text = ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)
            argv += ["--" + field.replace("_", "-"), text]
    return argv + (["--no-progress", "--no-tensorboard"] if quiet else [])


@pytest.fixture
def make_config(tmp_path):
    return lambda **kw: small_config(tmp_path, **kw)


def declare_huge(path: str, member: str | None = None) -> None:
    """Rewrite one member of the .npz at ``path`` (default: the first) to declare 10**12 float32 (4 TB) over
    64 bytes: a header that claims more than the file holds."""
    import io
    import zipfile

    with zipfile.ZipFile(path) as z:
        items = [(i.filename, z.read(i.filename)) for i in z.infolist()]
    member = member or items[0][0]
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False, "shape": (10**12,)})
    with zipfile.ZipFile(path, "w") as z:
        for name, data in items:
            z.writestr(name, header.getvalue() + b"\0" * 64 if name == member else data)
