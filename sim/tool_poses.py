"""How a tool is held: rotations of the tool frame and where the grip goes for them.

The building blocks of every action's trajectory (``sim/tasks/<action>.py``): turn the tool's
x axis along a direction, roll and tip it, find the head's lowest point and the grip that puts
a tool-frame point on a world point. Nothing here looks at what the tool is called.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sim.tool_geometry import ToolGeometry, unit


def tool_rotation(x_world: np.ndarray, z_world: np.ndarray) -> Rotation:
    """The rotation whose tool x axis is ``x_world`` and whose z is ``z_world`` made orthogonal."""
    x = unit(np.asarray(x_world, float))
    z = np.asarray(z_world, float)
    z = unit(z - (z @ x) * x)
    return Rotation.from_matrix(np.column_stack([x, np.cross(z, x), z]))


def rolled(rotation: Rotation, angle: float) -> Rotation:
    """``rotation`` turned by ``angle`` (rad) about the tool's own x axis."""
    return rotation * Rotation.from_rotvec([angle, 0.0, 0.0])


def roll_to(geometry: ToolGeometry, direction_in_yz: np.ndarray) -> float:
    """Roll angle about x that turns the head's wide axis onto ``direction_in_yz`` (tool y-z)."""
    wide = geometry.head_wide_axis
    current = np.arctan2(wide[2], wide[1])
    wanted = np.arctan2(direction_in_yz[2], direction_in_yz[1])
    return float(wanted - current)


def grip_for(point_world: np.ndarray, point_tool: np.ndarray, rotation: Rotation) -> np.ndarray:
    """Where the grip must be so that the tool-frame point lands on the world point."""
    return np.asarray(point_world, float) - rotation.apply(point_tool)


def lowest_head_point(geometry: ToolGeometry, rotation: Rotation) -> np.ndarray:
    """The head's point that is lowest (world z) when the tool is held at ``rotation``."""
    head = geometry.head_points()
    heights = rotation.apply(head)[:, 2]
    lowest = heights.min()
    # Average the points within a millimetre of the lowest: a face, not one corner sample.
    face = head[heights < lowest + 0.001]
    return face.mean(axis=0)


def pitched(rotation: Rotation, angle: float) -> Rotation:
    """``rotation`` tipped by ``angle`` (rad) about the tool's y axis: positive = tip down."""
    return rotation * Rotation.from_rotvec([0.0, angle, 0.0])


def tipped_down(rotation: Rotation, angle: float, forward: np.ndarray) -> Rotation:
    """``rotation`` turned about the world's horizontal axis across ``forward`` so that what
    points along ``forward`` dips by ``angle`` (rad); unlike :func:`pitched` this does not
    depend on which way up the tool frame is."""
    across = np.cross([0.0, 0.0, 1.0], unit(np.asarray(forward, float)))
    return Rotation.from_rotvec(across * angle) * rotation


def _head_margin(geometry: ToolGeometry, rotation: Rotation) -> float:
    """How far the rest of the tool stays above the head's lowest point when held so."""
    head_mask = geometry.points[:, 0] >= geometry.head_start
    if head_mask.all():
        return float("inf")
    head_low = float(rotation.apply(geometry.points[head_mask])[:, 2].min())
    rest_low = float(rotation.apply(geometry.points[~head_mask])[:, 2].min())
    return rest_low - head_low


def head_down(geometry: ToolGeometry, base: Rotation, *, margin: float = 0.004) -> Rotation:
    """Hold the head flat across the motion and lowest: the two rolls that lay the head's
    widest direction sideways, each tipped (about y) by the least angle that puts the head
    ``margin`` below the rest of the tool; the roll needing the smaller tip wins.

    A spatula whose handle sits as low as its blade would otherwise rest on the handle's end
    and hold the blade off the table.
    """
    angle = roll_to(geometry, np.array([0.0, 1.0, 0.0]))
    forward = base.apply([1.0, 0.0, 0.0])
    best: tuple[float, Rotation] | None = None
    for roll in (angle, angle + np.pi):
        rolled_base = rolled(base, roll)
        for degrees in sorted(range(-10, 31), key=abs):
            # Tip about the world's horizontal axis: the roll may have turned the tool's y.
            candidate = tipped_down(rolled_base, np.deg2rad(degrees), forward)
            if _head_margin(geometry, candidate) >= margin:
                if best is None or abs(degrees) < best[0]:
                    best = (abs(degrees), candidate)
                break
    if best is None:  # nothing puts the head lowest: tip it down as far as we go
        return tipped_down(rolled(base, angle), np.deg2rad(30.0), forward)
    return best[1]
