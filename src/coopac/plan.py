"""A run's plan: everything a run of one ``Config`` needs, resolved once, before the run writes anything.

``build(cfg, options)`` settles the config (``plugins.settle``: its imports loaded, the environment read, the
config validated), checks how it is to run (``RunOptions.check``), then ``resolve`` looks every name up once:
the method and its constants, the pair layout, the variant, the env's dimensions and action scaling, the
learner, the seed runner, the memory estimate, the seed directories and their config.json records; the plan
keeps its options. ``coopac train`` builds the plan and hands it to the Trainer (``Trainer(plan)``; a
``Trainer(cfg, **options)`` builds its own); ``coopac sweep`` (a job's resources) and the tests take a plan;
nothing downstream looks a name up again or changes the config.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import warnings

from coopac import coop as variants
from coopac import envs as envs_mod
from coopac import methods, plugins, resources, rundir, tracking
from coopac import seeds as seeds_mod
from coopac.config import Config
from coopac.errors import UserError
from coopac.learner import Learner
from coopac.methods.constants import resolve_method


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """How a run is carried out, not what it computes (``coopac train``'s run flags). ``resume``: continue
    from the seed directories' checkpoints; ``overwrite``: replace existing run directories; ``run_root``:
    the directory holding ``seed<k>/`` (default ``<out>/<env>/<method>``; a resume passes where the run is
    now, so a moved run resumes in place); ``extend_from``: the budget a ``--resume --steps N`` grows from."""

    resume: bool = False
    overwrite: bool = False
    run_root: str | None = None
    max_memory: int | str | None = "auto"
    track: str = "none"
    video_every: int = 0
    stop_at: int | None = None
    keep_checkpoints: int = 2
    stop_by: float | None = None
    extend_from: int | None = None
    mirror: str | None = None

    def check(self, cfg: Config) -> None:
        """Each option against ``cfg``, before the run writes anything: one line each."""
        stop_at, keep = self.stop_at, self.keep_checkpoints
        if stop_at is not None and (not isinstance(stop_at, int) or isinstance(stop_at, bool) or stop_at < 1):
            raise UserError(f"--stop-at must be a positive step, got {stop_at!r}")
        if stop_at is not None and stop_at > cfg.steps:
            raise UserError(
                f"--stop-at {stop_at} is past the run's budget (--steps {cfg.steps}); leave it out to train to the end"
            )
        if not isinstance(keep, int) or isinstance(keep, bool) or keep < 1:
            raise UserError(f"--keep-checkpoints must be a positive integer, got {keep!r}")
        if self.track not in tracking.TRACKERS:
            raise UserError(f"unknown --track {self.track!r}; choose one of {', '.join(tracking.TRACKERS)}")
        self._check_video(cfg)
        if self.mirror is not None and keep < 2:  # storage keeps the previous one while a push runs
            raise UserError("--mirror needs --keep-checkpoints of at least 2 (the default)")
        every = checkpoint_period(cfg)
        if stop_at is not None and stop_at < cfg.steps and every and stop_at % every:
            raise UserError(
                f"--stop-at {stop_at} must be a multiple of the checkpoint period ({every}), "
                "so that the run can be resumed from there"
            )
        if self.stop_by is not None and not every:
            raise UserError("--stop-by needs checkpoints to resume from; drop --checkpoint-every 0")

    def _check_video(self, cfg: Config) -> None:
        every = self.video_every
        if not isinstance(every, int) or every < 0:
            raise UserError(f"--video-every must be an integer >= 0, got {every!r}")
        if every and every % cfg.eval_every:
            raise UserError(
                f"--video-every {every} must be a multiple of --eval-every ({cfg.eval_every}): it films an "
                "evaluation episode"
            )
        if every:
            try:
                import imageio  # noqa: F401  (checked now, before the run writes anything)
            except ImportError:
                raise UserError("--video-every needs imageio: pip install 'coopac[video]'") from None

    def memory_limit(self) -> int | None:
        """``max_memory`` in bytes (``auto``: most of the machine's RAM; None: no limit)."""
        limit = resources.default_limit() if self.max_memory == "auto" else self.max_memory
        return resources.parse_size(limit) if isinstance(limit, str) else limit


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """What a run of ``cfg`` needs, resolved once (``resolve``). ``cfg`` is the config as recorded
    (``--pairs`` equal to the default layout dropped: one name per run); ``dirs[k]`` is seed
    ``cfg.seeds[k]``'s directory and ``records[k]`` the config.json a new one gets: the config, the versions
    and what the names resolved to; ``options``: how the run is carried out (checked against ``cfg``)."""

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
    dirs: list[str]
    records: list[dict]
    options: RunOptions = RunOptions()

    @property
    def checkpoint_every(self) -> int:
        return checkpoint_period(self.cfg)


def build(cfg: Config, options: RunOptions) -> RunPlan:
    """``cfg`` settled and planned for a run carried out as ``options``: within its memory limit, a budget
    extension allowed by its method; warns where the update will be costly to compile."""
    cfg = plugins.settle(cfg)
    options.check(cfg)
    p = resolve(cfg, options)
    n = p.learner.n_actors
    if n > 8 and p.variant.cooperates:  # the cost grows with n^2: say so before compiling
        print(
            f"coopac: note: {n} pairs with --coop {p.variant.name}: each update evaluates every pair's networks "
            f"for every pair ({n**2} actor and critic passes and more); estimated memory "
            f"{p.memory['total'] / 2**30:.1f} GiB; expect minutes of compilation before the first learning step",
            file=sys.stderr,
        )
    if options.extend_from is not None and p.method.reads_budget:  # --resume RUN --steps N
        raise UserError(
            f"{p.method.title}'s update reads the budget (--steps {options.extend_from}): an extended run would "
            f"not be the run trained to {p.cfg.steps}; train a new run with --steps {p.cfg.steps}"
        )
    return p


def resolve(cfg: Config, options: RunOptions | None = None) -> RunPlan:
    """The plan of a settled ``cfg`` run as ``options`` (its seeds under ``options.run_root/seed<k>`` where
    given; its memory estimate within ``options.memory_limit()``; no options: the default run root and no
    memory limit, as the plan records them); the warnings of the method's constants for this env are printed
    once, here."""
    options = RunOptions(max_memory=None) if options is None else options
    run_root, max_memory = options.run_root, options.memory_limit()
    origin = plugins.env_origin(cfg.env)  # None: no plugin registered or changed the env id
    try:  # a constant out of range, or a layout the constants cannot make: one line
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            method, consts = resolve_method(methods.get(cfg.algo), cfg.env, cfg.method_args)
        for w in caught:
            print(f"coopac: warning: {w.message}", file=sys.stderr)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    variant = variants.get(cfg.coop)
    if cfg.pairs is not None and (  # --pairs equal to the default layout is the default run
        (variant.cooperates and cfg.pairs == method.wrapped_pairs)
        or (not variant.cooperates and cfg.pairs == method.actors == method.critics)
    ):
        cfg = dataclasses.replace(cfg, pairs=None)
    probe = envs_mod.make_env(cfg.env)
    obs_dim, act_dim = envs_mod.dims(probe)
    scaler = envs_mod.ActionScaler(probe.action_space)  # type: ignore[arg-type]  # make_env checked: a Box
    probe.close()
    learner = Learner(method, variant, cfg, obs_dim, act_dim, consts)
    S = len(cfg.seeds)
    runner = seeds_mod.runner(learner, cfg.seed_batching)
    memory = resources.estimate_memory(learner, cfg, S, min(cfg.buffer_size, cfg.steps), runner.concurrent(S))
    resources.check_memory(memory, max_memory)
    if run_root is None:
        dirs = [rundir.run_path(cfg.out, cfg.env, cfg.algo, cfg.coop, cfg.pairs, s) for s in cfg.seeds]
    else:
        dirs = [os.path.join(run_root, f"seed{s}") for s in cfg.seeds]
    record = {  # config.json, less its seed: the config, versions and what the names resolved to
        "config": cfg.to_dict(),
        "seed": None,
        "env_origin": origin,
        "versions": rundir.versions(),
        "method": {
            "name": method.name,
            "title": method.title,
            "module": methods.module_of(method.name),  # None: built in
            "constants": consts,
            "actors": learner.n_actors,
            "critics": learner.n_critics,
            "actor_delay": learner.actor_delay,
            "confidence": method.confidence,
        },
        "variant": {"name": variant.name, "module": variants.module_of(variant.name)},
    }
    records = [{**record, "seed": s} for s in cfg.seeds]
    return RunPlan(
        cfg, method, consts, variant, learner, obs_dim, act_dim, scaler, runner, memory, dirs, records, options
    )  # fmt: skip


def checkpoint_period(cfg: Config) -> int:
    """Steps between checkpoints: ``--checkpoint-every``, else the evaluation period; 0: none."""
    return cfg.eval_every if cfg.checkpoint_every is None else cfg.checkpoint_every
