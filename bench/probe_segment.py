"""Benchmark: median time to segment one 640x480 RGB-D frame (target <= 300 ms).

The frame is the synthetic tabletop of tests/synthetic_frames.py (two boxes, two
cylinders and a bowl; 1.5 mm depth noise, 5 % missing pixels). Run with
``python bench/probe_segment.py [--runs N]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synthetic_frames import SyntheticCamera, render, tabletop_scene  # noqa: E402

from scorers.segmentation import segment_frame  # noqa: E402

TARGET_MS = 300.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="timed runs (default 10)")
    args = parser.parse_args()
    camera = SyntheticCamera(width=640, height=480)
    frame = render(tabletop_scene(), camera, seed=0).frame
    result = segment_frame(frame)  # warm-up (imports, caches)
    times = []
    for _ in range(args.runs):
        start = time.perf_counter()
        segment_frame(frame)
        times.append(1000 * (time.perf_counter() - start))
    median = statistics.median(times)
    valid = int((frame.depth > 0).sum())
    print(f"segmentation: 640x480 frame, {valid} valid pixels, {len(result.objects)} objects")
    print(
        f"segmentation: median {median:.1f} ms per frame over {args.runs} runs "
        f"(min {min(times):.1f}, max {max(times):.1f}; target <= {TARGET_MS:.0f} ms: "
        f"{'met' if median <= TARGET_MS else 'NOT met'})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
