"""Messages of the serial SCiO bridge, carried in the frames of :mod:`drivers.scio.framing`.

Every message body starts with a 4-byte header, little-endian (``docs/protocol-serial.md``
section 3)::

    u8 version (= 1) | u8 kind | u16 request_id | payload

``kind`` is a :class:`Command` in a request, ``command | 0x80`` in its reply and
``0xFF`` in an error reply. The reply echoes the request id, which is how the driver
tells the answer to its current request from a late answer to an earlier one.

This module is pure: encoding, decoding (:class:`MalformedMessage` on anything that
is not a well-formed message), the check of a spectrum's values, and the mapping
from the bridge's error codes to the typed errors of :mod:`drivers.errors`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag

import numpy as np

from drivers.errors import DeviceError, DeviceFault, DeviceUnavailable, ScanFailed
from drivers.scio.protocol import SPECTRUM_LENGTH

#: The protocol version this module speaks (the header's first byte).
PROTOCOL_VERSION = 1
#: Set in ``kind`` for a reply to a command.
REPLY_BIT = 0x80
#: ``kind`` of an error reply.
ERROR_KIND = 0xFF
#: Longest target label a scan request may carry (UTF-8 bytes).
MAX_LABEL_BYTES = 64
#: Longest message text in an error reply (UTF-8 bytes).
MAX_ERROR_TEXT_BYTES = 200
#: Wavelengths of the values of a version-1 scan reply: 740..1070 nm in 1 nm steps.
WAVELENGTHS_NM = 740.0 + np.arange(SPECTRUM_LENGTH, dtype=np.float64)
#: Reflectance a scan value may take; anything outside is a broken reading.
REFLECTANCE_RANGE = (-0.05, 2.0)

_HEADER = struct.Struct("<BBH")
_SCAN_HEAD = struct.Struct("<BH")  # flags, value count
_STATUS = struct.Struct("<BH")  # flags, scans since the last white reference
_BATTERY = struct.Struct("<BHB")  # percent (255 unknown), millivolts (0 unknown), charging
_ERROR_HEAD = struct.Struct("<BH")  # command answered, error code


class MalformedMessage(ValueError):
    """A frame whose body is not a message of this protocol version."""


class EchoedRequest(MalformedMessage):
    """A request where a reply was expected: the line echoes what the host sends.

    Loopback URLs, some RS-485 adapters and a tty left in echo mode do this; the host
    ignores such frames rather than taking them for garbled replies.
    """


class Command(IntEnum):
    """What the host may ask of the bridge."""

    SCAN = 0x01
    WHITE_REFERENCE = 0x02
    STATUS = 0x03
    BATTERY = 0x04


class DeviceFlags(IntFlag):
    """State bits every status-carrying reply reports."""

    NONE = 0
    WHITE_REFERENCE_DUE = 0x01
    BATTERY_LOW = 0x02
    SCIO_LINKED = 0x04  # the bridge holds a link to the SCiO itself


class ErrorCode(IntEnum):
    """Codes of an error reply; :func:`fault_for` maps each to a typed error."""

    UNKNOWN_COMMAND = 0x0001
    BAD_REQUEST = 0x0002
    BUSY = 0x0003
    UNSUPPORTED_VERSION = 0x0004
    NO_SAMPLE = 0x0010
    WHITE_REFERENCE_DUE = 0x0011
    WHITE_REFERENCE_FAILED = 0x0012
    SENSOR_SATURATED = 0x0013
    SCIO_DISCONNECTED = 0x0020
    BATTERY_LOW = 0x0021
    INTERNAL = 0x007F


# What a person reads for each code (the device's own text is appended).
_ERROR_TEXT: dict[int, str] = {
    ErrorCode.UNKNOWN_COMMAND: "the bridge does not know this command (firmware too old?)",
    ErrorCode.BAD_REQUEST: "the bridge could not parse the request",
    ErrorCode.BUSY: "the bridge's command queue is full",
    ErrorCode.UNSUPPORTED_VERSION: f"the bridge does not speak protocol version {PROTOCOL_VERSION}",
    ErrorCode.NO_SAMPLE: "no sample against the sensor (too little light came back)",
    ErrorCode.WHITE_REFERENCE_DUE: "a white reference is due before the next scan",
    ErrorCode.WHITE_REFERENCE_FAILED: "the white reference failed (is the cap on the sensor?)",
    ErrorCode.SENSOR_SATURATED: "the sensor saturated (ambient light leaking in?)",
    ErrorCode.SCIO_DISCONNECTED: "the bridge lost its link to the SCiO",
    ErrorCode.BATTERY_LOW: "the SCiO's battery is too low to scan",
    ErrorCode.INTERNAL: "the bridge hit an internal error",
}
_SCAN_FAILURES = {
    ErrorCode.NO_SAMPLE,
    ErrorCode.WHITE_REFERENCE_DUE,
    ErrorCode.SENSOR_SATURATED,
}


@dataclass(frozen=True)
class Request:
    """A command from the host; ``target`` labels a scan in the bridge's log (may be empty)."""

    command: Command
    request_id: int
    target: str = ""


@dataclass(frozen=True)
class ScanReply:
    """A scan's values (float32 as sent) and the device flags."""

    request_id: int
    flags: DeviceFlags
    values: np.ndarray = field(repr=False)
    command: Command = Command.SCAN


@dataclass(frozen=True)
class WhiteReferenceReply:
    """The white reference was taken."""

    request_id: int
    flags: DeviceFlags
    command: Command = Command.WHITE_REFERENCE


@dataclass(frozen=True)
class StatusReply:
    """The device flags and the scans taken since the last white reference."""

    request_id: int
    flags: DeviceFlags
    scans_since_white_reference: int = 0
    command: Command = Command.STATUS


@dataclass(frozen=True)
class BatteryReply:
    """Battery charge in percent (None if unknown), millivolts (None if unknown), charging."""

    request_id: int
    percent: int | None
    millivolts: int | None = None
    charging: bool = False
    command: Command = Command.BATTERY


@dataclass(frozen=True)
class ErrorReply:
    """The bridge could not do ``command``: an :class:`ErrorCode` (or an unknown code) and text."""

    request_id: int
    command: int
    code: int
    text: str = ""


Reply = ScanReply | WhiteReferenceReply | StatusReply | BatteryReply | ErrorReply


def _check_id(request_id: int) -> None:
    if not 0 <= request_id <= 0xFFFF:
        raise ValueError(f"request ids are 16-bit, got {request_id}")


def _header(kind: int, request_id: int) -> bytes:
    _check_id(request_id)
    return _HEADER.pack(PROTOCOL_VERSION, kind, request_id)


def encode_request(request: Request) -> bytes:
    """The body of a request frame."""
    label = request.target.encode("utf-8")[:MAX_LABEL_BYTES]
    payload = label if request.command is Command.SCAN else b""
    return _header(int(request.command), request.request_id) + payload


def _split_header(body: bytes) -> tuple[int, int, bytes]:
    if len(body) < _HEADER.size:
        raise MalformedMessage(f"a message needs a {_HEADER.size}-byte header, got {len(body)}")
    version, kind, request_id = _HEADER.unpack_from(body)
    if version != PROTOCOL_VERSION:
        raise MalformedMessage(
            f"protocol version {version}, this host speaks version {PROTOCOL_VERSION}"
        )
    return kind, request_id, body[_HEADER.size :]


def decode_request(body: bytes) -> Request:
    """A request from a frame body (the bridge's side); MalformedMessage if it is not one."""
    kind, request_id, payload = _split_header(body)
    try:
        command = Command(kind)
    except ValueError:
        raise MalformedMessage(f"unknown command 0x{kind:02X}") from None
    if command is not Command.SCAN and payload:
        raise MalformedMessage(f"{command.name} takes no payload, got {len(payload)} bytes")
    if len(payload) > MAX_LABEL_BYTES:
        raise MalformedMessage(f"scan label of {len(payload)} bytes exceeds {MAX_LABEL_BYTES}")
    target = payload.decode("utf-8", errors="replace")
    return Request(command=command, request_id=request_id, target=target)


def encode_reply(reply: Reply) -> bytes:
    """The body of a reply frame."""
    if isinstance(reply, ErrorReply):
        text = reply.text.encode("utf-8")[:MAX_ERROR_TEXT_BYTES]
        return (
            _header(ERROR_KIND, reply.request_id)
            + _ERROR_HEAD.pack(reply.command, reply.code)
            + text
        )
    head = _header(int(reply.command) | REPLY_BIT, reply.request_id)
    if isinstance(reply, ScanReply):
        values = np.asarray(reply.values, dtype="<f4").ravel()
        return head + _SCAN_HEAD.pack(int(reply.flags), values.size) + values.tobytes()
    if isinstance(reply, WhiteReferenceReply):
        return head + bytes([int(reply.flags)])
    if isinstance(reply, StatusReply):
        return head + _STATUS.pack(int(reply.flags), reply.scans_since_white_reference)
    percent = 0xFF if reply.percent is None else reply.percent
    return head + _BATTERY.pack(percent, reply.millivolts or 0, int(reply.charging))


def _exact(payload: bytes, size: int, what: str) -> bytes:
    if len(payload) != size:
        raise MalformedMessage(f"{what} payload must be {size} bytes, got {len(payload)}")
    return payload


def decode_reply(body: bytes) -> Reply:
    """A reply from a frame body (the host's side); MalformedMessage if it is not one."""
    kind, request_id, payload = _split_header(body)
    if kind == ERROR_KIND:
        if len(payload) < _ERROR_HEAD.size:
            raise MalformedMessage(f"error reply payload of {len(payload)} bytes is too short")
        command, code = _ERROR_HEAD.unpack_from(payload)
        text = payload[_ERROR_HEAD.size :].decode("utf-8", errors="replace")
        return ErrorReply(request_id=request_id, command=command, code=code, text=text)
    if not kind & REPLY_BIT:
        raise EchoedRequest(f"kind 0x{kind:02X} is a request, not a reply")
    try:
        command = Command(kind & ~REPLY_BIT)
    except ValueError:
        raise MalformedMessage(f"reply to unknown command 0x{kind & ~REPLY_BIT:02X}") from None
    if command is Command.SCAN:
        return _decode_scan(request_id, payload)
    if command is Command.WHITE_REFERENCE:
        flags = _exact(payload, 1, "white reference reply")[0]
        return WhiteReferenceReply(request_id=request_id, flags=DeviceFlags(flags))
    if command is Command.STATUS:
        flags, scans = _STATUS.unpack(_exact(payload, _STATUS.size, "status reply"))
        return StatusReply(
            request_id=request_id, flags=DeviceFlags(flags), scans_since_white_reference=scans
        )
    percent, millivolts, charging = _BATTERY.unpack(_exact(payload, _BATTERY.size, "battery reply"))
    if percent != 0xFF and percent > 100:
        raise MalformedMessage(f"battery reply says {percent} %")
    return BatteryReply(
        request_id=request_id,
        percent=None if percent == 0xFF else percent,
        millivolts=millivolts or None,
        charging=bool(charging),
    )


def _decode_scan(request_id: int, payload: bytes) -> ScanReply:
    if len(payload) < _SCAN_HEAD.size:
        raise MalformedMessage(f"scan reply payload of {len(payload)} bytes is too short")
    flags, count = _SCAN_HEAD.unpack_from(payload)
    data = payload[_SCAN_HEAD.size :]
    if len(data) != 4 * count:
        raise MalformedMessage(
            f"scan reply announces {count} values ({4 * count} bytes) but carries {len(data)} bytes"
        )
    values = np.frombuffer(data, dtype="<f4").copy()
    return ScanReply(request_id=request_id, flags=DeviceFlags(flags), values=values)


def check_spectrum(
    values: np.ndarray,
    *,
    target: str,
    device: str = "scio",
    reflectance_range: tuple[float, float] = REFLECTANCE_RANGE,
) -> np.ndarray:
    """``values`` as a (331,) float64 spectrum, or ScanFailed saying what is wrong with it."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size != SPECTRUM_LENGTH:
        raise ScanFailed(
            target=target,
            device=device,
            detail=f"the device sent {values.size} values, expected {SPECTRUM_LENGTH} "
            "(740-1070 nm), so the bridge may be set up for another sensor",
        )
    bad = ~np.isfinite(values)
    if bad.any():
        where = ", ".join(f"{WAVELENGTHS_NM[i]:.0f} nm" for i in np.flatnonzero(bad)[:5])
        raise ScanFailed(
            target=target,
            device=device,
            detail=f"{int(bad.sum())} of {SPECTRUM_LENGTH} values are NaN or infinite (at {where})",
        )
    low, high = reflectance_range
    outside = (values < low) | (values > high)
    if outside.any():
        first = int(np.flatnonzero(outside)[0])
        raise ScanFailed(
            target=target,
            device=device,
            detail=f"{int(outside.sum())} reflectance values lie outside [{low:g}, {high:g}] "
            f"(e.g. {values[first]:.4g} at {WAVELENGTHS_NM[first]:.0f} nm)",
        )
    return values


def error_name(code: int) -> str:
    """The code's name ("NO_SAMPLE") or its hex value for codes this version does not know."""
    try:
        return ErrorCode(code).name
    except ValueError:
        return f"0x{code:04X}"


def fault_for(
    reply: ErrorReply, *, device: str, operation: str, target: str | None = None
) -> DeviceFault:
    """The typed error an error reply stands for.

    Scan failures (no sample, white reference due, saturation) on a scan are
    :class:`ScanFailed`; a lost link to the SCiO is :class:`DeviceUnavailable`; every
    other code, known or not, is :class:`DeviceError` carrying the code's name.
    """
    meaning = _ERROR_TEXT.get(reply.code, "an error this host does not know")
    detail = f"{meaning}; the bridge says: {reply.text}" if reply.text else meaning
    if target is not None and reply.code in _SCAN_FAILURES:
        return ScanFailed(target=target, device=device, detail=detail)
    if reply.code == ErrorCode.SCIO_DISCONNECTED:
        return DeviceUnavailable(device=device, operation=operation, detail=detail)
    return DeviceError(
        device=device, operation=operation, detail=detail, code=error_name(reply.code)
    )
