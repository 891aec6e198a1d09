"""Bad input and bad configuration: the two error families every layer raises.

Both derive from ``macgyver.errors.MacgyverError``, whose module lays out the whole
taxonomy; the CLI turns them into one line on stderr and exit code 2.
"""

from __future__ import annotations

# MacgyverError moved to macgyver.errors; re-exported here until executive/behaviours/segment.py,
# executive/behaviours/validate.py, executive/bench/sim_trials.py, executive/bench/training_trials.py,
# drivers/zenoh_common/link.py, drivers/arm/sim.py and bench/run.py import it from there.
from macgyver.errors import MacgyverError


class InputError(MacgyverError, ValueError):
    """Bad input data: a corrupt file, a NaN spectrum, an unknown action.

    The message names the input (file, row, column, object) and the reason.
    """

    exit_code = 2


class ConfigError(MacgyverError):
    """A configuration or usage problem the user can fix on the command line."""

    exit_code = 2
