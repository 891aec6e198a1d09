"""Latency of one SCiO spectrum transfer over the serial bridge protocol, on a pty.

A fake bridge (drivers.scio.fake_device) serves real spectra from ../shared/data on a
pseudo-terminal; the serial driver scans through it. Prints the median and spread of
the time from ``scan()`` to the checked 331-value reading (the job's thread joined) (the fake device answers at
once, so this is the protocol's and the driver's own cost: framing, CRC, the pty, the
job thread), the same for a status round trip, and the frame sizes.

    python bench/probe_serial_scio.py [--scans 50]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from functools import partial

from drivers.arm.protocol import ObjectRef
from drivers.jobs import ThreadJob, wait
from drivers.scio.fake_device import FakeScioDevice
from drivers.scio.framing import encode_frame
from drivers.scio.serial import SerialScio
from drivers.scio.serial_protocol import (
    Command,
    DeviceFlags,
    Request,
    ScanReply,
    encode_reply,
    encode_request,
)
from scorers.io.datadir import require_data


def _summary(label: str, seconds: list[float]) -> str:
    ms = sorted(s * 1000 for s in seconds)
    p90 = ms[int(0.9 * (len(ms) - 1))]
    return (
        f"{label}: median {statistics.median(ms):.2f} ms, p90 {p90:.2f} ms, "
        f"min {ms[0]:.2f} ms, max {ms[-1]:.2f} ms over {len(ms)}"
    )


def _timed(start: Callable[[], ThreadJob]) -> float:
    """Seconds from starting a job until its thread ends (joined, not polled); raises its error."""
    begin = time.perf_counter()
    job = start()
    job.join(10.0)
    seconds = time.perf_counter() - begin
    job.result()
    return seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=50, help="scans to time (default 50)")
    args = parser.parse_args()
    csv = require_data("scio/everyday_objects.csv")
    with FakeScioDevice.from_export(csv) as device:
        scio = SerialScio(port=device.port)
        scio.connect()
        names = device.objects
        scans, statuses, polled = [], [], []
        for index in range(args.scans):
            target = ObjectRef(name=names[index % len(names)])
            scans.append(_timed(partial(scio.scan, target=target)))
            statuses.append(_timed(scio.refresh_status))  # a STATUS and a BATTERY round trip
            begin = time.perf_counter()
            wait(scio.scan(target=target), timeout=10.0)  # as a tree sees it, polling
            polled.append(time.perf_counter() - begin)
        scio.close()
        served = next(s for s in reversed(device.served) if s.values is not None)
        reply = ScanReply(served.request.request_id, DeviceFlags.SCIO_LINKED, served.values)
        reply_bytes = len(encode_frame(encode_reply(reply)))
    request_bytes = len(encode_frame(encode_request(Request(Command.SCAN, 1, "styrofoam_cup"))))
    print(f"serial SCiO bridge over a pty ({device.port}), fake device answering at once")
    print(_summary("spectrum transfer (scan job, 331 float32)", scans))
    print(_summary("status + battery (two round trips)", statuses))
    print(_summary("scan as seen by a 5 ms poller (drivers.jobs.wait)", polled))
    print(f"frames: scan request {request_bytes} B, scan reply {reply_bytes} B on the wire")
    wire = reply_bytes * 10 / 115200 * 1000
    print(f"at 115200 baud 8N1 the scan reply alone would take {wire:.0f} ms on a real UART")
    print(f"link stats: {scio.stats}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
