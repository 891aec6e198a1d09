"""Where the shared sensor data lives.

The data is never copied into the repository: code finds it through the
``MACGYVER_DATA`` environment variable, defaulting to ``../shared/data`` beside
the repository root.
"""

from __future__ import annotations

import os
from pathlib import Path

from scorers.errors import ConfigError

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = REPO_ROOT.parent / "shared" / "data"


def data_root(override: str | os.PathLike[str] | None = None) -> Path:
    """Return the data folder: ``override``, else ``$MACGYVER_DATA``, else the default."""
    if override is not None:
        return Path(override)
    env = os.environ.get("MACGYVER_DATA")
    return Path(env) if env else DEFAULT_DATA


def require_data(relative: str = "", override: str | os.PathLike[str] | None = None) -> Path:
    """Return ``data_root()/relative``, or raise ConfigError saying how to provide it."""
    path = data_root(override) / relative
    if not path.exists():
        raise ConfigError(
            f"data not found: {path} (set MACGYVER_DATA to the folder holding "
            "toolweb/, scio/ and substitution/)"
        )
    return path
