"""An object's geometry: its pieces and anchors in the object frame, with its mass properties.

Object frame: origin at the centre of the footprint's bounding box on the bottom face, z up,
x along the object's length. :func:`build_geometry` lays a catalogue spec out
(``sim.builders``), moves it into that frame, and computes mass, centre of mass and
inertia from each piece's volume and material density (pybullet would otherwise use the
bounding box). No pybullet here: ``sim.bodies`` makes the body.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cache, cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from scorers.errors import ConfigError
from sim.builders import lay_out
from sim.catalogue import ObjectSpec, PointRef
from sim.materials import material as material_named
from sim.pieces import Piece, tuple3


@dataclass(frozen=True)
class Geometry:
    """An object's pieces and anchors in its object frame, with its mass properties."""

    pieces: tuple[Piece, ...]
    anchors: dict[str, np.ndarray] = field(hash=False)
    mass: float
    com: np.ndarray = field(hash=False)  # centre of mass, object frame
    inertia: np.ndarray = field(hash=False)  # 3x3 about the centre of mass, object-frame axes

    @cached_property
    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (lower, upper) of the object in its own frame."""
        lows, highs = zip(*(piece.aabb() for piece in self.pieces), strict=True)
        return np.min(lows, axis=0), np.max(highs, axis=0)

    def rotated_aabb(self, orientation: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Exact bounds of the object turned by ``orientation`` (about the object origin)."""
        turn = Rotation.from_quat(orientation)
        lows, highs = zip(
            *(
                Piece(
                    pc.shape,
                    pc.size,
                    tuple3(turn.apply(pc.position)),
                    tuple((turn * Rotation.from_quat(pc.orientation)).as_quat()),
                    pc.material,
                    pc.tag,
                ).aabb()
                for pc in self.pieces
            ),
            strict=True,
        )
        return np.min(lows, axis=0), np.max(highs, axis=0)

    @property
    def dimensions(self) -> np.ndarray:
        """Bounding-box extents (x, y, z) in metres."""
        low, high = self.aabb
        return high - low

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per point: signed distance to the object (m) and the index of the nearest piece."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        distances = np.stack([piece.signed_distance(points) for piece in self.pieces], axis=1)
        nearest = distances.argmin(axis=1)
        return distances[np.arange(len(points)), nearest], nearest

    def surface_points(self, n: int = 2048, seed: int = 0) -> np.ndarray:
        """``n`` points on the object's outer surface (object frame), area-weighted."""
        rng = np.random.default_rng(seed)
        areas = np.array([piece.surface_area() for piece in self.pieces])
        collected: list[np.ndarray] = []
        total = 0
        while total < n:
            # Oversample: points buried inside another piece are dropped.
            counts = rng.multinomial(2 * (n - total) + 16, areas / areas.sum())
            batch = np.concatenate(
                [
                    piece.sample_surface(int(k), rng)
                    for piece, k in zip(self.pieces, counts, strict=True)
                    if k
                ]
            )
            if len(self.pieces) > 1:
                inside = np.stack([pc.signed_distance(batch) for pc in self.pieces], 1) < -1e-5
                batch = batch[~inside.any(axis=1)]
            collected.append(batch)
            total += len(batch)
        points = np.concatenate(collected)
        return points[rng.permutation(len(points))[:n]]

    def resolve(self, ref: PointRef, object_name: str = "") -> np.ndarray:
        """An anchor name or explicit coordinates as an object-frame point."""
        if isinstance(ref, str):
            if ref not in self.anchors:
                raise ConfigError(
                    f"object {object_name!r}: no anchor {ref!r} (anchors: {', '.join(self.anchors)})"
                )
            return self.anchors[ref].copy()
        return np.asarray(ref, dtype=float)


@cache
def build_geometry(spec: ObjectSpec) -> Geometry:
    """Lay out the spec's pieces (``sim.builders.lay_out``), normalise the object frame and
    compute mass properties.

    Cached per spec: treat the result as read-only.
    """
    laid_out, laid_anchors = lay_out(spec)
    # Normalise: footprint centred on the origin, bottom at z = 0.
    lows, highs = zip(*(piece.aabb() for piece in laid_out), strict=True)
    low, high = np.min(lows, axis=0), np.max(highs, axis=0)
    shift = -np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]])
    pieces = tuple(
        replace(piece, position=tuple3(np.asarray(piece.position) + shift)) for piece in laid_out
    )
    anchors = {name: point + shift for name, point in laid_anchors.items()}
    masses = np.array([pc.volume() * material_named(pc.material).density for pc in pieces])
    centres = np.array([pc.position for pc in pieces])
    com = masses @ centres / masses.sum()
    inertia = np.zeros((3, 3))
    for pc, m, c in zip(pieces, masses, centres, strict=True):
        rot = pc.rotation
        offset = c - com
        inertia += rot @ pc.inertia_local(m) @ rot.T
        inertia += m * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    return Geometry(pieces, anchors, float(masses.sum()), com, inertia)
