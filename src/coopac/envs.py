"""Gymnasium environments: validation, seeding, action scaling, and a snapshot of the env state.

Policies act in the normalised box [-1, 1]^m; ``to_env`` maps an action to the env's bounds. Time-limit
truncation is *not* termination: the buffer stores ``terminated`` only, so targets bootstrap on truncation.
"""

from __future__ import annotations

import difflib
import re
import sys
import warnings

import gymnasium as gym
import numpy as np

from coopac.errors import UserError

_MUJOCO_SEEN: set[str] = set()


def _mujoco_warning(message: str) -> None:
    """MuJoCo prints a warning per model compile (one per env instance); show each distinct one once."""
    if message not in _MUJOCO_SEEN:
        _MUJOCO_SEEN.add(message)
        print(f"coopac: MuJoCo warning: {message}", file=sys.stderr)


def _route_mujoco_warnings() -> str | None:
    """MuJoCo's warnings through ``_mujoco_warning``; returns why MuJoCo does not load (it raises on import
    for a ``MUJOCO_GL`` it does not know), else None."""
    try:
        import mujoco
    except ImportError:
        return None
    except RuntimeError as exc:
        return str(exc)
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)
    return None


def _registered_ids() -> list[str]:
    return sorted(gym.envs.registry.keys())


def make_env(env_id: str, **kwargs) -> gym.Env:
    """``gym.make`` with a one-line :class:`UserError` for unknown ids and unsupported action spaces."""
    if env_id not in gym.envs.registry:
        close = difflib.get_close_matches(env_id, _registered_ids(), n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UserError(f"unknown environment id {env_id!r}{hint}")
    mujoco_broken = _route_mujoco_warnings()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = gym.make(env_id, **kwargs)
    except gym.error.DependencyNotInstalled as exc:
        raise UserError(f"environment {env_id!r} needs a missing dependency: {exc}") from None
    except RuntimeError:
        if mujoco_broken is None:
            raise
        raise UserError(
            f"cannot make environment {env_id!r}: MuJoCo does not load ({mujoco_broken}); set MUJOCO_GL=egl or "
            "osmesa on a headless machine, or leave it unset"
        ) from None
    except (ImportError, gym.error.Error, TypeError, ValueError) as exc:  # e.g. the mujoco-py -v2/-v3 envs
        hint = ""
        if re.search(r"-v[23]$", env_id):
            hint = (
                f"; the paper's -v2 envs need mujoco-py, which Gymnasium no longer ships: use "
                f"{re.sub(r'-v[23]$', '-v5', env_id)}"
            )
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"cannot make environment {env_id!r}: {first}{hint}") from None
    check_spaces(env_id, env)
    return env


def check_spaces(env_id: str, env: gym.Env) -> None:
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        env.close()
        raise UserError(f"{env_id} has a {type(space).__name__} action space; coopac needs a continuous Box")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        env.close()
        raise UserError(f"{env_id} has an unbounded action space; coopac needs finite bounds")
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        env.close()
        raise UserError(f"{env_id} needs a flat Box observation space, got {env.observation_space}")


class ActionScaler:
    """Maps [-1, 1]^m to the env's [low, high]^m (TD3's max_action scaling for symmetric boxes)."""

    def __init__(self, space: gym.spaces.Box):
        self.low = np.asarray(space.low, np.float64)
        self.high = np.asarray(space.high, np.float64)

    def to_env(self, action: np.ndarray) -> np.ndarray:
        action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        return (self.low + 0.5 * (action + 1.0) * (self.high - self.low)).astype(np.float32)


def eval_reset_seed(seed: int, evaluation: int, episode: int) -> int:
    """Reset seed of episode ``episode`` of evaluation number ``evaluation`` (0-based) of a run's ``seed``:
    the training's evaluations and ``coopac eval --env-seed run`` use the same ones."""
    return int(np.random.SeedSequence([seed + 100, evaluation, episode]).generate_state(1)[0])


def run_episodes(
    act, envs: list[list[gym.Env]], reset_seeds: list[list[int]], to_env, n_pairs: int, render=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Greedy episodes stepped together, one per env of the grid ``envs[s][j]`` (S groups of E), each reset with
    ``reset_seeds[s][j]``: the one episode loop behind the training's evaluation, its videos and ``coopac eval``.

    ``act(obs [S, E, obs_dim])`` gives ``(action [S, E, m], pick [S, E])`` (which pair acted); ``to_env`` maps
    an action to the env's bounds. Returns returns and lengths ``[S, E]``, pick counts ``[S, n_pairs]`` and,
    where ``render`` is given, ``{(s, j): frames}`` for the envs made with ``render_mode``: ``render(env)`` after
    the reset and after every step. An env that ended is not stepped again."""
    S, E = len(envs), len(envs[0])
    first = [[env.reset(seed=seed)[0] for env, seed in zip(group, seeds)] for group, seeds in zip(envs, reset_seeds)]
    obs = np.asarray(first, np.float32).reshape(S, E, -1)
    filmed = [(s, j) for s in range(S) for j in range(E) if envs[s][j].render_mode is not None]
    frames = {sj: [render(envs[sj[0]][sj[1]])] for sj in filmed} if render else {}
    returns, lengths = np.zeros((S, E)), np.zeros((S, E), np.int64)
    picks = np.zeros((S, n_pairs), np.int64)
    active = np.ones((S, E), bool)
    while active.any():
        action, pick = act(obs)
        for s in range(S):
            for j in np.flatnonzero(active[s]):
                picks[s, pick[s, j]] += 1
                o, r, term, trunc, _ = envs[s][j].step(to_env(action[s, j]))
                returns[s, j] += r
                lengths[s, j] += 1
                obs[s, j] = o
                if (s, j) in frames:
                    frames[s, j].append(render(envs[s][j]))
                if term or trunc:
                    active[s, j] = False
    return returns, lengths, picks, frames


def dims(env: gym.Env) -> tuple[int, int]:
    return int(env.observation_space.shape[0]), int(env.action_space.shape[0])


# -- env state snapshot (for bit-exact resume) ----------------------------------------------------------
# An env that keeps its state in attributes of its own defines both: get returns {name: array} (numbers only,
# no objects: the checkpoint holds no pickle), set takes the same back. Used before any other rule.
STATE_HOOK = ("get_coopac_state", "set_coopac_state")


def get_env_state(env: gym.Env) -> dict:
    """Everything needed to continue an episode: the env's own state hook (``STATE_HOOK``) where it has one,
    else MuJoCo's data (or a classic-control ``state``); the time-limit counter and the env's RNG. Arrays and
    JSON-able values only. ``exact`` is False where none of these holds the env's state: its resume will not
    be bit-exact (``state_saved`` says so)."""
    inner = env.unwrapped
    snap: dict = {"np_random": _rng_state(inner.np_random)}
    if all(callable(getattr(inner, name, None)) for name in STATE_HOOK):
        state = inner.get_coopac_state()
        if not isinstance(state, dict) or not all(
            isinstance(k, str) and np.asarray(v).dtype.kind in "biuf" for k, v in state.items()
        ):
            raise UserError(
                f"{type(inner).__name__}.get_coopac_state must return {{name: numeric array}}, got {state!r:.80}"
            )
        snap["hook"] = {k: np.array(v) for k, v in state.items()}
    elif hasattr(inner, "data") and hasattr(inner.data, "qpos"):
        data = inner.data
        snap["mujoco"] = {name: np.array(getattr(data, name)) for name in MUJOCO_FIELDS if hasattr(data, name)}
    elif hasattr(inner, "state"):
        snap["state"] = np.array(inner.state)
    snap["wrappers"] = _wrapper_counters(env)
    return snap


def state_saved(snap: dict) -> bool:
    """Whether a snapshot holds the env's own state (a hook's, MuJoCo's or ``state``), not only its RNG."""
    return any(k in snap for k in ("hook", "mujoco", "state"))


def set_env_state(env: gym.Env, snap: dict) -> None:
    inner = env.unwrapped
    inner.np_random.bit_generator.state = snap["np_random"]
    if "hook" in snap:
        inner.set_coopac_state({k: np.array(v) for k, v in snap["hook"].items()})
    elif "mujoco" in snap:
        data = inner.data
        for name, value in snap["mujoco"].items():
            if name not in MUJOCO_FIELDS:  # what get_env_state writes, never another attribute of mjData
                raise ValueError(f"{name!r} is not a MuJoCo field a checkpoint holds")
            if name == "time":
                data.time = float(value)
            else:
                getattr(data, name)[...] = value
    elif "state" in snap:
        inner.state = np.array(snap["state"])
    _set_wrapper_counters(env, snap["wrappers"])


# The integration state (what mj_step reads: positions, velocities, activations, controls, applied forces,
# the solver's warm start, time) plus the fixed-size derived quantities that envs read *before* stepping
# (Ant's torso xpos, Humanoid's xipos, contact forces...). Restoring them without an mj_forward leaves mjData
# as the uninterrupted run had it, so the next step is the same to the last bit.
MUJOCO_FIELDS = (
    "time",
    "qpos",
    "qvel",
    "act",
    "qacc_warmstart",
    "ctrl",
    "qfrc_applied",
    "xfrc_applied",
    "mocap_pos",
    "mocap_quat",
    "userdata",
    "plugin_state",
    "qacc",
    "act_dot",
    "sensordata",
    "xpos",
    "xquat",
    "xmat",
    "xipos",
    "ximat",
    "xanchor",
    "xaxis",
    "geom_xpos",
    "geom_xmat",
    "site_xpos",
    "site_xmat",
    "cinert",
    "cdof",
    "cvel",
    "cacc",
    "cfrc_int",
    "cfrc_ext",
    "subtree_com",
    "subtree_linvel",
    "subtree_angmom",
    "qfrc_actuator",
    "qfrc_bias",
    "qfrc_passive",
    "qfrc_constraint",
    "qfrc_smooth",
    "qacc_smooth",
    "actuator_force",
    "actuator_length",
    "actuator_velocity",
    "ten_length",
    "ten_velocity",
    "energy",
)


def _rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


_COUNTERS = ("_elapsed_steps", "_has_reset", "_disable_render_order_enforcing")


def _wrapper_counters(env) -> list:
    out = []
    while isinstance(env, gym.Wrapper):
        out.append({name: getattr(env, name) for name in _COUNTERS if hasattr(env, name)})
        env = env.env
    return out


def _set_wrapper_counters(env, counters: list) -> None:
    for values in counters:
        for name, value in values.items():
            setattr(env, name, value)
        env = env.env
