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
from coopac import methods, plugins, resources, rundir, stopping, tracking
from coopac import mirror as mirror_mod
from coopac import resume as resume_mod
from coopac import seeds as seeds_mod
from coopac.collect import Collector, Evaluator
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
    """Train ``cfg.seeds`` of one configuration: the loop collect -> learn -> evaluate -> checkpoint over a
    ``Collector`` (envs, buffers, generators), the learner states of every seed (``plan(cfg).seeds``), an
    ``Evaluator`` and the run's log. ``resume=True`` continues from the seed dirs' checkpoints;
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
        self.progress, self.tensorboard, self.track, self.video_every = progress, tensorboard, track, video_every
        self.stop_at, self.stop_by, self.keep_checkpoints = stop_at, stop_by, keep_checkpoints
        self.stopped: str | None = None  # why the run stopped before its budget: "deadline", "SIGTERM"
        options = (stop_at, keep_checkpoints, track, video_every, stop_by, mirror, max_memory)
        self.plan = p = preflight(plugins.settle(cfg), *options)
        if extend_from is not None:  # --resume RUN --steps N: the run's budget was extend_from
            resume_mod.check_extension(p.method, extend_from, p.cfg.steps)
        self.cfg, self.method, self.consts, self.learner, self.seeds = p.cfg, p.method, p.consts, p.learner, p.seeds
        self.S, self.ckpt_every = len(p.cfg.seeds), checkpoint_period(p.cfg)
        self.mirror = None if mirror is None else mirror_mod.RunMirror(mirror)
        record = lambda seed: run_record(p, seed)  # noqa: E731
        run = resume_mod.prepare(p.cfg, resume, overwrite, run_root, record, extend_from is not None)
        self.dirs, self.locks, self.resuming, self.records = run.dirs, run.locks, run.resuming, run.records

    # -- setup --------------------------------------------------------------------------------------
    def _setup(self) -> None:
        cpus = resources.job_cpus()
        if cpus is not None:  # before the first compile; the numbers stay those of an unbound run
            resources.bind_threads(cpus)
        budgets = [resume_mod.earlier_budgets(r) for r in self.records]  # before an extension
        self.collector = Collector(self.plan, self.dirs, budgets, keep_replay=self.ckpt_every > 0)
        self.evaluator = Evaluator(self.plan)
        self.states = self.seeds.init(self.cfg.seeds)
        self.collector.reset()
        self.t = self.saved_at = self.iteration = 0  # saved_at: the step of the newest checkpoint (0: none)
        if self.resuming:
            self._restore(budgets)
        else:
            tracking.RunLog.remove(self.dirs)
        self.best = [_best_return(d) for d in self.dirs]  # what checkpoint/best holds (-inf: nothing yet)
        records = self.records if self.track != "none" else None
        self.log = tracking.RunLog(self.dirs, self.learner.n_actors, self.t, self.tensorboard, self.track, records)

    @property
    def buffers(self) -> list:
        return self.collector.buffers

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
        bar = progress_bar(cfg, self.t) if self.progress else None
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
        return write_done(cfg, self.dirs) if self.t >= cfg.steps else []

    def _step(self, t: int, bar) -> None:
        """Environment step ``t`` of every seed, then the update, the evaluation and the checkpoint it is due."""
        cfg = self.cfg
        self.collector.step(t)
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

    def _learn_and_act(self, t: int) -> None:
        c = self.collector
        obs = c.obs.copy()
        rows = c.batch(self.learner.n_batches) if t > self.cfg.warmup else None
        if rows is not None:
            self.iteration += 1
            self.states, action, pick = self.seeds.step(self.states, rows, obs, self.iteration)
            if not np.all(np.isfinite(action)):  # stop before a NaN action reaches the environment
                raise NumericalError(f"non-finite action at step {t} (iteration {self.iteration}){self._kept()}")
        else:
            self.states, action, pick = self.seeds.act(self.states, obs)
        c.pending, c.pending_pick = action, pick

    # -- evaluation and logging -------------------------------------------------------------------------
    def _act_eval(self, obs):
        return self.seeds.act_eval(self.states, obs)

    def _evaluate_and_log(self, bar) -> None:
        now, c = time.time(), self.collector
        # steps/s of training alone: the window ends before this evaluation and began after the last one
        sps = (self.t - self.mark[0]) / max(now - self.mark[1], 1e-9)
        returns, lengths, eval_picks = self.evaluator.run(self._act_eval)
        if self.video_every and self.t % self.video_every == 0:
            self.evaluator.film(self._act_eval, [os.path.join(d, "videos", f"step-{self.t}.mp4") for d in self.dirs])
        eval_seconds = time.time() - now
        stats = self.seeds.stats(self.states)
        for s in range(self.S):
            seed_stats = {k: v[s] for k, v in stats.items()}
            try:
                row = tracking.metrics_row(
                    self.t, returns[s], lengths[s], c.window_returns[s], c.picks[s], eval_picks[s], seed_stats,
                    self.learner.train_value, self.cfg.seeds[s],
                )  # fmt: skip
            except NumericalError as exc:
                raise NumericalError(f"{exc}{self._kept()}") from None
            self.log.append(s, row, sps, eval_seconds, time.time() - self.wall0)
        if self.ckpt_every:
            self._save_best(returns)
        if bar is None and not self.progress:  # --no-progress: one line per evaluation instead of a bar
            text = ", ".join(f"{r.mean():.1f}" for r in returns)
            print(f"step {self.t}/{self.cfg.steps}: return {text}; {sps:.0f} steps/s", flush=True)
        c.end_window()
        self.states = self.seeds.reset_stats(self.states)
        if bar is not None:
            bar.set_postfix(eval=f"{returns.mean():.1f}", sps=f"{sps:.0f}")
        self.mark = (self.t, time.time())

    # -- checkpoints ----------------------------------------------------------------------------------
    def _save_best(self, returns) -> None:
        """``checkpoint/best`` of every seed whose evaluation just now beats its best so far (SB3's
        EvalCallback keeps the same): ``coopac eval --checkpoint best``. It only reads the state."""
        better = [s for s in range(self.S) if float(returns[s].mean()) > self.best[s]]
        if not better:
            return
        trees = jax.device_get(self.seeds.trees(self.states))
        for s in better:
            self.best[s] = float(returns[s].mean())
            meta = {"step": self.t, "eval_index": self.evaluator.index, "return_mean": self.best[s]}
            policy = {k: v for k, v in ckpt.flatten(trees[s]).items() if ckpt.POLICY_LEAF.match(k)}
            ckpt.save_best(os.path.join(self.dirs[s], "checkpoint"), policy, meta)

    def _kept(self) -> str:
        """What a stop leaves to resume from, for the stop's message."""
        kept = ckpt.steps(os.path.join(self.dirs[0], "checkpoint"))
        return f"; the last good checkpoint, step-{kept[-1]}, is kept" if kept else "; there is no checkpoint yet"

    def save_checkpoint(self) -> None:
        trees = jax.device_get(self.seeds.trees(self.states))
        for name in ("actor", "critic"):
            if not all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves([getattr(t, name) for t in trees])):
                raise NumericalError(f"non-finite {name} parameters at step {self.t}{self._kept()}")
        run = {"t": self.t, "iteration": self.iteration, "eval_index": self.evaluator.index}
        for s, d in enumerate(self.dirs):
            host = self.collector.host(s)
            meta = {**run, **self.collector.meta(s), "config": self.cfg.run_key(), "version": coopac.__version__}
            root = os.path.join(d, "checkpoint")
            ckpt.save(root, self.t, ckpt.flatten(trees[s]), host, meta, keep=self.keep_checkpoints)
            self.collector.buffers[s].prune_undo(ckpt.oldest_buffer_added(root))
        self.saved_at = self.t
        if self.mirror is not None:
            self.mirror.push(self.dirs)

    def _restore(self, budgets: list[set]) -> None:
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
            resume_mod.check_written_by(meta, self.cfg.run_key(), r, budgets[s])
            per_seed.append(ckpt.unflatten_like(template, arrays, r))
            self.collector.restore(s, host, meta)
            self.t, self.iteration, self.evaluator.index = meta["t"], meta["iteration"], meta["eval_index"]
        self.saved_at = self.t
        self.states = self.seeds.from_trees(per_seed)
        tracking.RunLog.truncate(self.dirs, step)
        for d in self.dirs:
            done = os.path.join(d, "done.json")
            if os.path.exists(done):
                os.unlink(done)

    # -- end ----------------------------------------------------------------------------------------
    def _close(self) -> None:
        for piece in (getattr(self, "collector", None), getattr(self, "log", None), getattr(self, "evaluator", None)):
            if piece is not None:
                piece.close()


def write_done(cfg: Config, dirs: list[str]) -> list[dict]:
    """``done.json`` of every seed of a finished run (its final return: ``final_window``), returned."""
    window = final_window(cfg.steps, cfg.eval_every)
    records = []
    for seed, d in zip(cfg.seeds, dirs):
        rows = rundir.read_csv(os.path.join(d, "metrics.csv"))
        last = [float(r["return_mean"]) for r in rows if int(r["step"]) > cfg.steps - window]
        record = {
            "seed": seed,
            "steps": cfg.steps,
            "final_return": float(np.mean(last)),
            "final_window": window,
            "evaluations": len(rows),
            "last_return": float(rows[-1]["return_mean"]),
        }
        rundir.write_json(os.path.join(d, "done.json"), record)
        records.append(record)
    return records


def progress_bar(cfg: Config, t: int):
    """The tqdm bar of a run of ``cfg`` at step ``t`` (on stderr)."""
    from tqdm import tqdm

    desc = f"{cfg.env} {rundir.method_label(cfg.algo, cfg.coop, cfg.pairs)} x{len(cfg.seeds)}"
    return tqdm(total=cfg.steps, initial=t, unit="step", dynamic_ncols=True, file=sys.stderr, desc=desc)


def checkpoint_period(cfg: Config) -> int:
    """Steps between checkpoints: ``--checkpoint-every``, else the evaluation period; 0: none."""
    return cfg.eval_every if cfg.checkpoint_every is None else cfg.checkpoint_every


def _limit(max_memory: int | str | None) -> int | None:
    limit = resources.default_limit() if max_memory == "auto" else max_memory
    return resources.parse_size(limit) if isinstance(limit, str) else limit


def preflight(cfg: Config, stop_at, keep_checkpoints, track, video_every, stop_by, mirror, max_memory) -> RunPlan:
    """``cfg``'s run plan, once the options of how it runs are checked (``check_run_options``, the stop and
    checkpoint periods, ``--mirror``) and its memory estimate is within ``max_memory``; warns where the update
    will be costly to compile."""
    limit = _limit(max_memory)
    check_run_options(cfg, stop_at, keep_checkpoints, track, video_every)
    if mirror is not None and keep_checkpoints < 2:  # storage keeps the previous one while a push runs
        raise UserError("--mirror needs --keep-checkpoints of at least 2 (the default)")
    every = checkpoint_period(cfg)
    if stop_at is not None and stop_at < cfg.steps and every and stop_at % every:
        raise UserError(
            f"--stop-at {stop_at} must be a multiple of the checkpoint period ({every}), "
            "so that the run can be resumed from there"
        )
    if stop_by is not None and not every:
        raise UserError("--stop-by needs checkpoints to resume from; drop --checkpoint-every 0")
    p = plan(cfg)
    resources.check_memory(p.memory, limit)
    n = p.learner.n_actors
    if n > 8 and cfg.coop != "none":  # the cost grows with n^2: say so before compiling
        print(
            f"coopac: note: {n} pairs with --coop {cfg.coop}: each update evaluates every pair's networks for "
            f"every pair ({n**2} actor and critic passes and more); estimated memory "
            f"{p.memory['total'] / 2**30:.1f} GiB; expect minutes of compilation before the first learning step",
            file=sys.stderr,
        )
    return p


def run_record(p: RunPlan, seed: int) -> dict:
    """``config.json`` of seed ``seed`` of the run ``p``: its config, versions and what the names resolved to."""
    return {
        "config": p.cfg.to_dict(),
        "seed": seed,
        "env_origin": plugins.env_origin(p.cfg.env),  # None: no plugin registered or changed the env id
        "versions": rundir.versions(),
        "method": {
            "name": p.method.name,
            "title": p.method.title,
            "module": methods.module_of(p.method.name),  # None: built in
            "constants": p.consts,
            "actors": p.learner.n_actors,
            "critics": p.learner.n_critics,
            "actor_delay": p.learner.actor_delay,
            "confidence": p.method.confidence,
        },
        "variant": {"name": p.variant.name, "module": variants.module_of(p.variant.name)},
    }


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
