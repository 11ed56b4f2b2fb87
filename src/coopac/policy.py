"""A trained agent you can take away: load a checkpoint's greedy policy, evaluate it, film it, export it.

    from coopac import load_policy
    policy = load_policy("runs/HalfCheetah-v5/td3-II/seed0")       # or an exported policy.npz
    env = gymnasium.make(policy.env_id)
    obs, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, _ = env.step(policy(obs))   # NumPy in, NumPy out (env units)

The policy acts as training evaluates: every actor proposes an action, the competition picks the pair
(``coopac.coop.select_pair``: highest own-critic Q, or CAL's sum of critics), no noise. Only the actors
and the critics that selection reads are kept (none for a one-actor method). Loading reads ``.npz`` files
with ``allow_pickle=False`` and JSON; nothing is unpickled.
"""

from __future__ import annotations

import contextlib
import json
import os
import warnings
import zipfile
from dataclasses import dataclass
from functools import partial
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from coopac import checkpoint as ckpt
from coopac import nets, rundir
from coopac.errors import UserError, storage_error

EXPORT_FORMAT = 1


@dataclass
class Policy:
    """Greedy competitive policy of a trained run.

    ``params``: the actors' stacked parameter trees (leading axis = pair); ``critic_params``: the critics
    selection reads (``None`` with one actor); ``selection``: ``"own"`` or ``"critic_sum"``; actions are
    mapped from the networks' [-1, 1] to the env's ``[action_low, action_high]`` by ``to_env``, as the
    trainer maps them.
    """

    params: dict
    critic_params: dict | None
    selection: str
    env_id: str
    action_low: np.ndarray
    action_high: np.ndarray
    info: dict

    def __post_init__(self):
        from coopac.resources import jax_backend

        jax_backend()  # the first device arrays: a backend JAX cannot start is one line
        self.params = jax.tree.map(jnp.asarray, self.params)
        if self.critic_params is not None:
            self.critic_params = jax.tree.map(jnp.asarray, self.critic_params)
        from coopac.envs import ActionScaler

        self.action_low = np.asarray(self.action_low, np.float64)
        self.action_high = np.asarray(self.action_high, np.float64)
        self.to_env = ActionScaler(SimpleNamespace(low=self.action_low, high=self.action_high)).to_env
        self._act = jax.jit(partial(_greedy, selection=self.selection))

    @property
    def n_pairs(self) -> int:
        return int(jax.tree.leaves(self.params)[0].shape[0])

    @property
    def obs_dim(self) -> int:
        return int(self.params["w0"].shape[1])

    @property
    def act_dim(self) -> int:
        return int(self.action_low.shape[0])

    def __repr__(self) -> str:
        return (
            f"Policy({self.info.get('algo', '?')}, coop {self.info.get('coop', '?')}, {self.n_pairs} pair(s), "
            f"{self.env_id}, obs {self.obs_dim}, act {self.act_dim}, step {self.info.get('step')})"
        )

    def _observations(self, obs) -> tuple[np.ndarray, bool]:
        """``obs`` as ``[N, o]`` float32, and whether it was one observation ``[o]``: the one rule of both
        :meth:`act` and calling the policy."""
        obs = np.asarray(obs, np.float32)
        if obs.ndim not in (1, 2) or obs.shape[-1] != self.obs_dim:
            raise ValueError(
                f"expected an observation of shape [{self.obs_dim}] or [N, {self.obs_dim}], got {tuple(obs.shape)}"
            )
        return (obs[None], True) if obs.ndim == 1 else (obs, False)

    def act(self, obs, check: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(action in [-1, 1], shape ``[N, m]``; acting pair ``[N]``) for observations ``obs [N, o]`` (one
        observation ``[o]`` gives ``[m]`` and a scalar pair). ``check`` (default) refuses NaN or infinite
        observations, which would give NaN actions and an arbitrary pair."""
        obs, single = self._observations(obs)
        action, pick = self._act_batch(obs, check)
        return (action[0], pick[0]) if single else (action, pick)

    def _act_batch(self, obs: np.ndarray, check: bool) -> tuple[np.ndarray, np.ndarray]:
        if check and not np.all(np.isfinite(obs)):
            bad = np.argwhere(~np.isfinite(obs))[0]
            raise ValueError(f"observation {bad[0]} holds a non-finite value ({obs[tuple(bad)]}) at index {bad[1]}")
        obs = jnp.asarray(obs)
        action, pick = self._act(self.params, self.critic_params, obs)
        return np.asarray(action), np.asarray(pick)

    def __call__(self, obs, check: bool = True) -> np.ndarray:
        """The action for one observation ``[o]`` or a batch ``[N, o]``, in the env's units (``check``: see
        :meth:`act`)."""
        obs, single = self._observations(obs)
        action = self.to_env(self._act_batch(obs, check)[0])
        return action[0] if single else action

    def save(self, path: str, overwrite: bool = False) -> dict:
        """Write the policy to ``path`` (.npz: actor/critic arrays and the JSON description, no pickle) and
        the same description beside it as ``<stem>.json``; returns the description. Both files or neither:
        each is written to a temporary name first, and a failure removes them. Refused (one
        :class:`UserError`): a target inside a run directory (one holding ``config.json``), an existing
        target without ``overwrite``, a directory, and any OS error (read-only, full disk), named."""
        if not path.lower().endswith(".npz"):
            raise UserError(f"--out must name an .npz file, got {path!r}")
        targets = [path, os.path.splitext(path)[0] + ".json"]
        directory = os.path.dirname(os.path.abspath(path))
        run = rundir.enclosing_run(path)
        if (
            run is not None
            or os.path.basename(directory) in ("checkpoint", "replay", "tb")
            or os.path.basename(targets[1]) in ("config.json", "done.json")
        ):
            raise UserError(
                f"--out {path!r} is inside a run directory ({run or directory}); export elsewhere, so that "
                "the run's own files are never replaced"
            )
        for target in targets:
            if os.path.isdir(target):
                raise UserError(f"--out {path!r}: {target!r} is a directory")
            if os.path.exists(target) and not overwrite:
                raise UserError(f"--out {path!r}: {target!r} exists; pass --overwrite to replace it")
        arrays = {f"actor/{k}": np.asarray(v) for k, v in self.params.items()}
        if self.critic_params is not None:
            arrays.update({f"critic/{k}": np.asarray(v) for k, v in self.critic_params.items()})
        meta = {
            "format": EXPORT_FORMAT,
            "env_id": self.env_id,
            "selection": self.selection,
            "n_pairs": self.n_pairs,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "action_low": self.action_low.tolist(),
            "action_high": self.action_high.tolist(),
            "shapes": {k: list(v.shape) for k, v in arrays.items()},
            **self.info,
        }
        text = json.dumps(meta, indent=1, sort_keys=True)
        tmps = [f"{path}.tmp.npz", f"{targets[1]}.tmp"]
        try:
            os.makedirs(directory, exist_ok=True)
            with open(tmps[0], "wb") as f:
                np.savez(f, **arrays, meta=np.frombuffer(text.encode(), np.uint8))
            with open(tmps[1], "w") as f:
                f.write(text + "\n")
            for tmp, target in zip(tmps, targets):
                os.replace(tmp, target)
        except OSError as exc:
            for tmp in tmps:
                with contextlib.suppress(OSError):
                    os.remove(tmp)
            raise UserError(f"--out {path!r}: cannot write {exc.filename or path!r}: {exc.strerror}") from None
        return meta


def _greedy(actor, critic, obs, selection):
    from coopac.coop import compete

    return compete(critic, obs, nets.actors_apply(actor, obs), selection)  # every actor proposes [n, N, m]


# -- loading --------------------------------------------------------------------------------------------
def seed_dir(run_dir: str, seed: int | None = None) -> str:
    """A seed directory from a seed directory, or from a run root (``<out>/<env>/<method>``, or the ``--out``
    directory of one run) and ``seed``."""
    from coopac import rundir

    if not os.path.isdir(run_dir):
        raise UserError(f"{run_dir!r} is not a directory")
    run_dir = rundir.one_run_root(run_dir, "RUN_DIR")
    if os.path.exists(os.path.join(run_dir, "config.json")):
        if seed is not None and os.path.basename(os.path.normpath(run_dir)) != f"seed{seed}":
            raise UserError(f"{run_dir!r} is a seed directory of another seed than --seed {seed}")
        return run_dir
    seeds = rundir.seed_dirs(run_dir)
    if not seeds:
        raise UserError(f"{run_dir!r} holds no run (no config.json, no seed<k>/ directories)")
    if seed is None:
        if len(seeds) > 1:
            raise UserError(f"{run_dir!r} holds {len(seeds)} seeds ({', '.join(seeds)}); choose one with --seed")
        return os.path.join(run_dir, seeds[0])
    if f"seed{seed}" not in seeds:
        raise UserError(f"{run_dir!r} has no seed{seed} (it has {', '.join(seeds)})")
    return os.path.join(run_dir, f"seed{seed}")


def checkpoint_step(directory: str, checkpoint: str = "latest") -> int:
    """The step of ``checkpoint`` (``latest`` or ``step-N``) in a seed directory."""
    root = os.path.join(directory, "checkpoint")
    available = ckpt.steps(root)
    if not available:
        raise UserError(
            f"{directory!r} has no checkpoint: a run writes one at each evaluation unless --checkpoint-every 0, "
            "and collected results keep none"
        )
    if checkpoint == "latest":
        try:
            with open(os.path.join(root, "latest")) as f:
                name = f.read().strip()
        except OSError:
            name = f"step-{available[-1]}"
        match = ckpt.STEP_DIR.match(name)
        step = int(match.group(1)) if match else available[-1]
        return step if step in available else available[-1]
    match = ckpt.STEP_DIR.match(checkpoint)
    if not match:
        raise UserError(f"--checkpoint must be latest, best or step-N, got {checkpoint!r}")
    step = int(match.group(1))
    if step not in available:
        raise UserError(
            f"{directory!r} has no checkpoint {checkpoint} (it has {', '.join(f'step-{s}' for s in available)})"
        )
    return step


def load_policy(path: str, checkpoint: str = "latest", seed: int | None = None) -> Policy:
    """The greedy policy of a run directory's checkpoint (``path`` = a seed directory, or a run root with
    ``seed``) or of a file written by :meth:`Policy.save` / ``coopac export``."""
    if os.path.isfile(path):
        return _load_export(path)
    from coopac import envs, methods, rundir
    from coopac.config import Config

    directory = seed_dir(path, seed)
    record = rundir.read_json(os.path.join(directory, "config.json"))
    try:
        cfg = Config.from_record(record["config"])
    except (KeyError, TypeError) as exc:
        raise UserError(f"{directory}/config.json is not a coopac config ({exc})") from None
    from coopac import plugins

    plugins.require(cfg.imports, cfg.env, directory)  # the run's own methods and environments
    if cfg.algo not in methods.available():
        raise UserError(
            f"{directory} was trained with method {cfg.algo!r}, which is not registered here; "
            "import the module that registers it (--import MODULE)"
        )
    if checkpoint == "best":
        arrays, meta = ckpt.load_best(os.path.join(directory, "checkpoint"))
        step = int(meta["step"])
    else:
        step = checkpoint_step(directory, checkpoint)
        arrays, _, meta = ckpt.load(os.path.join(directory, "checkpoint"), step)
    trees: dict = {"actor": {}, "critic": {}}
    for name, value in arrays.items():
        match = ckpt.POLICY_LEAF.match(name)
        if match:
            trees[match.group(1)][match.group(2)] = value
    if not trees["actor"]:
        raise UserError(f"checkpoint step-{step} of {directory!r} holds no actor parameters")
    method = methods.get(cfg.algo)
    n = trees["actor"]["w0"].shape[0]
    critic = None
    if n > 1:  # own selection reads critics 0..n-1, CAL's sum reads every critic
        critic = trees["critic"] if method.selection == "critic_sum" else {k: v[:n] for k, v in trees["critic"].items()}
    env = envs.make_env(cfg.env)
    try:
        low, high = env.action_space.low, env.action_space.high
    finally:
        env.close()
    info = {
        "algo": cfg.algo,
        "coop": cfg.coop,
        "seed": int(record.get("seed", cfg.seeds[0])),
        "step": step,
        "eval_index": int(meta.get("eval_index", 0)),
        "hidden": list(cfg.hidden),
        "source": directory,
        "eval_episodes": cfg.eval_episodes,
        "imports": list(cfg.imports),  # the plugins of its method and env, which a loader must have imported
    }
    return Policy(trees["actor"], critic, method.selection, cfg.env, low, high, info)


def _load_export(path: str) -> Policy:
    try:
        arrays = ckpt.load_npz(path)
        meta = json.loads(bytes(arrays.pop("meta")).decode())
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, RecursionError) as exc:
        raise UserError(f"{path!r} is not a coopac policy file ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        raise UserError(f"{path!r} has an unknown policy format")
    actor = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("actor/")}
    critic = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("critic/")} or None
    info = {
        k: v
        for k, v in meta.items()
        if k
        not in ("format", "env_id", "selection", "n_pairs", "obs_dim", "act_dim", "action_low", "action_high", "shapes")
    }
    from coopac import plugins

    plugins.require(info.get("imports", []), meta.get("env_id"), path)  # so that gym.make(policy.env_id) works
    return Policy(
        actor,
        critic,
        meta["selection"],
        meta["env_id"],
        np.array(meta["action_low"]),
        np.array(meta["action_high"]),
        info,
    )


# -- evaluation and video -------------------------------------------------------------------------------
def evaluate(
    policy: Policy, episodes: int = 10, env_seed: int | str = "run", video: str | None = None, fps: int | None = None
) -> dict:
    """Run ``episodes`` greedy episodes, stepped together as training evaluates them.

    ``env_seed="run"``: episode j resets with the seed the run's own evaluation at this checkpoint used
    (so the returns reproduce that evaluation); an integer S: episode j resets with S + j. With ``video``,
    episode 0 is rendered (``rgb_array``) and written as MP4. Returns the JSON-able summary
    (``coopac eval --json`` prints it)."""
    from coopac import envs

    if not isinstance(episodes, int) or episodes < 1:
        raise UserError(f"--episodes must be a positive integer, got {episodes}")
    if env_seed == "run":
        if "eval_index" not in policy.info:
            raise UserError(
                "--env-seed run needs a run directory's checkpoint; give an integer seed for an exported policy"
            )
        evaluation = policy.info["eval_index"] - 1
        seeds = [envs.eval_reset_seed(policy.info["seed"], evaluation, j) for j in range(episodes)]
    else:
        seeds = [int(env_seed) + j for j in range(episodes)]
    if video:
        default_render_backend()
    kwargs = [{"render_mode": "rgb_array"} if video and j == 0 else {} for j in range(episodes)]
    envs_list = [envs.make_env(policy.env_id, **kw) for kw in kwargs]
    try:

        def act(obs):
            action, pick = policy.act(obs[0])
            return action[None], pick[None]

        returns, lengths, picks, filmed = envs.run_episodes(
            act, [envs_list], [seeds], policy.to_env, policy.n_pairs, render if video else None
        )
        returns, lengths, picks = returns[0], lengths[0], picks[0]
        frames = filmed.get((0, 0), [])
        if video:
            write_video(video, frames, fps or _fps(envs_list[0]))
    finally:
        for e in envs_list:
            e.close()
    return {
        "env_id": policy.env_id,
        "source": policy.info.get("source"),
        "step": policy.info.get("step"),
        "episodes": episodes,
        "reset_seeds": seeds,
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "return_min": float(returns.min()),
        "return_max": float(returns.max()),
        "returns": returns.tolist(),
        "lengths": lengths.tolist(),
        "length_mean": float(lengths.mean()),
        "pick_fraction": (picks / max(picks.sum(), 1)).tolist(),
        "video": video,
        "video_frames": len(frames) if video else 0,
    }


def default_render_backend() -> None:
    """MuJoCo renders through GLFW unless told otherwise, which needs a display: on a machine without one
    (no ``DISPLAY``) and no ``MUJOCO_GL`` set, use Mesa's EGL, which renders off-screen."""
    if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def render(env) -> np.ndarray:
    try:
        frame = env.render()
    except Exception as exc:  # MuJoCo without an OpenGL back-end, pygame missing, ...
        import gymnasium as gym

        name = env.spec.id if env.spec else env
        if isinstance(exc, (gym.error.DependencyNotInstalled, ImportError)):
            hint = "pip install 'coopac[video]'"
            raise UserError(f"cannot render {name}: a package is missing: {exc} (or {hint})") from None
        backend = os.environ.get("MUJOCO_GL", "(unset)")
        raise UserError(
            f"cannot render {name}: {type(exc).__name__}: {exc}. MUJOCO_GL is {backend}; on a headless machine "
            "set MUJOCO_GL=egl (Mesa's EGL) or osmesa"
        ) from None
    if frame is None:
        raise UserError("the env rendered no frame (render_mode rgb_array unsupported?)")
    return np.asarray(frame)


def _fps(env) -> int:
    return int(env.metadata.get("render_fps") or 30)


def write_video(path: str, frames: list, fps: int) -> None:
    """MP4 through imageio's ffmpeg plugin (the ``video`` extra)."""
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise UserError("--video needs imageio and imageio-ffmpeg: pip install 'coopac[video]'") from None
    directory = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(directory, exist_ok=True)
        with warnings.catch_warnings():
            # imageio starts ffmpeg through subprocess (fork, then exec at once: no Python runs in the child),
            # which JAX's at-fork hook warns about as if this process's threads were copied into a live child
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=1) as writer:
                for frame in frames:
                    writer.append_data(frame)
    except OSError as exc:  # a full disk: a partial file is removed, and the run's own files are untouched
        with contextlib.suppress(OSError):
            os.remove(path)
        raise storage_error(exc, path, "a video") from None
    except Exception as exc:
        raise UserError(f"cannot write video {path!r}: {type(exc).__name__}: {exc}") from None
