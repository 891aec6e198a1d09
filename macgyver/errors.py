"""The root of every error macgyver raises on purpose, and where each family lives.

Each error carries a message a person can act on; the CLI prints it as one line on
stderr and exits with the error's ``exit_code``:

- :class:`MacgyverError` (exit 1): the root, here;
- ``scorers.errors.InputError`` (exit 2): bad input data (a corrupt file, a NaN
  spectrum, an unknown action); ``scorers.errors.ConfigError`` (exit 2): a
  configuration or usage problem. Every layer raises both;
- ``drivers.errors.DeviceFault`` (exit 3): a device did not do its job; the run stops;
- ``drivers.errors.TaskFailure`` (exit 1): the device worked but the task did not (the
  parts cannot be attached, the grasp slipped); the attempt fails and the executive
  tries the next candidate.
"""

from __future__ import annotations


class MacgyverError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code: int = 1
