"""Training the learned scorers: shared data loading and bookkeeping.

The material and pierceability models train on the real SCiO scans in the shared
data folder (``TRAINING_FILES``), plus SMM50 when a user has its pickle.  Every
scan keeps its object's id so that evaluation can hold whole objects out.

Per-model trainers: ``scorers.training.material.train_material``,
``scorers.training.pierce.train_pierce`` (and ``scorers.training.shape.train_shape``
from the shape scorer), each ``(data_root, out_dir, seed, progress, ...) -> dict``
returning the model card it wrote.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scorers.errors import InputError
from scorers.io.scio import N_WAVELENGTHS, WAVELENGTH_START_NM, read_scio_csv
from scorers.io.smm50 import read_smm50_pickle

# SCiO exports with a Material column, relative to the data root.
TRAINING_FILES: tuple[str, ...] = (
    "scio/everyday_objects.csv",
    "substitution/objects_scio.csv",
)
# SMM50 stores integer labels indexing this list (Erickson et al. 2019, learn.py).
SMM50_MATERIALS: tuple[str, ...] = ("plastic", "fabric", "paper", "wood", "metal")
# Below this many scans an object counts as "one-scan" and is augmented up to it.
SCANS_PER_OBJECT = 10


@dataclass(frozen=True)
class ScanSet:
    """Labelled scans: raw spectra (n, 331), material, object id and source file each."""

    spectra: np.ndarray
    materials: np.ndarray  # (n,) str, lower case
    objects: np.ndarray  # (n,) str, unique across files ("file-stem/name")
    sources: list[dict]  # one record per file read: path, sha256, scans

    def __len__(self) -> int:
        return len(self.spectra)

    def subset(self, mask: np.ndarray) -> ScanSet:
        """The scans where ``mask`` is true (same sources)."""
        return ScanSet(self.spectra[mask], self.materials[mask], self.objects[mask], self.sources)

    def object_names(self) -> list[str]:
        """Object ids in first-seen order."""
        return list(dict.fromkeys(self.objects.tolist()))

    def object_material(self) -> dict[str, str]:
        """Each object's material."""
        return dict(zip(self.objects.tolist(), self.materials.tolist(), strict=True))


def sha256_file(path: Path) -> str:
    """The file's sha256 as hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_record(path: Path, data_root: Path | None, scans: int) -> dict:
    """What a model card says about one training file."""
    shown = path
    if data_root is not None:
        try:
            shown = path.resolve().relative_to(data_root.resolve())
        except ValueError:
            shown = path
    return {"path": str(shown), "sha256": sha256_file(path), "scans": scans}


def _read_labelled_scio(path: Path, data_root: Path) -> tuple[list, list, list, dict]:
    export = read_scio_csv(path)
    spectra, materials, objects = [], [], []
    for scan in export.scans:
        if not scan.material:
            raise InputError(
                f"{path}: line {scan.row}: object {scan.object_name!r} has no Material "
                "(training scans must be labelled)"
            )
        spectra.append(scan.spectrum)
        materials.append(scan.material.strip().lower())
        objects.append(f"{path.stem}/{scan.object_name}")
    return spectra, materials, objects, file_record(path, data_root, len(export.scans))


def _smm50_on_scio_grid(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data = read_smm50_pickle(path)
    grid = WAVELENGTH_START_NM + np.arange(N_WAVELENGTHS, dtype=np.float64)
    wavelengths = data.wavelengths
    if wavelengths.shape[0] == N_WAVELENGTHS and np.allclose(wavelengths, grid):
        X = data.X
    elif wavelengths.min() <= grid[0] and wavelengths.max() >= grid[-1]:
        order = np.argsort(wavelengths)
        X = np.stack([np.interp(grid, wavelengths[order], row[order]) for row in data.X])
    else:
        raise InputError(
            f"{path}: wavelengths {wavelengths.min():.0f}-{wavelengths.max():.0f} nm do not "
            f"cover the SCiO range {grid[0]:.0f}-{grid[-1]:.0f} nm"
        )
    labels = []
    for value in data.y.tolist():
        if isinstance(value, (int, np.integer)) or (
            isinstance(value, float) and value.is_integer()
        ):
            if not 0 <= int(value) < len(SMM50_MATERIALS):
                raise InputError(f"{path}: label {value} is not in 0..{len(SMM50_MATERIALS) - 1}")
            labels.append(SMM50_MATERIALS[int(value)])
        else:
            labels.append(str(value).strip().lower())
    objects = np.array([f"{path.stem}/{name}" for name in data.objects.tolist()])
    return X, np.array(labels), objects


def load_scans(data_root: Path, *, smm50: Path | None = None) -> ScanSet:
    """Read every labelled training scan under ``data_root`` (and SMM50 if given)."""
    spectra, materials, objects, sources = [], [], [], []
    for relative in TRAINING_FILES:
        path = Path(data_root) / relative
        if not path.is_file():
            raise InputError(f"{path}: training file not found (is --data the data folder?)")
        file_spectra, file_materials, file_objects, record = _read_labelled_scio(path, data_root)
        spectra += file_spectra
        materials += file_materials
        objects += file_objects
        sources.append(record)
    if smm50 is not None:
        X, labels, names = _smm50_on_scio_grid(Path(smm50))
        spectra += list(X)
        materials += labels.tolist()
        objects += names.tolist()
        sources.append(file_record(Path(smm50), None, len(X)))
    return ScanSet(np.stack(spectra), np.array(materials), np.array(objects), sources)


def expand_sparse_objects(
    scans: ScanSet,
    rng: np.random.Generator,
    augment,
    target: int = SCANS_PER_OBJECT,
) -> ScanSet:
    """Add augmented copies of scans of objects with fewer than ``target`` scans.

    The everyday objects have 10 scans each and the substitution objects one; without
    this, an object's weight in training would be proportional to its scan count.
    ``augment(spectra, rng) -> spectra`` perturbs raw reflectance.
    """
    extra_spectra, extra_materials, extra_objects = [], [], []
    for name in scans.object_names():
        mask = scans.objects == name
        count = int(mask.sum())
        if count >= target:
            continue
        picks = rng.choice(np.flatnonzero(mask), size=target - count)
        extra_spectra.append(augment(scans.spectra[picks], rng))
        extra_materials += [scans.materials[picks[0]]] * len(picks)
        extra_objects += [name] * len(picks)
    if not extra_spectra:
        return scans
    return ScanSet(
        np.concatenate([scans.spectra, *extra_spectra]),
        np.concatenate([scans.materials, np.array(extra_materials)]),
        np.concatenate([scans.objects, np.array(extra_objects)]),
        scans.sources,
    )


def _worker_init() -> None:
    from scorers.nets import configure_torch

    configure_torch(1)


def map_folds(function, folds: list, *, workers: int = 1, progress=None, label: str = "folds"):
    """``[function(fold) for fold in folds]``, in ``workers`` processes when > 1.

    ``function`` must be picklable (a module-level function or a partial of one).
    Each worker uses one torch thread; results come back in fold order.
    """
    if workers <= 1:
        iterator = progress(folds, total=len(folds), label=label) if progress else folds
        return [function(fold) for fold in iterator]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init) as pool:
        results = pool.map(function, folds)
        if progress:
            results = progress(results, total=len(folds), label=label)
        return list(results)
