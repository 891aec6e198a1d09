"""The root of every error macgyver raises on purpose, and the two families every layer
raises: bad input and bad configuration.

It lives in ``scorers``, the lowest layer (``scorers`` -> ``sim`` -> ``drivers`` ->
``executive``, each importing downwards only), so that any layer may import it without
importing upwards. Each error carries a message a person can act on; the CLI prints it
as one line on stderr and exits with the error's ``exit_code``:

- :class:`MacgyverError` (exit 1): the root;
- :class:`InputError` (exit 2): bad input data (a corrupt file, a NaN spectrum, an
  unknown action); :class:`ConfigError` (exit 2): a configuration or usage problem;
- ``drivers.errors.DeviceFault`` (exit 3): a device did not do its job; the run stops;
- ``drivers.errors.TaskFailure`` (exit 1): the device worked but the task did not (the
  parts cannot be attached, the grasp slipped); the attempt fails and the executive
  tries the next candidate.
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
