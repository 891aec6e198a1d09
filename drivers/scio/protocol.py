"""What a behaviour may ask of the SCiO spectrometer, whatever drives it.

A scan returns a :class:`SpectrumReading` of 331 reflectance values (740-1070 nm, as
the SCiO exports them). ``scan`` and ``white_reference`` return jobs; ``status`` and
the connection calls are immediate. A scan that yields no usable spectrum raises
:class:`~drivers.errors.ScanFailed`; timeouts and error replies raise the other
:class:`~drivers.errors.DeviceFault` subclasses. Scanning is safe to retry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from drivers.arm.protocol import ObjectRef
from drivers.jobs import Job

#: Values in one SCiO spectrum.
SPECTRUM_LENGTH = 331


@dataclass(frozen=True)
class SpectrumReading:
    """One scan: ``spectrum`` (331,) float64 and its ``wavelengths`` (331,) in nm, if known."""

    target: str
    spectrum: np.ndarray = field(repr=False)
    wavelengths: np.ndarray | None = field(default=None, repr=False)
    timestamp: float = 0.0


@dataclass(frozen=True)
class ScioStatus:
    """Connected, whether a white reference is due, battery fraction if reported."""

    connected: bool
    needs_white_reference: bool = False
    battery: float | None = None


@runtime_checkable
class Scio(Protocol):
    """A handheld NIR spectrometer held against an object."""

    @property
    def name(self) -> str:
        """The device's name in messages."""
        ...

    def connect(self) -> None:
        """Make the SCiO ready; idempotent; may block (setup only). DeviceUnavailable if not."""
        ...

    def status(self) -> ScioStatus:
        """The device's status, at once."""
        ...

    def white_reference(self) -> Job[None]:
        """Calibrate on the white reference (due after connecting and every so often)."""
        ...

    def scan(self, *, target: ObjectRef) -> Job[SpectrumReading]:
        """Scan ``target`` once."""
        ...

    def close(self) -> None:
        """Release the connection; idempotent."""
        ...
