"""Shared fixtures: the real data folder, skipped visibly when absent.

With ``MACGYVER_REQUIRE_DATA=1`` (set by ``.ci/run``) a missing data folder is a
failure, not a skip.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from scorers.io.datadir import data_root


def _require() -> bool:
    return os.environ.get("MACGYVER_REQUIRE_DATA", "") not in ("", "0")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared data folder (``MACGYVER_DATA`` or ``../shared/data``)."""
    root = data_root()
    if not (root / "toolweb").is_dir():
        message = f"shared data not found at {root} (set MACGYVER_DATA)"
        if _require():
            pytest.fail(message + " and MACGYVER_REQUIRE_DATA=1 is set")
        pytest.skip(message)
    return root
