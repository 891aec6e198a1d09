"""Time ESF per cloud over the 564 toolweb clouds (PCL 1.13's C++: about 13 ms here).

Run: ``python bench/probe_esf.py [--repeat N] [--limit N]``. Prints the median, mean and
90th percentile wall time per cloud, the CPU time (less sensitive to other jobs on
a shared machine), and the median time of each stage.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from scorers.errors import ConfigError
from scorers.esf import (
    _validated,
    descriptor,
    esf,
    line_tests,
    occupancy_grid,
    sample_triangles,
    to_grid,
)
from scorers.io.datadir import require_data
from scorers.io.ply import read_points


def _clouds(limit: int | None) -> list[np.ndarray]:
    toolweb = require_data("toolweb")
    files = sorted(Path(toolweb).rglob("*.ply"))[:limit]
    return [read_points(path) for path in files]


def _timed(function: Callable[[], object]) -> tuple[float, float]:
    """(wall, CPU) seconds of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    function()
    return time.perf_counter() - wall, time.process_time() - cpu


def _stage_times(points: np.ndarray, seed: int) -> dict[str, float]:
    """Wall seconds of each stage of one ESF."""
    times: dict[str, float] = {}

    def stage(name: str, function: Callable[[], object]) -> object:
        start = time.perf_counter()
        result = function()
        times[name] = time.perf_counter() - start
        return result

    cloud = stage("validate", lambda: _validated(points))
    grid_cloud = stage("centre+scale", lambda: to_grid(cloud))
    occupancy = stage("voxelise", lambda: occupancy_grid(grid_cloud))
    rng = np.random.default_rng(seed)
    triangles = stage("sample triples", lambda: sample_triangles(grid_cloud, rng))
    lines = stage("line tests", lambda: line_tests(grid_cloud, triangles, occupancy))
    stage("histograms", lambda: descriptor(triangles, lines))
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="passes over the clouds")
    parser.add_argument("--limit", type=int, default=None, help="only the first N clouds")
    args = parser.parse_args()
    clouds = _clouds(args.limit)
    for points in clouds[:5]:
        esf(points, seed=0)  # warm-up: imports, caches of the line tables
    walls, cpus = [], []
    stages: dict[str, list[float]] = {}
    for repeat in range(args.repeat):
        for index, points in enumerate(clouds):
            wall, cpu = _timed(lambda points=points, seed=index + repeat: esf(points, seed=seed))
            walls.append(wall)
            cpus.append(cpu)
        for index, points in enumerate(clouds[::10]):
            for name, seconds in _stage_times(points, index).items():
                stages.setdefault(name, []).append(seconds)
    wall_ms, cpu_ms = np.array(walls) * 1e3, np.array(cpus) * 1e3
    print(f"ESF over {len(clouds)} toolweb clouds x {args.repeat} (PCL 1.13 C++: ~13 ms/cloud)")
    print(
        f"  wall ms per cloud: median {np.median(wall_ms):.2f}  mean {wall_ms.mean():.2f}  "
        f"p90 {np.percentile(wall_ms, 90):.2f}  min {wall_ms.min():.2f}"
    )
    print(f"  CPU  ms per cloud: median {np.median(cpu_ms):.2f}  mean {cpu_ms.mean():.2f}")
    print(
        "  stage medians (ms): "
        + ", ".join(f"{name} {np.median(values) * 1e3:.2f}" for name, values in stages.items())
    )


if __name__ == "__main__":
    try:
        main()
    except ConfigError as error:
        raise SystemExit(f"bench/probe_esf.py: {error}") from None
