"""Command line: ``coopac train | eval | export | sweep | report | reproduce`` (also ``python -m coopac``).

Every :class:`coopac.config.Config` field is a flag of ``train`` (``hidden`` -> ``--hidden 256,256``).
Bad input prints one line ``coopac: error: ...`` and exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from coopac import plugins
from coopac.errors import BUSY, BusyError, NumericalError, StorageError, UserError
from coopac.flags import Parser, add_config_flags, add_stop_by_flag, strict_int

# The subcommands that live in modules of their own: name -> (module, one-line help). A module is imported, and
# its flags added (its ``add_arguments(parser)``), only for the command being run, so that ``coopac --help``
# and ``coopac train`` import none of them; ``build_parser(ALL)`` builds every one (the CLI reference).
COMMANDS = {
    "sweep": ("coopac.sweep", "run a grid of envs x algos x coop variants x seeds"),
    "report": ("coopac.report", "tables (paper's Table 1/2 shape), rliable aggregates and curves"),
    "reproduce": ("coopac.reproduce", "the seed paper's experiment: campaigns as data, run, status, collect"),
}
ALL = "*"


def build_parser(command: str | None = None) -> Parser:
    """coopac's parser, with the flags of ``command`` (a name of COMMANDS; ``ALL``: of every one; None: of the
    commands defined here only, which is all ``coopac --help`` shows)."""
    parser = Parser(
        prog="coopac",
        description="Competitive-cooperative actor-critic reinforcement learning "
        "(double-actor and multi-critic off-policy methods in JAX).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    _add_train(sub)
    _add_eval(sub)
    _add_export(sub)
    for name, (module, text) in COMMANDS.items():
        p = sub.add_parser(name, help=text, formatter_class=argparse.RawDescriptionHelpFormatter)
        if command in (name, ALL):
            mod = importlib.import_module(module)
            p.description = mod.__doc__  # its --help shows the module's docstring as written
            mod.add_arguments(p)
    return parser


def _add_train(sub) -> None:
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
    train.add_argument(
        "--overwrite", action="store_true", help="replace existing run directories (and their --mirror copies)"
    )
    train.add_argument(
        "--no-progress", action="store_true", help="no progress bar (there is one only when stderr is a terminal)"
    )
    _add_run_flags(train)


def _add_run_flags(train) -> None:
    """How a run is carried out, not what it computes (``plan.RunOptions``)."""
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


def _add_eval(sub) -> None:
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


def _add_export(sub) -> None:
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


def _policy_source_flags(p) -> None:
    p.add_argument("--seed", type=int, default=None, help="the seed, when RUN_DIR is a run root")
    p.add_argument(
        "--checkpoint", default="latest", help="latest (default), best (the best evaluation so far) or step-N"
    )


def cmd_eval(args) -> int:
    import json

    from coopac import policy as policy_mod
    from coopac import rundir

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
        rundir.refuse_inside_run(args.video, "--video", "film elsewhere")  # a run films its own videos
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


def cmd_train(args) -> int:
    from coopac.flags import train_setup
    from coopac.plan import RunOptions, build
    from coopac.train import Trainer

    cfg, options, display = train_setup(args)
    plan = build(cfg, RunOptions(**options))
    trainer = Trainer(plan, **display)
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


def main(argv: list[str] | None = None) -> int:
    try:
        argv = sys.argv[1:] if argv is None else argv
        command = next((a for a in argv if not a.startswith("-")), None)  # coopac's own options are -h alone
        args = build_parser(command).parse_args(argv)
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
