"""A fake SCiO bridge on a pseudo-terminal, for hardware-in-the-loop tests and benchmarks.

It speaks the serial bridge protocol (``docs/protocol-serial.md``) on the master side
of a pty from :func:`os.openpty`; a driver opens :attr:`FakeScioDevice.port` (the
slave, ``/dev/pts/N``) exactly as it would open a real bridge. Scans serve real
spectra: a scan request's target label picks the object, whose spectra come from a
SCiO Lab export read by :func:`scorers.io.scio.read_scio_csv` (the first scan of each
object unless told otherwise). An unknown label answers ``NO_SAMPLE``, as a real
sensor held against nothing would.

Faults are scripted per command and consumed in order::

    with FakeScioDevice.from_export(path) as device:
        device.inject(Fault.LATE_REPLY, seconds=0.8)        # the next scan answers late
        device.inject(Fault.CORRUPT_FRAME, times=2)          # then two garbled replies
        device.inject(Fault.DEVICE_ERROR, code=ErrorCode.SENSOR_SATURATED)

The device runs on one thread and handles one request at a time, like a small
microcontroller bridge; :meth:`FakeScioDevice.stop` ends it and closes both ends.
"""

from __future__ import annotations

import contextlib
import os
import random
import select
import threading
import time
import tty
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path

import numpy as np

from drivers.scio.framing import FrameReader, cobs_encode, crc16_ccitt_false, encode_frame
from drivers.scio.protocol import SPECTRUM_LENGTH
from drivers.scio.serial_protocol import (
    BatteryReply,
    Command,
    DeviceFlags,
    ErrorCode,
    ErrorReply,
    MalformedMessage,
    Reply,
    Request,
    ScanReply,
    StatusReply,
    WhiteReferenceReply,
    decode_request,
    encode_reply,
)
from scorers.io.scio import read_scio_csv

_POLL = 0.02
_WRITE_BOUND = 2.0  # seconds a reply may wait for room in the pty before it is dropped


class Fault(str, Enum):
    """What the fake device can do wrong with the reply to one request."""

    NO_REPLY = "no_reply"  # swallow the request
    LATE_REPLY = "late_reply"  # answer after ``seconds``
    CORRUPT_FRAME = "corrupt_frame"  # flip one bit of the encoded frame
    BAD_CRC = "bad_crc"  # a well-formed frame whose CRC is wrong
    GARBAGE = "garbage"  # random bytes (zeros included) before and after the reply
    NAN_SPECTRUM = "nan_spectrum"  # some values NaN
    OUT_OF_RANGE = "out_of_range"  # reflectance far above 1
    WRONG_COUNT = "wrong_count"  # 330 values instead of 331
    DEVICE_ERROR = "device_error"  # an error reply with ``code``


@dataclass(frozen=True)
class Injected:
    """One scripted fault: ``times`` replies (None: every one) to ``command`` (on ``target``)."""

    fault: Fault
    command: Command
    times: int | None
    seconds: float
    code: int
    target: str | None = None

    def applies_to(self, request: Request) -> bool:
        """True if this fault is for ``request``'s command (and target, if it names one)."""
        return self.command is request.command and self.target in (None, request.target)


@dataclass(frozen=True)
class Served:
    """A request the device received and what it did: the fault applied, the values sent."""

    request: Request
    fault: Fault | None
    values: np.ndarray | None = None
    received_at: float = 0.0


class FakeScioDevice:
    """A SCiO bridge on a pty, serving the given spectra with scripted faults."""

    def __init__(
        self,
        spectra: Mapping[str, np.ndarray],
        *,
        scan_seconds: float = 0.0,
        white_reference_due: bool = False,
        battery_percent: int | None = 87,
        seed: int = 0,
    ) -> None:
        self._spectra = {
            name: np.asarray(values, dtype=np.float64).ravel() for name, values in spectra.items()
        }
        self._scan_seconds = scan_seconds
        self._flags = DeviceFlags.SCIO_LINKED
        if white_reference_due:
            self._flags |= DeviceFlags.WHITE_REFERENCE_DUE
        self._battery = battery_percent
        self._random = random.Random(seed)
        self._faults: deque[Injected] = deque()
        self._faults_lock = threading.Lock()
        self._scans_since_white = 0
        self._reader = FrameReader()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: bytes pass untouched
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self.served: list[Served] = []

    @classmethod
    def from_export(cls, path: str | os.PathLike[str], **options) -> FakeScioDevice:
        """A device serving the first scan of every object in a SCiO Lab export."""
        export = read_scio_csv(Path(path))
        spectra = {name: scans[0].spectrum for name, scans in export.by_object().items()}
        return cls(spectra, **options)

    @property
    def objects(self) -> list[str]:
        """The target labels it has a spectrum for."""
        return sorted(self._spectra)

    def spectrum(self, name: str) -> np.ndarray:
        """The spectrum served for ``name`` (float64, before the float32 of the wire)."""
        return self._spectra[name].copy()

    def inject(
        self,
        fault: Fault,
        *,
        command: Command = Command.SCAN,
        times: int | None = 1,
        seconds: float = 1.0,
        code: int = ErrorCode.NO_SAMPLE,
        target: str | None = None,
    ) -> None:
        """Script ``fault`` for the next ``times`` requests of ``command`` (None: all of them).

        ``seconds`` is the delay of a late reply, ``code`` the code of a device error;
        ``target`` limits a scan fault to scans of that object.
        """
        if times is not None and times < 1:
            raise ValueError(f"times must be >= 1 or None, got {times}")
        with self._faults_lock:
            self._faults.append(Injected(fault, command, times, seconds, int(code), target))

    def clear_faults(self) -> None:
        """Drop every scripted fault."""
        with self._faults_lock:
            self._faults.clear()

    def requests(self, command: Command | None = None) -> list[Request]:
        """The requests received so far (of one command, if given)."""
        return [s.request for s in self.served if command is None or s.request.command is command]

    # -- running ------------------------------------------------------------------

    def start(self) -> FakeScioDevice:
        """Serve on a daemon thread; returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name="fake-scio", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the pty (a driver reading it then sees the port fail)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):  # already closed
                os.close(fd)
        self._master = self._slave = -1

    def __enter__(self) -> FakeScioDevice:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _serve(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self._master], [], [], _POLL)
            if not readable:
                continue
            try:
                chunk = os.read(self._master, 4096)
            except BlockingIOError:
                continue
            except OSError:
                return  # the pty was closed under us
            for body in self._reader.feed(chunk):
                self._handle(body)

    def _handle(self, body: bytes) -> None:
        try:
            request = decode_request(body)
        except MalformedMessage as error:
            if len(body) >= 4:  # a readable header: say what was wrong
                request_id = int.from_bytes(body[2:4], "little")
                reply = ErrorReply(request_id, body[1], ErrorCode.BAD_REQUEST, str(error))
                self._write(encode_frame(encode_reply(reply)))
            return
        injected = self._take_fault(request)
        fault = injected.fault if injected else None
        reply = self._answer(request, injected)
        values = reply.values if isinstance(reply, ScanReply) else None
        self.served.append(Served(request, fault, values, time.monotonic()))
        if fault is Fault.NO_REPLY:
            return
        if fault is Fault.LATE_REPLY and self._stop.wait(injected.seconds):
            return
        if (
            request.command is Command.SCAN
            and self._scan_seconds
            and self._stop.wait(self._scan_seconds)
        ):
            return
        self._write(self._frame(reply, fault))

    def _take_fault(self, request: Request) -> Injected | None:
        with self._faults_lock:
            for index, injected in enumerate(self._faults):
                if not injected.applies_to(request):
                    continue
                if injected.times is not None:
                    if injected.times <= 1:
                        del self._faults[index]
                    else:
                        self._faults[index] = replace(injected, times=injected.times - 1)
                return injected
        return None

    def _answer(self, request: Request, injected: Injected | None) -> Reply:
        if injected is not None and injected.fault is Fault.DEVICE_ERROR:
            return ErrorReply(request.request_id, request.command, injected.code, "scripted fault")
        if request.command is Command.STATUS:
            return StatusReply(request.request_id, self._flags, self._scans_since_white)
        if request.command is Command.BATTERY:
            return BatteryReply(request.request_id, self._battery, 3900, charging=False)
        if request.command is Command.WHITE_REFERENCE:
            self._flags &= ~DeviceFlags.WHITE_REFERENCE_DUE
            self._scans_since_white = 0
            return WhiteReferenceReply(request.request_id, self._flags)
        return self._scan(request, injected.fault if injected else None)

    def _scan(self, request: Request, fault: Fault | None) -> Reply:
        if self._flags & DeviceFlags.WHITE_REFERENCE_DUE:
            return ErrorReply(
                request.request_id, Command.SCAN, ErrorCode.WHITE_REFERENCE_DUE, "calibrate first"
            )
        if request.target not in self._spectra:
            return ErrorReply(
                request.request_id,
                Command.SCAN,
                ErrorCode.NO_SAMPLE,
                f"no spectrum for {request.target!r}",
            )
        values = self._spectra[request.target].astype(np.float32)
        if fault is Fault.NAN_SPECTRUM:
            values[[10, 100, 200]] = np.nan
        elif fault is Fault.OUT_OF_RANGE:
            values[150:160] = 7.5
        elif fault is Fault.WRONG_COUNT:
            values = values[: SPECTRUM_LENGTH - 1]
        self._scans_since_white += 1
        return ScanReply(request.request_id, self._flags, values)

    def _frame(self, reply: Reply, fault: Fault | None) -> bytes:
        body = encode_reply(reply)
        frame = encode_frame(body)
        if fault is Fault.BAD_CRC:
            # Re-frame the body with a CRC that cannot match (the framing layer is bypassed).
            wrong = (crc16_ccitt_false(body) ^ 0x5A5A).to_bytes(2, "big")
            return b"\x00" + cobs_encode(body + wrong) + b"\x00"
        if fault is Fault.CORRUPT_FRAME:
            return self._flip_bit(frame)
        if fault is Fault.GARBAGE:
            return self._garbage() + frame + self._garbage()
        return frame

    def _flip_bit(self, frame: bytes) -> bytes:
        corrupted = bytearray(frame)
        while True:
            index = self._random.randrange(1, len(frame) - 1)
            flipped = corrupted[index] ^ (1 << self._random.randrange(8))
            if flipped:  # a 0x00 would split the frame rather than corrupt it
                corrupted[index] = flipped
                return bytes(corrupted)

    def _garbage(self) -> bytes:
        length = self._random.randrange(1, 64)
        noise = bytearray(self._random.randrange(256) for _ in range(length))
        noise[self._random.randrange(length)] = 0  # at least one delimiter in the noise
        return bytes(noise)

    def _write(self, data: bytes) -> None:
        deadline = time.monotonic() + _WRITE_BOUND
        view = memoryview(data)
        while view and not self._stop.is_set() and time.monotonic() < deadline:
            _, writable, _ = select.select([], [self._master], [], _POLL)
            if not writable:
                continue
            try:
                written = os.write(self._master, view)
            except BlockingIOError:
                continue
            except OSError:
                return
            view = view[written:]
