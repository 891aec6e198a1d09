"""The SCiO of a zenoh device node (docs/protocol.md): the "zenoh" scio backend.

A scan is a query to ``macgyver/<robot>/scio/cmd/scan``; its reply carries the
spectrum as a little-endian float64 array (and the wavelengths when the device knows
them). The client checks what arrives exactly as the serial backend does
(:func:`drivers.scio.serial_protocol.check_spectrum`): 331 finite reflectances within
the plausible range, else ScanFailed naming the flaw. ``status()`` is the status the
node last published. Scanning is safe to retry, so the tree retries a failed scan.

Robot configuration::

    [scio]
    backend = "zenoh"
    timeouts = { scan = 8 }
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import zenoh

from drivers.arm.protocol import ObjectRef
from drivers.errors import DeviceError
from drivers.registry import SharedResources
from drivers.scio.protocol import ScioStatus, SpectrumReading
from drivers.scio.serial_protocol import REFLECTANCE_RANGE, check_spectrum
from drivers.zenoh_common.client import ZenohClient, client_arguments
from drivers.zenoh_common.codec import (
    Reply,
    Request,
    object_ref_to_wire,
    reading_from_wire,
    scio_status_from_wire,
)
from drivers.zenoh_common.lease import LeasedClient
from drivers.zenoh_common.link import RemoteJob
from scorers.errors import ConfigError

DEFAULT_TIMEOUTS: dict[str, float] = {"white_reference": 20.0, "scan": 10.0}


class ZenohScio(LeasedClient, ZenohClient):
    """A :class:`~drivers.scio.protocol.Scio` served by a device node over zenoh
    (``connect()`` takes the node's lease: one executive at a time)."""

    kind = "scio"
    default_timeouts = DEFAULT_TIMEOUTS
    state_operation = "status"

    def __init__(
        self,
        session: zenoh.Session,
        *,
        reflectance_range: tuple[float, float] = REFLECTANCE_RANGE,
        **settings: Any,
    ) -> None:
        super().__init__(session, **settings)
        self.reflectance_range = reflectance_range

    def initial_state(self) -> ScioStatus:
        """Not connected until the node answers."""
        return ScioStatus(connected=False)

    def decode_state(self, body: dict[str, Any]) -> ScioStatus:
        """The SCiO status from JSON."""
        return scio_status_from_wire(body)

    def status(self) -> ScioStatus:
        """The status the node last published; not connected while its token is gone."""
        status = self.last_state()
        if self.link.alive:
            return status
        return ScioStatus(
            connected=False,
            needs_white_reference=status.needs_white_reference,
            battery=status.battery,
        )

    def white_reference(self) -> RemoteJob[None]:
        """Calibrate on the white reference."""
        request = Request(
            operation="white_reference",
            timeout_s=self.timeouts["white_reference"],
            controller=self.lease.controller(),
        )
        return self.link.request(
            request,
            decode=lambda _reply: None,
            description=f"{self._name}: white reference",
            on_cancel=self._send_cancel,
        )

    def scan(self, *, target: ObjectRef) -> RemoteJob[SpectrumReading]:
        """Scan ``target``; the reading is checked before the job succeeds."""
        body, arrays = object_ref_to_wire(target, slot="target")
        request = Request(
            operation="scan",
            timeout_s=self.timeouts["scan"],
            args={"target": body},
            arrays=arrays,
            controller=self.lease.controller(),
        )
        return self.link.request(
            request,
            decode=lambda reply: self._reading(reply, target=target.name),
            description=f"{self._name}: scan {target.name}",
            on_cancel=self._send_cancel,
        )

    def _reading(self, reply: Reply, *, target: str) -> SpectrumReading:
        reading = reading_from_wire(reply.result, reply.arrays)
        if reading.target != target:
            raise DeviceError(
                device=self._name,
                operation=f"scan {target}",
                detail=f"the node answered with a scan of {reading.target!r}",
                code="protocol",
            )
        spectrum = check_spectrum(
            reading.spectrum,
            target=target,
            device=self._name,
            reflectance_range=self.reflectance_range,
        )
        wavelengths = reading.wavelengths
        if wavelengths is not None and np.asarray(wavelengths).shape != spectrum.shape:
            raise DeviceError(
                device=self._name,
                operation=f"scan {target}",
                detail=f"{np.asarray(wavelengths).size} wavelengths for {spectrum.size} values",
                code="protocol",
            )
        return SpectrumReading(
            target=target, spectrum=spectrum, wavelengths=wavelengths, timestamp=reading.timestamp
        )


def _reflectance_range(value: Any) -> tuple[float, float]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or not value[0] < value[1]
    ):
        raise ConfigError(
            f"[scio] backend 'zenoh': reflectance_range must be [low, high] with low < high, "
            f"got {value!r}"
        )
    return float(value[0]), float(value[1])


def create(settings: Mapping[str, Any], shared: SharedResources) -> ZenohScio:
    """The registry's factory for the "zenoh" scio backend."""
    arguments, checked = client_arguments(
        "scio", settings, shared, defaults=DEFAULT_TIMEOUTS, extra=("reflectance_range",)
    )
    return ZenohScio(
        **arguments,
        reflectance_range=_reflectance_range(checked.get("reflectance_range", REFLECTANCE_RANGE)),
    )
