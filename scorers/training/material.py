"""Training the material scorer: per-action dual networks (phi_mat) and the classifier.

Data (``scorers.training.load_scans``): the real scans of ``scio/everyday_objects.csv``
(10 scans per object) and ``substitution/objects_scio.csv`` (1 scan per object),
SMM50 when given.  Objects with fewer than 10 scans get augmented copies up to 10
(``expand_sparse_objects``), so every object weighs about the same; every training
batch is augmented again on the fly (``scorers.spectra.augment_spectra``).

Materials outside the five (ceramic, skin; fabric in SMM50):

- phi_mat: kept, as negatives of every action.  The action table lists what suits
  an action; a ceramic mug is a real object the robot will see, and a score that
  has only seen the five materials would have no reason to rate it low.
- 5-class classifier: left out.  Labelling a mug "plastic" or "metal" would teach
  wrong classes, and an extra class would not be one of the five the report uses.

Validation: objects are held out whole.  ``train_material`` reports a seeded
5-fold split grouped by object (cheap enough for every training run);
``bench/material_loo.py`` runs the full leave-one-object-out evaluation with the
same code (``evaluate_held_out``).
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from functools import partial
from pathlib import Path

import numpy as np
import torch

from scorers import modelio
from scorers.actions import ACTION_MATERIALS_PATH, ACTIONS, MATERIALS, load_action_materials
from scorers.material import MODEL_NAME, MaterialModel, label_set_key
from scorers.nets import (
    DualNetwork,
    MLPClassifier,
    ProgressFn,
    configure_torch,
    positive_embedding,
    train_classifier,
    train_dual_in_batch,
)
from scorers.spectra import Augmentation, SpectrumPreprocessor, augment_spectra
from scorers.training import (
    SCANS_PER_OBJECT,
    ScanSet,
    expand_sparse_objects,
    load_scans,
    map_folds,
    sha256_file,
)

PREPROCESS = {"snv": False, "derivative": 1, "window": 15, "polyorder": 2}
AUGMENTATION = Augmentation()
DUAL_HYPER = {
    "hidden": [426, 284],
    "embed_dim": 128,
    "activation": "tanh",
    "dropout": 0.5,
    "distance": "abs",
    "steps": 150,
    "batch_size": 64,
    "lr": 1e-3,
    "weight_decay": 1e-4,
}
CLASSIFIER_HYPER = {
    "hidden": [256],
    "activation": "relu",
    "dropout": 0.2,
    "epochs": 40,
    "batch_size": 64,
    "lr": 1e-3,
    "weight_decay": 1e-4,
}
VALIDATION_FOLDS = 5


def hyperparameters() -> dict:
    """Everything that shapes training, for the model card."""
    return {
        "preprocess": dict(PREPROCESS),
        "augmentation": AUGMENTATION.to_dict(),
        "scans_per_object": SCANS_PER_OBJECT,
        "dual": dict(DUAL_HYPER),
        "classifier": dict(CLASSIFIER_HYPER),
        "pairs": "in-batch: all (positive, positive) pairs = 1, (positive, negative) = 0",
    }


def sub_seed(seed: int, name: str) -> int:
    """A stable per-network seed, so one network's seed does not depend on the others."""
    return seed * 1_000_003 + zlib.crc32(name.encode()) % 1_000_003


def spectrum_augmenter(preprocessor: SpectrumPreprocessor):
    """Augment raw scans, then preprocess them: the `augment` callback of the trainers."""

    def augment(batch: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return preprocessor.transform(augment_spectra(batch, rng, AUGMENTATION))

    return augment


def prepare_training(scans: ScanSet, seed: int) -> tuple[ScanSet, SpectrumPreprocessor]:
    """Expand one-scan objects and fit the preprocessor on the result."""
    rng = np.random.default_rng(sub_seed(seed, "expand"))
    expanded = expand_sparse_objects(
        scans, rng, lambda batch, r: augment_spectra(batch, r, AUGMENTATION)
    )
    preprocessor = SpectrumPreprocessor(**PREPROCESS).fit(expanded.spectra)
    return expanded, preprocessor


def fit_action_network(
    train: ScanSet,
    preprocessor: SpectrumPreprocessor,
    materials: frozenset[str],
    seed: int,
    progress: ProgressFn | None = None,
) -> tuple[DualNetwork, torch.Tensor]:
    """Train the dual network for the actions suiting ``materials``; return it and D."""
    key = label_set_key(materials)
    positive = np.isin(train.materials, sorted(materials))
    torch.manual_seed(sub_seed(seed, key))  # the initial weights too, whatever ran before
    network = DualNetwork(
        331,
        DUAL_HYPER["hidden"],
        DUAL_HYPER["embed_dim"],
        activation=DUAL_HYPER["activation"],
        dropout=DUAL_HYPER["dropout"],
        distance=DUAL_HYPER["distance"],
    )
    train_dual_in_batch(
        network, train.spectra, positive,
        steps=DUAL_HYPER["steps"], batch_size=DUAL_HYPER["batch_size"], lr=DUAL_HYPER["lr"],
        weight_decay=DUAL_HYPER["weight_decay"], seed=sub_seed(seed, key),
        augment=spectrum_augmenter(preprocessor), progress=progress, label=f"phi_mat [{key}]",
    )  # fmt: skip
    modelio.round_like_storage(network)
    anchor = positive_embedding(network, preprocessor.transform(train.spectra[positive]))
    return network, anchor.to(modelio.STORAGE_DTYPE).float()


def fit_classifier(
    train: ScanSet,
    preprocessor: SpectrumPreprocessor,
    seed: int,
    progress: ProgressFn | None = None,
) -> MLPClassifier:
    """Train the 5-class material classifier on the scans of the five materials."""
    keep = np.isin(train.materials, MATERIALS)
    x, labels = train.spectra[keep], train.materials[keep]
    y = np.array([MATERIALS.index(m) for m in labels])
    # Balance the classes by scans (every object has >= 10 after expansion).
    counts = np.bincount(y, minlength=len(MATERIALS)).astype(np.float64)
    weight = np.where(counts > 0, counts.sum() / (len(MATERIALS) * np.maximum(counts, 1)), 0.0)
    torch.manual_seed(sub_seed(seed, "classifier"))
    classifier = MLPClassifier(
        331,
        CLASSIFIER_HYPER["hidden"],
        len(MATERIALS),
        activation=CLASSIFIER_HYPER["activation"],
        dropout=CLASSIFIER_HYPER["dropout"],
    )
    train_classifier(
        classifier, x, y,
        epochs=CLASSIFIER_HYPER["epochs"], batch_size=CLASSIFIER_HYPER["batch_size"],
        lr=CLASSIFIER_HYPER["lr"], weight_decay=CLASSIFIER_HYPER["weight_decay"],
        seed=sub_seed(seed, "classifier"), augment=spectrum_augmenter(preprocessor),
        class_weight=weight, progress=progress, label="material classifier",
    )  # fmt: skip
    return modelio.round_like_storage(classifier)


def fit_material_model(
    scans: ScanSet,
    table: Mapping[str, frozenset[str]],
    seed: int,
    progress: ProgressFn | None = None,
    *,
    with_classifier: bool = True,
) -> MaterialModel:
    """Train every network of the material model on ``scans`` (no file I/O)."""
    configure_torch()
    train, preprocessor = prepare_training(scans, seed)
    networks, anchors, action_networks = {}, {}, {}
    for action in ACTIONS:
        key = label_set_key(table[action])
        action_networks[action] = key
        if key not in networks:
            networks[key], anchors[key] = fit_action_network(
                train, preprocessor, table[action], seed, progress
            )
    classifier = (
        fit_classifier(train, preprocessor, seed, progress)
        if with_classifier
        else MLPClassifier(331, CLASSIFIER_HYPER["hidden"], len(MATERIALS))
    )
    return MaterialModel(preprocessor, networks, anchors, action_networks, classifier, table)


def object_folds(scans: ScanSet, n_folds: int | None, seed: int) -> list[list[str]]:
    """Objects split into folds: one object per fold (``None``: leave-one-object-out),
    or ``n_folds`` folds dealt round-robin per material after a seeded shuffle."""
    names = scans.object_names()
    if n_folds is None:
        return [[name] for name in names]
    material = scans.object_material()
    rng = np.random.default_rng(sub_seed(seed, "folds"))
    folds: list[list[str]] = [[] for _ in range(n_folds)]
    position = 0
    for kind in sorted(set(material.values())):
        group = [name for name in names if material[name] == kind]
        for name in rng.permutation(group).tolist():
            folds[position % n_folds].append(name)
            position += 1
    return [fold for fold in folds if fold]


def held_out_rows(
    fold: list[str], scans: ScanSet, table: Mapping[str, frozenset[str]], seed: int
) -> list[tuple]:
    """Train without ``fold``'s objects; score each of them: (name, material, scores,
    per-scan predicted classes)."""
    test = np.isin(scans.objects, fold)
    model = fit_material_model(scans.subset(~test), table, seed)
    material_of = scans.object_material()
    rows = []
    for name in fold:
        spectra = scans.spectra[scans.objects == name]
        scores = model.score_objects({name: spectra})[name]
        rows.append((name, material_of[name], scores, model.classify(spectra).argmax(axis=1)))
    return rows


def evaluate_held_out(
    scans: ScanSet,
    table: Mapping[str, frozenset[str]],
    seed: int,
    folds: list[list[str]],
    progress: ProgressFn | None = None,
    *,
    workers: int = 1,
) -> dict:
    """Train on all objects but a fold's, score the fold's objects; pool over folds.

    Object-level predictions average the probabilities of the object's scans (as the
    CLI does).  Returns accuracies, per-material counts and the confusion matrix.
    """
    function = partial(held_out_rows, scans=scans, table=dict(table), seed=seed)
    per_fold = map_folds(function, folds, workers=workers, progress=progress,
                         label="material: held-out folds")  # fmt: skip
    return summarise([row for rows in per_fold for row in rows], table)


def summarise(rows: list, table: Mapping[str, frozenset[str]]) -> dict:
    """Accuracies from per-object held-out scores (see ``evaluate_held_out``)."""
    classified = [row for row in rows if row[1] in MATERIALS]
    confusion = np.zeros((len(MATERIALS), len(MATERIALS)), dtype=int)
    scan_hits = scan_total = 0
    for _, material, scores, scan_classes in classified:
        truth = MATERIALS.index(material)
        confusion[truth, MATERIALS.index(scores.material)] += 1
        scan_hits += int((scan_classes == truth).sum())
        scan_total += len(scan_classes)
    per_material = {
        m: {"correct": int(confusion[i, i]), "objects": int(confusion[i].sum())}
        for i, m in enumerate(MATERIALS)
    }
    phi = {}
    for action in ACTIONS:
        truth = np.array([row[1] in table[action] for row in rows])
        predicted = np.array([row[2].phi_mat[action] > 0.5 for row in rows])
        phi[action] = {
            "accuracy": float((truth == predicted).mean()),
            "true_positive": int((truth & predicted).sum()),
            "true_negative": int((~truth & ~predicted).sum()),
            "false_positive": int((~truth & predicted).sum()),
            "false_negative": int((truth & ~predicted).sum()),
        }
    return {
        "material_accuracy": float(np.trace(confusion) / max(1, confusion.sum())),
        "material_scan_accuracy": float(scan_hits / max(1, scan_total)),
        "material_objects": int(confusion.sum()),
        "material_per_class": per_material,
        "material_confusion": {
            "rows_true_cols_predicted": list(MATERIALS),
            "counts": confusion.tolist(),
        },  # fmt: skip
        "phi_mat_accuracy": float(np.mean([phi[a]["accuracy"] for a in ACTIONS])),
        "phi_mat_objects": len(rows),
        "phi_mat": phi,
        "objects": {
            row[0]: {
                "material": row[1],
                "predicted": row[2].material,
                "phi_mat": {a: round(row[2].phi_mat[a], 4) for a in ACTIONS},
            }
            for row in rows
        },  # fmt: skip
    }


def train_material(
    data_root: Path,
    out_dir: Path,
    seed: int = 0,
    progress: ProgressFn | None = None,
    *,
    smm50: Path | None = None,
    table_path: Path | None = None,
    validate: bool = True,
) -> dict:
    """Train the material model on all data, validate it, write weights + card; return card."""
    table_file = Path(table_path) if table_path is not None else ACTION_MATERIALS_PATH
    table = load_action_materials(table_file)
    scans = load_scans(Path(data_root), smm50=smm50)
    metrics: dict = {}
    if validate:
        folds = object_folds(scans, VALIDATION_FOLDS, seed)
        summary = evaluate_held_out(scans, table, seed, folds, progress)
        summary.pop("objects")
        metrics = {"scheme": f"{len(folds)}-fold, grouped by object (seeded)", **summary}
    model = fit_material_model(scans, table, seed, progress)
    card = {
        "description": "phi_mat dual networks per action (shared by actions with the same "
        "materials) and a 5-class material classifier, on SCiO spectra (740-1070 nm)",
        "data": scans.sources,
        "action_materials_file": {"path": table_file.name, "sha256": sha256_file(table_file)},
        "action_materials": {a: sorted(m) for a, m in table.items()},
        "action_networks": model.action_networks,
        "materials": list(MATERIALS),
        "training_counts": _counts(scans),
        "seed": seed,
        "hyperparameters": hyperparameters(),
        "validation": metrics,
    }
    return modelio.save_model(MODEL_NAME, model.to_payload(), card, out_dir)


def _counts(scans: ScanSet) -> dict:
    material_of = scans.object_material()
    counts: dict[str, dict[str, int]] = {}
    for material in sorted(set(material_of.values())):
        counts[material] = {
            "objects": sum(1 for m in material_of.values() if m == material),
            "scans": int((scans.materials == material).sum()),
        }
    return counts
