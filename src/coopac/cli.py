"""Command line: ``coopac train | sweep | report | eval | export`` (also ``python -m coopac``).

Every :class:`coopac.config.Config` field is a flag of ``train`` (``hidden`` -> ``--hidden 256,256``).
Bad input prints one line ``coopac: error: ...`` and exits with status 2.
"""

from __future__ import annotations

import dataclasses
import os
import sys

from coopac import plugins
from coopac.config import Config
from coopac.errors import BUSY, BusyError, NumericalError, StorageError, UserError
from coopac.flags import Parser, add_config_flags, add_stop_by_flag, config_from_args, given_fields, strict_int


def build_parser() -> Parser:
    parser = Parser(
        prog="coopac",
        description="Competitive-cooperative actor-critic reinforcement learning "
        "(double-actor and multi-critic off-policy methods in JAX).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    train = sub.add_parser(
        "train",
        help="train one configuration (all its seeds in one process)",
        description="Train one configuration; every seed of --seeds runs in this process (--seed-batching "
        "says how). Defaults are the paper's protocol (spec section 1.3); --preset chooses others.",
    )
    add_config_flags(train)
    train.add_argument(
        "--resume",
        metavar="RUN_DIR",
        default=None,
        help="continue the run in RUN_DIR (a seed directory, or the run root <out>/<env>/<method>) from its last "
        "checkpoint; its config.json supplies the configuration; with --steps N, extend its budget to N (a "
        "finished run too: the rows so far stay as they are)",
    )
    train.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="JSON file of config fields (flags given on the command line override it)",
    )
    train.add_argument("--overwrite", action="store_true", help="replace existing run directories")
    train.add_argument(
        "--no-progress", action="store_true", help="no progress bar (there is one only when stderr is a terminal)"
    )
    train.add_argument(
        "--keep-checkpoints",
        type=strict_int,
        default=2,
        metavar="N",
        help="keep the N newest checkpoints (default 2: a torn newest one falls back to the one before); the "
        "best evaluation's networks are kept apart in checkpoint/best (eval --checkpoint best)",
    )
    train.add_argument(
        "--stop-at",
        type=strict_int,
        default=None,
        metavar="STEP",
        help="stop after STEP environment steps (a multiple of the checkpoint period); --resume "
        "continues bit-exactly: a long run in chunks",
    )
    add_stop_by_flag(train, "checkpoint the step reached and stop at WHEN")
    train.add_argument(
        "--mirror",
        default=None,
        metavar="URI",
        help="copy each seed directory to URI/seed<k> (a path or a pyarrow.fs URI: s3://, gs://, ...) at every "
        "checkpoint and at the end, in an order that keeps the copy resumable (coopac.mirror)",
    )
    train.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard events")
    train.add_argument(
        "--track",
        default="none",
        help="also log the scalars and the config to: none (default) "
        "or wandb (extra 'wandb'; offline unless WANDB_MODE or WANDB_API_KEY says otherwise)",
    )
    train.add_argument(
        "--video-every",
        type=strict_int,
        default=0,
        metavar="K",
        help="film the first evaluation episode every K steps to <seed dir>/videos/step-<t>.mp4 "
        "(extra 'video'; default 0: never)",
    )
    train.add_argument(
        "--max-memory",
        default="auto",
        metavar="SIZE",
        help="refuse a run whose estimated memory "
        "(parameters, optimiser, replay, the update's temporaries) exceeds SIZE, e.g. 8G "
        "(default auto: 85%% of the machine's RAM)",
    )

    ev = sub.add_parser(
        "eval",
        help="evaluate a checkpoint's greedy policy again (optionally filmed)",
        description="Load a checkpoint, act as training evaluates (the competing pairs' "
        "selection, no noise) and report the returns and how often each pair acted.",
    )
    ev.add_argument(
        "run_dir", help="a seed directory, or a run root <out>/<env>/<method> (or the --out of one run) with --seed"
    )
    _policy_source_flags(ev)
    ev.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="episodes (default: the run's own --eval-episodes, so that the numbers equal the run's evaluation)",
    )
    ev.add_argument(
        "--env-seed",
        default="run",
        help="run (default: the reset seeds of the run's own "
        "evaluation at that checkpoint, so its numbers are reproduced) or an integer S (episode j "
        "resets with S + j)",
    )
    ev.add_argument(
        "--video",
        metavar="FILE.mp4",
        default=None,
        help="film episode 0 to an MP4 (extra 'video'; MuJoCo on a headless machine: MUJOCO_GL=egl)",
    )
    ev.add_argument("--json", action="store_true", help="print the result as one JSON object")
    plugins.add_flag(ev)
    ev.set_defaults(handler=cmd_eval)

    ex = sub.add_parser(
        "export",
        help="write a checkpoint's policy (actors + selection critics) to .npz",
        description="Write the actors and the critics the competition reads, with a JSON "
        "description (shapes, env id, action bounds), loadable by coopac.load_policy.",
    )
    ex.add_argument("run_dir", help="a seed directory, or a run root (or the --out of one run) with --seed")
    _policy_source_flags(ex)
    ex.add_argument(
        "--out",
        required=True,
        metavar="FILE.npz",
        help="the policy file (a .json beside it); never inside a run directory",
    )
    ex.add_argument("--overwrite", action="store_true", help="replace an existing FILE.npz and its .json")
    plugins.add_flag(ex)
    ex.set_defaults(handler=cmd_export)

    from coopac import report as report_mod
    from coopac import reproduce as reproduce_mod
    from coopac import sweep as sweep_mod

    sweep_mod.add_parser(sub)
    report_mod.add_parser(sub)
    reproduce_mod.add_parser(sub)
    return parser


def _policy_source_flags(p) -> None:
    p.add_argument("--seed", type=int, default=None, help="the seed, when RUN_DIR is a run root")
    p.add_argument(
        "--checkpoint", default="latest", help="latest (default), best (the best evaluation so far) or step-N"
    )


def cmd_eval(args) -> int:
    import json

    from coopac import policy as policy_mod

    env_seed = args.env_seed
    if env_seed != "run":
        try:
            env_seed = int(env_seed)
        except ValueError:
            raise UserError(f"--env-seed must be run or an integer, got {args.env_seed!r}") from None
        if env_seed < 0:
            raise UserError(f"--env-seed must be run or an integer >= 0, got {env_seed}")
    if args.episodes is not None and args.episodes < 1:
        raise UserError(f"--episodes must be a positive integer, got {args.episodes}")
    if args.video is not None and not args.video.lower().endswith(".mp4"):
        raise UserError(f"--video must name an .mp4 file, got {args.video!r}")
    if args.video is not None:
        try:
            os.makedirs(os.path.dirname(os.path.abspath(args.video)), exist_ok=True)
        except OSError as exc:
            raise UserError(f"--video {args.video!r}: cannot create its directory: {exc.strerror}") from None
    pol = policy_mod.load_policy(args.run_dir, args.checkpoint, args.seed)
    episodes = args.episodes if args.episodes is not None else int(pol.info.get("eval_episodes", 10))
    result = policy_mod.evaluate(pol, episodes, env_seed, args.video)
    if args.json:
        print(json.dumps(result))
        return 0
    picks = ", ".join(f"pair {i}: {f:.1%}" for i, f in enumerate(result["pick_fraction"]))
    print(
        f"{result['env_id']} {result['source']} step {result['step']}: return {result['return_mean']:.2f} "
        f"± {result['return_std']:.2f} (min {result['return_min']:.2f}, max {result['return_max']:.2f}) over "
        f"{result['episodes']} episodes; acted: {picks}" + (f"; video {args.video}" if args.video else "")
    )
    return 0


def cmd_export(args) -> int:
    from coopac import policy as policy_mod

    if not args.out.lower().endswith(".npz"):
        raise UserError(f"--out must name an .npz file, got {args.out!r}")
    meta = policy_mod.load_policy(args.run_dir, args.checkpoint, args.seed).save(args.out, overwrite=args.overwrite)
    critics = "critics for selection" if meta["n_pairs"] > 1 else "no critic"
    print(
        f"wrote {args.out} ({meta['n_pairs']} actor(s), {critics}, {meta['env_id']}, step {meta.get('step')}) "
        f"and {args.out[:-4]}.json"
    )
    return 0


def load_config_file(path: str) -> tuple[Config, set]:
    """A JSON object of Config fields (parsed with json: no code runs), and the keys it gives."""
    from coopac import rundir

    if not os.path.isfile(path):
        raise UserError(f"--config {path!r} is not a file")
    try:
        data = rundir.read_json(path)
    except UserError as exc:
        raise UserError(f"--config {path!r}: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"--config {path!r} must hold a JSON object of config fields, got {type(data).__name__}")
    try:
        cfg = Config.from_dict(data)
        cfg._check_types()  # the file's own values, even those a flag will override
    except (TypeError, UserError) as exc:
        raise UserError(f"--config {path!r}: {exc}") from None
    return cfg, set(data)


def cmd_train(args) -> int:
    from coopac.resources import parse_size
    from coopac.train import Trainer

    max_memory = (
        None
        if args.max_memory in ("none", "off")
        else ("auto" if args.max_memory == "auto" else parse_size(args.max_memory))
    )
    run_flags = dict(
        progress=not args.no_progress and sys.stderr.isatty(),  # a log file gets no bar redrawn in it
        tensorboard=not args.no_tensorboard,
        max_memory=max_memory,
        track=args.track,
        video_every=args.video_every,
        stop_at=args.stop_at,
        keep_checkpoints=args.keep_checkpoints,
        stop_by=args.stop_by,
        mirror=args.mirror,
    )
    if args.resume is not None:
        args.resume = resume_seed_dir(args.resume)
        cfg = resume_config(args.resume)
        if any(getattr(args, f.name, None) is not None for f in dataclasses.fields(Config) if f.name != "steps"):
            raise UserError(
                "--resume takes the configuration from RUN_DIR/config.json; drop the other flags "
                "(--steps N alone extends the budget)"
            )
        extend_from = None  # --steps N: the run's budget grows from its recorded one
        if args.steps is not None and args.steps != cfg.steps:
            if args.steps < cfg.steps:
                raise UserError(
                    f"--steps {args.steps} is below the run's budget ({cfg.steps}): a budget can only grow; to "
                    "stop earlier, resume with --stop-at"
                )
            extend_from, cfg = cfg.steps, dataclasses.replace(cfg, steps=args.steps)
        run_root = os.path.dirname(os.path.abspath(args.resume))
        trainer = Trainer(cfg, resume=True, run_root=run_root, extend_from=extend_from, **run_flags)
    else:
        from coopac import presets

        base, file_keys = load_config_file(args.config) if args.config else (None, set())
        cfg = presets.apply(config_from_args(args, base), given_fields(args) | file_keys)
        trainer = Trainer(cfg, overwrite=args.overwrite, **run_flags)
    from coopac.resume import how_to_continue

    try:
        records = trainer.run()
    except KeyboardInterrupt:
        print(
            f"coopac: interrupted at step {trainer.t}; continue with: {how_to_continue(cfg.seeds, trainer.dirs)}",
            file=sys.stderr,
        )
        return 130
    except StorageError as exc:
        print(
            f"coopac: storage error: {exc.strerror}; free space, then: {how_to_continue(cfg.seeds, trainer.dirs)}",
            file=sys.stderr,
        )
        return 4
    if not records:
        why = f" ({trainer.stopped})" if trainer.stopped else ""
        print(
            f"stopped at step {trainer.t} of {cfg.steps}{why}; continue with: coopac train --resume {trainer.dirs[0]}",
            flush=True,
        )
        return 0
    for rec in records:
        print(
            f"seed {rec['seed']}: final return {rec['final_return']:.2f} (mean of evaluations in the last "
            f"{rec['final_window']} steps); last evaluation {rec['last_return']:.2f}"
        )
    print(f"run directories: {', '.join(trainer.dirs)}")
    return 0


def resume_seed_dir(path: str) -> str:
    """``--resume``'s seed directory: ``path`` itself, or, for a run root ``<out>/<env>/<method>`` (or the
    ``--out`` directory of one run) as ``eval`` takes, the first seed of the one run trained there (a root
    holding seeds trained separately is ambiguous: the error lists them)."""
    from coopac import rundir

    if os.path.isfile(os.path.join(path, "config.json")) or not os.path.isdir(path):
        return path
    path = rundir.one_run_root(path, "--resume")
    runs: dict = {}
    for name in sorted(os.listdir(path)):
        seed_dir = os.path.join(path, name)
        if name.startswith("seed") and os.path.isfile(os.path.join(seed_dir, "config.json")):
            seeds = rundir.read_json(os.path.join(seed_dir, "config.json")).get("config", {}).get("seeds")
            runs.setdefault(repr(seeds), []).append(seed_dir)
    if len(runs) == 1:
        return sorted(next(iter(runs.values())), key=lambda d: int(os.path.basename(d)[4:] or 0))[0]
    if runs:
        listed = ", ".join(dirs[0] for dirs in runs.values())
        raise UserError(f"--resume {path!r} holds {len(runs)} separately trained runs; resume one of: {listed}")
    return path


def resume_config(run_dir: str) -> Config:
    from coopac import rundir

    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise UserError(f"--resume {run_dir!r}: no config.json there (expected a seed directory)")
    record = rundir.read_json(path)
    try:
        cfg = Config.from_record(record["config"])
    except (KeyError, TypeError) as exc:
        raise UserError(f"{path} is not a coopac config ({exc})") from None
    cfg.validate()
    # The run is resumed where it is now (its seeds are the siblings seed<k> of RUN_DIR), even if it was moved
    # out of <out>/<env>/<method>/; out is where that would be, for the record.
    name = os.path.basename(os.path.normpath(run_dir))
    seed = record.get("seed")
    if name != f"seed{seed}":  # a run keeps its seeds in sibling directories seed<k>
        raise UserError(
            f"--resume {run_dir!r}: config.json says seed {seed}, so the directory must be named "
            f"seed{seed}; rename it back"
        )
    return dataclasses.replace(cfg, out=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(run_dir)))))


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        plugins.load(getattr(args, "imports", None) or [])
        handler = {"train": cmd_train}.get(args.command) or args.handler
        return handler(args)
    except BusyError as exc:
        print(f"coopac: busy: {exc}", file=sys.stderr)
        return BUSY
    except UserError as exc:
        print(f"coopac: error: {exc}", file=sys.stderr)
        return 2
    except NumericalError as exc:
        print(f"coopac: numerical error: {exc}", file=sys.stderr)
        return 3
    except StorageError as exc:
        print(f"coopac: storage error: {exc.strerror}", file=sys.stderr)
        return 4
    except KeyboardInterrupt:
        print("coopac: interrupted; resume with coopac train --resume RUN_DIR", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`coopac reproduce list | head`): stop quietly, as cat does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so the exit's flush finds no pipe
        return 141  # 128 + SIGPIPE, what a shell reports for a process the pipe ended


if __name__ == "__main__":
    sys.exit(main())
