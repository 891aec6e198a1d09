"""A scriptable SCiO for tests: spectra per object, delays, and scripted failures.

Spectra come from ``spectra`` (object name -> (331,) array); objects not listed get
a flat 0.5 spectrum. Script failures through :attr:`MockScio.script`::

    scio = MockScio(delays={"scan": 0.2})
    scio.script.add("scan", key="sponge", seconds=math.inf, times=2)  # two scans hang
    scio.script.add("scan", key="cup", error=ScanFailed(target="cup", detail="no light"))

Keys: the target's name for ``scan``. Every call is recorded in ``calls``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from drivers.arm.protocol import ObjectRef
from drivers.jobs import Clock, Job
from drivers.mock_base import MockDevice
from drivers.registry import SharedResources, check_settings
from drivers.scio.protocol import SPECTRUM_LENGTH, ScioStatus, SpectrumReading


class MockScio(MockDevice):
    """A :class:`~drivers.scio.protocol.Scio` whose answers come from a script."""

    kind = "SCiO"

    def __init__(
        self,
        *,
        name: str = "scio",
        spectra: Mapping[str, np.ndarray] | None = None,
        delays: Mapping[str, float] | None = None,
        default_delay: float = 0.0,
        needs_white_reference: bool = True,
        available: bool = True,
        clock: Clock = time.monotonic,
    ) -> None:
        super().__init__(
            name=name, delays=delays, default_delay=default_delay, available=available, clock=clock
        )
        self._spectra = {
            key: np.asarray(value, dtype=np.float64) for key, value in (spectra or {}).items()
        }
        self._needs_white_reference = needs_white_reference

    def status(self) -> ScioStatus:
        """Connected, and whether the white reference is still due."""
        return ScioStatus(
            connected=self.connected, needs_white_reference=self._needs_white_reference
        )

    def white_reference(self) -> Job[None]:
        """Calibrate; once done, no white reference is due."""

        def calibrated() -> None:
            self._needs_white_reference = False

        self.calls.append(("white_reference", {"key": None}))
        return self.script.job(
            "white_reference",
            key=None,
            description=f"{self._name}: white reference",
            value=calibrated,
        )

    def scan(self, *, target: ObjectRef) -> Job[SpectrumReading]:
        """A reading of the object's listed spectrum (or a flat one)."""
        spectrum = self._spectra.get(target.name, np.full(SPECTRUM_LENGTH, 0.5))

        def reading() -> SpectrumReading:
            return SpectrumReading(
                target=target.name, spectrum=spectrum.copy(), timestamp=time.time()
            )

        self.calls.append(("scan", {"key": target.name}))
        return self.script.job(
            "scan", key=target.name, description=f"{self._name}: scan {target.name}", value=reading
        )


def create(settings: Mapping[str, Any], shared: SharedResources) -> MockScio:
    """The registry's factory for the "mock" scio backend (``shared`` is unused)."""
    del shared
    return MockScio(
        **check_settings(
            "scio",
            "mock",
            settings,
            allowed=(
                "name",
                "spectra",
                "delays",
                "default_delay",
                "needs_white_reference",
                "available",
            ),
        )
    )
