"""User-facing errors: the CLI prints them as one line and exits with status 2, without a traceback."""


class UserError(Exception):
    """Bad input from the user (arguments, config files, run directories, checkpoints)."""


class NumericalError(RuntimeError):
    """A loss or parameter became non-finite; the message names the step and the quantity."""
