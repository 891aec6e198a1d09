"""Scoop: ten beads in a shallow bin; success when at least three are carried 15 cm up.

The beads are free plastic spheres. Nothing holds them on the tool but its shape: the carry is
done with the tool tipped a little, so beads roll off anything that has no walls to keep them.

The trajectory (:func:`plan_scoop`) drags the head's leading edge along the bin floor to the
far wall, tips it up and lifts. A hollow head is joined to its handle just under its rim.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation, Slerp

from sim.tasks.fixture import Fixture, Judgement
from sim.tasks.task import Task
from sim.tool_geometry import ToolGeometry
from sim.tool_poses import grip_for, lowest_head_point, pitched, tool_rotation
from sim.wrist import Waypoint

BEADS = 10
BEAD_RADIUS = 0.008
BEADS_NEEDED = 3
LIFT_NEEDED = 0.15  # m above the bin floor
INNER = (0.20, 0.10)  # m, inner length (away from the robot) and width of the bin
WALL_HEIGHT = 0.03
WALL = 0.006
FLOOR = 0.008


class BeadBinFixture(Fixture):
    """A shallow wooden bin with ten loose beads; counts the beads carried up."""

    action = "scoop"
    threshold = float(BEADS_NEEDED)
    unit = "beads"

    def build(self) -> None:
        length, width = INNER
        self._box(
            [length / 2 + WALL, width / 2 + WALL, FLOOR / 2],
            self._world(np.array([0.0, 0.0, FLOOR / 2])),
            "wood",
        )
        for sign in (-1.0, 1.0):
            self._box(
                [WALL / 2, width / 2 + WALL, WALL_HEIGHT / 2],
                self._world(np.array([sign * (length + WALL) / 2, 0.0, FLOOR + WALL_HEIGHT / 2])),
                "wood",
            )
            self._box(
                [length / 2, WALL / 2, WALL_HEIGHT / 2],
                self._world(np.array([0.0, sign * (width + WALL) / 2, FLOOR + WALL_HEIGHT / 2])),
                "wood",
            )
        self.floor = self.origin[2] + FLOOR
        self.rim_top = self.floor + WALL_HEIGHT
        self.near_wall = self._world(np.array([-length / 2, 0.0, FLOOR]))
        self.far_wall = self._world(np.array([length / 2, 0.0, FLOOR]))
        self.inner_length, self.inner_width = length, width
        shape = p.createCollisionShape(
            p.GEOM_SPHERE, radius=BEAD_RADIUS, physicsClientId=self.client
        )
        visual = p.createVisualShape(p.GEOM_SPHERE, radius=BEAD_RADIUS, physicsClientId=self.client)
        mass = 1050.0 * 4.0 / 3.0 * np.pi * BEAD_RADIUS**3
        self.beads: list[int] = []
        # Beads in the middle of the bin, jittered by the seed, one layer.
        # 2 x 1.8 cm apart and jittered by at most 1 mm: they never start overlapping.
        spots = [(x, y) for x in (-0.03, -0.01, 0.01, 0.03) for y in (-0.027, -0.009, 0.009, 0.027)]
        order = self.rng.permutation(len(spots))[:BEADS]
        for index in order:
            x, y = spots[index]
            jitter = self.rng.uniform(-0.001, 0.001, size=2)
            where = self._world(
                np.array([x + jitter[0], y + jitter[1], FLOOR + BEAD_RADIUS + 0.001])
            )
            bead = p.createMultiBody(
                float(mass), shape, visual, basePosition=where.tolist(), physicsClientId=self.client
            )
            self._apply(bead, "plastic")
            p.changeDynamics(
                bead, -1, rollingFriction=0.0005, restitution=0.1, physicsClientId=self.client
            )
            self.bodies.append(bead)
            self.beads.append(bead)

    def heights(self) -> np.ndarray:
        """Each bead's height above the bin floor (m)."""
        return np.array(
            [
                p.getBasePositionAndOrientation(b, physicsClientId=self.client)[0][2] - self.floor
                for b in self.beads
            ]
        )

    def judge(self) -> Judgement:
        heights = self.heights()
        carried = int(np.sum(heights >= LIFT_NEEDED))
        details = {"carried": float(carried), "highest_m": float(heights.max())}
        if carried >= BEADS_NEEDED:
            return Judgement(True, float(carried), f"{carried} beads carried 15 cm up", details)
        return Judgement(
            False,
            float(carried),
            f"only {carried} of {BEADS} beads carried 15 cm up (needs {BEADS_NEEDED}): the beads "
            "did not stay on the tool as it rose (nothing hollow to hold them)",
            details,
        )


# ------------------------------------------------------------------- the trajectory


def plan_scoop(
    geometry: ToolGeometry,
    fixture: BeadBinFixture,
    *,
    dig_pitch: float | None = None,
    carry_pitch: float = np.deg2rad(-10.0),
    lift: float = 0.25,
) -> list[Waypoint]:
    """Drag the head's leading edge along the bin floor to the far wall, tip it up, lift.

    The head is tipped forward (``dig_pitch``, by default the least tip from 70 degrees that
    makes its front edge the lowest point) so that edge leads along the floor and the beads it
    meets collect in front of its inner face; against the far wall it turns back to
    level, its lowest point just above the floor, so the beads fall into whatever hollow the
    head has; then it rises ``lift`` metres held slightly tilted back (``carry_pitch``).
    """
    forward = -fixture.toward_robot
    level = tool_rotation(forward, [0, 0, 1])
    dig = pitched(
        level, _leading_edge_pitch(geometry, level, forward) if dig_pitch is None else dig_pitch
    )
    carry = pitched(level, carry_pitch)
    floor = fixture.floor + 0.002
    edge = lowest_head_point(geometry, dig)
    ahead = rotation_extent(geometry, dig, forward)
    start = fixture.near_wall + forward * 0.015
    start[2] = floor
    end = fixture.far_wall - forward * (0.006 + ahead)
    end[2] = floor
    if (end - start) @ forward < 0.03:
        end = start + forward * 0.03
    # Scoop up: turn back to the carry tilt pivoting about the leading edge, which pushes on
    # into the beads piled at the wall, the head never dipping below the floor.
    turn = Slerp([0.0, 1.0], Rotation.concatenate([dig, carry]))
    head_mask = geometry.points[:, 0] >= geometry.head_start
    scoop_up = []
    for fraction in (0.25, 0.5, 0.75, 1.0):
        rotation = turn([fraction])[0]
        pivot = end + forward * 0.005 * fraction
        grip = grip_for(pivot, edge, rotation)
        # The head stays above the floor, the rest of the tool above the bin's rim.
        heights = rotation.apply(geometry.points)[:, 2] + grip[2]
        head_low = float(heights[head_mask].min())
        rest_low = float(heights[~head_mask].min()) if (~head_mask).any() else np.inf
        grip[2] += max(0.0, floor - head_low, fixture.rim_top + 0.005 - rest_low)
        scoop_up.append(Waypoint(grip, rotation, 0.25, 40.0, from_actual=fraction == 0.25))
    top = scoop_up[-1].position + np.array([0.0, 0.0, lift])
    return [
        Waypoint(grip_for(start + [0, 0, 0.05], edge, dig), dig, 0.4),
        Waypoint(grip_for(start, edge, dig), dig, 0.3, 40.0),
        Waypoint(grip_for(end, edge, dig), dig, 1.0, 40.0),
        *scoop_up,
        Waypoint(top, carry, 1.0, from_actual=True),
        Waypoint(top, carry, 0.5),
    ]


def _leading_edge_pitch(geometry: ToolGeometry, level: Rotation, forward: np.ndarray) -> float:
    """The least forward tip (70 to 135 degrees) that makes the head's front edge its lowest
    point (within 3 mm of the best): a shallow bowl needs about 70, a deep cup held by its side
    about 100 (its rim must lead along the floor, not its bottom)."""
    options = np.deg2rad(np.arange(70, 136, 5))
    reach = [rotation_extent(geometry, pitched(level, angle), forward) for angle in options]
    best = min(reach)
    return float(next(a for a, r in zip(options, reach, strict=True) if r <= best + 0.003))


def rotation_extent(geometry: ToolGeometry, rotation: Rotation, direction: np.ndarray) -> float:
    """How far the head reaches beyond its lowest point along ``direction`` when held so."""
    head = rotation.apply(geometry.head_points())
    lowest = rotation.apply(lowest_head_point(geometry, rotation))
    return float(((head - lowest) @ direction).max())


TASK = Task(fixture=BeadBinFixture, plan=plan_scoop, joined_under_rim=True)
