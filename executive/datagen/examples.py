"""Generate the example recorded dataset (``examples/``) from the simulator.

Run: ``python -m executive.datagen.examples --out examples/ --seed 0``. Deterministic for
a seed. It writes the recorded-data format of ``docs/benchmarks.md``:

- ``objects/NAME.ply``: every catalogue object (``sim/objects.toml``), alone on the
  table at a seeded yaw, rendered once by the simulated camera (the executive's view)
  and cut out of the depth image by the segmentation mask pybullet renders with it;
  world-frame points, seeded subsample to at most ``MAX_POINTS``, binary PLY;
- ``scio.csv``: a SCiO Lab export laid out like the real ``everyday_objects.csv``
  (metadata rows, header, types row, one row per scan; the spectrum columns only, no
  raw white-reference or sample columns) with 1-3 ``sim.scio`` scans per object at the
  top of its surface (the material column says what the probe read);
- ``objects.json``: each object's capabilities as ``executive rank`` reads them, magnet
  points in the frame of the object's cloud;
- ``sets.json``: construction, substitution and arbitration sets (``"kind"`` says which)
  of ``SET_OBJECTS`` objects from ``sim.scenes.make_scene`` scenes, whose truth is
  physics-checked: every known-good construction or substitute in the scene is built
  and validated in the simulator exactly as ``executive bench sim`` does, and the truth
  is the one that works with the largest margin (measured value / success threshold).
  An arbitration set holds the best known-good construction and a substitute: in odd
  sets the scene's known-good substitute, in even sets (scenes without one) the best of
  every object validated as a substitute; the preferred option is the one that works
  when the other does not, else the one with a clearly larger margin, else (a tie) the
  substitute. Each set
  keeps its scene seed and the physics outcomes in ``"physics"`` (extra keys the loader
  ignores).
- ``README.md``: what is in the folder and how it was made.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scorers.actions import CONSTRUCTION_ACTIONS as ACTIONS
from scorers.errors import InputError

#: Sets per kind per action.
DEFAULT_COUNTS = {"construction": 3, "substitution": 3, "arbitration": 2}
SET_OBJECTS = 8
MAX_POINTS = 2048
#: Where each object is rendered: the table point (x, y) in front of the robot, in view.
RENDER_AT = (0.5, 0.0)
#: Scene seeds tried per set before giving up (a seed whose known-good rules all fail
#: physically is skipped).
SEED_TRIES = 12
#: Seed offsets per kind, so that no two sets share a scene.
SEED_OFFSETS = {"construction": 0, "substitution": 400, "arbitration": 800}
SIGNIFICANT_DIGITS = 7
#: Margins within this fraction of each other are a tie in an arbitration set.
TIE_MARGIN = 0.1
#: Wall time of a full generation (measured on the 2-core machine, written into README).
MEASURED_MINUTES = "about 6 minutes of wall time (3 of CPU) on the loaded 2-core machine"


@dataclass(frozen=True)
class RenderedObject:
    """One object as the dataset records it."""

    name: str
    points: int
    material: str
    spectra: np.ndarray
    capabilities: dict[str, Any]


# --- objects: clouds, scans, capabilities -----------------------------------------------


def capabilities_json(obj: Any) -> dict[str, Any]:
    """The catalogue's capabilities of ``obj`` as capabilities JSON, magnets in world frame
    at the object's pose now (the frame of its cloud)."""
    capabilities = obj.spec.capabilities
    entry: dict[str, Any] = {
        "pierces": capabilities.pierce is not None,
        "grasps": capabilities.grasp is not None,
    }
    if capabilities.grasp is not None:
        entry["grasp_opening"] = capabilities.grasp.opening
    if capabilities.magnets == "anywhere":
        entry["magnets"] = "anywhere"
    elif capabilities.magnets:
        local = np.array([obj.point(ref) for ref in capabilities.magnets], dtype=float)
        entry["magnets"] = [[round(float(v), 6) for v in row] for row in obj.to_world(local)]
    return entry


def render_objects(
    names: Sequence[str], folder: Path, *, seed: int, out: Any = None
) -> list[RenderedObject]:
    """Render, cut out and write each object's cloud; scan it 1-3 times (module docstring)."""
    from scorers.io.ply import write_ply
    from sim.scio import SimScio
    from sim.world import World, yaw_quaternion

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([seed, 1])
    rendered = []
    with World(seed=seed) as world:
        scio = SimScio(world, seed=seed)
        for name in names:
            obj = world.add_object(name, RENDER_AT, yaw_quaternion(float(rng.uniform(-0.6, 0.6))))
            world.settle(max_time=1.0)
            frame = world.camera.capture()
            points = frame.points(frame.body_mask(obj.body))
            points = points[np.isfinite(points).all(axis=1)]
            if len(points) < 3:
                raise InputError(f"{name}: the camera sees only {len(points)} points of it")
            if len(points) > MAX_POINTS:
                points = points[np.sort(rng.choice(len(points), MAX_POINTS, replace=False))]
            write_ply(folder / f"{name}.ply", points)
            surface = obj.points_world(512, seed=0)
            material = scio.material_at(surface[np.argmax(surface[:, 2])])
            spectra = np.stack([scio.spectrum_of(material) for _ in range(rng.integers(1, 4))])
            rendered.append(
                RenderedObject(name, len(points), material, spectra, capabilities_json(obj))
            )
            world.remove_object(name)
            if out is not None:
                out(f"rendered {name}: {len(points)} points, {len(spectra)} {material} scans")
    return rendered


def scio_csv(objects: Sequence[RenderedObject], wavelengths: np.ndarray) -> str:
    """A SCiO Lab export of every scan (layout of ``everyday_objects.csv``, spectra only)."""
    rows = sum(len(obj.spectra) for obj in objects)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    metadata = [
        ("name", "Macgyver_Sim_Examples"),
        ("description", "Simulated SCiO scans (sim.scio) of the simulator's catalogue objects"),
        ("num_records", str(rows)),
        ("num_samples", str(len(objects))),
        ("num_wavelengths", str(len(wavelengths))),
        ("wavelengths_start", f"{wavelengths[0]:g}"),
        ("wavelengths_resolution", f"{wavelengths[1] - wavelengths[0]:g}"),
    ]
    for key, value in metadata:
        buffer.write(f"{key}, {value}\n")
    attributes = ["id", "sample_id", "sampling_time", "Object Name", "Material", "device_id"]
    attributes += ["comment", "temperature", "location", "outlier"]
    types = ["int", "unicode", "datetime", "unicode", "unicode", "unicode"]
    types += ["NoneType", "float", "NoneType", "str"]
    spectrum = [f"spectrum_{index} + {wavelengths[0]:g}" for index in range(len(wavelengths))]
    writer.writerow(attributes + spectrum)
    writer.writerow(types + ["float"] * len(wavelengths))
    row_id = 0
    for obj in objects:
        sample = uuid.uuid5(uuid.NAMESPACE_URL, f"macgyver-sim/{obj.name}")
        for scan in obj.spectra:
            row_id += 1
            cells = [str(row_id), str(sample), "12/13/26", obj.name, obj.material, "SIMULATED"]
            cells += ["None", "0", "None", "no"]
            writer.writerow(cells + [f"{value:.{SIGNIFICANT_DIGITS}g}" for value in scan])
    return buffer.getvalue()


# --- physics-checked sets --------------------------------------------------------------


def margin(trial: Any) -> float:
    """The measured value over the success threshold (every fixture succeeds at value >=
    threshold); for a tool that could not be built or measured: 0 (1 if it worked)."""
    if trial.value is None or not trial.threshold:
        return 1.0 if trial.success else 0.0
    return float(trial.value) / float(trial.threshold)


def _check(devices: Any, action: str, options: Iterable[tuple[str, tuple[str, ...], Any]]):
    from executive.datagen.sim_trials import validate_known

    checked = []
    for kind, objects, attachment in options:
        trial = validate_known(devices, kind, objects, attachment, action)
        checked.append(trial)
    return checked


def _physics(trial: Any) -> dict[str, Any]:
    return {
        "objects": list(trial.objects),
        "attachment": trial.attachment,
        "outcome": trial.outcome,
        "value": None if trial.value is None else round(float(trial.value), 4),
        "threshold": None if trial.threshold is None else round(float(trial.threshold), 4),
        "reason": trial.reason,
    }


def preference(construction: Any, substitute: Any) -> tuple[str, str]:
    """Which option an arbitration set prefers, and why: the one that works when the other
    does not; else the clearly larger margin; else (a tie) the substitute, which needs
    nothing built."""
    if construction.success != substitute.success:
        return ("construction" if construction.success else "substitution"), "only it works"
    made, sub = margin(construction), margin(substitute)
    if abs(made - sub) > TIE_MARGIN * max(abs(made), abs(sub)):
        return ("construction" if made > sub else "substitution"), "larger margin"
    return "substitution", "tie: both work as well, nothing to build"


def _best(trials: Sequence[Any], *, working: bool = True) -> Any | None:
    """The working trial with the largest margin (None if none works); with ``working``
    False, the best trial even if none works (the closest to working)."""
    pool = [trial for trial in trials if trial.success or not working]

    def key(trial: Any) -> tuple[bool, float, bool]:
        return (trial.success, margin(trial), trial.outcome != "build_failed")

    return max(pool, key=key) if pool else None


def check_scene(
    kind: str, action: str, scene_seed: int, *, objects: int, every_substitute: bool = False
) -> dict[str, Any] | None:
    """One set of ``kind`` from the scene of ``scene_seed``, or None if its truth fails.

    ``every_substitute`` (arbitration): a scene without a known-good substitute, every
    object of it validated as a substitute; the best of them is the substitution truth.
    """
    from executive.datagen.sim_trials import SceneSession, SimDevices
    from sim.scenes import make_scene

    with_substitute = kind == "substitution" or (kind == "arbitration" and not every_substitute)
    scene = make_scene(action, n_objects=objects, seed=scene_seed, substitute=with_substitute)
    constructions = [
        ("construction", (c.part, c.handle), c.attachment) for c in scene.constructions
    ]
    offered = scene.object_names if every_substitute else scene.substitutes
    substitutes = [("substitute", (name,), None) for name in offered]
    options = {
        "construction": constructions,
        "substitution": substitutes,
        "arbitration": constructions + substitutes,
    }[kind]
    devices = SimDevices(SceneSession(scene, seed=scene_seed))
    try:
        trials = _check(devices, action, options)
    finally:
        devices.close()
    record: dict[str, Any] = {"action": action, "kind": kind, "objects": list(scene.object_names)}
    physics: dict[str, Any] = {
        "scene_seed": scene_seed,
        "checked": [_physics(trial) for trial in trials],
    }
    if kind != "arbitration":
        best = _best(trials)
        if best is None:
            return None
        record["truth"] = list(best.objects)
    else:
        made = [trial for trial in trials if trial.kind == "construction"]
        subs = [trial for trial in trials if trial.kind == "substitute"]
        best_made = _best(made, working=False)
        best_sub = _best(subs, working=False)
        if best_made is None or best_sub is None or not (best_made.success or best_sub.success):
            return None
        preferred, because = preference(best_made, best_sub)
        record["truth_construction"] = list(best_made.objects)
        record["truth_substitution"] = list(best_sub.objects)
        record["preferred"] = preferred
        physics["preferred_because"] = because
        physics["substitutes"] = "every object" if every_substitute else "known-good"
    record["physics"] = physics
    return record


def physics_sets(
    actions: Sequence[str],
    counts: dict[str, int],
    *,
    seed: int,
    objects: int = SET_OBJECTS,
    out: Any = None,
) -> list[dict[str, Any]]:
    """Every set, kind by kind and action by action, numbered from 1 within each."""
    rng = np.random.default_rng([seed, 2])
    sets = []
    for kind, count in counts.items():
        for action in actions:
            number, tries = 0, 0
            scene_seed = 1000 * seed + SEED_OFFSETS[kind]
            while number < count:
                if tries >= SEED_TRIES * count:
                    raise InputError(
                        f"{kind} {action}: only {number} of {count} scenes have a truth that "
                        f"works physically after {tries} seeds"
                    )
                # Arbitration: odd sets hold a known-good substitute, even sets do not (the
                # best object as it is competes), so both options get to be preferred.
                every = kind == "arbitration" and (number + 1) % 2 == 0
                record = check_scene(
                    kind, action, scene_seed, objects=objects, every_substitute=every
                )
                scene_seed += 1
                tries += 1
                if record is None:
                    if out is not None:
                        out(f"{kind} {action} seed {scene_seed - 1}: no truth works, next seed")
                    continue
                number += 1
                # The scene lists the known-good parts first: shuffle so order tells nothing.
                names = record["objects"]
                record["objects"] = [names[i] for i in rng.permutation(len(names))]
                record = {"action": action, "set": number, **record}
                sets.append(record)
                if out is not None:
                    out(f"{kind} {action} set {number}: {_truth_text(record)}")
    return sets


def _truth_text(record: dict[str, Any]) -> str:
    if record["kind"] == "arbitration":
        return (
            f"construction {'+'.join(record['truth_construction'])}, substitute "
            f"{record['truth_substitution'][0]}, preferred {record['preferred']}"
        )
    return "+".join(record["truth"])


# --- the whole folder ------------------------------------------------------------------

#: The files of the dataset beside ``objects/`` (other files in the folder are not its).
DATASET_FILES = ("scio.csv", "objects.json", "sets.json", "README.md")


def generate(
    folder: Path,
    *,
    seed: int = 0,
    actions: Sequence[str] = ACTIONS,
    counts: dict[str, int] | None = None,
    names: Sequence[str] | None = None,
    objects: int = SET_OBJECTS,
    out: Any = None,
) -> dict[str, Any]:
    """Write the dataset into ``folder``; a summary (counts, sizes, seconds)."""
    from sim.catalogue import default_catalogue
    from sim.scio import material_library

    started = time.perf_counter()
    counts = dict(DEFAULT_COUNTS if counts is None else counts)
    folder.mkdir(parents=True, exist_ok=True)
    sets = physics_sets(actions, counts, seed=seed, objects=objects, out=out)
    physics_seconds = time.perf_counter() - started
    if names is None:
        names = sorted(default_catalogue())
    missing = sorted({name for record in sets for name in record["objects"]} - set(names))
    if missing:
        raise InputError(f"sets name objects that are not rendered: {', '.join(missing)}")
    objects_dir = folder / "objects"
    for stale in objects_dir.glob("*.ply") if objects_dir.is_dir() else ():
        stale.unlink()
    rendered = render_objects(names, objects_dir, seed=seed, out=out)
    wavelengths = material_library().wavelengths
    (folder / "scio.csv").write_text(scio_csv(rendered, wavelengths), encoding="utf-8")
    capabilities = {obj.name: obj.capabilities for obj in rendered}
    (folder / "objects.json").write_text(json.dumps(capabilities, indent=1) + "\n")
    (folder / "sets.json").write_text(json.dumps(sets, indent=1) + "\n")
    summary = {
        "seed": seed,
        "objects": len(rendered),
        "scans": int(sum(len(obj.spectra) for obj in rendered)),
        "sets": {kind: sum(r["kind"] == kind for r in sets) for kind in counts},
        "physics_seconds": round(physics_seconds, 1),
        "seconds": round(time.perf_counter() - started, 1),
    }
    (folder / "README.md").write_text(readme(summary, sets, rendered, objects), encoding="utf-8")
    written = [*objects_dir.glob("*.ply"), *(folder / name for name in DATASET_FILES)]
    summary["bytes"] = sum(path.stat().st_size for path in written if path.is_file())
    return summary


def readme(
    summary: dict[str, Any],
    sets: Sequence[dict[str, Any]],
    rendered: Sequence[RenderedObject],
    set_objects: int,
) -> str:
    """The folder's README: what is in it and how it was made."""
    points = [obj.points for obj in rendered]
    lines = [
        "# Example recorded dataset (generated from the simulator)",
        "",
        "Every `executive bench` subcommand can be tried on this folder without external",
        "data, e.g. `executive bench construction --data examples/`. The format is the",
        "recorded-data format of `docs/benchmarks.md`.",
        "",
        f"Regenerate (deterministic for a seed; it took {MEASURED_MINUTES}):",
        "",
        "```",
        f"python -m executive.datagen.examples --out examples/ --seed {summary['seed']}",
        "```",
        "",
        "## Contents",
        "",
        f"- `objects/NAME.ply`: {summary['objects']} objects (the whole simulator catalogue,",
        "  `sim/objects.toml`). Each was put alone on the table at a seeded yaw, rendered once",
        "  by the simulated camera (the executive's view, 640x480) and cut out of the depth",
        "  image by the segmentation mask pybullet renders with it: one single view, world",
        f"  frame (metres, z up, table top at z = 0.62), at most {MAX_POINTS} points (seeded",
        f"  subsample; {min(points)}-{max(points)} points per object), binary PLY.",
        f"- `scio.csv`: {summary['scans']} simulated SCiO scans (`sim.scio`: real scans of the",
        "  object's material with measured scan-to-scan variation), 1-3 per object, in the",
        "  layout of a SCiO Lab export (metadata rows, header, types row; spectrum columns",
        "  only). `Material` is what the probe read at the top of the object.",
        "- `objects.json`: capabilities as `executive rank --capabilities` reads them",
        "  (`pierces`, `grasps`, `grasp_opening` of pliers and tongs in metres, `magnets`:",
        '  "anywhere" or points in the cloud\'s frame).',
        f'- `sets.json`: {len(sets)} sets of {set_objects} objects, each with `"kind"`:',
    ]
    for kind, count in summary["sets"].items():
        lines.append(f"  - {kind}: {count} sets ({count // len(ACTIONS)} per action)")
    lines += [
        "",
        '  Construction sets have `"truth": [action_part, handle]`, substitution sets',
        '  `"truth": [object]`, arbitration sets `"truth_construction"`,',
        '  `"truth_substitution"` and `"preferred"`. `"set"` counts from 1 per kind and',
        '  action. `"physics"` (ignored by the loader) keeps the scene seed and every',
        "  candidate that was physically checked, with its outcome.",
        "",
        "## How the truth was checked",
        "",
        "Each set is the object list of a `sim.scenes.make_scene(action, n_objects="
        f"{set_objects}, seed)`",
        "scene (substitution scenes and odd arbitration scenes with a known-good",
        "substitute). Every known-good construction (`sim/scenes.toml`) or substitute in",
        "the scene was built and validated in that scene by the simulated arm, as",
        "`executive bench sim` does",
        "(pick the handle, attach the part, do the action at the action's fixture; the",
        "fixture's physics judges). The truth is the option that worked with the largest",
        "margin (measured value / success threshold); a scene where none worked was skipped",
        "for the next seed. Arbitration sets hold the best known-good construction and a",
        "substitute: in odd sets the scene's known-good substitute, in even sets (scenes",
        "without one) the best of every object validated as a substitute. The preferred",
        "option is the one that works when the other does not, else the one with a margin",
        f"more than {TIE_MARGIN:.0%} larger, else (a tie) the substitute, which needs nothing",
        "built (`physics.preferred_because`).",
        "",
        "## Sets",
        "",
        "| kind | action | set | truth | seed |",
        "|---|---|---|---|---|",
    ]
    for record in sets:
        lines.append(
            f"| {record['kind']} | {record['action']} | {record['set']} | "
            f"{_truth_text(record)} | {record['physics']['scene_seed']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("examples"), help="folder to write")
    parser.add_argument("--seed", type=int, default=0, help="generation seed (default 0)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    from scorers.errors import MacgyverError

    def say(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr, flush=True)

    try:
        summary = generate(args.out, seed=args.seed, out=say)
    except MacgyverError as error:
        print(f"examples: error: {error}", file=sys.stderr)
        return 1
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
