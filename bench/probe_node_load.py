"""A device node under a burst of queries: its threads and memory before, during and after.

Run: ``python bench/probe_node_load.py [--queries 400] [--delay 0.3] [--points N]``. A device
node serving a mock arm (each command takes ``--delay`` seconds) runs in a child process
on a free loopback port; this process connects as the executive does (holding the node's
lease) and sends ``--queries`` commands at once, then waits for every answer: ``move_home``,
or with ``--points N`` a ``pick`` of an object of N points (24 bytes each on the wire). The child's
threads and resident memory (``/proc/<pid>/status``) are read before the burst, sampled
every 5 ms during it (the peak), once every answer has arrived, and again ``--idle``
seconds later (the node's idle workers exit after 2 s). Prints how the answers went:
served, or refused ``busy`` by the node's bounded worker pool (docs/protocol.md §5).

Figures for the record only: nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

from drivers.arm.mock import MockArm
from drivers.arm.protocol import ObjectRef
from drivers.arm.zenoh import ZenohArm
from drivers.errors import MacgyverError
from drivers.zenoh_common.node import DeviceNode
from drivers.zenoh_common.options import ZenohOptions
from drivers.zenoh_common.session import open_session

ROBOT = "bench"


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port free right now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def serve(endpoint: str, delay: float) -> DeviceNode:
    """Serve a mock arm whose move_home takes ``delay`` seconds."""
    session = open_session(ZenohOptions(listen=(endpoint,), robot=ROBOT))
    arm = MockArm(delays={"move_home": delay, "pick": delay})
    return DeviceNode(session, arm, robot=ROBOT).start()


def usage(pid: int) -> tuple[int, float]:
    """Threads and resident memory (MB) of process ``pid``."""
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        fields[key] = value.split()
    return int(fields["Threads"][0]), int(fields["VmRSS"][0]) / 1024


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=400, help="commands sent at once")
    parser.add_argument("--delay", type=float, default=0.3, help="seconds each one takes")
    parser.add_argument("--idle", type=float, default=3.0, help="seconds to wait afterwards")
    parser.add_argument(
        "--points", type=int, default=0, help="send picks of an object of N points instead"
    )
    parser.add_argument("--serve", metavar="EP", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(args.serve, args.delay)
        print("serving", flush=True)
        threading.Event().wait()
        return 0

    endpoint = free_endpoint()
    child = subprocess.Popen(
        [sys.executable, __file__, "--serve", endpoint, "--delay", str(args.delay)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    if child.stdout.readline().strip() != "serving":
        raise SystemExit("the device node did not start")
    session = open_session(ZenohOptions(connect=(endpoint,), robot=ROBOT))
    arm = ZenohArm(session, robot=ROBOT, timeouts={"move_home": 60.0})
    try:
        arm.connect()
        before = usage(child.pid)
        began = time.monotonic()
        if args.points:
            points = np.random.default_rng(0).normal(size=(args.points, 3))
            target = ObjectRef(name="stick", centroid=(0.4, 0.0, 0.02), points=points)
            jobs = [arm.pick(target=target) for _ in range(args.queries)]
        else:
            jobs = [arm.move_home() for _ in range(args.queries)]
        peak = before
        while not all(job.done() for job in jobs):
            now = usage(child.pid)
            peak = (max(peak[0], now[0]), max(peak[1], now[1]))
            time.sleep(0.005)
        took = time.monotonic() - began
        answered = usage(child.pid)
        time.sleep(args.idle)
        idle = usage(child.pid)
        outcomes: Counter[str] = Counter()
        for job in jobs:
            try:
                job.result()
                outcomes["served"] += 1
            except MacgyverError as error:
                outcomes[str(getattr(error, "code", None) or type(error).__name__)] += 1
        what = f"pick of {args.points} points" if args.points else "move_home"
        print(
            f"device node in a child process, zenoh {endpoint}: {args.queries} {what} at once "
            f"({args.delay} s each), all answered in {took:.2f} s: "
            + ", ".join(f"{count} {what}" for what, count in sorted(outcomes.items()))
        )
        print(f"{'':22s} {'threads':>8s} {'RSS MB':>8s}")
        for label, (threads, rss) in (
            ("before the burst", before),
            ("peak during it", peak),
            ("every answer in", answered),
            (f"{args.idle:.0f} s later", idle),
        ):
            print(f"{label:22s} {threads:8d} {rss:8.1f}")
    finally:
        arm.close()
        session.close()
        child.kill()
        child.wait(timeout=5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
