"""Material scores from models that never saw the object: leave one object out.

The shipped material model is trained on the scans under the data folder, the 30
substitution objects included, so its phi_mat of those objects is in-sample. For
every dataset object whose spectra are among the training scans (byte-identical), a
material model is fitted on all training scans except that object's (the
preprocessor's statistics included) and scores the object's scans. Objects the
training never saw keep the shipped model's scores.

The scores depend on the material training code, the data and the seed (the cache's
fingerprint) and on the object's name, spectra and the training objects held out (its
key in the cache). They are kept in a cache file (default
``~/.cache/macgyver/held-out-material.json``) and reused while both hold.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Collection, Iterator, Mapping
from functools import partial
from pathlib import Path

import numpy as np

from executive.bench.recorded import RecordedDataset
from executive.output import Output
from scorers.actions import ACTIONS
from scorers.io.datadir import data_root

SHIPPED, HELD_OUT, AUTO, SIM = "shipped", "held-out", "auto", "sim"
MATERIAL_MODES = (AUTO, SHIPPED, HELD_OUT, SIM)
MATERIAL_SOURCES = (
    "training/material.py",
    "training/__init__.py",
    "material.py",
    "spectra.py",
    "familiarity.py",
    "nets.py",
    "data/action_materials.toml",
)

MaterialTable = dict[bytes, dict[str, float]]


class HeldOutMaterial:
    """phi_mat looked up per scan where held out, from the shipped model elsewhere."""

    def __init__(self, shipped, table: Mapping[bytes, Mapping[str, float]]) -> None:
        self.shipped = shipped
        self.table = table

    def phi_mat(self, spectra: np.ndarray, action: str) -> np.ndarray:
        spectra = np.asarray(spectra, dtype=np.float64)
        keys = [row.tobytes() for row in spectra]
        missing = [i for i, key in enumerate(keys) if key not in self.table]
        values = np.zeros(len(keys))
        if missing:
            values[missing] = self.shipped.phi_mat(spectra[missing], action)
        for i, key in enumerate(keys):
            if key in self.table:
                values[i] = self.table[key][action]
        return values


def training_objects(dataset: RecordedDataset, scans) -> dict[str, list[str]]:
    """Dataset object -> the training objects sharing one of its spectra."""
    by_spectrum: dict[bytes, set[str]] = {}
    for row, name in zip(scans.spectra, scans.objects, strict=True):
        by_spectrum.setdefault(np.asarray(row, dtype=np.float64).tobytes(), set()).add(str(name))
    seen = {}
    for name, obj in dataset.objects.items():
        matches = set()
        for row in obj.spectra:
            matches |= by_spectrum.get(row.tobytes(), set())
        if matches:
            seen[name] = sorted(matches)
    return seen


def resolve_mode(mode: str, dataset: RecordedDataset) -> str:
    """``auto``: the simulator's material model for a simulated dataset (it never saw
    the real objects the simulated SCiO draws), held-out when the training scans hold
    some of the dataset's spectra, else the shipped model."""
    if mode != AUTO:
        return mode
    if dataset.simulated:
        return SIM
    scans = _training_scans()
    return HELD_OUT if scans is not None and training_objects(dataset, scans) else SHIPPED


def _training_scans():
    from scorers.training import TRAINING_FILES, load_scans

    root = data_root()
    if not all((root / relative).is_file() for relative in TRAINING_FILES):
        return None
    return load_scans(root)


def held_out_table(
    dataset: RecordedDataset,
    *,
    seed: int,
    workers: int,
    out: Output,
    cache: Path | None,
    objects: Collection[str] | None = None,
) -> MaterialTable:
    """phi_mat per action of every scan of the seen ``objects`` (default: all), held out.

    With ``cache``, scores stored there under the same fingerprint are reused, and each
    newly fitted object's scores are added to it at once (an interrupted run keeps them).
    """
    scans = _training_scans()
    if scans is None:
        out.warn(f"no training data under {data_root()}: material scores from the shipped model")
        return {}
    wanted = set(dataset.objects if objects is None else objects)
    seen = {name: ids for name, ids in training_objects(dataset, scans).items() if name in wanted}
    keys = {
        name: _object_key(name, dataset.objects[name].spectra, ids) for name, ids in seen.items()
    }
    fingerprint = _fingerprint(seed)
    stored = _cached_scores(cache, fingerprint, out)
    missing = sorted(name for name in seen if keys[name] not in stored)
    if missing:
        out.info(f"fitting {len(missing)} held-out material models ({workers} workers)")
        spectra = {name: dataset.objects[name].spectra for name in missing}
        fit = partial(_scores_without, scans=scans, spectra=spectra, seen=seen, seed=seed)
        fitted = _fit_all(fit, missing, workers)
        for name, scores in out.track(fitted, total=len(missing), label="material models"):
            stored[keys[name]] = scores
            if cache is not None:
                _write_cache(cache, fingerprint, stored)
    return _table(dataset, {name: stored[keys[name]] for name in seen})


def _fit_all(fit, names: list[str], workers: int) -> Iterator[tuple[str, dict]]:
    """(name, scores) as each fit ends; in ``workers`` spawned processes when > 1."""
    if workers <= 1 or len(names) == 1:
        for name in names:
            yield name, fit(name)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        min(workers, len(names)), mp_context=context, initializer=_one_torch_thread
    ) as pool:
        yield from zip(names, pool.map(fit, names), strict=True)


def _one_torch_thread() -> None:
    from scorers.nets import configure_torch

    configure_torch(1)


def _object_key(name: str, spectra: np.ndarray, training_ids: list[str]) -> str:
    """What an object's held-out scores depend on besides the fingerprint."""
    digest = hashlib.sha256(name.encode())
    digest.update(np.ascontiguousarray(spectra, dtype=np.float64).tobytes())
    digest.update(",".join(training_ids).encode())
    return digest.hexdigest()


def _cached_scores(cache: Path | None, fingerprint: str, out: Output) -> dict[str, dict]:
    if cache is None or not cache.is_file():
        return {}
    try:
        stored = json.loads(cache.read_text())
    except json.JSONDecodeError:
        out.warn(f"{cache}: not valid JSON, ignored")
        return {}
    if stored.get("fingerprint") != fingerprint:
        out.info(f"{cache} is stale: the held-out material scores are recomputed")
        return {}
    out.info(f"held-out material scores of {len(stored['scores'])} objects in {cache}")
    return dict(stored["scores"])


def _write_cache(cache: Path, fingerprint: str, scores: Mapping[str, dict]) -> None:
    cache.parent.mkdir(parents=True, exist_ok=True)
    temporary = cache.with_name(cache.name + ".tmp")
    temporary.write_text(json.dumps({"fingerprint": fingerprint, "scores": scores}))
    temporary.replace(cache)


def default_cache() -> Path:
    """``$XDG_CACHE_HOME/macgyver/held-out-material.json`` (default ``~/.cache``)."""
    root = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(root) / "macgyver" / "held-out-material.json"


def _scores_without(
    name: str,
    *,
    scans,
    spectra: Mapping[str, np.ndarray],
    seen: Mapping[str, list[str]],
    seed: int,
) -> dict[str, list[float]]:
    """phi_mat of ``name``'s scans per action, from a model fitted without its scans."""
    from scorers.actions import load_action_materials
    from scorers.training.material import PHI_MODE, fit_material_model

    held_out = np.isin(scans.objects, seen[name])
    model = fit_material_model(
        scans.subset(~held_out), load_action_materials(), seed, with_dual=PHI_MODE != "expected"
    )
    return {action: model.phi_mat(spectra[name], action).tolist() for action in ACTIONS}


def _table(
    dataset: RecordedDataset, scores: Mapping[str, Mapping[str, list[float]]]
) -> MaterialTable:
    table: MaterialTable = {}
    for name, per_action in scores.items():
        for k, row in enumerate(dataset.objects[name].spectra):
            table[row.tobytes()] = {action: float(per_action[action][k]) for action in per_action}
    return table


def _fingerprint(seed: int) -> str:
    """What the held-out scores depend on: the training code, data and seed."""
    import scorers
    from scorers.training import TRAINING_FILES

    digest = hashlib.sha256(f"seed={seed}".encode())
    package = Path(scorers.__file__).parent
    for relative in MATERIAL_SOURCES:
        digest.update((package / relative).read_bytes())
    for relative in TRAINING_FILES:
        digest.update((data_root() / relative).read_bytes())
    return digest.hexdigest()
