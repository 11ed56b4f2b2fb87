"""Where the scalars of an evaluation go besides ``metrics.csv``: TensorBoard (default) and, with ``--track
wandb``, Weights & Biases, one run per seed, with the same names (CleanRL's ``charts/...``) and the config.

W&B runs offline unless ``WANDB_MODE`` says otherwise or an API key is set (``WANDB_API_KEY``): the machines
this project runs on have no network, and an offline run can be synced later with ``wandb sync``. Its files
are in ``<seed dir>/wandb/``. A resumed training process starts a new W&B run (steps continue from the
checkpoint's).
"""
from __future__ import annotations

import os

from coopac.errors import UserError

TRACKERS = ("none", "wandb")


def scalar_name(name: str) -> str:
    return name if name.startswith("pick") else f"charts/{name}"


class Sinks:
    """TensorBoard writers and W&B runs of a trainer's seeds."""

    def __init__(self, dirs: list[str], start_step: int, tensorboard: bool, track: str = "none",
                 records: list[dict] | None = None, project: str = "coopac"):
        if track not in TRACKERS:
            raise UserError(f"unknown --track {track!r}; choose one of {', '.join(TRACKERS)}")
        self.writers, self.runs = [], []
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.writers = [SummaryWriter(os.path.join(d, "tb"), purge_step=start_step + 1 if start_step else None)
                            for d in dirs]
        if track == "wandb":
            try:
                import wandb
            except ImportError:
                raise UserError("--track wandb needs wandb: pip install 'coopac[wandb]'") from None
            mode = os.environ.get("WANDB_MODE") or ("online" if os.environ.get("WANDB_API_KEY") else "offline")
            for d, record in zip(dirs, records or [{}] * len(dirs)):
                parts = os.path.normpath(d).split(os.sep)
                self.runs.append(wandb.init(project=project, name="/".join(parts[-3:]), dir=d, mode=mode,
                                            config=record, reinit="create_new"))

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
