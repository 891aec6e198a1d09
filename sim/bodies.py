"""pybullet bodies of catalogue objects: :func:`create_body` and :class:`SimObject`.

A body is made from an object's :class:`~sim.geometry.Geometry`: one compound shape of
its pieces, with the mass, centre of mass and inertia computed there. pybullet reports a
base's *centre-of-mass* frame, so always use ``SimObject.pose()`` /
``SimObject.set_pose()``, which convert to the object frame (the orientation is the
same, only the origin differs by ``SimObject.com``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from sim.catalogue import ObjectSpec, PointRef
from sim.geometry import Geometry
from sim.materials import material as material_named
from sim.pieces import NO_ROTATION, Piece


def _thickened_centre(piece: Piece) -> list[float]:
    """A piece's collision-shape centre in the object frame: moved half its ``thicken``
    along its axis, so that the extra thickness grows on one side only."""
    axis = piece.rotation[:, 2]
    return list(np.asarray(piece.position) + axis * piece.thicken / 2.0)


def create_body(
    client: int,
    spec: ObjectSpec,
    geometry: Geometry,
    position: Sequence[float],
    orientation: Sequence[float] = NO_ROTATION,
    *,
    fixed: bool = False,
) -> int:
    """Create the pybullet body of ``spec`` with its object frame at ``position``/``orientation``.

    The inertia's products are dropped (pybullet takes a diagonal in the given inertial
    frame); every kind here is mirror-symmetric about its xz plane, so only the x-z product of
    asymmetric pieces (a raised handle) is lost.
    """
    pieces = geometry.pieces
    shape_types = [
        {
            "box": p.GEOM_BOX,
            "cylinder": p.GEOM_CYLINDER,
            "capsule": p.GEOM_CAPSULE,
            "sphere": p.GEOM_SPHERE,
        }[pc.shape]
        for pc in pieces
    ]
    half_extents = [list(pc.size) if pc.shape == "box" else [0.0, 0.0, 0.0] for pc in pieces]
    radii = [0.0 if pc.shape == "box" else pc.size[0] for pc in pieces]
    lengths = [pc.size[1] if pc.shape in ("cylinder", "capsule") else 0.0 for pc in pieces]
    positions = [list(pc.position) for pc in pieces]
    orientations = [list(pc.orientation) for pc in pieces]
    colours = [list(spec.colour or material_named(pc.material).colour) for pc in pieces]
    collision = p.createCollisionShapeArray(
        shapeTypes=shape_types,
        halfExtents=half_extents,
        radii=radii,
        lengths=[length + abs(pc.thicken) for length, pc in zip(lengths, pieces, strict=True)],
        collisionFramePositions=[_thickened_centre(pc) for pc in pieces],
        collisionFrameOrientations=orientations,
        physicsClientId=client,
    )
    visual = p.createVisualShapeArray(
        shapeTypes=shape_types,
        halfExtents=half_extents,
        radii=radii,
        lengths=lengths,
        visualFramePositions=positions,
        visualFrameOrientations=orientations,
        rgbaColors=colours,
        physicsClientId=client,
    )
    body = p.createMultiBody(
        baseMass=0.0 if fixed else geometry.mass,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=list(position),
        baseOrientation=list(orientation),
        baseInertialFramePosition=list(geometry.com),
        physicsClientId=client,
    )
    dynamics = material_named(spec.material).dynamics_kwargs()
    if not fixed:
        dynamics["localInertiaDiagonal"] = list(np.maximum(np.diag(geometry.inertia), 1e-9))
    p.changeDynamics(body, -1, physicsClientId=client, **dynamics)
    return body


class SimObject:
    """A catalogue object living in a pybullet world."""

    def __init__(
        self, name: str, spec: ObjectSpec, geometry: Geometry, body: int, client: int
    ) -> None:
        self.name = name
        self.spec = spec
        self.geometry = geometry
        self.body = body
        self.client = client

    def __repr__(self) -> str:
        return f"SimObject({self.name!r}, kind={self.spec.kind!r}, body={self.body})"

    @property
    def material(self) -> str:
        return self.spec.material

    @property
    def mass(self) -> float:
        return self.geometry.mass

    @property
    def com(self) -> np.ndarray:
        """Centre of mass in the object frame (pybullet's base frame sits here)."""
        return self.geometry.com.copy()

    @property
    def dimensions(self) -> np.ndarray:
        """Bounding-box extents (x, y, z) of the object in its own frame, metres."""
        return self.geometry.dimensions

    @property
    def anchors(self) -> dict[str, np.ndarray]:
        return {name: point.copy() for name, point in self.geometry.anchors.items()}

    def point(self, ref: PointRef) -> np.ndarray:
        """An anchor name or object-frame coordinates as an object-frame point."""
        return self.geometry.resolve(ref, self.name)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and orientation (quaternion x, y, z, w) of the object frame."""
        com_pos, quat = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        rot = Rotation.from_quat(quat).as_matrix()
        return np.asarray(com_pos) - rot @ self.geometry.com, np.asarray(quat)

    def pose_matrix(self) -> np.ndarray:
        """4x4 object-to-world transform."""
        position, quat = self.pose()
        matrix = np.eye(4)
        matrix[:3, :3] = Rotation.from_quat(quat).as_matrix()
        matrix[:3, 3] = position
        return matrix

    def set_pose(
        self, position: Sequence[float], orientation: Sequence[float] = NO_ROTATION
    ) -> None:
        """Teleport the object frame to a pose and zero its velocity (setup and reset only)."""
        rot = Rotation.from_quat(orientation).as_matrix()
        com_world = np.asarray(position, dtype=float) + rot @ self.geometry.com
        p.resetBasePositionAndOrientation(
            self.body, list(com_world), list(orientation), physicsClientId=self.client
        )
        p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def to_world(self, points_local: np.ndarray) -> np.ndarray:
        """Object-frame points (N,3) to world coordinates."""
        matrix = self.pose_matrix()
        return np.asarray(points_local, dtype=float) @ matrix[:3, :3].T + matrix[:3, 3]

    def to_local(self, points_world: np.ndarray) -> np.ndarray:
        """World points (N,3) to the object frame."""
        matrix = self.pose_matrix()
        return (np.asarray(points_world, dtype=float) - matrix[:3, 3]) @ matrix[:3, :3]

    def to_com_frame(self, points_local: np.ndarray) -> np.ndarray:
        """Object-frame points to pybullet's base (centre-of-mass) frame, e.g. for
        ``createConstraint(parentFramePosition=...)``."""
        return np.asarray(points_local, dtype=float) - self.geometry.com

    def points_local(self, n: int = 2048, seed: int = 0) -> np.ndarray:
        """``n`` surface samples in the object frame (deterministic for a seed)."""
        return self.geometry.surface_points(n, seed)

    def points_world(self, n: int = 2048, seed: int = 0) -> np.ndarray:
        """``n`` surface samples at the object's current pose, world frame."""
        return self.to_world(self.points_local(n, seed))

    def distance_to(self, point_world: Sequence[float]) -> tuple[float, Piece]:
        """Signed distance (m) from a world point to the object and the nearest piece."""
        local = self.to_local(np.asarray(point_world, dtype=float)[None, :])
        distance, index = self.geometry.signed_distance(local)
        return float(distance[0]), self.geometry.pieces[int(index[0])]
