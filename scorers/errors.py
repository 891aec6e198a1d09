"""Errors shared by every layer: each carries a message a person can act on.

Lower layers (scorers, sim, drivers) raise these; the CLI turns them into one
line on stderr and an exit code, so the code lives with the lowest layer.
"""

from __future__ import annotations


class MacgyverError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code: int = 1


class InputError(MacgyverError, ValueError):
    """Bad input data: a corrupt file, a NaN spectrum, an unknown action.

    The message names the input (file, row, column, object) and the reason.
    """

    exit_code = 2


class ConfigError(MacgyverError):
    """A configuration or usage problem the user can fix on the command line."""

    exit_code = 2
