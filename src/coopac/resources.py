"""What a run will hold in memory, estimated before anything is compiled, so a layout that cannot fit is
refused with the numbers instead of swapping the machine to a halt.

The estimate (``estimate_memory``) adds, in bytes:

* ``runtime``: JAX, XLA and MuJoCo themselves (measured: a TD3 run on Pendulum peaks near 0.6 GB);
* ``parameters``: every actor and critic with its target copy and two Adam moments (4 float32 values per
  weight), the auxiliary value nets (II's V where it is trained, N-Step's V_N), per seed;
* ``replay``: the replay rows of every seed (float32, capacity x row width);
* ``temporaries``: the compiled update's activations: the widest batched evaluation of networks on one
  minibatch, times three (forward values, their gradients, the optimiser's updates). Implementation I/II
  evaluates every actor and critic per pair step (II: critic i on every action as well); a joint update
  (CAL, one-actor methods) holds all pairs at once, II then every critic on every action (n^2).

The estimate leaves out XLA's compiler, so it is a floor; docs/performance.md has it beside measured peak
memory. A layout that fits can still cost a lot of time (``--pairs 64 --coop II`` evaluates every critic on
every other actor's action, n(n - 1) passes), and ``Trainer`` says so before it compiles.
"""

from __future__ import annotations

import itertools
import os

from coopac.errors import UserError

RUNTIME_BYTES = 600 * 2**20
UNITS = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def parse_size(text: str) -> int:
    """``8G``, ``512M``, ``2.5G`` or a number of bytes."""
    raw = str(text).strip().upper().removesuffix("B")
    scale = UNITS.get(raw[-1:], 1)
    number = raw[:-1] if raw[-1:] in UNITS else raw
    try:
        value = float(number) * scale
    except ValueError:
        raise UserError(f"--max-memory must be a size such as 8G or 512M, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise UserError(f"--max-memory must be a positive, finite size, got {text!r}")
    return int(value)


def machine_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def seed_threads() -> int:
    """Threads for ``--seed-batching threads``: ``COOPAC_SEED_THREADS`` (a sweep job sets it to its
    ``--threads``), else the cores this process may run on."""
    text = os.environ.get("COOPAC_SEED_THREADS", "").strip()
    if text:
        try:
            value = int(text)
        except ValueError:
            value = 0
        if value < 1:
            raise UserError(f"COOPAC_SEED_THREADS must be a positive integer, got {text!r}")
        return value
    return len(allowed_cpus())


def allowed_cpus() -> set[int]:
    """The CPUs this process may run on."""
    try:
        return set(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return set(range(os.cpu_count() or 1))


def cpu_list(cpus) -> str:
    """``{0, 1, 2, 5}`` as ``0-2,5`` (the form ``COOPAC_CPUS`` and taskset take)."""
    parts = []
    for _, run in itertools.groupby(enumerate(sorted(cpus)), key=lambda ic: ic[1] - ic[0]):  # consecutive CPUs
        first, *rest = [c for _, c in run]
        parts.append(f"{first}-{rest[-1]}" if rest else str(first))
    return ",".join(parts)


MAX_CPU = 1 << 16  # above any CPU number Linux gives (its NR_CPUS is at most 8192): a range is checked first


def parse_cpus(text: str) -> set[int]:
    """``0-2,5`` as ``{0, 1, 2, 5}``; the empty set for a malformed list (or a CPU number past ``MAX_CPU``)."""
    cpus: set[int] = set()
    for part in text.strip().split(","):
        low, dash, high = part.strip().partition("-")
        if not (low.isdigit() and (high.isdigit() or not dash)) or not int(low) <= int(high or low) < MAX_CPU:
            return set()
        cpus.update(range(int(low), int(high or low) + 1))
    return cpus


def job_cpus() -> set[int] | None:
    """The CPUs ``COOPAC_CPUS`` binds this run to (``0``, ``2,3``, ``0-3``; a local sweep sets it for each
    worker), or None when it is unset."""
    text = os.environ.get("COOPAC_CPUS", "").strip()
    if not text:
        return None
    cpus = parse_cpus(text)
    allowed = allowed_cpus()
    if not cpus or not cpus <= allowed or not hasattr(os, "sched_setaffinity"):
        raise UserError(f"COOPAC_CPUS must list CPUs this process may use ({cpu_list(allowed)}), got {text!r}")
    return cpus


_XLA_CPUS: int | None = None


def jax_backend() -> str:
    """JAX's default backend (``cpu``, ``gpu``, ...), started here if it is not yet: the first place a
    process touches JAX's devices. A ``JAX_PLATFORMS`` that JAX cannot start (``cuda`` without the CUDA
    plugin fails with a bare AssertionError in JAX) is one line."""
    import jax

    try:
        return jax.default_backend()
    except (AssertionError, RuntimeError) as exc:
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(
            f"JAX cannot start a backend for JAX_PLATFORMS={os.environ.get('JAX_PLATFORMS', '')!r} ({why}); "
            "for a GPU: pip install 'coopac[cuda]'; else unset JAX_PLATFORMS"
        ) from None


def xla_cpus() -> int:
    """The CPUs this process could use when JAX's CPU client started. XLA sizes its thread pool by them and
    partitions compiled loops by that size, so a run's last bits depend on it (1 against 2 CPUs: measured);
    runs record it (``versions.cpus``)."""
    global _XLA_CPUS
    if _XLA_CPUS is None:
        jax_backend()
        _XLA_CPUS = len(allowed_cpus())
    return _XLA_CPUS


def bind_threads(cpus: set[int]) -> None:
    """Bind every thread of this process to ``cpus``, after JAX's CPU client exists. XLA sizes its thread
    pool by the CPUs a process may use when the client starts, and partitions compiled loops by that size,
    which moves results in the last bits; binding afterwards keeps an unbound run's numbers while the job
    stays off the other jobs' cores (threads started later inherit the binding)."""
    xla_cpus()  # the client exists from here, its pool sized
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except ProcessLookupError:  # a thread that ended meanwhile
            pass


def format_size(nbytes: float) -> str:
    """A byte count in the unit that shows it: 0.6 GB, 12.0 MB, 512 B."""
    for unit, scale in (("GB", 2**30), ("MB", 2**20), ("KB", 2**10)):
        if nbytes >= 0.1 * scale:
            return f"{nbytes / scale:.1f} {unit}"
    return f"{int(nbytes)} B"


def default_limit() -> int | None:
    """Most of the machine's RAM: 85%."""
    total = machine_memory()
    return None if total is None else int(0.85 * total)


def _mlp_weights(sizes) -> int:
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


def estimate_memory(learner, cfg, seeds: int, capacity: int, concurrent: int = 1) -> dict:
    """Bytes a run of ``seeds`` seeds needs; ``concurrent``: how many seeds' update temporaries exist at once
    (the seed runner's ``concurrent(seeds)``)."""
    from coopac import nets

    o, m, hid = learner.obs_dim, learner.act_dim, list(cfg.hidden)
    n, c = learner.n_actors, learner.n_critics
    weights = n * _mlp_weights(nets.actor_sizes(o, m, hid)) + c * _mlp_weights(nets.critic_sizes(o, m, hid))
    params = 4 * 4 * weights  # float32 value, target copy, two Adam moments
    aux_temporaries = 0
    for net in learner.aux:  # coopac.value_net: value, two Adam moments and, with polyak, the target copy
        v_hid = list(getattr(cfg, net.hidden))
        params += (3 + net.polyak) * 4 * _mlp_weights(nets.value_sizes(o, v_hid))
        aux_temporaries += 3 * 4 * cfg.batch_size * (sum(v_hid) + 1)  # its fit: one minibatch, forward and back
    width = sum(hid) + m + 1
    variant = learner.variant
    if variant.per_partner is None:
        evaluated = n + c
    elif learner.joint:
        evaluated = n + c * (n if variant.cross else 1)
    else:
        evaluated = 2 * n + (n if variant.cross else 0)
    temporaries = 3 * 4 * cfg.batch_size * learner.n_batches * width * evaluated + aux_temporaries
    samples = int(learner.consts.get("samples", 1))  # SD3, GD3, PC: every pair's target critics on K actions,
    if samples > 1:  # forward only (no gradient flows through a target)
        temporaries += 4 * cfg.batch_size * learner.n_batches * width * n * c * samples
    out = {
        "runtime": RUNTIME_BYTES,
        "parameters": seeds * params,
        "replay": seeds * capacity * learner.layout.width * 4,
        "temporaries": concurrent * temporaries,
    }
    out["total"] = sum(out.values())
    return out


def check_memory(estimate: dict, limit: int | None) -> None:
    if limit is not None and estimate["total"] > limit:
        parts = ", ".join(f"{k} {format_size(v)}" for k, v in estimate.items() if k != "total")
        raise UserError(
            f"this run needs about {format_size(estimate['total'])} ({parts}), more than "
            f"--max-memory {format_size(limit)}; use fewer pairs, seeds or a smaller --buffer-size, "
            "or raise --max-memory"
        )
