"""Frames of the serial SCiO bridge: COBS with a CRC-16/CCITT-FALSE, delimited by 0x00.

One frame on the wire (``docs/protocol-serial.md`` section 2)::

    0x00 | COBS(body || CRC16(body) big-endian) | 0x00

COBS (consistent overhead byte stuffing) removes every 0x00 from the encoded bytes,
so 0x00 marks frame boundaries and nothing else: after garbage or a lost byte the
reader is back in step at the next 0x00, losing at most the frame it was in. A sender
writes a 0x00 *before* each frame as well, so noise on an idle line is cut off before
the frame starts; empty frames (two 0x00 in a row) are ignored.

:func:`encode_frame` and :func:`decode_frame` are pure; :class:`FrameReader` takes
byte chunks as they arrive and returns only bodies whose CRC is right.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass

#: The frame delimiter; never appears inside an encoded frame.
DELIMITER = b"\x00"
#: Largest frame body (header + payload) either side may send; a scan reply is 1331 bytes.
MAX_BODY = 2048
#: Bytes of CRC after the body.
CRC_BYTES = 2
_COBS_BLOCK = 254


class FrameError(ValueError):
    """Bytes that are not one well-formed frame (bad COBS, too short, CRC mismatch)."""


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data``: poly 0x1021, init 0xFFFF, no reflection, xorout 0.

    ``binascii.crc_hqx`` is this CRC (MSB-first, poly 0x1021) with the initial value
    passed in; the check value of ``b"123456789"`` is 0x29B1.
    """
    return binascii.crc_hqx(data, 0xFFFF)


def max_encoded_length(body_length: int) -> int:
    """Longest COBS encoding of a body of ``body_length`` bytes plus its CRC, delimiters excluded."""
    raw = body_length + CRC_BYTES
    return raw + raw // _COBS_BLOCK + 1


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data``: the result holds no 0x00 and is at most len/254 + 1 bytes longer."""
    out = bytearray()
    for block in data.split(DELIMITER):
        # Each block but the last was followed by a zero, which the code byte implies.
        while len(block) >= _COBS_BLOCK:
            out.append(0xFF)
            out += block[:_COBS_BLOCK]
            block = block[_COBS_BLOCK:]
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(encoded: bytes) -> bytes:
    """Undo :func:`cobs_encode`; FrameError if ``encoded`` holds a 0x00 or is truncated."""
    out = bytearray()
    index = 0
    length = len(encoded)
    while index < length:
        code = encoded[index]
        if code == 0:
            raise FrameError(f"COBS data holds a 0x00 at byte {index}")
        end = index + code
        if end > length:
            raise FrameError(
                f"COBS block at byte {index} claims {code - 1} bytes, only {length - index - 1} left"
            )
        block = encoded[index + 1 : end]
        if 0 in block:
            raise FrameError(f"COBS data holds a 0x00 in the block at byte {index}")
        out += block
        index = end
        if code < 0xFF and index < length:
            out.append(0)
    return bytes(out)


def encode_frame(body: bytes) -> bytes:
    """The bytes to write for one frame carrying ``body`` (with both delimiters)."""
    if not 1 <= len(body) <= MAX_BODY:
        raise FrameError(f"a frame body must hold 1..{MAX_BODY} bytes, got {len(body)}")
    checked = body + crc16_ccitt_false(body).to_bytes(CRC_BYTES, "big")
    return DELIMITER + cobs_encode(checked) + DELIMITER


def decode_frame(encoded: bytes) -> bytes:
    """The body of one encoded frame (delimiters optional); FrameError if it is not valid."""
    raw = cobs_decode(encoded.strip(DELIMITER))
    if len(raw) < CRC_BYTES + 1:
        raise FrameError(f"a frame needs a body and a CRC, got {len(raw)} bytes")
    body, crc = raw[:-CRC_BYTES], int.from_bytes(raw[-CRC_BYTES:], "big")
    expected = crc16_ccitt_false(body)
    if crc != expected:
        raise FrameError(f"CRC mismatch: frame says 0x{crc:04X}, body gives 0x{expected:04X}")
    if len(body) > MAX_BODY:
        raise FrameError(f"frame body of {len(body)} bytes exceeds {MAX_BODY}")
    return body


@dataclass
class ReaderStats:
    """What a :class:`FrameReader` has seen: good frames and each kind of rejection."""

    frames: int = 0
    bad_crc: int = 0
    bad_cobs: int = 0
    too_short: int = 0
    oversized: int = 0
    discarded_bytes: int = 0

    @property
    def rejected(self) -> int:
        """Frames (or runs of bytes between delimiters) thrown away."""
        return self.bad_crc + self.bad_cobs + self.too_short + self.oversized


class FrameReader:
    """Turns a byte stream, in chunks of any size, into CRC-valid frame bodies.

    Bytes are gathered until a 0x00; the run before it is decoded and checked, and
    yielded only if its CRC matches. A run longer than any valid frame is dropped as
    soon as it is too long (so garbage without delimiters cannot grow memory) and the
    reader skips to the next 0x00. Rejections are counted in :attr:`stats`.
    """

    def __init__(self, *, max_body: int = MAX_BODY) -> None:
        self._max_encoded = max_encoded_length(max_body)
        self._max_body = max_body
        self._pending = bytearray()
        self._skipping = False
        self.stats = ReaderStats()

    @property
    def pending(self) -> int:
        """Bytes held back waiting for a delimiter."""
        return len(self._pending)

    def feed(self, data: bytes) -> list[bytes]:
        """Take the next chunk of the stream; the bodies of the frames it completed."""
        bodies: list[bytes] = []
        pieces = bytes(data).split(DELIMITER)
        for position, piece in enumerate(pieces):
            self._gather(piece)
            if position < len(pieces) - 1:  # a delimiter followed this piece
                body = self._close_run()
                if body is not None:
                    bodies.append(body)
        return bodies

    def reset(self) -> None:
        """Forget a partial frame (after the port was reopened)."""
        self.stats.discarded_bytes += len(self._pending)
        self._pending.clear()
        self._skipping = False

    def _gather(self, piece: bytes) -> None:
        if self._skipping:
            self.stats.discarded_bytes += len(piece)
            return
        self._pending += piece
        if len(self._pending) > self._max_encoded:
            self.stats.oversized += 1
            self.stats.discarded_bytes += len(self._pending)
            self._pending.clear()
            self._skipping = True

    def _close_run(self) -> bytes | None:
        if self._skipping:
            self._skipping = False
            return None
        run = bytes(self._pending)
        self._pending.clear()
        if not run:
            return None  # back-to-back delimiters: an empty frame, ignored
        try:
            raw = cobs_decode(run)
        except FrameError:
            self._reject("bad_cobs", len(run))
            return None
        if len(raw) < CRC_BYTES + 1 or len(raw) - CRC_BYTES > self._max_body:
            self._reject("too_short" if len(raw) < CRC_BYTES + 1 else "oversized", len(run))
            return None
        body = raw[:-CRC_BYTES]
        if int.from_bytes(raw[-CRC_BYTES:], "big") != crc16_ccitt_false(body):
            self._reject("bad_crc", len(run))
            return None
        self.stats.frames += 1
        return body

    def _reject(self, reason: str, length: int) -> None:
        setattr(self.stats, reason, getattr(self.stats, reason) + 1)
        self.stats.discarded_bytes += length
