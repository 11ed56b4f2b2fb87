"""What a training run writes as it goes: one row per evaluation and seed in ``metrics.csv`` (``metrics_row``)
and ``timing.csv``, and the same scalars to TensorBoard (default) and, with ``--track wandb``, Weights & Biases,
one run per seed, with the same names (CleanRL's ``charts/...``) and the config. ``RunLog`` holds all of them.

W&B runs offline unless ``WANDB_MODE`` says otherwise or an API key is set (``WANDB_API_KEY``): the machines
this project runs on have no network, and an offline run can be synced later with ``wandb sync``. Its files
are in ``<seed dir>/wandb/``. A resumed training process starts a new W&B run (steps continue from the
checkpoint's).
"""

from __future__ import annotations

import math
import os

import numpy as np

from coopac import rundir
from coopac.errors import NumericalError, UserError

TRACKERS = ("none", "wandb")
LOSSES = ("critic_loss", "actor_loss", "coop_loss", "value_loss", "q")
TIMING_COLUMNS = ["step", "sps", "eval_seconds", "wall_time"]
LOGS = ("metrics.csv", "timing.csv")


def metric_columns(n_pairs: int) -> list[str]:
    return (
        [
            "step",
            "return_mean",
            "return_std",
            "return_min",
            "return_max",
            "length_mean",
            "train_episodes",
            "train_return",
        ]
        + [f"pick_train_{i}" for i in range(n_pairs)]
        + [f"pick_eval_{i}" for i in range(n_pairs)]
        + list(LOSSES)
    )


def metrics_row(
    step: int,
    returns: np.ndarray,
    lengths: np.ndarray,
    train_returns: list[float],
    train_picks: np.ndarray,
    eval_picks: np.ndarray,
    stats: dict,
    value_trained: bool,
    seed: int,
) -> dict:
    """One seed's ``metrics.csv`` row: its evaluation's returns and lengths ``[E]``, the training episodes'
    returns since the last evaluation, how often each pair acted in training and in evaluation, and the
    learner's summed statistics of the updates since then (``stats``: this seed's scalars), as means per
    critic update (critic loss, Q, V loss) or per actor update (actor and collaborative loss). A non-finite
    loss raises :class:`NumericalError`: the run stops before that state is checkpointed."""
    row = {
        "step": step,
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "return_min": float(returns.min()),
        "return_max": float(returns.max()),
        "length_mean": float(lengths.mean()),
        "train_episodes": len(train_returns),
        "train_return": float(np.mean(train_returns)) if train_returns else "",
    }
    total_train, total_eval = train_picks.sum(), eval_picks.sum()
    for i in range(len(train_picks)):
        row[f"pick_train_{i}"] = float(train_picks[i] / total_train) if total_train else ""
        row[f"pick_eval_{i}"] = float(eval_picks[i] / total_eval) if total_eval else ""
    critic_n, actor_n = float(stats["critic_updates"]), float(stats["actor_updates"])
    for name in ("critic_loss", "q", "value_loss"):
        row[name] = float(stats[name] / critic_n) if critic_n else ""
    for name in ("actor_loss", "coop_loss"):
        row[name] = float(stats[name] / actor_n) if actor_n else ""
    if not value_trained:
        row["value_loss"] = ""
    for name in LOSSES:
        if row[name] != "" and not math.isfinite(row[name]):
            raise NumericalError(
                f"seed {seed}: {name} is {row[name]} in the {int(critic_n)} updates before step {step}"
            )
    return row


class RunLog:
    """The logs of a trainer's seeds (``dirs``): ``metrics.csv`` and ``timing.csv`` appended (a resumed run has
    truncated them to its checkpoint's step first: ``truncate``), and the scalar sinks."""

    def __init__(
        self,
        dirs: list[str],
        n_pairs: int,
        start_step: int,
        tensorboard: bool,
        track: str = "none",
        records: list[dict] | None = None,
    ):
        self.metrics = [rundir.CsvLog(os.path.join(d, "metrics.csv"), metric_columns(n_pairs)) for d in dirs]
        self.timing = [rundir.CsvLog(os.path.join(d, "timing.csv"), TIMING_COLUMNS) for d in dirs]
        self.sinks = Sinks(dirs, start_step, tensorboard, track, records)

    def append(self, s: int, row: dict, sps: float, eval_seconds: float, wall_time: float) -> None:
        self.metrics[s].append(row)
        self.timing[s].append({"step": row["step"], "sps": sps, "eval_seconds": eval_seconds, "wall_time": wall_time})
        self.sinks.log(s, row, sps, row["step"])

    def close(self) -> None:
        for log in self.metrics + self.timing:
            log.close()
        self.sinks.close()

    @staticmethod
    def truncate(dirs: list[str], step: int) -> None:
        """Keep the rows up to ``step`` (0: none) of every seed's logs."""
        for d in dirs:
            for name in LOGS:
                rundir.truncate_csv(os.path.join(d, name), step)

    @staticmethod
    def remove(dirs: list[str]) -> None:
        for d in dirs:
            for name in LOGS:
                if os.path.exists(os.path.join(d, name)):
                    os.unlink(os.path.join(d, name))


def scalar_name(name: str) -> str:
    return name if name.startswith("pick") else f"charts/{name}"


class Sinks:
    """TensorBoard writers and W&B runs of a trainer's seeds."""

    def __init__(
        self,
        dirs: list[str],
        start_step: int,
        tensorboard: bool,
        track: str = "none",
        records: list[dict] | None = None,
        project: str = "coopac",
    ):
        if track not in TRACKERS:
            raise UserError(f"unknown --track {track!r}; choose one of {', '.join(TRACKERS)}")
        self.writers, self.runs = [], []
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.writers = [
                SummaryWriter(os.path.join(d, "tb"), purge_step=start_step + 1 if start_step else None) for d in dirs
            ]
        if track == "wandb":
            try:
                import wandb
            except ImportError:
                raise UserError("--track wandb needs wandb: pip install 'coopac[wandb]'") from None
            mode = os.environ.get("WANDB_MODE") or ("online" if os.environ.get("WANDB_API_KEY") else "offline")
            for d, record in zip(dirs, records or [{}] * len(dirs)):
                parts = os.path.normpath(d).split(os.sep)
                self.runs.append(
                    wandb.init(
                        project=project, name="/".join(parts[-3:]), dir=d, mode=mode, config=record, reinit="create_new"
                    )
                )

    def log(self, s: int, row: dict, sps: float, step: int) -> None:
        scalars = {scalar_name(k): v for k, v in row.items() if k != "step" and v != ""}
        scalars["charts/sps"] = sps
        if self.writers:
            w = self.writers[s]
            for name, value in scalars.items():
                w.add_scalar(name, value, step)
            w.flush()
        if self.runs:
            self.runs[s].log(scalars, step=step)

    def close(self) -> None:
        for w in self.writers:
            w.close()
        for run in self.runs:
            run.finish()
        self.writers, self.runs = [], []
