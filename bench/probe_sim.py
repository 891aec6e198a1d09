"""Cost of one validation attempt per action: wall time and real-time factor, camera off.

Run: ``python bench/probe_sim.py [--repeats N]``. For each action a known-good substitute is laid on
the table of a fresh world and validated (fixture built, action done, physics judged); the
figures are the median over the repeats. Targets: <= 2 s wall per attempt, real-time factor
(simulated seconds per wall second) >= 5.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

# This script is itself called sim.py: keep its folder off the import path so that
# ``import sim`` finds the package, not this file.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [entry for entry in sys.path if Path(entry or ".").resolve() != _HERE]

import numpy as np  # noqa: E402
import pybullet as p  # noqa: E402

from sim.held_tool import HeldTool  # noqa: E402
from sim.validate import validate_in_world  # noqa: E402
from sim.world import World  # noqa: E402

#: A known-good tool per action and the anchor at its working end.
GOOD_TOOLS = {
    "hit": ("claw_hammer", "head"),
    "scoop": ("plastic_ladle", "bowl"),
    "flip": ("steel_spatula", "blade_tip"),
    "screw": ("screwdriver_long", "tip"),
    "rake": ("plastic_rake", "tips"),
    "squeegee": ("foam_paint_brush", "head"),
}
PARKING = (0.32, -0.36)


def one_attempt(action: str, seed: int) -> tuple[float, float, bool, float]:
    """(wall s of the attempt, simulated s, success, world build s)."""
    started = time.perf_counter()
    with World(seed=seed) as world:
        name, anchor = GOOD_TOOLS[action]
        obj = world.add_object(name, PARKING)
        world.step(30)
        end = obj.to_world(obj.point(anchor)[None, :])[0]
        tool = HeldTool.from_bodies(world.client, [obj.body], working_end=end)
        built = time.perf_counter() - started
        outcome = validate_in_world(world, tool, action)
    return outcome.wall_seconds, outcome.sim_seconds, outcome.success, built


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="attempts per action (median)")
    args = parser.parse_args()
    with World() as world:
        engine = p.getPhysicsEngineParameters(physicsClientId=world.client)
    print(
        f"time step {engine['fixedTimeStep'] * 1000:.2f} ms, "
        f"{engine['numSolverIterations']} solver iterations, camera off"
    )
    print(
        f"{'action':9s} {'tool':18s} {'wall s':>7s} {'sim s':>6s} {'RTF':>6s} "
        f"{'world s':>8s}  success"
    )
    walls, sims = [], []
    for action in GOOD_TOOLS:
        runs = [one_attempt(action, seed) for seed in range(args.repeats)]
        wall = statistics.median(r[0] for r in runs)
        sim = statistics.median(r[1] for r in runs)
        built = statistics.median(r[3] for r in runs)
        successes = sum(r[2] for r in runs)
        walls.append(wall)
        sims.append(sim)
        print(
            f"{action:9s} {GOOD_TOOLS[action][0]:18s} {wall:7.2f} {sim:6.2f} "
            f"{sim / wall:6.1f} {built:8.2f}  {successes}/{len(runs)}"
        )
    print(
        f"{'all':9s} {'':18s} {max(walls):7.2f} {'':6s} "
        f"{float(np.sum(sims) / np.sum(walls)):6.1f}   (worst wall, overall RTF)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
