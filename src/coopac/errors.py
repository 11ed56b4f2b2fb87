"""User-facing errors: the CLI prints each as one line, without a traceback, and exits with status 2 (bad
input), 3 (a non-finite number), 4 (the disk refused a write) or 75 (``BUSY``: another process holds the run
directory; try again later, as sysexits' EX_TEMPFAIL)."""

BUSY = 75


class UserError(Exception):
    """Bad input from the user (arguments, config files, run directories, checkpoints)."""


class BusyError(UserError):
    """The run directory is locked by another coopac process (``rundir.RunLock``): nothing is wrong with the
    input, the run is someone else's right now (exit ``BUSY``; a sweep leaves such a job to its holder)."""


class NumericalError(RuntimeError):
    """A loss or parameter became non-finite; the message names the step and the quantity."""


class StorageError(OSError):
    """A write failed (full disk, read-only file system): the message names the path and what was being
    written; temporaries are removed and the last intact checkpoint is kept, so ``--resume`` continues
    bit-exactly once there is space."""


def storage_error(exc: OSError, path: str, what: str) -> StorageError:
    """The one-line error for ``exc`` raised while writing ``what`` to ``path``."""
    reason = exc.strerror or type(exc).__name__
    return StorageError(exc.errno, f"cannot write {what} to {path}: {reason}")
