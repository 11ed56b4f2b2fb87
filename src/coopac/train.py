"""The trainer: warm-up, act, step, store, update, evaluate, log, checkpoint, resume (spec 1.4).

One process trains every seed of a configuration in lockstep: the learner state has a leading seed axis
and each environment step makes one compiled call (update every seed, then act for every seed). Each seed
has its own env, eval envs, replay buffer, NumPy generator and PRNG stream, so its numbers do not depend on
which seeds share the process.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import time
import warnings

import jax
import numpy as np

import coopac
from coopac import checkpoint as ckpt
from coopac import coop as variants
from coopac import envs as envs_mod
from coopac import methods, resources, rundir, stopping, tracking
from coopac import mirror as mirror_mod
from coopac import resume as resume_mod
from coopac import seeds as seeds_mod
from coopac.buffer import ReplayBuffer
from coopac.config import Config
from coopac.errors import NumericalError, UserError
from coopac.learner import Learner
from coopac.methods.constants import resolve as resolve_constants
from coopac.rundir import final_window


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """What a run of ``cfg`` needs, resolved once (``plan``): the method and its constants, the variant,
    the learner, the env's dimensions and action scaling, the seed runner and the memory estimate. ``cfg``
    is the config as recorded (``--pairs`` equal to the default layout dropped: one name per run)."""

    cfg: Config
    method: methods.Method
    consts: dict
    variant: variants.Variant
    learner: Learner
    obs_dim: int
    act_dim: int
    scaler: envs_mod.ActionScaler
    seeds: seeds_mod.Loop
    memory: dict


def plan(cfg: Config) -> RunPlan:
    """``cfg``'s run plan; the warnings of the method's constants for this env are printed once, here."""
    method = methods.get(cfg.algo)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            consts = resolve_constants(method, cfg.env, cfg.method_args)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    for w in caught:
        print(f"coopac: warning: {w.message}", file=sys.stderr)
    try:
        layout = method.resolved(consts)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if cfg.pairs is not None and (  # --pairs equal to the default layout is the default run
        (cfg.coop != "none" and cfg.pairs == layout.wrapped_pairs)
        or (cfg.coop == "none" and cfg.pairs == layout.actors == layout.critics)
    ):
        cfg = dataclasses.replace(cfg, pairs=None)
    probe = envs_mod.make_env(cfg.env)
    obs_dim, act_dim = envs_mod.dims(probe)
    scaler = envs_mod.ActionScaler(probe.action_space)
    probe.close()
    variant = variants.get(cfg.coop)
    learner = Learner(method, variant, cfg, obs_dim, act_dim, consts)
    S = len(cfg.seeds)
    runner = seeds_mod.runner(learner, cfg.seed_batching)
    memory = resources.estimate_memory(learner, cfg, S, min(cfg.buffer_size, cfg.steps), runner.concurrent(S))
    return RunPlan(cfg, method, consts, variant, learner, obs_dim, act_dim, scaler, runner, memory)


class Trainer:
    """Train ``cfg.seeds`` of one configuration. ``resume=True`` continues from the seed dirs' checkpoints;
    ``overwrite=True`` replaces existing run directories. ``run_root`` (the directory holding ``seed<k>/``)
    defaults to ``<out>/<env>/<method>``; a resume passes where the run is now, so a moved run resumes in
    place. A run directory is locked for the Trainer's life (``rundir.RunLock``): one writer per run."""

    def __init__(
        self,
        cfg: Config,
        resume: bool = False,
        overwrite: bool = False,
        progress: bool = True,
        tensorboard: bool = True,
        run_root: str | None = None,
        max_memory: int | str | None = "auto",
        track: str = "none",
        video_every: int = 0,
        stop_at: int | None = None,
        keep_checkpoints: int = 2,
        stop_by: float | None = None,
        extend_from: int | None = None,
        mirror: str | None = None,
    ):
        cfg.validate()
        self.cfg, self.progress, self.tensorboard = cfg, progress, tensorboard
        check_run_options(cfg, stop_at, keep_checkpoints, track, video_every)
        if mirror is not None and keep_checkpoints < 2:  # storage keeps the previous one while a push runs
            raise UserError("--mirror needs --keep-checkpoints of at least 2 (the default)")
        self.mirror = None if mirror is None else mirror_mod.RunMirror(mirror)
        self.stop_at = stop_at  # train up to this step only: the run stays resumable (a chunk of a long run)
        self.stop_by = stop_by  # seconds since the epoch: checkpoint and stop there (coopac.stopping)
        self.stopped: str | None = None  # why the run stopped before its budget: "deadline", "SIGTERM"
        self.keep_checkpoints, self.track, self.video_every = keep_checkpoints, track, video_every
        p = plan(cfg)
        self.cfg = cfg = p.cfg
        self.method, self.consts, self.variant, self.learner = p.method, p.consts, p.variant, p.learner
        self.obs_dim, self.act_dim, self.scaler = p.obs_dim, p.act_dim, p.scaler
        self.S, self.seeds, self.memory = len(cfg.seeds), p.seeds, p.memory
        limit = resources.default_limit() if max_memory == "auto" else max_memory
        resources.check_memory(self.memory, resources.parse_size(limit) if isinstance(limit, str) else limit)
        if self.learner.n_actors > 8 and cfg.coop != "none":  # the cost grows with n^2: say so before compiling
            print(
                f"coopac: note: {self.learner.n_actors} pairs with --coop {cfg.coop}: each update evaluates "
                f"every pair's networks for every pair ({self.learner.n_actors**2} actor and critic passes "
                f"and more); estimated memory {self.memory['total'] / 2**30:.1f} GiB; expect minutes of "
                "compilation before the first learning step",
                file=sys.stderr,
            )
        self.ckpt_every = cfg.eval_every if cfg.checkpoint_every is None else cfg.checkpoint_every
        if stop_at is not None and stop_at < cfg.steps and self.ckpt_every and stop_at % self.ckpt_every:
            raise UserError(
                f"--stop-at {stop_at} must be a multiple of the checkpoint period ({self.ckpt_every}), "
                "so that the run can be resumed from there"
            )
        if stop_by is not None and not self.ckpt_every:
            raise UserError("--stop-by needs checkpoints to resume from; drop --checkpoint-every 0")
        if extend_from is not None:  # --resume RUN --steps N: the run's budget was extend_from
            resume_mod.check_extension(self.method, extend_from, cfg.steps)
        run = resume_mod.prepare(cfg, resume, overwrite, run_root, self._config_record, extend_from is not None)
        self.dirs, self.locks, self.resuming, self.records = run.dirs, run.locks, run.resuming, run.records

    # -- run directories ----------------------------------------------------------------------------
    def _config_record(self, seed: int) -> dict:
        from coopac import plugins

        return {
            "config": self.cfg.to_dict(),
            "seed": seed,
            "env_origin": plugins.env_origin(self.cfg.env),  # None: no plugin registered or changed the env id
            "versions": rundir.versions(),
            "method": {
                "name": self.method.name,
                "title": self.method.title,
                "module": methods.module_of(self.method.name),  # None: built in
                "constants": self.consts,
                "actors": self.learner.n_actors,
                "critics": self.learner.n_critics,
                "actor_delay": self.learner.actor_delay,
                "confidence": self.method.confidence,
            },
            "variant": {"name": self.variant.name, "module": variants.module_of(self.variant.name)},
        }

    # -- setup --------------------------------------------------------------------------------------
    def _setup(self) -> None:
        cfg = self.cfg
        cpus = resources.job_cpus()
        if cpus is not None:  # before the first compile; the numbers stay those of an unbound run
            resources.bind_threads(cpus)
        self.envs = [envs_mod.make_env(cfg.env) for _ in cfg.seeds]
        self.eval_envs = [[envs_mod.make_env(cfg.env) for _ in range(cfg.eval_episodes)] for _ in cfg.seeds]
        keep = self.ckpt_every > 0
        cap = min(cfg.buffer_size, cfg.steps)
        self.budgets = [resume_mod.earlier_budgets(r) for r in self.records]  # before an extension
        self.buffers = [
            ReplayBuffer(
                cap,
                self.obs_dim,
                self.act_dim,
                os.path.join(d, "replay") if keep else None,
                frozenset(min(cfg.buffer_size, b) for b in budgets),
            )
            for d, budgets in zip(self.dirs, self.budgets)
        ]
        self.rngs = [np.random.default_rng(s) for s in cfg.seeds]
        self.states = self.seeds.init(cfg.seeds)
        self.obs = np.stack([env.reset(seed=s)[0] for env, s in zip(self.envs, cfg.seeds)]).astype(np.float32)
        for env, s in zip(self.envs, cfg.seeds):
            env.action_space.seed(s)
        self.t = 0
        self.saved_at = 0  # the step of the newest checkpoint (0: none)
        self.iteration = 0
        self.eval_index = 0
        self.pending = np.zeros((self.S, self.act_dim), np.float32)
        self.pending_pick = np.zeros(self.S, np.int64)
        self.ep_return = np.zeros(self.S)
        self.ep_length = np.zeros(self.S, np.int64)
        self.window_returns: list[list[float]] = [[] for _ in cfg.seeds]
        self.picks = np.zeros((self.S, self.learner.n_actors), np.int64)
        self.staged: list[list[tuple]] = [[] for _ in cfg.seeds]  # N-Step: the current episode
        if self.resuming:
            self._restore()
        else:
            tracking.RunLog.remove(self.dirs)
        self.best = [_best_return(d) for d in self.dirs]  # what checkpoint/best holds (-inf: nothing yet)
        records = self.records if self.track != "none" else None
        self.log = tracking.RunLog(self.dirs, self.learner.n_actors, self.t, self.tensorboard, self.track, records)

    # -- main loop ------------------------------------------------------------------------------------
    def run(self) -> list[dict]:
        """Train to ``cfg.steps``; returns the ``done.json`` record of every seed (none when ``stop_at``,
        ``stop_by`` or SIGTERM ended the run before its budget: it is resumable from there)."""
        try:
            records = self._run()
        except BaseException:
            if self.mirror is not None:  # what the last checkpoint left, for a retry elsewhere
                with contextlib.suppress(Exception):
                    self.mirror.push(self.dirs)
            raise
        else:
            if self.mirror is not None:  # the closed segments and done.json
                self.mirror.push(self.dirs)
            return records
        finally:
            for lock in self.locks:  # after done.json: nobody else writes the run before it is complete
                lock.release()

    def _run(self) -> list[dict]:
        cfg = self.cfg
        try:
            self._setup()
        except BaseException:
            self._close()
            raise
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(
                total=cfg.steps,
                initial=self.t,
                unit="step",
                dynamic_ncols=True,
                file=sys.stderr,
                desc=f"{cfg.env} {rundir.method_label(cfg.algo, cfg.coop, cfg.pairs)} x{self.S}",
            )
        for d in self.dirs:
            rundir.open_segment(d, self.t)
        end = "error"
        self.wall0 = time.time()
        self.mark = (self.t, time.time())
        last = cfg.steps if self.stop_at is None else min(cfg.steps, self.stop_at)
        stop = stopping.Stop(self.stop_by, catch_term=self.ckpt_every > 0)
        try:
            with stop:
                for t in range(self.t + 1, last + 1):
                    if stop.due():
                        break
                    self._step(t, bar)
                if stop.reason is not None and self.t < last:
                    self._stopped(stop.reason)
            end = "finished" if self.t >= cfg.steps else "stopped"
        finally:
            if bar is not None:
                bar.close()
            self._close()
            for d in self.dirs:
                with contextlib.suppress(UserError, OSError):  # the run's own error is the one to show
                    rundir.close_segment(d, self.t, end)
        if self.t < cfg.steps:
            return []
        return self._finish()

    def _step(self, t: int, bar) -> None:
        """Environment step ``t`` of every seed, then the update, the evaluation and the checkpoint it is due."""
        cfg, smooth = self.cfg, self.method.episode_rewards
        if t <= cfg.warmup:
            actions = np.stack([rng.uniform(-1.0, 1.0, self.act_dim) for rng in self.rngs]).astype(np.float32)
        else:
            actions = self.pending
            self.picks[np.arange(self.S), self.pending_pick] += 1
        for s, env in enumerate(self.envs):
            next_obs, reward, term, trunc, _ = env.step(self.scaler.to_env(actions[s]))
            transition = (self.obs[s].copy(), actions[s].copy(), float(reward), next_obs, bool(term))
            if smooth is None:
                self.buffers[s].add(*transition)
            else:
                self.staged[s].append(transition)
            self.ep_return[s] += reward
            self.ep_length[s] += 1
            if term or trunc:
                if smooth is not None:
                    self._flush_episode(s)
                self.window_returns[s].append(float(self.ep_return[s]))
                self.ep_return[s], self.ep_length[s] = 0.0, 0
                next_obs, _ = env.reset()
            self.obs[s] = next_obs
        self.t = t
        if t >= cfg.warmup:
            self._learn_and_act(t)
        if t % cfg.eval_every == 0 or t == cfg.steps:
            self._evaluate_and_log(bar)
        if self.ckpt_every and (t % self.ckpt_every == 0 or t == cfg.steps):
            self.save_checkpoint()
        if bar is not None:
            bar.update(1)

    def _stopped(self, reason: str) -> None:
        """A stop before the budget (``stop_by`` or SIGTERM): checkpoint the step reached, so that nothing
        done is lost; ``--resume`` continues from it bit-exactly."""
        if self.t > self.saved_at:
            self.save_checkpoint()
        self.stopped = reason

    def _flush_episode(self, s: int) -> None:
        episode = self.staged[s]
        rewards = self.method.episode_rewards(np.array([tr[2] for tr in episode]), self.consts)
        for tr, r in zip(episode, rewards):
            self.buffers[s].add(tr[0], tr[1], float(r), tr[3], tr[4])
        self.staged[s] = []

    def _learn_and_act(self, t: int) -> None:
        cfg = self.cfg
        obs = self.obs.copy()
        if t > cfg.warmup and all(len(b) > 0 for b in self.buffers):
            self.iteration += 1
            nb = self.learner.n_batches
            rows = np.stack([b.sample(rng, nb, cfg.batch_size) for b, rng in zip(self.buffers, self.rngs)])
            self.states, action, pick = self.seeds.step(self.states, rows, obs, self.iteration)
            if not np.all(np.isfinite(action)):  # stop before a NaN action reaches the environment
                raise NumericalError(f"non-finite action at step {t} (iteration {self.iteration}){self._kept()}")
        else:
            self.states, action, pick = self.seeds.act(self.states, obs)
        self.pending, self.pending_pick = action, pick

    # -- evaluation and logging -------------------------------------------------------------------------
    def evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``eval_episodes`` noiseless episodes per seed, stepped together: returns, lengths [S, E] and
        pick counts [S, n]. Episode j of evaluation k resets with a seed drawn from (seed + 100, k, j)."""
        seeds = [
            [envs_mod.eval_reset_seed(seed, self.eval_index, j) for j in range(self.cfg.eval_episodes)]
            for seed in self.cfg.seeds
        ]
        returns, lengths, picks, _ = envs_mod.run_episodes(
            lambda obs: self.seeds.act_eval(self.states, obs),
            self.eval_envs,
            seeds,
            self.scaler.to_env,
            self.learner.n_actors,
        )
        self.eval_index += 1
        return returns, lengths, picks

    def film(self) -> list[str]:
        """One greedy episode per seed, rendered, to ``<seed dir>/videos/step-<t>.mp4``: the first episode of
        the evaluation just run (same reset seed), on envs of its own, so no RNG or metric changes."""
        from coopac import policy as policy_mod

        policy_mod.default_render_backend()
        envs = [[envs_mod.make_env(self.cfg.env, render_mode="rgb_array")] for _ in self.cfg.seeds]
        try:
            seeds = [[envs_mod.eval_reset_seed(seed, self.eval_index - 1, 0)] for seed in self.cfg.seeds]
            *_, frames = envs_mod.run_episodes(
                lambda obs: self.seeds.act_eval(self.states, obs),
                envs,
                seeds,
                self.scaler.to_env,
                self.learner.n_actors,
                policy_mod.render,
            )
        finally:
            for group in envs:
                group[0].close()
        paths = []
        for s, (d, group) in enumerate(zip(self.dirs, envs)):
            paths.append(os.path.join(d, "videos", f"step-{self.t}.mp4"))
            policy_mod.write_video(paths[-1], frames[s, 0], int(group[0].metadata.get("render_fps") or 30))
        return paths

    def _evaluate_and_log(self, bar) -> None:
        now = time.time()
        # steps/s of training alone: the window ends before this evaluation and began after the last one
        sps = (self.t - self.mark[0]) / max(now - self.mark[1], 1e-9)
        returns, lengths, eval_picks = self.evaluate()
        if self.video_every and self.t % self.video_every == 0:
            self.film()
        eval_seconds = time.time() - now
        stats = self.seeds.stats(self.states)
        for s in range(self.S):
            try:
                row = tracking.metrics_row(
                    self.t,
                    returns[s],
                    lengths[s],
                    self.window_returns[s],
                    self.picks[s],
                    eval_picks[s],
                    {k: v[s] for k, v in stats.items()},
                    self.learner.train_value,
                    self.cfg.seeds[s],
                )
            except NumericalError as exc:
                raise NumericalError(f"{exc}{self._kept()}") from None
            self.log.append(s, row, sps, eval_seconds, time.time() - self.wall0)
        if self.ckpt_every:
            self._save_best(returns)
        if bar is None and not self.progress:  # --no-progress: one line per evaluation instead of a bar
            text = ", ".join(f"{r.mean():.1f}" for r in returns)
            print(f"step {self.t}/{self.cfg.steps}: return {text}; {sps:.0f} steps/s", flush=True)
        self.window_returns = [[] for _ in self.cfg.seeds]
        self.picks[:] = 0
        self.states = self.seeds.reset_stats(self.states)
        if bar is not None:
            bar.set_postfix(eval=f"{returns.mean():.1f}", sps=f"{sps:.0f}")
        self.mark = (self.t, time.time())

    # -- checkpoints ----------------------------------------------------------------------------------
    def _check_finite_params(self, trees) -> None:
        for name in ("actor", "critic"):
            for leaf in jax.tree.leaves([getattr(t, name) for t in trees]):
                if not np.all(np.isfinite(leaf)):
                    raise NumericalError(f"non-finite {name} parameters at step {self.t}{self._kept()}")

    def _save_best(self, returns) -> None:
        """``checkpoint/best`` of every seed whose evaluation just now beats its best so far (SB3's
        EvalCallback keeps the same): ``coopac eval --checkpoint best``. It only reads the state."""
        better = [s for s in range(self.S) if float(returns[s].mean()) > self.best[s]]
        if not better:
            return
        trees = jax.device_get(self.seeds.trees(self.states))
        for s in better:
            self.best[s] = float(returns[s].mean())
            meta = {"step": self.t, "eval_index": self.eval_index, "return_mean": self.best[s]}
            policy = {k: v for k, v in ckpt.flatten(trees[s]).items() if ckpt.POLICY_LEAF.match(k)}
            ckpt.save_best(os.path.join(self.dirs[s], "checkpoint"), policy, meta)

    def _kept(self) -> str:
        """What a stop leaves to resume from, for the stop's message."""
        kept = ckpt.steps(os.path.join(self.dirs[0], "checkpoint"))
        return f"; the last good checkpoint, step-{kept[-1]}, is kept" if kept else "; there is no checkpoint yet"

    def save_checkpoint(self) -> None:
        trees = jax.device_get(self.seeds.trees(self.states))
        self._check_finite_params(trees)
        for s, d in enumerate(self.dirs):
            self.buffers[s].flush()
            state = ckpt.flatten(trees[s])
            host = {
                "obs": self.obs[s],
                "pending": self.pending[s],
                "pending_pick": self.pending_pick[s],
                "picks": self.picks[s],
                "ep_return": self.ep_return[s],
                "ep_length": self.ep_length[s],
                "window_returns": np.array(self.window_returns[s], np.float64),
                **resume_mod.staged_arrays(self.staged[s], self.obs_dim, self.act_dim),
            }
            meta = {
                "t": self.t,
                "iteration": self.iteration,
                "eval_index": self.eval_index,
                "rng": self.rngs[s].bit_generator.state,
                "buffer": self.buffers[s].state(),
                "env": resume_mod.jsonable(self._env_state(s, d)),
                "config": self.cfg.run_key(),
                "version": coopac.__version__,
            }
            root = os.path.join(d, "checkpoint")
            ckpt.save(root, self.t, state, host, meta, keep=self.keep_checkpoints)
            self.buffers[s].prune_undo(ckpt.oldest_buffer_added(root))
        self.saved_at = self.t
        if self.mirror is not None:
            self.mirror.push(self.dirs)

    def _env_state(self, s: int, seed_dir: str) -> dict:
        """Seed ``s``'s env snapshot; where it cannot hold the env's own state, said once per run and recorded
        in the segment: the resume from this checkpoint will not be bit-exact."""
        snap = envs_mod.get_env_state(self.envs[s])
        if not envs_mod.state_saved(snap) and not getattr(self, "_said_env_state", False):
            self._said_env_state = True
            print(
                f"coopac: warning: {self.cfg.env} keeps its state where coopac cannot save it (no MuJoCo data, "
                f"no .state, no {' / '.join(envs_mod.STATE_HOOK)} methods): a resume of this run will not be "
                "bit-exact (docs/extending.md: the env state hook)",
                file=sys.stderr,
            )
            for d in self.dirs:
                rundir.note_segment(d, env_state="not saved: resume not bit-exact")
        return snap

    def _restore(self) -> None:
        roots = [os.path.join(d, "checkpoint") for d in self.dirs]
        intact = resume_mod.intact_checkpoints(self.cfg.seeds, roots)
        step = resume_mod.resume_step(self.cfg.seeds, roots, intact)
        if step is None:  # killed before the first checkpoint: start again in the same directories
            tracking.RunLog.truncate(self.dirs, 0)
            return
        template = jax.device_get(self.seeds.trees(self.states)[0])
        per_seed = []
        for s, r in enumerate(roots):
            arrays, host, meta = intact[s][step]
            resume_mod.check_written_by(meta, self.cfg.run_key(), r, self.budgets[s])
            per_seed.append(ckpt.unflatten_like(template, arrays, r))
            self.obs[s] = host["obs"]
            self.pending[s], self.pending_pick[s] = host["pending"], int(host["pending_pick"])
            self.picks[s], self.ep_return[s], self.ep_length[s] = host["picks"], host["ep_return"], host["ep_length"]
            self.window_returns[s] = [float(x) for x in host["window_returns"]]
            self.staged[s] = resume_mod.staged_from(host)
            self.rngs[s].bit_generator.state = meta["rng"]
            self.buffers[s].restore(meta["buffer"])
            envs_mod.set_env_state(self.envs[s], resume_mod.from_jsonable(meta["env"]))
            self.t, self.iteration, self.eval_index = meta["t"], meta["iteration"], meta["eval_index"]
        self.saved_at = self.t
        self.states = self.seeds.from_trees(per_seed)
        tracking.RunLog.truncate(self.dirs, step)
        for d in self.dirs:
            done = os.path.join(d, "done.json")
            if os.path.exists(done):
                os.unlink(done)

    # -- end ----------------------------------------------------------------------------------------
    def _close(self) -> None:
        for buffer in getattr(self, "buffers", []):
            buffer.close()
        if getattr(self, "log", None) is not None:
            self.log.close()
        for env in getattr(self, "envs", []):
            env.close()
        for group in getattr(self, "eval_envs", []):
            for env in group:
                env.close()

    def _finish(self) -> list[dict]:
        window = final_window(self.cfg.steps, self.cfg.eval_every)
        records = []
        for s, d in enumerate(self.dirs):
            rows = rundir.read_csv(os.path.join(d, "metrics.csv"))
            last = [float(r["return_mean"]) for r in rows if int(r["step"]) > self.cfg.steps - window]
            record = {
                "seed": self.cfg.seeds[s],
                "steps": self.cfg.steps,
                "final_return": float(np.mean(last)),
                "final_window": window,
                "evaluations": len(rows),
                "last_return": float(rows[-1]["return_mean"]),
            }
            rundir.write_json(os.path.join(d, "done.json"), record)
            records.append(record)
        return records


def _best_return(seed_dir: str) -> float:
    """The mean evaluation return of ``seed_dir``'s ``checkpoint/best``, -inf where there is none (or it is
    unreadable: the next evaluation replaces it)."""
    try:
        return float(ckpt.load_best(os.path.join(seed_dir, "checkpoint"))[1]["return_mean"])
    except (UserError, KeyError, TypeError, ValueError):
        return -math.inf


def check_run_options(cfg: Config, stop_at, keep_checkpoints, track, video_every) -> None:
    """How a run is carried out (not what it computes), checked before it writes anything: one line each."""
    if stop_at is not None and (not isinstance(stop_at, int) or isinstance(stop_at, bool) or stop_at < 1):
        raise UserError(f"--stop-at must be a positive step, got {stop_at!r}")
    if stop_at is not None and stop_at > cfg.steps:
        raise UserError(
            f"--stop-at {stop_at} is past the run's budget (--steps {cfg.steps}); leave it out to train to the end"
        )
    if not isinstance(keep_checkpoints, int) or isinstance(keep_checkpoints, bool) or keep_checkpoints < 1:
        raise UserError(f"--keep-checkpoints must be a positive integer, got {keep_checkpoints!r}")
    if track not in tracking.TRACKERS:
        raise UserError(f"unknown --track {track!r}; choose one of {', '.join(tracking.TRACKERS)}")
    if not isinstance(video_every, int) or video_every < 0:
        raise UserError(f"--video-every must be an integer >= 0, got {video_every!r}")
    if video_every and video_every % cfg.eval_every:
        raise UserError(
            f"--video-every {video_every} must be a multiple of --eval-every ({cfg.eval_every}): it films an "
            "evaluation episode"
        )
    if video_every:
        try:
            import imageio  # noqa: F401  (checked now, before the run writes anything)
        except ImportError:
            raise UserError("--video-every needs imageio: pip install 'coopac[video]'") from None
