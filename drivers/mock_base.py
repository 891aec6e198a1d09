"""What every mock device shares: a name, a job script, a call log, connect and close.

The mock backends (``drivers/*/mock.py``) subclass :class:`MockDevice` and add their
Protocol's operations; tests script answers through :attr:`MockDevice.script`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from drivers.errors import DeviceUnavailable
from drivers.jobs import Clock, JobScript


class MockDevice:
    """Base of the scriptable mock devices (named Mock* so tests say what they use)."""

    #: How the device is called in messages ("arm", "SCiO", "camera").
    kind = "device"

    def __init__(
        self,
        *,
        name: str,
        delays: Mapping[str, float] | None = None,
        default_delay: float = 0.0,
        available: bool = True,
        clock: Clock = time.monotonic,
    ) -> None:
        self._name = name
        self._available = available
        self.script = JobScript(delays=delays, default_delay=default_delay, clock=clock)
        self.calls: list[tuple[str, dict[str, Any]]] = []
        self.connected = False

    @property
    def name(self) -> str:
        """The device's name in messages."""
        return self._name

    def connect(self) -> None:
        """Connect (instant); DeviceUnavailable when built with ``available=False``."""
        if not self._available:
            raise DeviceUnavailable(
                device=self._name,
                operation="connect",
                detail=f"the mock {self.kind} is set unavailable",
            )
        self.connected = True

    def close(self) -> None:
        """Disconnect."""
        self.connected = False
