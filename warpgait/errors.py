"""Errors that the CLI reports as one clear line (no traceback)."""


class WarpgaitError(Exception):
    """Base class: a user-facing problem with input, options or files."""


class ModelError(WarpgaitError):
    """An invalid character model (names the field)."""


class OptionError(WarpgaitError):
    """An invalid command-line or API option (names the option)."""
