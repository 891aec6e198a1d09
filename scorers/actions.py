"""The actions a tool can serve, the materials the scorers know, and which suit which.

The action-to-material table is data, not code: ``scorers/data/action_materials.toml``
(a user may edit it and retrain the material scorer).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

from scorers.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ACTIONS: tuple[str, ...] = ("hit", "scoop", "flip", "screw", "rake", "squeegee", "cut", "poke")
#: The actions a tool can be constructed for (cut and poke only have substitutes); the
#: simulator judges each (its registry, ``sim.tasks``, says which of ACTIONS it can judge;
#: tests/sim/test_tasks.py checks the two agree).
CONSTRUCTION_ACTIONS: tuple[str, ...] = ACTIONS[:6]
#: Actions whose action part is narrower than their handle (a screwdriver's tip, an awl);
#: for every other action the head is the wider end (``scorers.alignment`` splits a
#: canonical tool so).
NARROW_HEAD_ACTIONS: frozenset[str] = frozenset({"screw", "poke"})
MATERIALS: tuple[str, ...] = ("metal", "wood", "plastic", "paper", "foam")
# Materials a piercing handle can go through (DESIGN.md: foam and paper).
PIERCEABLE_MATERIALS: frozenset[str] = frozenset({"foam", "paper"})

ACTION_MATERIALS_PATH = Path(__file__).resolve().parent / "data" / "action_materials.toml"


def read_toml(path: Path) -> dict:
    """A TOML data file's document; InputError naming the file if missing or invalid."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None


def check_action(name: str) -> str:
    """Return ``name`` if it is a known action, else raise InputError listing the known ones."""
    if name not in ACTIONS:
        raise InputError(f"unknown action {name!r} (known: {', '.join(ACTIONS)})")
    return name


def load_action_materials(path: str | os.PathLike[str] | None = None) -> dict[str, frozenset[str]]:
    """Read the action-to-material table: ``{action: frozenset of suitable materials}``.

    Every action in ``ACTIONS`` must be listed, with at least one material; raise
    InputError naming the file and the entry otherwise.
    """
    path = Path(path) if path is not None else ACTION_MATERIALS_PATH
    document = read_toml(path)
    table = document.get("actions")
    if not isinstance(table, dict):
        raise InputError(f"{path}: expected an [actions] table")
    unknown = sorted(set(table) - set(ACTIONS))
    if unknown:
        raise InputError(f"{path}: unknown action {unknown[0]!r} (known: {', '.join(ACTIONS)})")
    result = {}
    for action in ACTIONS:
        if action not in table:
            raise InputError(f"{path}: action {action!r} is missing from [actions]")
        materials = table[action]
        if (
            not isinstance(materials, list)
            or not materials
            or not all(isinstance(m, str) and m.strip() for m in materials)
        ):
            raise InputError(f"{path}: [actions].{action} must be a non-empty list of names")
        result[action] = frozenset(m.strip().lower() for m in materials)
    return result


def table_digest(table: dict[str, frozenset[str]]) -> str:
    """A stable sha256 of a table's content, recorded in model cards to detect edits."""
    text = ";".join(f"{action}={','.join(sorted(table[action]))}" for action in sorted(table))
    return hashlib.sha256(text.encode()).hexdigest()


SIMULATOR_SCANS_PATH = Path(__file__).resolve().parent / "data" / "simulator_scans.toml"


def load_simulator_scans(
    path: str | os.PathLike[str] | None = None,
) -> tuple[dict[str, tuple[str, ...]], frozenset[str]]:
    """The real objects the simulated SCiO scans, per material, and those of them the
    simulator's material model also trains on (``in_sample``)."""
    path = Path(path) if path is not None else SIMULATOR_SCANS_PATH
    document = read_toml(path)
    objects = document.get("objects")
    if not isinstance(objects, dict) or set(objects) != set(MATERIALS):
        raise InputError(f"{path}: [objects] must list every one of {', '.join(MATERIALS)}")
    table = {}
    for material, names in objects.items():
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise InputError(f"{path}: objects.{material} must be a non-empty list of ids")
        table[material] = tuple(names)
    in_sample = document.get("in_sample", [])
    if not isinstance(in_sample, list) or not all(isinstance(n, str) for n in in_sample):
        raise InputError(f"{path}: in_sample must be a list of object ids")
    return table, frozenset(in_sample)
