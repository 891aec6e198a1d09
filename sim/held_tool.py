"""A held tool: rigidly attached bodies used as one tool, and where it is gripped."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pybullet as p

from scorers.errors import InputError
from sim.surface_sampling import body_surface_points
from sim.tool_geometry import ToolGeometry, measure_geometry, unit


@dataclass
class HeldTool:
    """Rigidly attached bodies used as one tool, and where it is gripped.

    ``grip_body`` is the body the hand holds; ``grip_point``, ``axis`` and ``up`` (world frame,
    at the moment the tool is handed over) define the tool frame. :meth:`from_bodies` finds
    them from the geometry when the caller does not know them.
    """

    client: int
    bodies: tuple[int, ...]
    grip_body: int
    grip_point: np.ndarray
    axis: np.ndarray
    up: np.ndarray

    @classmethod
    def from_bodies(
        cls,
        client: int,
        bodies: Iterable[int],
        *,
        grip_body: int | None = None,
        grip_point: Iterable[float] | None = None,
        working_end: Iterable[float] | None = None,
        up: Iterable[float] = (0.0, 0.0, 1.0),
    ) -> HeldTool:
        """A tool from its bodies as they lie now.

        The axis is the principal direction of the bodies' surface samples, pointing to the
        end with the larger cross-section (the head) unless ``working_end`` (a world point)
        says which end works. The grip defaults to a tenth of the length in from the other
        end, on ``grip_body`` (default: the body nearest that end).
        """
        bodies = tuple(bodies)
        if not bodies:
            raise InputError("a tool needs at least one body")
        clouds = {body: body_surface_points(client, body) for body in bodies}
        points = np.vstack(list(clouds.values()))
        centre = points.mean(axis=0)
        _, vectors = np.linalg.eigh((points - centre).T @ (points - centre))
        axis = vectors[:, -1]
        along = (points - centre) @ axis
        if working_end is not None:
            if float((np.asarray(list(working_end), float) - centre) @ axis) < 0:
                axis = -axis
        else:
            radial = np.linalg.norm((points - centre) - np.outer(along, axis), axis=1)
            tip_band = along > along.max() - 0.25 * np.ptp(along)
            tail_band = along < along.min() + 0.25 * np.ptp(along)
            if radial[tail_band].max() > radial[tip_band].max():
                axis = -axis
        along = (points - centre) @ axis
        if grip_point is None:
            tail = along.min() + 0.1 * np.ptp(along)
            near_tail = np.abs(along - tail) < 0.02
            grip = centre + axis * tail
            # Centre the grip on the handle's cross-section there.
            offset = points[near_tail] - centre - np.outer(along[near_tail], axis)
            grip = grip + offset.mean(axis=0) if near_tail.any() else grip
        else:
            grip = np.asarray(list(grip_point), float)
        if grip_body is None:
            grip_body = min(
                bodies, key=lambda b: float(np.min(np.linalg.norm(clouds[b] - grip, axis=1)))
            )
        up_vec = np.asarray(list(up), float)
        up_vec = up_vec - (up_vec @ axis) * axis
        if np.linalg.norm(up_vec) < 1e-6:  # tool standing upright: any perpendicular will do
            up_vec = np.cross(axis, [1.0, 0.0, 0.0])
        return cls(client, bodies, int(grip_body), grip, unit(axis), unit(up_vec))

    def frame(self) -> np.ndarray:
        """Rotation (columns x, y, z of the tool frame, world) at hand-over."""
        y = np.cross(self.up, self.axis)
        return np.column_stack([self.axis, y, self.up])

    def geometry(self) -> ToolGeometry:
        """The tool's dimensions, measured in the tool frame from its bodies as they are now.

        Call it at hand-over, before the tool moves: the frame is the hand-over frame.
        """
        points = np.vstack([body_surface_points(self.client, b) for b in self.bodies])
        return measure_geometry((points - self.grip_point) @ self.frame())

    def mass(self) -> float:
        """Total mass of the tool's bodies (kg)."""
        total = 0.0
        for body in self.bodies:
            for link in range(-1, p.getNumJoints(body, physicsClientId=self.client)):
                total += p.getDynamicsInfo(body, link, physicsClientId=self.client)[0]
        return total
