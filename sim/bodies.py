"""Procedural bodies: catalogue specs built from convex primitives into pybullet bodies.

A spec's *kind* selects a builder that lays out *pieces* (boxes, cylinders, capsules,
spheres) in the object frame; concave objects (bowls, cups, bins, combs) are unions of convex
pieces. Mass follows from each piece's volume and material density; the centre of mass and
inertia are computed from the pieces (pybullet would otherwise use the bounding box).

Object frame: origin at the centre of the footprint's bounding box on the bottom face, z up,
x along the object's length. pybullet reports a base's *centre-of-mass* frame, so always use
``SimObject.pose()`` / ``SimObject.set_pose()``, which convert (the orientation is the same,
only the origin differs by ``SimObject.com``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cache, cached_property

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from scorers.errors import ConfigError
from sim.catalogue import ObjectSpec, PointRef
from sim.materials import material as material_named

SHAPES = ("box", "cylinder", "capsule", "sphere")
#: pybullet's compound shapes hold at most 16 children (more crash the physics server).
MAX_PIECES = 16
_IDENTITY = (0.0, 0.0, 0.0, 1.0)
#: The least thickness (m) of a hollow object's floor or lid disc in collisions. pybullet's
#: contact between a table and a cylinder about 1 mm thick jitters: a bowl, spoon or can
#: standing on such a disc crept across the table (up to 20 mm in 2.5 s) and never
#: settled; at 4 mm none of the 60 benchmark scenes' objects moves 0.5 mm in 2.5 s.
FLOOR_COLLISION = 0.004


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


# --------------------------------------------------------------------------- builders


class _Dims:
    """Typed access to a spec's ``dims`` with errors that name the object and the key."""

    def __init__(self, spec: ObjectSpec) -> None:
        self.spec = spec
        self.used: set[str] = set()

    def __call__(self, key: str, default: float | None = None) -> float:
        self.used.add(key)
        value = self.spec.dims.get(key, default)
        if value is None:
            raise ConfigError(f"object {self.spec.name!r} ({self.spec.kind}): dims.{key} missing")
        if isinstance(value, bool) or not isinstance(value, int | float) or value <= 0:
            raise ConfigError(f"object {self.spec.name!r}: dims.{key} must be a positive number")
        return float(value)

    def count(self, key: str, default: int) -> int:
        self.used.add(key)
        value = self.spec.dims.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"object {self.spec.name!r}: dims.{key} must be a positive integer")
        return value

    def flag(self, key: str, default: bool = False) -> bool:
        self.used.add(key)
        value = self.spec.dims.get(key, default)
        if not isinstance(value, bool):
            raise ConfigError(f"object {self.spec.name!r}: dims.{key} must be true or false")
        return value

    def triple(self, key: str) -> tuple[float, float, float]:
        self.used.add(key)
        value = self.spec.dims.get(key)
        if not (isinstance(value, list) and len(value) == 3) or any(
            not isinstance(v, int | float) or v <= 0 for v in value
        ):
            raise ConfigError(f"object {self.spec.name!r}: dims.{key} must be [x, y, z] > 0")
        return (float(value[0]), float(value[1]), float(value[2]))


class _Layout:
    """Collects pieces and named anchors while a builder runs."""

    def __init__(self, spec: ObjectSpec) -> None:
        self.spec = spec
        self.pieces: list[Piece] = []
        self.anchors: dict[str, np.ndarray] = {}

    def material(self, tag: str) -> str:
        return self.spec.piece_materials.get(tag, self.spec.material)

    def box(self, centre: Sequence[float], half: Sequence[float], tag: str, rot=None) -> None:
        quat = _IDENTITY if rot is None else tuple(Rotation.from_matrix(rot).as_quat())
        self.pieces.append(
            Piece("box", tuple(map(float, half)), _t3(centre), quat, self.material(tag), tag)
        )

    def rod(
        self,
        start: Sequence[float],
        end: Sequence[float],
        radius: float,
        tag: str,
        shape: str = "cylinder",
    ) -> None:
        """A cylinder (or capsule) from ``start`` to ``end``."""
        a, b = np.asarray(start, float), np.asarray(end, float)
        axis = b - a
        length = float(np.linalg.norm(axis))
        quat = _quat_z_to(axis / length)
        if shape == "capsule":
            length = max(length - 2.0 * radius, 1e-4)
        self.pieces.append(
            Piece(shape, (radius, length), _t3((a + b) / 2), quat, self.material(tag), tag)
        )

    def disc(
        self,
        centre: Sequence[float],
        radius: float,
        thickness: float,
        tag: str,
        *,
        inside: int = 0,
    ) -> None:
        """A flat disc; ``inside`` (+1 up, -1 down): the floor or lid of a hollow object,
        whose collision shape grows that way to ``FLOOR_COLLISION`` thick."""
        thicken = inside * max(0.0, FLOOR_COLLISION - thickness)
        material = self.material(tag)
        self.pieces.append(
            Piece("cylinder", (radius, thickness), _t3(centre), _IDENTITY, material, tag, thicken)
        )

    def anchor(self, name: str, point: Sequence[float]) -> None:
        self.anchors[name] = np.asarray(point, dtype=float)


def _t3(values: Sequence[float]) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def _quat_z_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion turning the z axis onto ``direction`` (unit)."""
    z = np.array([0.0, 0.0, 1.0])
    cross = np.cross(z, direction)
    norm = np.linalg.norm(cross)
    if norm < 1e-9:
        return _IDENTITY if direction[2] > 0 else (1.0, 0.0, 0.0, 0.0)
    angle = math.atan2(norm, float(np.dot(z, direction)))
    return tuple(Rotation.from_rotvec(cross / norm * angle).as_quat())


def _build_box(lay: _Layout, d: _Dims) -> None:
    x, y, z = d.triple("size")
    lay.box((0, 0, z / 2), (x / 2, y / 2, z / 2), "body")
    lay.anchor("top", (0, 0, z))
    lay.anchor("end_a", (-x / 2, 0, z / 2))
    lay.anchor("end_b", (x / 2, 0, z / 2))
    lay.anchor("side", (0, y / 2, z / 2))


def _build_stick(lay: _Layout, d: _Dims, shape: str = "cylinder") -> None:
    r, length = d("radius"), d("length")
    lay.rod((-length / 2, 0, r), (length / 2, 0, r), r, "body", shape=shape)
    lay.anchor("end_a", (-length / 2, 0, r))
    lay.anchor("end_b", (length / 2, 0, r))
    lay.anchor("middle", (0, 0, r))
    lay.anchor("top", (0, 0, 2 * r))


def _build_capsule(lay: _Layout, d: _Dims) -> None:
    _build_stick(lay, d, shape="capsule")


def _build_disc(lay: _Layout, d: _Dims) -> None:
    r, t = d("radius"), d("thickness")
    lay.disc((0, 0, t / 2), r, t, "body")
    lay.anchor("top", (0, 0, t))
    lay.anchor("edge", (r, 0, t / 2))
    lay.anchor("centre", (0, 0, t / 2))


def _build_sphere(lay: _Layout, d: _Dims) -> None:
    r = d("radius")
    lay.pieces.append(Piece("sphere", (r,), (0.0, 0.0, r), _IDENTITY, lay.material("body"), "body"))
    lay.anchor("top", (0, 0, 2 * r))
    lay.anchor("side", (r, 0, r))


def _ring_of_boxes(
    lay: _Layout,
    radius: float,
    z: float,
    segments: int,
    radial: float,
    height: float,
    tag: str,
    tilt: float = 0.0,
    slant: float | None = None,
) -> None:
    """``segments`` boxes around a circle (tangent walls), optionally tilted outward."""
    chord = 2.0 * radius * math.tan(math.pi / segments) * 1.08  # slight overlap closes gaps
    length = height if slant is None else slant
    for i in range(segments):
        theta = 2.0 * math.pi * i / segments
        rot = (Rotation.from_euler("z", theta) * Rotation.from_euler("y", tilt)).as_matrix()
        centre = (radius * math.cos(theta), radius * math.sin(theta), z)
        lay.box(centre, (radial / 2, chord / 2, length / 2), tag, rot=rot)


def _build_ring(lay: _Layout, d: _Dims) -> None:
    radius, tube = d("radius"), d("tube")
    _ring_of_boxes(lay, radius, tube / 2, d.count("segments", 12), tube, tube, "body")
    lay.anchor("edge", (radius + tube / 2, 0, tube / 2))
    lay.anchor("top", (radius, 0, tube))


def _build_bowl(lay: _Layout, d: _Dims) -> None:
    radius, depth, wall = d("radius"), d("depth"), d("wall")
    base = radius * d("base_fraction", 0.55)
    lay.disc((0, 0, wall / 2), base, wall, "bottom", inside=1)
    run, rise = radius - base, depth - wall
    slant = math.hypot(run, rise)
    tilt = math.atan2(run, rise)
    mid_r = (base + radius) / 2 + wall / 2 * math.cos(tilt)
    _ring_of_boxes(
        lay,
        mid_r,
        wall + rise / 2,
        d.count("segments", 12),
        wall,
        rise,
        "wall",
        tilt=tilt,
        slant=slant + wall,
    )
    lay.anchor("rim", (radius, 0, depth))
    lay.anchor("centre", (0, 0, depth / 2))
    lay.anchor("bottom", (0, 0, wall))


def _build_cup(lay: _Layout, d: _Dims) -> None:
    radius, height, wall = d("radius"), d("height"), d("wall")
    segments = d.count("segments", 12)
    lay.disc((0, 0, wall / 2), radius, wall, "bottom", inside=1)
    _ring_of_boxes(
        lay, radius - wall / 2, height / 2 + wall / 2, segments, wall, height - wall, "wall"
    )
    if d.flag("closed"):
        lay.disc((0, 0, height - wall / 2), radius, wall, "lid", inside=-1)
    lay.anchor("rim", (radius, 0, height))
    lay.anchor("side", (radius, 0, height / 2))
    lay.anchor("top", (0, 0, height))
    lay.anchor("bottom", (0, 0, wall))
    if d.flag("handle"):
        reach, bar = d("handle_reach", 0.025), d("handle_bar", 0.006)
        x0 = radius - wall
        top, bottom = height * 0.8, height * 0.25
        lay.box((x0 + reach / 2, 0, top), (reach / 2, bar / 2, bar / 2), "handle")
        lay.box((x0 + reach / 2, 0, bottom), (reach / 2, bar / 2, bar / 2), "handle")
        lay.box(
            (x0 + reach, 0, (top + bottom) / 2),
            (bar / 2, bar / 2, (top - bottom) / 2 + bar / 2),
            "handle",
        )
        lay.anchor("handle", (x0 + reach, 0, (top + bottom) / 2))


def _build_bin(lay: _Layout, d: _Dims) -> None:
    x, y, z = d.triple("size")
    wall = d("wall")
    lay.box((0, 0, wall / 2), (x / 2, y / 2, wall / 2), "bottom")
    wall_z, wall_h = (z + wall) / 2, (z - wall) / 2
    lay.box((x / 2 - wall / 2, 0, wall_z), (wall / 2, y / 2, wall_h), "wall")
    lay.box((-x / 2 + wall / 2, 0, wall_z), (wall / 2, y / 2, wall_h), "wall")
    lay.box((0, y / 2 - wall / 2, wall_z), (x / 2 - wall, wall / 2, wall_h), "wall")
    lay.box((0, -y / 2 + wall / 2, wall_z), (x / 2 - wall, wall / 2, wall_h), "wall")
    if d.flag("closed"):
        lay.box((0, 0, z - wall / 2), (x / 2 - wall, y / 2 - wall, wall / 2), "lid")
    lay.anchor("rim_a", (-x / 2, 0, z))
    lay.anchor("rim_b", (x / 2, 0, z))
    lay.anchor("top", (0, 0, z))
    lay.anchor("bottom", (0, 0, wall))
    lay.anchor("side", (0, y / 2, z / 2))


def _build_toothed(lay: _Layout, d: _Dims) -> None:
    """A comb or toothed bar: a spine along x with teeth pointing +y, lying flat."""
    length, spine, thick = d("length"), d("spine_width"), d("thickness")
    teeth, tooth_len = d.count("teeth", 12), d("tooth_length")
    tooth_w = d("tooth_width", min(length / (2 * teeth), 0.004))
    lay.box((0, 0, thick / 2), (length / 2, spine / 2, thick / 2), "spine")
    pitch = length / teeth
    for i in range(teeth):
        x = -length / 2 + pitch * (i + 0.5)
        lay.box(
            (x, spine / 2 + tooth_len / 2, thick / 2),
            (tooth_w / 2, tooth_len / 2 + 5e-4, thick / 2),
            "teeth",
        )
    lay.anchor("end_a", (-length / 2, 0, thick / 2))
    lay.anchor("end_b", (length / 2, 0, thick / 2))
    lay.anchor("spine", (0, 0, thick / 2))
    lay.anchor("back", (0, -spine / 2, thick / 2))
    lay.anchor("tips", (0, spine / 2 + tooth_len, thick / 2))
    lay.anchor("top", (0, 0, thick))


def _build_rake(lay: _Layout, d: _Dims) -> None:
    """A handle along x ending in a toothed head across y whose teeth point +x (flat rake, fork)."""
    handle_len, r = d("handle_length"), d("handle_radius")
    head_w, head_d, thick = d("head_width"), d("head_depth"), d("thickness")
    teeth, tooth_len = d.count("teeth", 6), d("tooth_length")
    tooth_w = d("tooth_width", min(head_w / (2 * teeth), 0.005))
    z = max(r, thick / 2)
    lay.rod((0, 0, z), (handle_len + head_d / 2, 0, z), r, "handle")
    x_head = handle_len + head_d / 2
    lay.box((x_head, 0, thick / 2), (head_d / 2, head_w / 2, thick / 2), "head")
    pitch = head_w / teeth
    for i in range(teeth):
        y = -head_w / 2 + pitch * (i + 0.5)
        lay.box(
            (handle_len + head_d + tooth_len / 2, y, thick / 2),
            (tooth_len / 2 + 5e-4, tooth_w / 2, thick / 2),
            "teeth",
        )
    lay.anchor("handle_end", (0, 0, z))
    lay.anchor("head", (x_head, 0, thick / 2))
    lay.anchor("tips", (handle_len + head_d + tooth_len, 0, thick / 2))


def _build_spatula(lay: _Layout, d: _Dims) -> None:
    """A handle along x with a flat blade at its +x end (spatula, knife, putty knife)."""
    handle_len, r = d("handle_length"), d("handle_radius")
    blade_l, blade_w, blade_t = d.triple("blade")
    lay.rod((0, 0, r), (handle_len + 0.01, 0, r), r, "handle")
    lay.box(
        (handle_len + blade_l / 2, 0, blade_t / 2), (blade_l / 2, blade_w / 2, blade_t / 2), "blade"
    )
    lay.anchor("handle_end", (0, 0, r))
    lay.anchor("blade", (handle_len + blade_l / 2, 0, blade_t / 2))
    lay.anchor("blade_tip", (handle_len + blade_l, 0, blade_t / 2))
    lay.anchor("neck", (handle_len, 0, r))


def _build_hammer(lay: _Layout, d: _Dims) -> None:
    """A handle along x with a head across y at its +x end."""
    handle_len, r = d("handle_length"), d("handle_radius")
    hx, hy, hz = d.triple("head")
    z = hz / 2
    lay.rod((0, 0, z), (handle_len, 0, z), r, "handle")
    lay.box((handle_len + hx / 2 - r, 0, z), (hx / 2, hy / 2, hz / 2), "head")
    lay.anchor("handle_end", (0, 0, z))
    lay.anchor("head", (handle_len + hx / 2 - r, 0, z))
    lay.anchor("face", (handle_len + hx / 2 - r, hy / 2, z))


def _build_screwdriver(lay: _Layout, d: _Dims) -> None:
    """Handle, shaft and flat tip along x; the tip points +x."""
    handle_len, handle_r = d("handle_length"), d("handle_radius")
    shaft_len, shaft_r = d("shaft_length"), d("shaft_radius")
    tip_w, tip_t = d("tip_width"), d("tip_thickness", 0.001)
    z = handle_r
    lay.rod((0, 0, z), (handle_len, 0, z), handle_r, "handle")
    lay.rod((handle_len - 0.01, 0, z), (handle_len + shaft_len, 0, z), shaft_r, "shaft")
    tip_len = 0.008
    lay.box(
        (handle_len + shaft_len + tip_len / 2, 0, z), (tip_len / 2, tip_w / 2, tip_t / 2), "shaft"
    )
    lay.anchor("handle_end", (0, 0, z))
    lay.anchor("tip", (handle_len + shaft_len + tip_len, 0, z))
    lay.anchor("shaft", (handle_len + shaft_len / 2, 0, z))


def _build_pliers(lay: _Layout, d: _Dims) -> None:
    """Two handles meeting at a pivot, then two parallel jaws with a gap (pliers, tongs).

    Lying flat in the xy plane; the jaws point +x and close along y.
    """
    handle_len, jaw_len = d("handle_length"), d("jaw_length")
    bar, thick, opening = d("bar_width"), d("thickness"), d("opening")
    spread = d("spread", 0.06)
    z = thick / 2
    jaw_y = opening / 2 + bar / 2
    for sign in (1.0, -1.0):
        start = np.array([0.0, sign * spread / 2, z])
        end = np.array([handle_len, sign * jaw_y, z])
        direction = end - start
        length = float(np.linalg.norm(direction))
        yaw = math.atan2(direction[1], direction[0])
        lay.box(
            (start + end) / 2,
            (length / 2 + bar / 2, bar / 2, thick / 2),
            "handle",
            rot=Rotation.from_euler("z", yaw).as_matrix(),
        )
        lay.box(
            (handle_len + jaw_len / 2, sign * jaw_y, z), (jaw_len / 2, bar / 2, thick / 2), "jaw"
        )
    lay.box((handle_len, 0, z), (bar, jaw_y + bar / 2, thick / 2), "pivot")
    lay.anchor("jaw", (handle_len + 0.7 * jaw_len, 0, z))
    lay.anchor("handle_end", (0, 0, z))
    lay.anchor("pivot", (handle_len, 0, z))


def _build_spoon(lay: _Layout, d: _Dims) -> None:
    """A bowl (spoon, ladle) with a handle rising from its rim toward -x."""
    handle_len, r = d("handle_length"), d("handle_radius")
    radius, depth, wall = d("bowl_radius"), d("bowl_depth"), d("wall")
    base = radius * 0.55
    lay.disc((0, 0, wall / 2), base, wall, "bowl", inside=1)
    run, rise = radius - base, depth - wall
    tilt = math.atan2(run, rise)
    _ring_of_boxes(
        lay,
        (base + radius) / 2 + wall / 2 * math.cos(tilt),
        wall + rise / 2,
        d.count("segments", 10),
        wall,
        rise,
        "bowl",
        tilt=tilt,
        slant=math.hypot(run, rise) + wall,
    )
    lay.rod((-radius * 0.9, 0, depth), (-radius - handle_len, 0, r), r, "handle")
    lay.anchor("handle_end", (-radius - handle_len, 0, r))
    lay.anchor("bowl", (0, 0, wall))
    lay.anchor("rim", (-radius, 0, depth))


_BUILDERS: dict[str, Callable[[_Layout, _Dims], None]] = {
    "box": _build_box,
    "stick": _build_stick,
    "capsule": _build_capsule,
    "disc": _build_disc,
    "sphere": _build_sphere,
    "ring": _build_ring,
    "bowl": _build_bowl,
    "cup": _build_cup,
    "bin": _build_bin,
    "toothed": _build_toothed,
    "rake": _build_rake,
    "spatula": _build_spatula,
    "hammer": _build_hammer,
    "screwdriver": _build_screwdriver,
    "pliers": _build_pliers,
    "spoon": _build_spoon,
}

#: Procedural kinds an ``objects.toml`` entry may use.
KINDS: tuple[str, ...] = tuple(_BUILDERS)


# --------------------------------------------------------------------------- geometry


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
                    _t3(turn.apply(pc.position)),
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
    """Lay out the spec's pieces, normalise the object frame and compute mass properties.

    Cached per spec: treat the result as read-only.
    """
    if spec.kind not in _BUILDERS:
        raise ConfigError(
            f"object {spec.name!r}: unknown kind {spec.kind!r} (known: {', '.join(KINDS)})"
        )
    lay, dims = _Layout(spec), _Dims(spec)
    _BUILDERS[spec.kind](lay, dims)
    if len(lay.pieces) > MAX_PIECES:
        raise ConfigError(
            f"object {spec.name!r}: {len(lay.pieces)} pieces, pybullet allows {MAX_PIECES} "
            "(use fewer teeth or segments)"
        )
    unused = set(spec.dims) - dims.used
    if unused:
        raise ConfigError(f"object {spec.name!r} ({spec.kind}): unknown dims {sorted(unused)}")
    unknown_tags = set(spec.piece_materials) - {piece.tag for piece in lay.pieces}
    if unknown_tags:
        raise ConfigError(
            f"object {spec.name!r}: piece_materials names no piece {sorted(unknown_tags)}"
        )
    # Normalise: footprint centred on the origin, bottom at z = 0.
    lows, highs = zip(*(piece.aabb() for piece in lay.pieces), strict=True)
    low, high = np.min(lows, axis=0), np.max(highs, axis=0)
    shift = -np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]])
    pieces = tuple(
        replace(piece, position=_t3(np.asarray(piece.position) + shift)) for piece in lay.pieces
    )
    anchors = {name: point + shift for name, point in lay.anchors.items()}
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


# --------------------------------------------------------------------------- pybullet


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
    orientation: Sequence[float] = _IDENTITY,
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

    def set_pose(self, position: Sequence[float], orientation: Sequence[float] = _IDENTITY) -> None:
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
