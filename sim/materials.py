"""Simulated materials: the physical properties a piece of an object gets from what it is made of.

The values live in ``sim/materials.toml`` so they can be tuned without touching code. Each
material knows its density (an object's mass follows from its volume), friction, restitution,
contact stiffness and damping (foam is light and soft, metal heavy and stiff) and whether a
piercing tool can go into it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

from scorers.errors import ConfigError

MATERIALS_TOML = Path(__file__).with_name("materials.toml")

#: The materials every catalogue must be able to use (the SCiO data covers exactly these).
MATERIAL_NAMES: tuple[str, ...] = ("metal", "wood", "plastic", "paper", "foam")

_FIELDS = (
    "density",
    "lateral_friction",
    "spinning_friction",
    "rolling_friction",
    "restitution",
    "contact_stiffness",
    "contact_damping",
)


@dataclass(frozen=True)
class Material:
    """Physical properties of one material (SI units)."""

    name: str
    density: float  # kg/m^3
    lateral_friction: float
    spinning_friction: float
    rolling_friction: float
    restitution: float
    contact_stiffness: float  # N/m
    contact_damping: float  # N s/m
    pierceable: bool
    colour: tuple[float, float, float, float]

    def dynamics_kwargs(self) -> dict[str, float]:
        """Keyword arguments for ``pybullet.changeDynamics`` that give a body this material."""
        return {
            "lateralFriction": self.lateral_friction,
            "spinningFriction": self.spinning_friction,
            "rollingFriction": self.rolling_friction,
            "restitution": self.restitution,
            "contactStiffness": self.contact_stiffness,
            "contactDamping": self.contact_damping,
        }


def _parse_material(name: str, table: object, path: Path) -> Material:
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [{name}] must be a table of properties")
    missing = [field for field in (*_FIELDS, "pierceable", "colour") if field not in table]
    if missing:
        raise ConfigError(f"{path}: [{name}] lacks {', '.join(missing)}")
    values: dict[str, float] = {}
    for field in _FIELDS:
        value = table[field]
        if not isinstance(value, int | float) or isinstance(value, bool) or value < 0:
            raise ConfigError(f"{path}: [{name}] {field} must be a non-negative number")
        values[field] = float(value)
    if values["density"] <= 0 or values["contact_stiffness"] <= 0:
        raise ConfigError(f"{path}: [{name}] density and contact_stiffness must be positive")
    if not isinstance(table["pierceable"], bool):
        raise ConfigError(f"{path}: [{name}] pierceable must be true or false")
    colour = table["colour"]
    if not (isinstance(colour, list) and len(colour) == 4):
        raise ConfigError(f"{path}: [{name}] colour must be [r, g, b, a]")
    return Material(
        name=name,
        pierceable=table["pierceable"],
        colour=(float(colour[0]), float(colour[1]), float(colour[2]), float(colour[3])),
        **values,
    )


def load_materials(path: Path | None = None) -> dict[str, Material]:
    """Read the materials table (default ``sim/materials.toml``), keyed by material name."""
    path = path or MATERIALS_TOML
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"cannot read materials {path}: {error}") from error
    materials = {name: _parse_material(name, table, path) for name, table in data.items()}
    absent = [name for name in MATERIAL_NAMES if name not in materials]
    if absent:
        raise ConfigError(f"{path}: no entry for material(s) {', '.join(absent)}")
    return materials


@cache
def default_materials() -> dict[str, Material]:
    """The materials of ``sim/materials.toml``, read once."""
    return load_materials()


def material(name: str) -> Material:
    """One material by name; ConfigError naming the known ones if it is unknown."""
    materials = default_materials()
    if name not in materials:
        raise ConfigError(f"unknown material {name!r} (known: {', '.join(sorted(materials))})")
    return materials[name]
