"""The ``serial`` SCiO backend: a SCiO behind a small bridge on a serial port (pyserial).

``port`` is a device path (``/dev/ttyUSB0``, ``/dev/pts/5``) or any pyserial URL
(``loop://``, ``socket://host:port``, ``rfc2217://...``). The wire protocol is
``docs/protocol-serial.md``: COBS frames with a CRC-16 (:mod:`drivers.scio.framing`)
carrying the messages of :mod:`drivers.scio.serial_protocol`.

How it behaves on the line:

- One request is in flight at a time (a lock serialises jobs); every request has a
  fresh 16-bit id and only a reply echoing an id of the current operation answers
  it. A reply that comes after its request timed out is discarded by id, never
  taken as the answer to the next request (counted in ``stats.stale_replies``).
- Silence until the timeout is :class:`~drivers.errors.DeviceTimeout`, not retried
  here: the executive decides (it retries a scan, then skips the object).
- A frame that fails its CRC, or a reply that does not parse, means the device is
  alive but the line garbled something, so the request is sent again (a new id)
  once ``resend_after`` seconds pass without a good reply, at most ``retries``
  times. Every command of this protocol is safe to repeat.
- A spectrum that is not 331 finite reflectances within ``reflectance_range`` is
  :class:`~drivers.errors.ScanFailed`; so are the bridge's scan error codes.
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import serial

from drivers.arm.protocol import ObjectRef
from drivers.errors import DeviceError, DeviceTimeout, DeviceUnavailable, JobCancelled
from drivers.jobs import CancelToken, Job, ThreadJob, failed
from drivers.registry import SharedResources, check_settings
from drivers.scio.framing import FrameReader, encode_frame
from drivers.scio.protocol import ScioStatus, SpectrumReading
from drivers.scio.serial_protocol import (
    REFLECTANCE_RANGE,
    WAVELENGTHS_NM,
    BatteryReply,
    Command,
    DeviceFlags,
    EchoedRequest,
    ErrorCode,
    ErrorReply,
    MalformedMessage,
    Reply,
    Request,
    ScanReply,
    StatusReply,
    check_spectrum,
    decode_reply,
    encode_request,
    fault_for,
)
from scorers.errors import ConfigError

T = TypeVar("T")

#: Seconds a pyserial read waits for the first byte; the job loop checks cancel between reads.
_READ_SLICE = 0.02
#: Bytes on the wire per frame byte at 8N1.
_BITS_PER_BYTE = 10
#: The largest reply (a scan) in bytes, to add its transfer time at the baud rate to timeouts.
_LARGEST_REPLY = 1340


@dataclass
class LinkStats:
    """What happened on the line, for tests, benchmarks and a person debugging a cable."""

    requests: int = 0
    resends: int = 0
    echoes: int = 0
    stale_replies: int = 0
    malformed: int = 0
    bad_frames: int = 0


class SerialScio:
    """A :class:`~drivers.scio.protocol.Scio` talking to a SCiO bridge over a serial port."""

    def __init__(
        self,
        *,
        port: str,
        name: str = "scio",
        baudrate: int = 115200,
        scan_timeout: float = 4.0,
        command_timeout: float = 1.0,
        retries: int = 2,
        resend_after: float = 0.25,
        reflectance_range: tuple[float, float] = REFLECTANCE_RANGE,
    ) -> None:
        self._port_name = port
        self._name = name
        self._baudrate = baudrate
        # A reply of 1340 bytes takes 0.12 s at 115200 baud: time the device cannot help.
        transfer = _LARGEST_REPLY * _BITS_PER_BYTE / baudrate
        self._timeouts = {
            Command.SCAN: scan_timeout + transfer,
            Command.WHITE_REFERENCE: scan_timeout + transfer,
            Command.STATUS: command_timeout + transfer,
            Command.BATTERY: command_timeout + transfer,
        }
        self._retries = retries
        self._resend_after = resend_after
        self._range = reflectance_range
        self._serial: serial.SerialBase | None = None
        self._reader = FrameReader()
        self._lock = threading.Lock()
        self._ids = itertools.cycle(range(1, 0x10000))  # 0 is never used, so never matches
        self._flags = DeviceFlags.NONE
        self._battery: float | None = None
        self.stats = LinkStats()

    @property
    def name(self) -> str:
        """The device's name in messages."""
        return self._name

    @property
    def port(self) -> str:
        """The device path or pyserial URL."""
        return self._port_name

    def timeout(self, command: Command) -> float:
        """Seconds one request of ``command`` may take before it is a timeout."""
        return self._timeouts[command]

    def connect(self) -> None:
        """Open the port and ask the bridge's status and battery (blocking; setup only)."""
        if self._serial is not None:
            return
        try:
            self._serial = serial.serial_for_url(
                self._port_name, baudrate=self._baudrate, timeout=_READ_SLICE, write_timeout=2.0
            )
        except (serial.SerialException, OSError, ValueError) as error:
            raise DeviceUnavailable(
                device=self._name,
                operation="connect",
                detail=f"cannot open {self._port_name}: {error}",
            ) from error
        self._reader.reset()
        token = CancelToken()
        try:
            self._refresh(token)
        except DeviceTimeout as error:
            self.close()
            raise DeviceUnavailable(
                device=self._name,
                operation="connect",
                detail=f"no SCiO bridge answered on {self._port_name} within {error.seconds:.1f} s "
                f"(right port? baud rate {self._baudrate}?)",
            ) from error
        except BaseException:
            self.close()
            raise

    def status(self) -> ScioStatus:
        """Connected, white reference due and battery as of the last reply (no I/O)."""
        return ScioStatus(
            connected=self._serial is not None,
            needs_white_reference=bool(self._flags & DeviceFlags.WHITE_REFERENCE_DUE),
            battery=self._battery,
        )

    def refresh_status(self) -> Job[ScioStatus]:
        """Ask the bridge for its status and battery now."""
        return self._job("status", self._refresh)

    def white_reference(self) -> Job[None]:
        """Calibrate on the white reference."""

        def calibrate(token: CancelToken) -> None:
            self._ask(Request(Command.WHITE_REFERENCE, 0), token, operation="white reference")
            self._flags &= ~DeviceFlags.WHITE_REFERENCE_DUE

        return self._job("white reference", calibrate)

    def scan(self, *, target: ObjectRef) -> Job[SpectrumReading]:
        """Scan ``target`` once: 331 checked reflectance values at 740-1070 nm."""

        def scan(token: CancelToken) -> SpectrumReading:
            operation = f"scan {target.name}"
            reply = self._ask(
                Request(Command.SCAN, 0, target=target.name),
                token,
                operation=operation,
                target=target.name,
            )
            assert isinstance(reply, ScanReply)
            spectrum = check_spectrum(
                reply.values, target=target.name, device=self._name, reflectance_range=self._range
            )
            return SpectrumReading(
                target=target.name,
                spectrum=spectrum,
                wavelengths=WAVELENGTHS_NM.copy(),
                timestamp=time.time(),
            )

        return self._job(f"scan {target.name}", scan)

    def close(self) -> None:
        """Close the port; idempotent. A job still waiting ends with DeviceUnavailable."""
        port, self._serial = self._serial, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):  # gone either way
                port.close()

    # -- the transaction ------------------------------------------------------------

    def _job(self, operation: str, work: Callable[[CancelToken], T]) -> Job[T]:
        description = f"{self._name}: {operation}"
        if self._serial is None:
            return failed(  # type: ignore[return-value]
                DeviceUnavailable(
                    device=self._name, operation=operation, detail="the SCiO is not connected"
                ),
                description=description,
            )
        return ThreadJob(work, description=description)

    def _refresh(self, token: CancelToken) -> ScioStatus:
        status = self._ask(Request(Command.STATUS, 0), token, operation="status")
        battery = self._ask(Request(Command.BATTERY, 0), token, operation="battery")
        assert isinstance(status, StatusReply) and isinstance(battery, BatteryReply)
        self._battery = None if battery.percent is None else battery.percent / 100.0
        return self.status()

    def _ask(
        self, request: Request, token: CancelToken, *, operation: str, target: str | None = None
    ) -> Reply:
        """Send ``request`` (with fresh ids) and return its reply, or raise its typed error."""
        description = f"{self._name}: {operation}"
        while not self._lock.acquire(timeout=_READ_SLICE):
            token.raise_if_cancelled(description=description)
        try:
            reply = self._exchange(request, token, operation=operation)
        finally:
            self._lock.release()
        if isinstance(reply, ErrorReply):
            if reply.code == ErrorCode.WHITE_REFERENCE_DUE:
                self._flags |= DeviceFlags.WHITE_REFERENCE_DUE
            raise fault_for(reply, device=self._name, operation=operation, target=target)
        if reply.command is not request.command:
            raise DeviceError(
                device=self._name,
                operation=operation,
                detail=f"the bridge answered request {reply.request_id} ({request.command.name}) "
                f"with a {reply.command.name} reply; its firmware does not follow the protocol",
                code="PROTOCOL",
            )
        flags = getattr(reply, "flags", None)
        if flags is not None:
            self._flags = flags
        return reply

    def _exchange(self, request: Request, token: CancelToken, *, operation: str) -> Reply:
        timeout = self._timeouts[request.command]
        ids: set[int] = set()
        resends = 0
        deadline = self._send(request, ids) + timeout
        garbled_at: float | None = None
        while True:
            if token.cancelled:
                raise JobCancelled(description=f"{self._name}: {operation}")
            now = time.monotonic()
            if garbled_at is not None and now - garbled_at >= self._resend_after:
                if resends < self._retries:
                    resends += 1
                    self.stats.resends += 1
                    deadline = self._send(request, ids) + timeout
                garbled_at = None
            if now >= deadline:
                raise self._timeout_error(operation, timeout, resends)
            for reply in self._receive(operation):
                if reply is None:
                    garbled_at = garbled_at if garbled_at is not None else time.monotonic()
                elif reply.request_id not in ids:
                    self.stats.stale_replies += 1
                elif (
                    isinstance(reply, ErrorReply) and reply.code == ErrorCode.BUSY and len(ids) > 1
                ):
                    continue  # a resend found the bridge busy with our first request
                else:
                    return reply

    def _send(self, request: Request, ids: set[int]) -> float:
        request_id = next(self._ids)
        ids.add(request_id)
        frame = encode_frame(encode_request(Request(request.command, request_id, request.target)))
        port = self._open_port(request.command.name.lower())
        try:
            port.write(frame)
            port.flush()
        except (serial.SerialException, OSError) as error:
            raise self._lost(request.command.name.lower(), error) from error
        self.stats.requests += 1
        return time.monotonic()

    def _receive(self, operation: str) -> list[Reply | None]:
        """Replies that arrived (None for each garbled frame or message); waits up to a slice."""
        port = self._open_port(operation)
        try:
            chunk = port.read(max(1, port.in_waiting))
        except (serial.SerialException, OSError, TypeError, AttributeError) as error:
            # TypeError/AttributeError: pyserial's read on a port closed by another thread.
            raise self._lost(operation, error) from error
        rejected = self._reader.stats.rejected
        replies: list[Reply | None] = []
        for body in self._reader.feed(chunk):
            try:
                replies.append(decode_reply(body))
            except EchoedRequest:
                self.stats.echoes += 1
            except MalformedMessage:
                self.stats.malformed += 1
                replies.append(None)
        bad = self._reader.stats.rejected - rejected
        self.stats.bad_frames += bad
        replies.extend([None] * bad)
        return replies

    def _open_port(self, operation: str) -> serial.SerialBase:
        port = self._serial
        if port is None:
            raise DeviceUnavailable(
                device=self._name, operation=operation, detail="the port was closed"
            )
        return port

    def _lost(self, operation: str, error: BaseException) -> DeviceUnavailable:
        self.close()
        return DeviceUnavailable(
            device=self._name,
            operation=operation,
            detail=f"the serial port {self._port_name} failed ({error}); it was closed",
        )

    def _timeout_error(self, operation: str, timeout: float, resends: int) -> DeviceTimeout:
        if resends:
            hint = (
                f"{resends} resend(s) after corrupt frames got no good reply; check the cable, "
                f"the baud rate ({self._baudrate}) and electrical noise"
            )
        else:
            hint = f"no reply on {self._port_name}; check that the bridge is powered and running"
        return DeviceTimeout(device=self._name, operation=operation, seconds=timeout, hint=hint)


_SETTINGS = (
    "port",
    "name",
    "baudrate",
    "scan_timeout",
    "command_timeout",
    "retries",
    "resend_after",
    "reflectance_range",
)


def _positive(settings: Mapping[str, Any], key: str, kind: type) -> None:
    if key not in settings:
        return
    value = settings[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ConfigError(
            f"[scio] backend 'serial': {key} must be a positive number, got {value!r}"
        )
    if kind is int and not isinstance(value, int):
        raise ConfigError(f"[scio] backend 'serial': {key} must be an integer, got {value!r}")


def create(settings: Mapping[str, Any], shared: SharedResources) -> SerialScio:
    """The registry's factory for the "serial" scio backend (``shared`` is unused)."""
    del shared
    checked = check_settings("scio", "serial", settings, allowed=_SETTINGS)
    port = checked.get("port")
    if not isinstance(port, str) or not port:
        raise ConfigError(
            "[scio] backend 'serial': set port = a device path (\"/dev/ttyUSB0\") "
            'or a pyserial URL ("socket://host:7000")'
        )
    for key in ("scan_timeout", "command_timeout", "resend_after"):
        _positive(checked, key, float)
    _positive(checked, "baudrate", int)
    retries = checked.get("retries", 2)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(
            f"[scio] backend 'serial': retries must be an integer >= 0, got {retries!r}"
        )
    if "reflectance_range" in checked:
        bounds = checked["reflectance_range"]
        try:
            low, high = (float(value) for value in bounds)
        except (TypeError, ValueError):
            raise ConfigError(
                f"[scio] backend 'serial': reflectance_range must be [low, high], got {bounds!r}"
            ) from None
        if not low < high:
            raise ConfigError(
                f"[scio] backend 'serial': reflectance_range needs low < high, got {bounds!r}"
            )
        checked["reflectance_range"] = (low, high)
    return SerialScio(**checked)
