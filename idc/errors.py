"""Error types that the CLI turns into one-line messages and exit codes (no traceback).

Every error a user can cause by bad input (a malformed data file, an unknown config key, a wrong
checkpoint, a non-finite loss) is, or derives from, :class:`IdcError`. The CLI prints
``error: <message>`` to stderr and exits with :attr:`IdcError.exit_code`.
"""

from __future__ import annotations


class IdcError(Exception):
    """Base class for user-facing errors. The message must be one line."""

    exit_code = 1


class ConfigError(IdcError):
    """A bad override, unknown key, wrong type or unknown group choice."""

    exit_code = 2


class ParameterError(IdcError, ValueError):
    """A physically meaningless simulator parameter (a non-positive mass, a control step longer than the
    decision step, ...), found when the parameter object or the simulator is built."""

    exit_code = 2


def require(ok: bool, message: str) -> None:
    """Raise :class:`ParameterError` with ``message`` unless ``ok``."""
    if not ok:
        raise ParameterError(message)
