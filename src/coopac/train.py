"""The trainer: warm-up, act, step, store, update, evaluate, log, checkpoint, resume (spec 1.4).

One process trains every seed of a configuration in lockstep: the learner state has a leading seed axis
and each environment step makes one compiled call (update every seed, then act for every seed). Each seed
has its own env, eval envs, replay buffer, NumPy generator and PRNG stream, so its numbers do not depend on
which seeds share the process.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time

import jax
import numpy as np

from coopac import checkpoint as ckpt
from coopac import mirror as mirror_mod
from coopac import resources, rundir, stopping, tracking
from coopac import resume as resume_mod
from coopac._version import __version__
from coopac.collect import Collector, Evaluator
from coopac.config import Config
from coopac.errors import NumericalError, UserError
from coopac.plan import RunOptions, RunPlan, build
from coopac.rundir import final_window


class Trainer:
    """Train the seeds of one run plan: the loop collect -> learn -> evaluate -> checkpoint over a
    ``Collector`` (envs, buffers, generators), the learner states of every seed (the plan's seed runner), an
    ``Evaluator`` and the run's log. ``run``: a :class:`coopac.plan.RunPlan` (``plan.build``), or a
    ``Config`` planned here with ``options``, :class:`coopac.plan.RunOptions`' fields (``resume``,
    ``overwrite``, ``stop_at``, ...); ``progress`` draws a bar, ``tensorboard`` writes its event files. A run
    directory is locked for the Trainer's life (``rundir.RunLock``): one writer per run."""

    def __init__(self, run: Config | RunPlan, *, progress: bool = True, tensorboard: bool = True, **options):
        if isinstance(run, RunPlan) and options:
            raise TypeError(f"Trainer(plan) takes its options from the plan, not {', '.join(sorted(options))}")
        p = run if isinstance(run, RunPlan) else build(run, RunOptions(**options))
        self.plan, self.options, self.progress, self.tensorboard = p, p.options, progress, tensorboard
        self.cfg, self.method, self.consts, self.learner, self.seeds = p.cfg, p.method, p.consts, p.learner, p.seeds
        self.S, self.ckpt_every = len(p.cfg.seeds), p.checkpoint_every
        self.stopped: str | None = None  # why the run stopped before its budget: "deadline", "SIGTERM"
        self.mirror = None if self.options.mirror is None else mirror_mod.RunMirror(self.options.mirror)
        ready = resume_mod.prepare(p)
        self.dirs, self.locks, self.resuming, self.records = ready.dirs, ready.locks, ready.resuming, ready.records

    # -- setup --------------------------------------------------------------------------------------
    def _setup(self) -> None:
        cpus = resources.job_cpus()
        if cpus is not None:  # before the first compile; the numbers stay those of an unbound run
            resources.bind_threads(cpus)
        budgets = [resume_mod.earlier_budgets(r) for r in self.records]  # before an extension
        self.collector = Collector(self.plan, budgets, keep_replay=self.ckpt_every > 0)
        self.evaluator = Evaluator(self.plan)
        self.states = self.seeds.init(self.cfg.seeds)
        self.collector.reset()
        self.t = self.saved_at = self.iteration = 0  # saved_at: the step of the newest checkpoint (0: none)
        if self.resuming:
            self._restore(budgets)
        else:
            tracking.RunLog.remove(self.dirs)
        self.best = [_best_return(d) for d in self.dirs]  # what checkpoint/best holds (-inf: nothing yet)
        track = self.options.track
        records = self.records if track != "none" else None
        self.log = tracking.RunLog(self.dirs, self.learner.n_actors, self.t, self.tensorboard, track, records)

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
        last = cfg.steps if self.options.stop_at is None else min(cfg.steps, self.options.stop_at)
        stop = stopping.Stop(self.options.stop_by, catch_term=self.ckpt_every > 0)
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
        if self.options.video_every and self.t % self.options.video_every == 0:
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
            meta = {**run, **self.collector.meta(s), "config": self.cfg.run_key(), "version": __version__}
            root = os.path.join(d, "checkpoint")
            ckpt.save(root, self.t, ckpt.flatten(trees[s]), host, meta, keep=self.options.keep_checkpoints)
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
            try:
                self.collector.restore(s, host, meta)
            except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:  # a damaged meta.json
                raise UserError(
                    f"checkpoint in {r} is damaged: its host state does not restore ({type(exc).__name__}: {exc}); "
                    "the run is left as it is"
                ) from None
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


def _best_return(seed_dir: str) -> float:
    """The mean evaluation return of ``seed_dir``'s ``checkpoint/best``, -inf where there is none (or it is
    unreadable: the next evaluation replaces it)."""
    try:
        return float(ckpt.load_best(os.path.join(seed_dir, "checkpoint"))[1]["return_mean"])
    except (UserError, KeyError, TypeError, ValueError):
        return -math.inf
