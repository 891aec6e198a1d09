"""Scenes: catalogue objects laid out on the table so that an action can be done with them.

``make_scene(action, n_objects, seed)`` picks a known-good construction (an action part, a
handle and how they attach) from the rules in ``sim/scenes.toml``, optionally a working
substitute, fills up with other catalogue objects, and lays everything out without overlap,
within the Panda's reach and clear of the action's fixture zone. The rules are data; each is
checked against the catalogue's capabilities here and proven by sim-arm's physics tests.
A scene is a plain description; ``Scene.build(world)`` puts it into a world.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

from scorers.errors import ConfigError, InputError
from sim.bodies import SimObject
from sim.catalogue import ObjectSpec, default_catalogue
from sim.geometry import Geometry, build_geometry
from sim.materials import material
from sim.tasks import ACTIONS
from sim.world import TABLE_EXTENT, TABLE_HEIGHT, World, yaw_quaternion

SCENES_TOML = Path(__file__).with_name("scenes.toml")
ATTACHMENTS = ("pierce", "grasp", "magnetic")
#: How many sets of filler objects make_scene tries before giving up.
FILLER_DRAWS = 8


@dataclass(frozen=True)
class Construction:
    """A known-good construction: ``part`` (the action part) attached to ``handle``."""

    action: str
    part: str
    handle: str
    attachment: str


@dataclass(frozen=True)
class Placement:
    """Where one object goes: footprint centre (x, y) on the table and yaw (rad) about z."""

    name: str
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class Layout:
    """Where objects may be put (see ``[layout]`` in scenes.toml)."""

    reach_min: float
    reach_max: float
    reach_outer: float
    table_margin: float
    clearance: float
    placement_tries: int
    layout_restarts: int
    settle_time: float


@dataclass(frozen=True)
class SceneRules:
    """Everything ``sim/scenes.toml`` declares."""

    layout: Layout
    fixture_zones: dict[str, tuple[float, float, float, float]]
    constructions: tuple[Construction, ...]
    substitutes: dict[str, tuple[str, ...]]
    demos: dict[str, dict]
    corridors: dict[str, float] = field(default_factory=dict)  # action -> half width (m)


@dataclass(frozen=True)
class Scene:
    """A laid-out scene for an action."""

    name: str
    action: str
    seed: int
    placements: tuple[Placement, ...]
    constructions: tuple[Construction, ...]  # known-good constructions present in the scene
    substitutes: tuple[str, ...]  # known-good substitutes present in the scene
    fixture_zone: tuple[float, float, float, float]  # (x_min, x_max, y_min, y_max), kept free

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(placement.name for placement in self.placements)

    @property
    def fixture_origin(self) -> np.ndarray:
        """Centre of the fixture zone on the table top (world, z = table height)."""
        x0, x1, y0, y1 = self.fixture_zone
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2, TABLE_HEIGHT])

    def as_dict(self) -> dict:
        """Plain data (for JSON output and logs)."""
        return {
            "name": self.name,
            "action": self.action,
            "seed": self.seed,
            "objects": [
                {"name": pl.name, "x": round(pl.x, 4), "y": round(pl.y, 4), "yaw": round(pl.yaw, 4)}
                for pl in self.placements
            ],
            "constructions": [
                {"part": c.part, "handle": c.handle, "attachment": c.attachment}
                for c in self.constructions
            ],
            "substitutes": list(self.substitutes),
            "fixture_zone": list(self.fixture_zone),
        }

    def build(self, world: World, *, settle: bool = True) -> dict[str, SimObject]:
        """Add the scene's objects to ``world``, let them settle and ``world.save()``."""
        added = {}
        for placement in self.placements:
            added[placement.name] = world.add_object(
                placement.name, (placement.x, placement.y), yaw_quaternion(placement.yaw)
            )
        if settle:
            world.step(max(1, round(scene_rules().layout.settle_time / world.time_step)))
        world.save()
        return added


# --------------------------------------------------------------------------- rules


def _zone(value: object, where: str) -> tuple[float, float, float, float]:
    if not (isinstance(value, list) and len(value) == 4):
        raise ConfigError(f"{where} must be [x_min, x_max, y_min, y_max]")
    x0, x1, y0, y1 = (float(v) for v in value)
    if not (x0 < x1 and y0 < y1):
        raise ConfigError(f"{where}: empty zone {value}")
    return (x0, x1, y0, y1)


def _corridors(table: object, where: str) -> dict[str, float]:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table of action = half width (m)")
    corridors = {}
    for action, value in table.items():
        if action not in ACTIONS:
            raise ConfigError(f"{where}.{action}: unknown action (one of {', '.join(ACTIONS)})")
        if not isinstance(value, int | float) or not 0 < float(value) < 0.3:
            raise ConfigError(f"{where}.{action} must be a half width in metres, got {value!r}")
        corridors[action] = float(value)
    return corridors


def load_scene_rules(path: Path | None = None) -> SceneRules:
    """Read and check ``sim/scenes.toml`` (layout, fixture zones, rules, demos)."""
    path = path or SCENES_TOML
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"cannot read scene rules {path}: {error}") from error
    try:
        layout = Layout(**data["layout"])
    except (KeyError, TypeError) as error:
        raise ConfigError(f"{path}: bad [layout] ({error})") from error
    zones = {
        a: _zone(v, f"{path}: fixture_zone.{a}") for a, v in data.get("fixture_zone", {}).items()
    }
    constructions = tuple(
        Construction(
            action=str(c.get("action")),
            part=str(c.get("part")),
            handle=str(c.get("handle")),
            attachment=str(c.get("attachment")),
        )
        for c in data.get("construction", [])
    )
    substitutes = {a: tuple(names) for a, names in data.get("substitute", {}).items()}
    corridors = _corridors(data.get("approach_corridor", {}), f"{path}: approach_corridor")
    rules = SceneRules(
        layout, zones, constructions, substitutes, dict(data.get("demo", {})), corridors
    )
    problems = check_rules(rules, default_catalogue())
    if problems:
        raise ConfigError(f"{path}: " + "; ".join(problems))
    return rules


@cache
def scene_rules() -> SceneRules:
    """The rules of ``sim/scenes.toml``, read and checked once."""
    return load_scene_rules()


def thinnest_piece(geometry: Geometry) -> float:
    """Smallest extent of any piece (m): what grasping jaws must close on."""
    widths = []
    for piece in geometry.pieces:
        if piece.shape == "box":
            widths.append(2.0 * min(piece.size))
        elif piece.shape == "sphere":
            widths.append(2.0 * piece.size[0])
        else:
            radius, length = piece.size
            widths.append(min(2.0 * radius, length if piece.shape == "cylinder" else 2 * radius))
    return min(widths)


def attachment_problem(
    construction: Construction, part: ObjectSpec, handle: ObjectSpec
) -> str | None:
    """Why the catalogue's capabilities rule out this attachment, or None when they allow it."""
    kind = construction.attachment
    if kind == "pierce":
        if handle.capabilities.pierce is None:
            return f"{handle.name} is not a piercing tool"
        if not material(part.material).pierceable:
            return f"{part.name} ({part.material}) is not pierceable"
    elif kind == "grasp":
        grasp = handle.capabilities.grasp
        if grasp is None:
            return f"{handle.name} is not a grasping tool"
        if thinnest_piece(build_geometry(part)) > grasp.opening:
            return f"{part.name} has nothing thin enough for {handle.name}'s {grasp.opening} m jaws"
    elif kind == "magnetic":
        part_caps, handle_caps = part.capabilities, handle.capabilities
        carries = (
            isinstance(handle_caps.magnets, tuple) and handle_caps.magnets and part_caps.magnetic
        ) or (isinstance(part_caps.magnets, tuple) and part_caps.magnets and handle_caps.magnetic)
        if not carries:
            return f"{part.name} and {handle.name} do not have a magnet meeting a magnet or steel"
    else:
        return f"unknown attachment {kind!r} (one of {', '.join(ATTACHMENTS)})"
    return None


def check_rules(rules: SceneRules, catalogue: dict[str, ObjectSpec]) -> list[str]:
    """Every inconsistency between the rules and the catalogue, as messages."""
    problems = []
    for action in ACTIONS:
        if action not in rules.fixture_zones:
            problems.append(f"no fixture_zone for {action}")
        if not any(c.action == action for c in rules.constructions):
            problems.append(f"no known-good construction for {action}")
    for c in rules.constructions:
        where = f"construction {c.action}: {c.part} + {c.handle}"
        if c.action not in ACTIONS:
            problems.append(f"{where}: unknown action")
            continue
        missing = [name for name in (c.part, c.handle) if name not in catalogue]
        if missing:
            problems.append(f"{where}: not in the catalogue: {', '.join(missing)}")
            continue
        problem = attachment_problem(c, catalogue[c.part], catalogue[c.handle])
        if problem:
            problems.append(f"{where} ({c.attachment}): {problem}")
    for action, names in rules.substitutes.items():
        problems += [
            f"substitute {action}: {n} not in the catalogue" for n in names if n not in catalogue
        ]
    return problems


# --------------------------------------------------------------------------- layout


@dataclass(frozen=True)
class Footprints:
    """Footprint rectangles on the table (vectorised over K rectangles)."""

    centres: np.ndarray  # (K, 2)
    half: np.ndarray  # (K, 2) half extents along the object's own x and y
    ux: np.ndarray  # (K, 2) the object's x direction in the world
    uy: np.ndarray  # (K, 2) the object's y direction

    @staticmethod
    def of(geometry: Geometry, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> Footprints:
        low, high = geometry.aabb
        c, s = np.cos(yaw), np.sin(yaw)
        ux, uy = np.stack([c, s], 1), np.stack([-s, c], 1)
        middle = (low[:2] + high[:2]) / 2  # the object origin is the footprint centre; be safe
        centres = np.stack([x, y], 1) + middle[0] * ux + middle[1] * uy
        half = np.broadcast_to((high[:2] - low[:2]) / 2, centres.shape)
        return Footprints(centres, half, ux, uy)

    @staticmethod
    def box(zone: Sequence[float]) -> Footprints:
        x0, x1, y0, y1 = zone
        return Footprints(
            np.array([[(x0 + x1) / 2, (y0 + y1) / 2]]),
            np.array([[(x1 - x0) / 2, (y1 - y0) / 2]]),
            np.array([[1.0, 0.0]]),
            np.array([[0.0, 1.0]]),
        )

    @staticmethod
    def strip(start: np.ndarray, end: np.ndarray, half_width: float) -> Footprints:
        """The rectangle of half width ``half_width`` around the segment ``start``-``end``."""
        along = np.asarray(end, float) - np.asarray(start, float)
        length = float(np.linalg.norm(along))
        ux = along / length
        return Footprints(
            ((np.asarray(start, float) + np.asarray(end, float)) / 2)[None, :],
            np.array([[length / 2, half_width]]),
            ux[None, :],
            np.array([[-ux[1], ux[0]]]),
        )

    def take(self, index: int) -> Footprints:
        keep = slice(index, index + 1)
        return Footprints(self.centres[keep], self.half[keep], self.ux[keep], self.uy[keep])

    def corners(self) -> np.ndarray:
        """(K, 4, 2) corner points."""
        hx = self.half[:, :1, None] * self.ux[:, None, :]
        hy = self.half[:, 1:, None] * self.uy[:, None, :]
        signs = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
        return self.centres[:, None, :] + signs[None, :, :1] * hx + signs[None, :, 1:] * hy

    def radius_along(self, axes: np.ndarray) -> np.ndarray:
        """Half width along per-pair axes (K, M, 2) -> (K, M)."""
        return self.half[:, None, 0] * np.abs(np.einsum("kd,kmd->km", self.ux, axes)) + self.half[
            :, None, 1
        ] * np.abs(np.einsum("kd,kmd->km", self.uy, axes))

    def overlaps(self, other: Footprints, clearance: float) -> np.ndarray:
        """(K, M) separating-axis test, with ``clearance`` added to the gap needed."""
        between = other.centres[None, :, :] - self.centres[:, None, :]
        k, m = len(self.centres), len(other.centres)
        candidate_axes = (
            np.broadcast_to(self.ux[:, None, :], (k, m, 2)),
            np.broadcast_to(self.uy[:, None, :], (k, m, 2)),
            np.broadcast_to(other.ux[None, :, :], (k, m, 2)),
            np.broadcast_to(other.uy[None, :, :], (k, m, 2)),
        )
        overlapping = np.ones((k, m), dtype=bool)
        for axes in candidate_axes:
            gap = np.abs(np.einsum("kmd,kmd->km", between, axes))
            reach = self.radius_along(axes) + other.radius_along(np.swapaxes(axes, 0, 1)).T
            overlapping &= gap <= reach + clearance
        return overlapping

    def distance_to_origin(self) -> np.ndarray:
        local = np.stack([-(self.centres * self.ux).sum(1), -(self.centres * self.uy).sum(1)], 1)
        return np.linalg.norm(np.maximum(np.abs(local) - self.half, 0.0), axis=1)


def approach_corridor(zone: Sequence[float], half_width: float) -> Footprints:
    """The strip from the fixture zone's centre straight back to the Panda's base axis."""
    x0, x1, y0, y1 = zone
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return Footprints.strip(np.zeros(2), centre, half_width)


def footprints_allowed(
    prints: Footprints,
    layout: Layout,
    zone: Sequence[float],
    corridor: Footprints | None = None,
) -> np.ndarray:
    """Which footprints are within reach (centre within ``reach_max``, every part between
    ``reach_min`` and ``reach_outer``), on the table (with margin), clear of the zone and of
    the approach corridor when there is one."""
    corners = prints.corners()
    x0, x1, y0, y1 = TABLE_EXTENT
    m = layout.table_margin
    on_table = (
        (corners[..., 0] >= x0 + m).all(1)
        & (corners[..., 0] <= x1 - m).all(1)
        & (corners[..., 1] >= y0 + m).all(1)
        & (corners[..., 1] <= y1 - m).all(1)
    )
    reach = (
        (np.linalg.norm(prints.centres, axis=1) <= layout.reach_max)
        & (np.linalg.norm(corners, axis=2).max(1) <= layout.reach_outer)
        & (prints.distance_to_origin() >= layout.reach_min)
    )
    clear = ~prints.overlaps(Footprints.box(zone), layout.clearance)[:, 0]
    if corridor is not None:
        clear &= ~prints.overlaps(corridor, layout.clearance)[:, 0]
    return on_table & reach & clear


def _candidates(geometry: Geometry, layout: Layout, rng: np.random.Generator) -> tuple:
    """Random poses, uniform over the reach annulus; long objects fit best lying tangentially,
    so half the yaws are near the tangent."""
    k = layout.placement_tries
    radius = np.sqrt(rng.uniform(layout.reach_min**2, layout.reach_max**2, k))
    bearing = rng.uniform(-math.pi / 2, math.pi / 2, k)
    tangential = rng.uniform(size=k) < 0.5
    yaw = np.where(
        tangential,
        bearing + math.pi / 2 + rng.normal(0.0, 0.2, k),
        rng.uniform(-math.pi, math.pi, k),
    )
    x, y = radius * np.cos(bearing), radius * np.sin(bearing)
    return x, y, yaw, Footprints.of(geometry, x, y, yaw)


def _layout(
    names: list[str], action: str, rng: np.random.Generator, rules: SceneRules
) -> tuple[Placement, ...]:
    layout, zone = rules.layout, rules.fixture_zones[action]
    corridor = (
        approach_corridor(zone, rules.corridors[action]) if action in rules.corridors else None
    )
    geometries = {name: build_geometry(default_catalogue()[name]) for name in names}
    # Big footprints first: they are the hard ones to fit.
    order = sorted(names, key=lambda n: -float(np.prod(geometries[n].dimensions[:2])))
    for _ in range(layout.layout_restarts):
        placements: dict[str, Placement] = {}
        placed: Footprints | None = None
        for name in order:
            x, y, yaw, prints = _candidates(geometries[name], layout, rng)
            valid = footprints_allowed(prints, layout, zone, corridor)
            if placed is not None:
                valid &= ~prints.overlaps(placed, layout.clearance).any(axis=1)
            if not valid.any():
                break  # this object did not fit: start the layout over
            i = int(np.argmax(valid))
            placements[name] = Placement(name, float(x[i]), float(y[i]), float(yaw[i]))
            chosen = prints.take(i)
            placed = (
                chosen
                if placed is None
                else Footprints(
                    *(
                        np.concatenate([a, b])
                        for a, b in zip(
                            (placed.centres, placed.half, placed.ux, placed.uy),
                            (chosen.centres, chosen.half, chosen.ux, chosen.uy),
                            strict=True,
                        )
                    )
                )
            )
        if len(placements) == len(order):
            return tuple(placements[name] for name in names)
    raise ConfigError(f"cannot lay out {len(names)} objects for {action} without overlap: {names}")


# --------------------------------------------------------------------------- scenes


def _present(
    action: str, names: list[str], rules: SceneRules
) -> tuple[tuple[Construction, ...], tuple[str, ...]]:
    chosen = set(names)
    constructions = tuple(
        c for c in rules.constructions if c.action == action and {c.part, c.handle} <= chosen
    )
    substitutes = tuple(n for n in rules.substitutes.get(action, ()) if n in chosen)
    return constructions, substitutes


def _check_action(action: str) -> None:
    if action not in ACTIONS:
        raise InputError(f"unknown action {action!r} for a scene (one of {', '.join(ACTIONS)})")


def make_scene(
    action: str, n_objects: int = 10, seed: int = 0, *, substitute: bool = False
) -> Scene:
    """A scene for ``action`` with ``n_objects`` objects, deterministic for ``seed``.

    It holds at least one known-good construction; with ``substitute`` also a known-good
    substitute, and without it no object meant as a substitute for the action.
    """
    _check_action(action)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"a scene's seed must be a non-negative integer, got {seed!r}")
    rules = scene_rules()
    needed = 2 + int(substitute)
    if n_objects < needed:
        raise InputError(f"a {action} scene needs at least {needed} objects, got {n_objects}")
    rng = np.random.default_rng([seed, ACTIONS.index(action)])
    options = [c for c in rules.constructions if c.action == action]
    construction = options[rng.integers(len(options))]
    names = [construction.part, construction.handle]
    if substitute:
        candidates = [n for n in rules.substitutes.get(action, ()) if n not in names]
        if not candidates:
            raise ConfigError(f"no known-good substitute for {action} in {SCENES_TOML.name}")
        names.append(candidates[rng.integers(len(candidates))])
    excluded = set(rules.substitutes.get(action, ())) | {
        spec.name for spec in default_catalogue().values() if f"substitute-{action}" in spec.roles
    }
    fillers = [
        n for n in default_catalogue() if n not in names and (substitute or n not in excluded)
    ]
    if n_objects - len(names) > len(fillers):
        raise InputError(
            f"n_objects {n_objects} exceeds the {len(fillers) + len(names)} objects available"
        )
    for _ in range(FILLER_DRAWS):
        picks = rng.choice(len(fillers), size=n_objects - len(names), replace=False)
        chosen = names + [fillers[i] for i in sorted(picks)]
        try:
            placements = _layout(chosen, action, rng, rules)
            break
        except ConfigError:
            continue  # these objects do not fit together: draw other fillers
    else:
        raise ConfigError(f"cannot lay out {n_objects} objects for {action} (seed {seed})")
    constructions, substitutes = _present(action, chosen, rules)
    return Scene(
        name=f"{action}-seed{seed}",
        action=action,
        seed=seed,
        placements=placements,
        constructions=constructions,
        substitutes=substitutes,
        fixture_zone=rules.fixture_zones[action],
    )


def demo_names() -> tuple[str, ...]:
    """Names of the demo scenes in scenes.toml."""
    return tuple(scene_rules().demos)


def demo_scene(name: str) -> Scene:
    """A named demo scene from scenes.toml (``squeegee-demo``, ``hit-demo``, ...)."""
    rules = scene_rules()
    if name not in rules.demos:
        raise InputError(f"unknown demo scene {name!r} (known: {', '.join(rules.demos)})")
    entry = rules.demos[name]
    action, seed = str(entry.get("action")), int(entry.get("seed", 0))
    _check_action(action)
    if "objects" not in entry:
        scene = make_scene(
            action,
            int(entry.get("n_objects", 10)),
            seed,
            substitute=bool(entry.get("substitute", False)),
        )
        return replace(scene, name=name)
    names = [str(n) for n in entry["objects"]]
    unknown = [n for n in names if n not in default_catalogue()]
    if unknown or len(set(names)) != len(names):
        raise ConfigError(f"demo {name}: unknown or repeated objects {unknown or names}")
    constructions, substitutes = _present(action, names, rules)
    if not constructions:
        raise ConfigError(f"demo {name}: no known-good {action} construction among its objects")
    rng = np.random.default_rng([seed, ACTIONS.index(action)])
    return Scene(
        name,
        action,
        seed,
        _layout(names, action, rng, rules),
        constructions,
        substitutes,
        rules.fixture_zones[action],
    )
