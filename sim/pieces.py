"""Convex primitives placed in an object frame: the pieces procedural objects are made of.

A :class:`Piece` is a box, cylinder, capsule or sphere with its pose in the object frame
and its material; it knows its volume, inertia, exact bounds and signed distance, and
samples its surface. ``sim.builders`` lays pieces out per kind, ``sim.geometry`` sums
them into an object, ``sim.bodies`` turns them into a pybullet body. No pybullet here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

SHAPES = ("box", "cylinder", "capsule", "sphere")
#: The identity quaternion (x, y, z, w): a piece or body not turned.
NO_ROTATION = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Piece:
    """One convex primitive of an object, placed in the object frame.

    ``size``: box half extents (hx, hy, hz); cylinder and capsule (radius, length) with the
    axis along the piece's local z (a capsule's length excludes its end caps, as in
    pybullet); sphere (radius,). ``thicken``: extra length (m) of a cylinder's collision
    shape only, grown toward local +z (negative: toward -z); mass, visuals and sampled
    surfaces keep ``size``.
    """

    shape: str
    size: tuple[float, ...]
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    material: str
    tag: str = ""
    thicken: float = 0.0

    @cached_property
    def rotation(self) -> np.ndarray:
        """3x3 rotation of the piece frame in the object frame."""
        return Rotation.from_quat(self.orientation).as_matrix()

    def volume(self) -> float:
        """Volume in m^3."""
        if self.shape == "box":
            hx, hy, hz = self.size
            return 8.0 * hx * hy * hz
        if self.shape == "cylinder":
            r, h = self.size
            return math.pi * r * r * h
        if self.shape == "capsule":
            r, h = self.size
            return math.pi * r * r * h + 4.0 / 3.0 * math.pi * r**3
        (r,) = self.size
        return 4.0 / 3.0 * math.pi * r**3

    def inertia_local(self, mass: float) -> np.ndarray:
        """Inertia tensor (3x3) about the piece centre, in the piece frame."""
        if self.shape == "box":
            a, b, c = (2.0 * s for s in self.size)
            return np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12.0
        if self.shape == "cylinder":
            r, h = self.size
            side = mass * (3.0 * r * r + h * h) / 12.0
            return np.diag([side, side, mass * r * r / 2.0])
        if self.shape == "capsule":
            r, h = self.size
            cylinder_volume = math.pi * r * r * h
            total = self.volume()
            m_cyl = mass * cylinder_volume / total
            m_caps = mass - m_cyl
            axial = m_cyl * r * r / 2.0 + m_caps * 0.4 * r * r
            side = m_cyl * (h * h / 12.0 + r * r / 4.0) + m_caps * (
                0.4 * r * r + h * h / 4.0 + 3.0 * h * r / 8.0
            )
            return np.diag([side, side, axial])
        (r,) = self.size
        return np.eye(3) * 0.4 * mass * r * r

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact axis-aligned bounds (lower, upper) in the object frame."""
        rot = self.rotation
        centre = np.asarray(self.position)
        if self.shape == "box":
            half = np.abs(rot) @ np.asarray(self.size)
        elif self.shape == "sphere":
            half = np.full(3, self.size[0])
        else:
            r, h = self.size
            axis = rot[:, 2]
            if self.shape == "cylinder":
                half = 0.5 * h * np.abs(axis) + r * np.sqrt(np.clip(1.0 - axis * axis, 0.0, 1.0))
            else:
                half = 0.5 * h * np.abs(axis) + r
        return centre - half, centre + half

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (m, negative inside) of object-frame points to this piece."""
        local = (np.asarray(points, dtype=float) - np.asarray(self.position)) @ self.rotation
        if self.shape == "box":
            q = np.abs(local) - np.asarray(self.size)
            outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
            return outside + np.minimum(q.max(axis=1), 0.0)
        if self.shape == "sphere":
            return np.linalg.norm(local, axis=1) - self.size[0]
        r, h = self.size
        if self.shape == "cylinder":
            d = np.stack([np.linalg.norm(local[:, :2], axis=1) - r, np.abs(local[:, 2]) - h / 2], 1)
            outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
            return outside + np.minimum(d.max(axis=1), 0.0)
        axial = np.clip(local[:, 2], -h / 2, h / 2)
        offset = local - np.stack([np.zeros_like(axial), np.zeros_like(axial), axial], 1)
        return np.linalg.norm(offset, axis=1) - r

    def surface_area(self) -> float:
        """Surface area in m^2 (used to spread surface samples)."""
        if self.shape == "box":
            hx, hy, hz = self.size
            return 8.0 * (hx * hy + hy * hz + hx * hz)
        if self.shape == "cylinder":
            r, h = self.size
            return 2.0 * math.pi * r * h + 2.0 * math.pi * r * r
        if self.shape == "capsule":
            r, h = self.size
            return 2.0 * math.pi * r * h + 4.0 * math.pi * r * r
        return 4.0 * math.pi * self.size[0] ** 2

    def sample_surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniformly on the piece's surface, in the object frame."""
        local = _SAMPLERS[self.shape](self.size, n, rng)
        return local @ self.rotation.T + np.asarray(self.position)


def _sample_box(size: tuple[float, ...], n: int, rng: np.random.Generator) -> np.ndarray:
    half = np.asarray(size)
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    points = rng.uniform(-1.0, 1.0, size=(n, 3)) * half
    sign = rng.choice([-1.0, 1.0], size=n)
    points[np.arange(n), axis] = sign * half[axis]
    return points


def _sample_cylinder(size: tuple[float, ...], n: int, rng: np.random.Generator) -> np.ndarray:
    r, h = size
    side, cap = 2.0 * math.pi * r * h, math.pi * r * r
    on_side = rng.uniform(size=n) < side / (side + 2.0 * cap)
    angle = rng.uniform(0.0, 2.0 * math.pi, size=n)
    radius = np.where(on_side, r, r * np.sqrt(rng.uniform(size=n)))
    z = np.where(on_side, rng.uniform(-h / 2, h / 2, size=n), rng.choice([-h / 2, h / 2], size=n))
    return np.stack([radius * np.cos(angle), radius * np.sin(angle), z], 1)


def _sample_sphere_dirs(n: int, rng: np.random.Generator) -> np.ndarray:
    dirs = rng.normal(size=(n, 3))
    return dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


def _sample_capsule(size: tuple[float, ...], n: int, rng: np.random.Generator) -> np.ndarray:
    r, h = size
    side, caps = 2.0 * math.pi * r * h, 4.0 * math.pi * r * r
    on_side = rng.uniform(size=n) < side / (side + caps)
    angle = rng.uniform(0.0, 2.0 * math.pi, size=n)
    side_points = np.stack([r * np.cos(angle), r * np.sin(angle), rng.uniform(-h / 2, h / 2, n)], 1)
    dirs = _sample_sphere_dirs(n, rng) * r
    dirs[:, 2] += np.sign(dirs[:, 2]) * h / 2
    return np.where(on_side[:, None], side_points, dirs)


def _sample_sphere(size: tuple[float, ...], n: int, rng: np.random.Generator) -> np.ndarray:
    return _sample_sphere_dirs(n, rng) * size[0]


_SAMPLERS: dict[str, Callable[[tuple[float, ...], int, np.random.Generator], np.ndarray]] = {
    "box": _sample_box,
    "cylinder": _sample_cylinder,
    "capsule": _sample_capsule,
    "sphere": _sample_sphere,
}


def tuple3(values: Sequence[float]) -> tuple[float, float, float]:
    """Three numbers as a tuple of floats (a piece's position)."""
    return (float(values[0]), float(values[1]), float(values[2]))
