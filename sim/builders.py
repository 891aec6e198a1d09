"""One builder per procedural kind: a catalogue spec's ``dims`` laid out as pieces and anchors.

A spec's *kind* selects a builder that lays out *pieces* (``sim.pieces``: boxes,
cylinders, capsules, spheres) in the object frame and names *anchors* (points a scene or
an attachment refers to, e.g. a stick's ``end_a``); concave objects (bowls, cups, bins,
combs) are unions of convex pieces. :func:`lay_out` runs the builder and checks the
spec against what it used; ``sim.geometry`` then normalises the frame and adds the
mass properties. To add a kind, write ``_build_<kind>`` and list it in ``_BUILDERS``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from scorers.errors import ConfigError
from sim.catalogue import ObjectSpec
from sim.pieces import NO_ROTATION, Piece, tuple3

#: pybullet's compound shapes hold at most 16 children (more crash the physics server).
MAX_PIECES = 16
#: The least thickness (m) of a hollow object's floor or lid disc in collisions. pybullet's
#: contact between a table and a cylinder about 1 mm thick jitters: a bowl, spoon or can
#: standing on such a disc crept across the table (up to 20 mm in 2.5 s) and never
#: settled; at 4 mm none of the 60 benchmark scenes' objects moves 0.5 mm in 2.5 s.
FLOOR_COLLISION = 0.004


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
        quat = NO_ROTATION if rot is None else tuple(Rotation.from_matrix(rot).as_quat())
        self.pieces.append(
            Piece("box", tuple(map(float, half)), tuple3(centre), quat, self.material(tag), tag)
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
            Piece(shape, (radius, length), tuple3((a + b) / 2), quat, self.material(tag), tag)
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
            Piece(
                "cylinder", (radius, thickness), tuple3(centre), NO_ROTATION, material, tag, thicken
            )
        )

    def anchor(self, name: str, point: Sequence[float]) -> None:
        self.anchors[name] = np.asarray(point, dtype=float)


def _quat_z_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion turning the z axis onto ``direction`` (unit)."""
    z = np.array([0.0, 0.0, 1.0])
    cross = np.cross(z, direction)
    norm = np.linalg.norm(cross)
    if norm < 1e-9:
        return NO_ROTATION if direction[2] > 0 else (1.0, 0.0, 0.0, 0.0)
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
    lay.pieces.append(
        Piece("sphere", (r,), (0.0, 0.0, r), NO_ROTATION, lay.material("body"), "body")
    )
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


def lay_out(spec: ObjectSpec) -> tuple[list[Piece], dict[str, np.ndarray]]:
    """The pieces and anchors of ``spec`` as its kind's builder lays them out.

    Raises ConfigError for an unknown kind, too many pieces for pybullet, ``dims`` the
    builder does not use, or ``piece_materials`` that name no piece.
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
    return lay.pieces, lay.anchors
