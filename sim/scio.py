"""The simulated SCiO: real spectra of the probed material with realistic scan-to-scan variation.

A scan looks for the object under the probe window (within ``PROBE_RANGE``), takes the
material of the piece it touches (a screwdriver's plastic handle reads as plastic, its shaft
as metal) and returns a 331-value reflectance spectrum (740-1070 nm) built from the real SCiO
scans of that material in the shared data:

1. pick a real object of the material, then one of its real scans (uniformly, from the
   scanner's own random stream, so the result depends on the material and the seed only,
   never on which simulated object is scanned).  Only the objects listed in
   ``scorers/data/simulator_scans.toml`` are drawn: the material model the simulator
   ranks with (``material_sim``) never trained on them (but paper's single object);
2. perturb it the way repeated real scans of one object differ, with sizes measured from the
   10-scans-per-object export (``scio/everyday_objects.csv``): a multiplicative gain
   (log-normal), a baseline tilt across the band, a smooth residual shape borrowed from a
   real repeated scan, and a little white noise.

With nothing under the probe the real device reads garbage; here that is a ``ScanError``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from scorers.actions import load_simulator_scans
from scorers.errors import MacgyverError
from scorers.io.datadir import require_data
from scorers.io.scio import ScioExport, ScioScan, read_scio_csv
from sim.materials import MATERIAL_NAMES

#: Exports whose scans give each material's spectra (relative to the data root).
SCIO_SOURCES = ("scio/everyday_objects.csv", "substitution/objects_scio.csv")
#: The export with repeated scans of each object, used to measure scan-to-scan variation.
REPEATS_SOURCE = "scio/everyday_objects.csv"
#: The probe must be this close (m) to an object's surface to read it.
PROBE_RANGE = 0.01


class ScanError(MacgyverError):
    """A scan with nothing (or only the table or the robot) under the probe."""


@dataclass(frozen=True)
class ScanVariation:
    """How repeated scans of one object differ, measured from real repeated scans.

    ``log_gain_std``: std of log(mean(scan) / mean(object's mean scan)); ``tilt_std``: std of
    the linear baseline slope (reflectance units per half band); ``residuals``: smooth
    residual shapes (n, 331) left after removing gain and tilt; ``white_std``: pixel-to-pixel
    noise. Each std is the median over objects of the within-object std, so one unusually
    variable object does not set the scale.
    """

    log_gain_std: float
    tilt_std: float
    white_std: float
    residuals: np.ndarray


def measure_variation(export: ScioExport) -> ScanVariation:
    """Measure ``ScanVariation`` from an export with several scans per object."""
    band = np.linspace(-1.0, 1.0, export.wavelengths.size)
    gains, tilts, whites, residuals = [], [], [], []
    for scans in export.by_object().values():
        if len(scans) < 3:
            continue
        spectra = np.stack([scan.spectrum for scan in scans])
        mean = spectra.mean(axis=0)
        log_gain = np.log(spectra.mean(axis=1) / mean.mean())
        object_tilts = []
        for spectrum, lg in zip(spectra, log_gain, strict=True):
            difference = spectrum / np.exp(lg) - mean
            tilt, offset = np.polyfit(band, difference, 1)
            residual = difference - (tilt * band + offset)
            object_tilts.append(tilt)
            residuals.append(residual)
            whites.append(np.std(np.diff(residual)) / np.sqrt(2.0))
        gains.append(np.std(log_gain))
        tilts.append(np.std(object_tilts))
    if not gains:
        raise MacgyverError(f"{export.path}: no object has 3 or more scans to measure variation")
    return ScanVariation(
        log_gain_std=float(np.median(gains)),
        tilt_std=float(np.median(tilts)),
        white_std=float(np.median(whites)),
        residuals=np.stack(residuals),
    )


@dataclass(frozen=True)
class MaterialLibrary:
    """Real scans per material (grouped by real object) and the measured variation."""

    wavelengths: np.ndarray
    scans: dict[str, list[list[ScioScan]]]  # material -> real objects -> scans
    variation: ScanVariation


@cache
def _library(root: str | None) -> MaterialLibrary:
    exports = [read_scio_csv(require_data(source, root)) for source in SCIO_SOURCES]
    reserved, _ = load_simulator_scans()
    allowed = {name for names in reserved.values() for name in names}
    by_material: dict[str, dict[str, list[ScioScan]]] = {name: {} for name in MATERIAL_NAMES}
    for export in exports:
        for scan in export.scans:
            material = (scan.material or "").strip().lower()
            if material in by_material and f"{export.path.stem}/{scan.object_name}" in allowed:
                key = f"{export.path.name}:{scan.object_name}"
                by_material[material].setdefault(key, []).append(scan)
    empty = [name for name, objects in by_material.items() if not objects]
    if empty:
        raise MacgyverError(f"no real SCiO scans of {', '.join(empty)} in {SCIO_SOURCES}")
    repeats = next(e for e, s in zip(exports, SCIO_SOURCES, strict=True) if s == REPEATS_SOURCE)
    return MaterialLibrary(
        wavelengths=exports[0].wavelengths.copy(),
        scans={name: list(objects.values()) for name, objects in by_material.items()},
        variation=measure_variation(repeats),
    )


def material_library(data_root: str | Path | None = None) -> MaterialLibrary:
    """The real scans and variation model (read once per data root)."""
    return _library(None if data_root is None else str(data_root))


class SimScio:
    """A SCiO scanner in a simulated world; deterministic for a seed."""

    def __init__(self, world, *, seed: int = 0, data_root: str | Path | None = None) -> None:
        self.world = world
        self.library = material_library(data_root)
        self.rng = np.random.default_rng(seed)

    @property
    def wavelengths(self) -> np.ndarray:
        """The 331 wavelengths (nm), 740 to 1070."""
        return self.library.wavelengths.copy()

    def scan(self) -> np.ndarray:
        """Scan whatever is under the probe on the Panda's hand."""
        return self.scan_at(self.world.probe_position())

    def scan_at(self, point: Sequence[float]) -> np.ndarray:
        """Scan with the probe window at a world point."""
        return self.spectrum_of(self.material_at(point))

    def scan_object(self, name: str) -> np.ndarray:
        """Scan an object at the top of its surface (for backends that do not move the arm)."""
        if name not in self.world.objects:
            raise ScanError(f"no object {name!r} in the world to scan")
        points = self.world.objects[name].points_world(512, seed=0)
        return self.scan_at(points[np.argmax(points[:, 2])])

    def material_at(self, point: Sequence[float]) -> str:
        """Material of the object piece nearest to ``point``; ScanError if none is in range."""
        nearest: tuple[float, str, str] | None = None
        for obj in self.world.objects.values():
            distance, piece = obj.distance_to(point)
            if distance <= PROBE_RANGE and (nearest is None or distance < nearest[0]):
                nearest = (distance, piece.material, obj.name)
        if nearest is None:
            where = ", ".join(f"{v:.3f}" for v in point)
            raise ScanError(
                f"SCiO scan at ({where}): no object within {PROBE_RANGE * 1000:.0f} mm of the probe"
            )
        return nearest[1]

    def spectrum_of(self, material: str) -> np.ndarray:
        """A fresh simulated scan of ``material`` (one of sim.materials.MATERIAL_NAMES)."""
        objects = self.library.scans.get(material)
        if not objects:
            raise ScanError(f"no real SCiO scans of material {material!r} to simulate from")
        scans = objects[self.rng.integers(len(objects))]
        base = scans[self.rng.integers(len(scans))].spectrum
        variation = self.library.variation
        band = np.linspace(-1.0, 1.0, base.size)
        gain = np.exp(self.rng.normal(0.0, variation.log_gain_std))
        tilt = self.rng.normal(0.0, variation.tilt_std)
        residual = variation.residuals[self.rng.integers(len(variation.residuals))]
        residual = residual * self.rng.choice((-1.0, 1.0))
        white = self.rng.normal(0.0, variation.white_std, size=base.size)
        spectrum = gain * (base + tilt * band + residual) + white
        return np.clip(spectrum, 1e-4, None)
