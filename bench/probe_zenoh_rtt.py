"""Latency of the zenoh device protocol: one command round trip, one spectrum, one frame.

Run: ``python bench/probe_zenoh_rtt.py [--repeats 100] [--same-process]``. A device node serving
mock devices (no delays) runs in a child process listening on a free loopback port; this
process connects as the executive does and times, from the call to the job being done:

- a command round trip: the arm's ``move_home`` (a query, the node runs the mock's job,
  the reply);
- a spectrum transfer: a SCiO ``scan`` (331 float64 values in a bulk reply, checked);
- a camera frame: a 640x480 ``capture`` (float32 depth, uint8 RGB, int32 labels: 3.1 MB).

Prints the median, 10th and 90th percentiles over the repeats (after a few warm-ups).
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from drivers.arm.mock import MockArm
from drivers.arm.protocol import ObjectRef
from drivers.arm.zenoh import ZenohArm
from drivers.camera.mock import MockCamera
from drivers.camera.protocol import CameraFrame
from drivers.camera.zenoh import ZenohCamera
from drivers.scio.mock import MockScio
from drivers.scio.zenoh import ZenohScio
from drivers.zenoh_common.link import RemoteJob
from drivers.zenoh_common.node import DeviceNode
from drivers.zenoh_common.options import ZenohOptions
from drivers.zenoh_common.session import open_session
from scorers.rgbd import CameraIntrinsics, RGBDFrame

ROBOT = "bench"
WARMUP = 5


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port free right now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def demo_frame(height: int = 480, width: int = 640) -> CameraFrame:
    """A VGA frame with depth, colour and labels."""
    rng = np.random.default_rng(0)
    rgbd = RGBDFrame(
        depth=rng.uniform(0.5, 1.5, size=(height, width)),
        intrinsics=CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5),
        camera_to_world=np.eye(4),
        rgb=rng.integers(0, 255, size=(height, width, 3), dtype=np.uint8),
    )
    labels = np.full((height, width), -1, dtype=np.int32)
    labels[100:200, 100:300] = 3
    return CameraFrame(rgbd=rgbd, labels=labels, label_names={3: "cup"}, timestamp=time.time())


def serve(endpoint: str) -> list[DeviceNode]:
    """Serve a mock arm, SCiO and camera on ``endpoint`` (returns the nodes)."""
    session = open_session(ZenohOptions(listen=(endpoint,), robot=ROBOT))
    spectrum = np.linspace(0.1, 0.9, 331)
    devices = (MockArm(), MockScio(spectra={"cup": spectrum}), MockCamera(frame=demo_frame()))
    return [DeviceNode(session, device, robot=ROBOT).start() for device in devices]


def timed(start: Callable[[], RemoteJob], repeats: int) -> list[float]:
    """Seconds from the call to the job being done, per repeat (after warm-ups)."""
    times = []
    for index in range(WARMUP + repeats):
        began = time.perf_counter()
        job = start()
        if not job.wait(10.0):
            raise SystemExit(f"{job.description} did not finish within 10 s")
        elapsed = time.perf_counter() - began
        job.result()
        if index >= WARMUP:
            times.append(elapsed)
    return times


def report(label: str, times: list[float]) -> None:
    """Print the median and the 10th/90th percentiles in milliseconds."""
    deciles = statistics.quantiles(times, n=10)
    print(
        f"{label:34s} median {statistics.median(times) * 1e3:7.2f} ms   "
        f"p10 {deciles[0] * 1e3:7.2f} ms   p90 {deciles[-1] * 1e3:7.2f} ms   (n={len(times)})"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument(
        "--same-process", action="store_true", help="run the node in this process (two sessions)"
    )
    parser.add_argument("--serve", metavar="EP", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(args.serve)
        print("serving", flush=True)
        threading.Event().wait()
        return 0

    endpoint = free_endpoint()
    child = None
    if args.same_process:
        serve(endpoint)
    else:
        child = subprocess.Popen(
            [sys.executable, __file__, "--serve", endpoint], stdout=subprocess.PIPE, text=True
        )
        assert child.stdout is not None
        if child.stdout.readline().strip() != "serving":
            raise SystemExit("the device node did not start")
    session = open_session(ZenohOptions(connect=(endpoint,), robot=ROBOT))
    arm = ZenohArm(session, robot=ROBOT)
    scio = ZenohScio(session, robot=ROBOT)
    camera = ZenohCamera(session, robot=ROBOT)
    try:
        for device in (arm, scio, camera):
            device.connect()
        where = "same process" if args.same_process else "node in a child process"
        print(f"zenoh {endpoint} ({where}); {args.repeats} repeats after {WARMUP} warm-ups")
        report("command round trip (arm move_home)", timed(arm.move_home, args.repeats))
        cup = ObjectRef(name="cup")
        report(
            "spectrum transfer (scio scan, 2.6 kB)",
            timed(lambda: scio.scan(target=cup), args.repeats),
        )
        repeats = max(10, args.repeats // 5)
        report("camera frame (640x480 capture, 3.1 MB)", timed(camera.capture, repeats))
    finally:
        for device in (arm, scio, camera):
            device.close()
        session.close()
        if child is not None:
            child.kill()
            child.wait(timeout=5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
