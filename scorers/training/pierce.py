"""Training the pierceability classifier on the real SCiO scans.

Labels: pierceable when the scan's material is foam or paper
(``scorers.actions.PIERCEABLE_MATERIALS``); every other material, including ceramic
and skin, is not (a ceramic plate cannot be pierced; skin must never be a target).
Same data handling and preprocessing as the material scorer (one-scan objects
expanded to 10 augmented scans, on-the-fly augmentation); classes weighted to equal
total weight.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np
import torch

from scorers import modelio
from scorers.actions import PIERCEABLE_MATERIALS
from scorers.nets import MLPClassifier, ProgressFn, configure_torch, train_classifier
from scorers.pierce import MODEL_NAME, PierceModel
from scorers.training import SCANS_PER_OBJECT, ScanSet, load_scans, map_folds
from scorers.training.material import (
    AUGMENTATION,
    PREPROCESS,
    VALIDATION_FOLDS,
    object_folds,
    prepare_training,
    spectrum_augmenter,
    sub_seed,
)

PIERCE_HYPER = {
    "hidden": [256],
    "activation": "relu",
    "dropout": 0.0,
    "epochs": 30,
    "batch_size": 64,
    "lr": 1e-3,
    "weight_decay": 1e-4,
}


def hyperparameters() -> dict:
    """Everything that shapes training, for the model card."""
    return {
        "preprocess": dict(PREPROCESS),
        "augmentation": AUGMENTATION.to_dict(),
        "scans_per_object": SCANS_PER_OBJECT,
        "classifier": dict(PIERCE_HYPER),
        "pierceable_materials": sorted(PIERCEABLE_MATERIALS),
    }


def pierce_labels(materials: np.ndarray) -> np.ndarray:
    """1.0 for pierceable materials, 0.0 otherwise."""
    return np.isin(materials, sorted(PIERCEABLE_MATERIALS)).astype(np.float64)


def fit_pierce_model(scans: ScanSet, seed: int, progress: ProgressFn | None = None) -> PierceModel:
    """Train the pierceability classifier on ``scans`` (no file I/O)."""
    configure_torch()
    train, preprocessor = prepare_training(scans, seed)
    y = pierce_labels(train.materials)
    positives = y.sum()
    if positives == 0 or positives == len(y):
        raise ValueError("pierceability training needs pierceable and non-pierceable scans")
    weight = np.array([len(y) / (2 * (len(y) - positives)), len(y) / (2 * positives)])
    torch.manual_seed(sub_seed(seed, "pierce"))  # the initial weights too
    classifier = MLPClassifier(
        331,
        PIERCE_HYPER["hidden"],
        1,
        activation=PIERCE_HYPER["activation"],
        dropout=PIERCE_HYPER["dropout"],
    )
    train_classifier(
        classifier, train.spectra, y,
        epochs=PIERCE_HYPER["epochs"], batch_size=PIERCE_HYPER["batch_size"],
        lr=PIERCE_HYPER["lr"], weight_decay=PIERCE_HYPER["weight_decay"],
        seed=sub_seed(seed, "pierce"), augment=spectrum_augmenter(preprocessor),
        class_weight=weight, progress=progress, label="pierceability",
    )  # fmt: skip
    return PierceModel(preprocessor, modelio.round_like_storage(classifier))


def held_out_probabilities(fold: list[str], scans: ScanSet, seed: int) -> dict[str, float]:
    """Train without ``fold``'s objects; each held-out object's mean P(pierceable)."""
    model = fit_pierce_model(scans.subset(~np.isin(scans.objects, fold)), seed)
    return {
        name: float(model.probability(scans.spectra[scans.objects == name]).mean()) for name in fold
    }


def evaluate_held_out(
    scans: ScanSet,
    seed: int,
    folds: list[list[str]],
    progress: ProgressFn | None = None,
    *,
    workers: int = 1,
    materials: set[str] | None = None,
) -> dict:
    """Object-level accuracy (mean probability > 0.5) with each fold's objects held out
    (``materials``: only objects of those materials count)."""
    material_of = scans.object_material()
    function = partial(held_out_probabilities, scans=scans, seed=seed)
    per_fold = map_folds(function, folds, workers=workers, progress=progress,
                         label="pierce: held-out folds")  # fmt: skip
    objects = {
        name: {"material": material_of[name], "probability": round(probability, 4)}
        for result in per_fold
        for name, probability in result.items()
        if materials is None or material_of[name] in materials
    }
    truth = np.array([pierce_labels(np.array([o["material"]]))[0] > 0 for o in objects.values()])
    predicted = np.array([o["probability"] > 0.5 for o in objects.values()])
    per_material: dict[str, dict[str, int]] = {}
    for (_name, entry), ok in zip(objects.items(), truth == predicted, strict=True):
        slot = per_material.setdefault(entry["material"], {"correct": 0, "objects": 0})
        slot["correct"] += int(ok)
        slot["objects"] += 1
    return {
        "accuracy": float((truth == predicted).mean()),
        "objects": len(objects),
        "true_positive": int((truth & predicted).sum()),
        "true_negative": int((~truth & ~predicted).sum()),
        "false_positive": int((~truth & predicted).sum()),
        "false_negative": int((truth & ~predicted).sum()),
        "per_material": per_material,
        "per_object": objects,
    }


def train_pierce(
    data_root: Path,
    out_dir: Path,
    seed: int = 0,
    progress: ProgressFn | None = None,
    *,
    smm50: Path | None = None,
    validate: bool = True,
) -> dict:
    """Train the pierceability classifier on all data, validate, write weights + card."""
    scans = load_scans(Path(data_root), smm50=smm50)
    metrics: dict = {}
    if validate:
        folds = object_folds(scans, VALIDATION_FOLDS, seed)
        summary = evaluate_held_out(scans, seed, folds, progress)
        summary.pop("per_object")
        metrics = {"scheme": f"{len(folds)}-fold, grouped by object (seeded)", **summary}
    model = fit_pierce_model(scans, seed, progress)
    labels = pierce_labels(scans.materials)
    card = {
        "description": "pierceability classifier on SCiO spectra (740-1070 nm); "
        "pierceable: " + ", ".join(sorted(PIERCEABLE_MATERIALS)),
        "data": scans.sources,
        "training_counts": {
            "pierceable_scans": int(labels.sum()),
            "not_pierceable_scans": int(len(labels) - labels.sum()),
        },
        "seed": seed,
        "hyperparameters": hyperparameters(),
        "validation": metrics,
    }
    return modelio.save_model(MODEL_NAME, model.to_payload(), card, out_dir)
