"""Stopping a run early and resumably: at a deadline (``--stop-by``), or when the process gets SIGTERM, which is
what a cluster's scheduler (Slurm, Kubernetes, a preemptible cloud machine) sends before it kills a job.

``coopac train`` then checkpoints the step it has reached and exits 0; ``--resume`` continues bit-exactly, as
from any checkpoint. ``coopac sweep`` and ``coopac reproduce run`` pass the deadline to their jobs, start no
job after it, and on SIGTERM pass the signal on to the jobs running and start no more.
"""

from __future__ import annotations

import datetime as dt
import re
import signal
import threading
import time

from coopac.errors import UserError

_DURATION = re.compile(r"^(?:(\d+)h)?(?:(\d+)m)?(?:(\d+)s)?$")


PAST_GRACE = 60.0  # seconds an ISO --stop-by may lie in the past: a sweep's job started as the deadline came


def parse_deadline(text: str, now: float | None = None) -> float:
    """The deadline ``text`` names, in seconds since the epoch: a duration from ``now`` (``90m``, ``2h30m``,
    ``45s``), a local clock time (``13:25`` or ``13:25:30``: its next occurrence, tomorrow when it has passed
    today) or an ISO 8601 date and time (``2026-12-18T13:25``; local time unless it gives an offset)."""
    now = time.time() if now is None else now
    text = text.strip()
    m = _DURATION.match(text)
    if text and m:
        h, mins, s = (int(x or 0) for x in m.groups())
        return now + 3600 * h + 60 * mins + s
    if re.fullmatch(r"\d{1,2}:\d{2}(:\d{2})?", text):
        try:
            clock = dt.time(*(int(x) for x in text.split(":")))
        except ValueError:
            raise UserError(f"--stop-by {text!r}: not a clock time (HH:MM or HH:MM:SS)") from None
        today = dt.datetime.fromtimestamp(now)
        at = dt.datetime.combine(today.date(), clock)
        if at.timestamp() <= now:
            at += dt.timedelta(days=1)
        return at.timestamp()
    try:
        at = dt.datetime.fromisoformat(text)
    except ValueError:
        raise UserError(
            f"--stop-by {text!r}: expected a duration (90m, 2h30m), a clock time (13:25) or an ISO date and "
            "time (2026-12-18T13:25)"
        ) from None
    if at.timestamp() < now - PAST_GRACE:  # a typo, not a deadline (a job a sweep starts at its deadline: within it)
        raise UserError(f"--stop-by {text!r} has passed ({iso(at.timestamp())}); give a time to come")
    return at.timestamp()  # a naive time is local


def passed(deadline: float | None) -> bool:
    """Whether ``deadline`` (seconds since the epoch; None: none) has come."""
    return deadline is not None and time.time() >= deadline


def iso(deadline: float) -> str:
    """``deadline`` as an ISO 8601 time with its UTC offset: what a sweep passes on to its jobs."""
    return dt.datetime.fromtimestamp(deadline).astimezone().isoformat(timespec="seconds")


class Stop:
    """Whether to stop now: ``due()`` names the reason ("SIGTERM", "deadline") or is None. Used as a context
    manager it catches SIGTERM while it lasts (in the main thread only, where Python delivers signals;
    ``on_term`` is called then too) and restores the handler before."""

    def __init__(self, deadline: float | None = None, catch_term: bool = True, on_term=None):
        self.deadline, self.catch_term, self.on_term = deadline, catch_term, on_term
        self.reason: str | None = None
        self._previous = None

    def __enter__(self) -> Stop:
        if self.catch_term and threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._term)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGTERM, self._previous)
            self._previous = None

    def _term(self, signum, frame) -> None:
        self.reason = "SIGTERM"
        if self.on_term is not None:
            self.on_term()

    def due(self) -> str | None:
        if self.reason is None and passed(self.deadline):
            self.reason = "deadline"
        return self.reason
