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

Calibration: the ensemble's softmax temperature T is fitted on training data only:
out-of-fold logits of a grouped-by-object inner cross-validation of the training
objects (``CALIBRATION["folds"]``: each training object's scans scored by an ensemble
trained without it, with the same recipe and seed), T minimising the negative log
likelihood of the calibrated distribution, every object weighing the same
(``fit_temperature``).  A held-out object whose class has no other object in its
inner training set (the single paper object) is left out of the fit: that measures
the class's absence, not the confidence.  The NLL is that of what the model outputs
for an object: each scan's distribution blended with the prior by the familiarity
(fitted on the inner training set), averaged over the object's scans.  Measured on
held-out objects and collections (``bench/probe_material_loo.py``), the per-scan NLL
before the blend (the textbook recipe) picked T > 1 and made the held-out
calibration worse: the mean over an object's scans and the prior blend already
soften the distribution, and the held-out objects were under-confident.

Validation: objects are held out whole.  ``train_material`` reports a seeded
5-fold split grouped by object (cheap enough for every training run);
``bench/probe_material_loo.py`` runs the full leave-one-object-out evaluation with the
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
from scorers.actions import (
    ACTION_MATERIALS_PATH,
    ACTIONS,
    MATERIALS,
    PIERCEABLE_MATERIALS,
    SIMULATOR_SCANS_PATH,
    load_action_materials,
    load_simulator_scans,
)
from scorers.errors import InputError
from scorers.familiarity import Familiarity
from scorers.material import (
    CLASSES,
    MODEL_NAME,
    OTHER,
    SIM_MODEL_NAME,
    MaterialModel,
    blend_with_prior,
    ensemble_probabilities,
    label_set_key,
    member_logits,
)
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
    "ensemble": 5,  # members with different seeds; their mean distribution is used
}
#: phi_mat from the class distribution ("expected"), the dual networks, or their mean;
#: chosen by held-out objects and collections (bench/probe_material_loo.py).
PHI_MODE = "expected"
VALIDATION_FOLDS = 5
#: Temperature scaling of the classifier ensemble, fitted on out-of-fold predictions
#: of a grouped inner cross-validation of the training objects (module docstring).
#: "per_member": one T per member (each on its own NLL) instead of one for the mean.
#: "level": the NLL of each "object"'s mean distribution over its scans (what
#: ``score_objects`` gives) or of each "scan"; "prior_blend": of the distribution
#: after the familiarity's pull toward the prior (what the model outputs) or before.
CALIBRATION = {
    "method": "temperature", "folds": 5, "per_member": False, "level": "object",
    "prior_blend": True,
}  # fmt: skip
#: Cross-entropy class weights: "balanced" (inverse scan count after expansion, i.e.
#: about inverse object count), "sqrt" (its square root) or "none".
CLASS_WEIGHTING = "balanced"
#: The range searched for T (log-spaced grid, then refined).
TEMPERATURE_RANGE = (0.05, 20.0)


def hyperparameters() -> dict:
    """Everything that shapes training, for the model card."""
    return {
        "preprocess": dict(PREPROCESS),
        "augmentation": AUGMENTATION.to_dict(),
        "scans_per_object": SCANS_PER_OBJECT,
        "dual": dict(DUAL_HYPER),
        "classifier": dict(CLASSIFIER_HYPER),
        "classes": list(CLASSES),
        "phi_mode": PHI_MODE,
        "calibration": dict(CALIBRATION),
        "class_weighting": CLASS_WEIGHTING,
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


def class_labels(materials: np.ndarray) -> np.ndarray:
    """Each scan's class index in ``CLASSES``: one of the five materials, else "other"."""
    return np.array([CLASSES.index(m if m in MATERIALS else OTHER) for m in materials])


def fit_classifiers(
    train: ScanSet,
    preprocessor: SpectrumPreprocessor,
    seed: int,
    progress: ProgressFn | None = None,
) -> list[MLPClassifier]:
    """Train the classifier ensemble on every scan: the five materials and "other"."""
    x, y = train.spectra, class_labels(train.materials)
    weight = class_weights(y, CLASS_WEIGHTING)
    members = []
    for member in range(CLASSIFIER_HYPER["ensemble"]):
        name = "classifier" if member == 0 else f"classifier-{member}"
        torch.manual_seed(sub_seed(seed, name))
        classifier = MLPClassifier(
            331,
            CLASSIFIER_HYPER["hidden"],
            len(CLASSES),
            activation=CLASSIFIER_HYPER["activation"],
            dropout=CLASSIFIER_HYPER["dropout"],
        )
        train_classifier(
            classifier, x, y,
            epochs=CLASSIFIER_HYPER["epochs"], batch_size=CLASSIFIER_HYPER["batch_size"],
            lr=CLASSIFIER_HYPER["lr"], weight_decay=CLASSIFIER_HYPER["weight_decay"],
            seed=sub_seed(seed, name), augment=spectrum_augmenter(preprocessor),
            class_weight=weight, progress=progress, label=f"material classifier {member + 1}",
        )  # fmt: skip
        members.append(modelio.round_like_storage(classifier))
    return members


def class_weights(y: np.ndarray, scheme: str) -> np.ndarray | None:
    """Cross-entropy weights per class from the scan labels (after expansion every
    object has >= 10 scans, so scan counts are about 10 x object counts)."""
    if scheme == "none":
        return None
    counts = np.bincount(y, minlength=len(CLASSES)).astype(np.float64)
    weight = np.where(counts > 0, counts.sum() / (len(CLASSES) * np.maximum(counts, 1)), 0.0)
    if scheme == "sqrt":
        return np.sqrt(weight)
    if scheme == "balanced":
        return weight
    raise ValueError(f"unknown class weighting {scheme!r}")


def out_of_fold_logits(
    scans: ScanSet, seed: int, n_folds: int, progress: ProgressFn | None = None
) -> dict:
    """Every training object's scans scored by an ensemble trained without its fold.

    Folds are grouped by object (``object_folds``); each fold's ensemble is trained
    with the shipped recipe and seed (expansion, preprocessing, augmentation).
    Returns logits (members, n, classes), labels (n,), objects (n,), ``prior`` (n,):
    the familiarity's prior weight of each scan (fitted on the fold's training set),
    and ``usable`` (n,): False where no object of the scan's class was in its fold's
    training set.
    """
    configure_torch()
    folds = object_folds(scans, min(n_folds, len(scans.object_names())), seed)
    labels = class_labels(scans.materials)
    members = CLASSIFIER_HYPER["ensemble"]
    logits = np.zeros((members, len(scans), len(CLASSES)))
    usable = np.zeros(len(scans), dtype=bool)
    prior = np.zeros(len(scans))
    for fold in folds:
        test = np.isin(scans.objects, fold)
        if test.all():
            continue
        train, preprocessor = prepare_training(scans.subset(~test), seed)
        classifiers = fit_classifiers(train, preprocessor, seed, progress)
        inputs = preprocessor.transform(scans.spectra[test])
        logits[:, test] = member_logits(classifiers, inputs)
        familiarity = Familiarity.fit(preprocessor.transform(train.spectra), train.objects)
        prior[test] = familiarity.prior_weight(inputs)
        usable[test] = np.isin(labels[test], class_labels(train.materials))
    return {
        "logits": logits, "labels": labels, "objects": scans.objects, "prior": prior,
        "usable": usable,
    }  # fmt: skip


def object_weights(objects: np.ndarray) -> np.ndarray:
    """Per-scan weights so that every object sums to 1 (10-scan and 1-scan objects alike)."""
    _, inverse, counts = np.unique(objects, return_inverse=True, return_counts=True)
    return 1.0 / counts[inverse]


def weighted_nll(probabilities: np.ndarray, labels: np.ndarray, weights: np.ndarray) -> float:
    """Weighted mean negative log likelihood of the true classes."""
    picked = np.clip(probabilities[np.arange(len(labels)), labels], 1e-12, 1.0)
    return float(-(weights * np.log(picked)).sum() / weights.sum())


def object_means(
    probabilities: np.ndarray, labels: np.ndarray, objects: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each object's mean distribution over its scans (as ``score_objects`` gives it)
    and its class: (objects, classes), (objects,)."""
    names, inverse = np.unique(objects, return_inverse=True)
    sums = np.zeros((len(names), probabilities.shape[1]))
    np.add.at(sums, inverse, probabilities)
    object_labels = np.zeros(len(names), dtype=int)
    object_labels[inverse] = labels
    return sums / np.bincount(inverse)[:, None], object_labels


def calibrated_nll(
    logits: np.ndarray,
    labels: np.ndarray,
    temperature: float | list[float],
    *,
    weights: np.ndarray | None = None,
    prior_weight: np.ndarray | None = None,
    objects: np.ndarray | None = None,
) -> float:
    """NLL of the distribution the model gives at ``temperature``: per scan (weighted by
    ``weights``), or per object (``objects``: the mean over its scans, every object
    once); blended with the prior by ``prior_weight`` first, as at inference."""
    probabilities = ensemble_probabilities(logits, temperature)
    if prior_weight is not None:
        probabilities = blend_with_prior(probabilities, prior_weight, CLASSES)
    if objects is not None:
        probabilities, labels = object_means(probabilities, labels, objects)
        weights = None
    weights = np.ones(len(labels)) if weights is None else weights
    return weighted_nll(probabilities, labels, weights)


def fit_temperature(
    logits: np.ndarray,
    labels: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    per_member: bool = False,
    prior_weight: np.ndarray | None = None,
    objects: np.ndarray | None = None,
) -> float | list[float]:
    """The T minimising ``calibrated_nll`` of mean_m softmax(z_m / T) (``logits`` of
    shape (members, n, classes)); ``per_member``: one T per member, each on its own
    NLL.  ``prior_weight`` and ``objects``: see ``calibrated_nll``.

    A log-spaced grid over ``TEMPERATURE_RANGE``, then a bounded refinement around
    the best grid point (one-dimensional, deterministic)."""
    from scipy.optimize import minimize_scalar

    z = np.asarray(logits, dtype=np.float64)
    options = {"weights": weights, "prior_weight": prior_weight, "objects": objects}
    if per_member:
        return [fit_temperature(member[None], labels, **options) for member in z]
    if z.shape[1] == 0:
        return 1.0

    def loss(log_t: float) -> float:
        return calibrated_nll(z, labels, float(np.exp(log_t)), **options)

    low, high = np.log(TEMPERATURE_RANGE[0]), np.log(TEMPERATURE_RANGE[1])
    grid = np.linspace(low, high, 61)
    best = int(np.argmin([loss(v) for v in grid]))
    bounds = (grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)])
    refined = minimize_scalar(loss, bounds=bounds, method="bounded", options={"xatol": 1e-4})
    log_t = refined.x if refined.fun <= loss(grid[best]) else grid[best]
    return float(np.exp(log_t))


def fit_calibration(
    scans: ScanSet, seed: int, progress: ProgressFn | None = None
) -> tuple[float | list[float], dict]:
    """The temperature from out-of-fold training predictions, and its card entry."""
    oof = out_of_fold_logits(scans, seed, CALIBRATION["folds"], progress)
    use = oof["usable"]
    logits, labels, objects = oof["logits"][:, use], oof["labels"][use], oof["objects"][use]
    options = {
        "prior_weight": oof["prior"][use] if CALIBRATION["prior_blend"] else None,
        "objects": objects if CALIBRATION["level"] == "object" else None,
        "weights": object_weights(objects),
    }
    temperature = fit_temperature(logits, labels, per_member=CALIBRATION["per_member"], **options)
    level = (
        "each object's mean distribution over its scans"
        if CALIBRATION["level"] == "object"
        else "each scan, every object weighing the same"
    )
    blend = " blended with the prior by the familiarity (as at inference)," * bool(
        CALIBRATION["prior_blend"]
    )
    entry = {
        "method": "temperature scaling (members' logits / T, then the mean softmax)",
        "temperature": np.round(temperature, 4).tolist(),
        "fitted_on": f"out-of-fold logits of a {CALIBRATION['folds']}-fold cross-validation "
        "of the training objects, grouped by object (seeded), same recipe and seed; T "
        f"minimises the NLL of{blend} {level}",
        "objects": int(len(np.unique(objects))),
        "left_out_objects": sorted(set(oof["objects"][~use].tolist())),
        "out_of_fold_nll": {
            "T=1": round(calibrated_nll(logits, labels, 1.0, **options), 4),
            "fitted": round(calibrated_nll(logits, labels, temperature, **options), 4),
        },
        "out_of_fold_ece": {
            "T=1": round(_object_ece(logits, labels, objects, 1.0, options["prior_weight"]), 4),
            "fitted": round(
                _object_ece(logits, labels, objects, temperature, options["prior_weight"]), 4
            ),
        },
    }
    return temperature, entry


def _object_ece(logits, labels, objects, temperature, prior_weight) -> float:
    """ECE of the five-material distributions of the objects of the five materials."""
    probabilities = ensemble_probabilities(logits, temperature)
    if prior_weight is not None:
        probabilities = blend_with_prior(probabilities, prior_weight, CLASSES)
    means, object_labels = object_means(probabilities, labels, objects)
    five = [CLASSES.index(m) for m in MATERIALS]
    keep = np.isin(object_labels, five)
    distribution = means[keep][:, five]
    distribution /= np.maximum(distribution.sum(axis=1, keepdims=True), 1e-12)
    return expected_calibration_error(distribution, object_labels[keep])


def fit_material_model(
    scans: ScanSet,
    table: Mapping[str, frozenset[str]],
    seed: int,
    progress: ProgressFn | None = None,
    *,
    with_dual: bool = True,
    calibrate: bool = True,
) -> MaterialModel:
    """Train every network of the material model on ``scans`` (no file I/O).

    ``with_dual=False`` skips the dual networks (the model then has none): enough
    wherever phi_mat comes from the class distribution (``PHI_MODE = "expected"``).
    A label set with fewer than two positive scans (one collection held out) gets a
    placeholder too: its dual figures are then meaningless, the expected ones not.
    ``calibrate=False`` skips the temperature (T = 1; 5 ensemble trainings fewer).
    """
    configure_torch()
    train, preprocessor = prepare_training(scans, seed)
    networks, anchors, action_networks = {}, {}, {}
    for action in ACTIONS:
        key = label_set_key(table[action])
        action_networks[action] = key
        if key in networks:
            continue
        positives = int(np.isin(train.materials, sorted(table[action])).sum())
        if not with_dual:
            continue
        if 2 <= positives < len(train):
            networks[key], anchors[key] = fit_action_network(
                train, preprocessor, table[action], seed, progress
            )
        else:
            networks[key] = DualNetwork(331, DUAL_HYPER["hidden"], DUAL_HYPER["embed_dim"])
            anchors[key] = torch.zeros(DUAL_HYPER["embed_dim"])
    classifiers = fit_classifiers(train, preprocessor, seed, progress)
    familiarity = Familiarity.fit(preprocessor.transform(train.spectra), train.objects)
    phi_mode = PHI_MODE if with_dual else "expected"
    temperature, calibration = 1.0, None
    if calibrate and CALIBRATION["method"] == "temperature":
        temperature, calibration = fit_calibration(scans, seed, progress)
    return MaterialModel(
        preprocessor, networks, anchors, action_networks, classifiers, table,
        familiarity=familiarity, phi_mode=phi_mode, temperature=temperature,
        calibration=calibration,
    )  # fmt: skip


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


def collection_of(name: str) -> str:
    """The export an object id comes from ("everyday_objects/ball" -> "everyday_objects")."""
    return name.split("/", 1)[0]


def collection_folds(scans: ScanSet) -> list[list[str]]:
    """One fold per collection (training file): every object of it held out at once."""
    groups: dict[str, list[str]] = {}
    for name in scans.object_names():
        groups.setdefault(collection_of(name), []).append(name)
    return list(groups.values())


def shared_materials(scans: ScanSet) -> set[str]:
    """The five-class materials present in every collection (the cross-collection test
    can only score those: a class absent from training cannot be predicted)."""
    by_collection: dict[str, set[str]] = {}
    for name, material in scans.object_material().items():
        by_collection.setdefault(collection_of(name), set()).add(material)
    shared = set.intersection(*by_collection.values()) if by_collection else set()
    return shared & set(MATERIALS)


def held_out_rows(
    fold: list[str], scans: ScanSet, table: Mapping[str, frozenset[str]], seed: int
) -> list[dict]:
    """Train without ``fold``'s objects; score each of them (all its scans)."""
    test = np.isin(scans.objects, fold)
    model = fit_material_model(scans.subset(~test), table, seed)
    material_of = scans.object_material()
    rows = []
    for name in fold:
        spectra = scans.spectra[scans.objects == name]
        scores = model.score_objects({name: spectra})[name]
        dual = {a: float(model.phi_mat_dual(spectra, a).mean()) for a in ACTIONS}
        expected = {a: float(model.phi_mat_expected(spectra, a).mean()) for a in ACTIONS}
        rows.append(
            {
                "name": name,
                "material": material_of[name],
                "scores": scores,
                "scan_classes": model.classify(spectra).argmax(axis=1),
                "phi": {"expected": expected, "dual": dual},
                "temperature": model.temperature,
            }
        )
    return rows


def evaluate_held_out(
    scans: ScanSet,
    table: Mapping[str, frozenset[str]],
    seed: int,
    folds: list[list[str]],
    progress: ProgressFn | None = None,
    *,
    workers: int = 1,
    materials: set[str] | None = None,
) -> dict:
    """Train on all objects but a fold's, score the fold's objects; pool over folds.

    Object-level predictions average the probabilities of the object's scans (as the
    CLI does).  ``materials`` restricts the figures to objects of those materials
    (the cross-collection protocol scores only the shared ones).
    """
    function = partial(held_out_rows, scans=scans, table=dict(table), seed=seed)
    per_fold = map_folds(function, folds, workers=workers, progress=progress,
                         label="material: held-out folds")  # fmt: skip
    rows = [row for rows in per_fold for row in rows]
    temperatures = [rows[0]["temperature"] for rows in per_fold if rows]
    if materials is not None:
        rows = [row for row in rows if row["material"] in materials]
    return {**summarise(rows, table), "temperatures": temperatures}


def expected_calibration_error(probabilities: np.ndarray, truth: np.ndarray, bins: int = 10):
    """ECE of the top class: the gap between confidence and accuracy, binned, weighted."""
    if len(truth) == 0:
        return float("nan")
    confidence = probabilities.max(axis=1)
    correct = probabilities.argmax(axis=1) == truth
    edges = np.linspace(0.0, 1.0, bins + 1)
    total = 0.0
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        inside = (confidence > low) & (confidence <= high)
        if inside.any():
            total += inside.mean() * abs(correct[inside].mean() - confidence[inside].mean())
    return float(total)


def binary_figures(truth: np.ndarray, score: np.ndarray) -> dict:
    """Accuracy at 0.5, the confusion counts and the AUC of one suit / not-suit score."""
    from scorers.metrics import auc

    predicted = score > 0.5
    return {
        "accuracy": float((truth == predicted).mean()) if len(truth) else float("nan"),
        "auc": auc(score, truth) if 0 < truth.sum() < len(truth) else None,
        "true_positive": int((truth & predicted).sum()),
        "true_negative": int((~truth & ~predicted).sum()),
        "false_positive": int((~truth & predicted).sum()),
        "false_negative": int((truth & ~predicted).sum()),
    }


def summarise(rows: list[dict], table: Mapping[str, frozenset[str]]) -> dict:
    """Accuracies, confusion, calibration and phi_mat figures from held-out rows."""
    classified = [row for row in rows if row["material"] in MATERIALS]
    confusion = np.zeros((len(MATERIALS), len(MATERIALS)), dtype=int)
    scan_hits = scan_total = 0
    for row in classified:
        truth = MATERIALS.index(row["material"])
        confusion[truth, MATERIALS.index(row["scores"].material)] += 1
        scan_hits += int((row["scan_classes"] == truth).sum())
        scan_total += len(row["scan_classes"])
    per_material = {
        m: {"correct": int(confusion[i, i]), "objects": int(confusion[i].sum())}
        for i, m in enumerate(MATERIALS)
    }
    probabilities = np.array(
        [[row["scores"].probabilities[m] for m in MATERIALS] for row in classified]
    ).reshape(-1, len(MATERIALS))
    truths = np.array([MATERIALS.index(row["material"]) for row in classified], dtype=int)
    phi: dict[str, dict] = {}
    modes: dict[str, dict] = {}
    for mode in ("expected", "dual", "mean"):
        per_action = {}
        for action in ACTIONS:
            truth = np.array([row["material"] in table[action] for row in rows], dtype=bool)
            score = np.array([_mode_score(row["phi"], mode, action) for row in rows])
            per_action[action] = binary_figures(truth, score)
        modes[mode] = {
            "accuracy": _mean([per_action[a]["accuracy"] for a in ACTIONS]),
            "auc": _mean(
                [per_action[a]["auc"] for a in ACTIONS if per_action[a]["auc"] is not None]
            ),
            "per_action": per_action,
        }
    for action in ACTIONS:
        phi[action] = modes[PHI_MODE]["per_action"][action]
    pierce_truth = np.array([row["material"] in PIERCEABLE_MATERIALS for row in rows], dtype=bool)
    pierce_score = np.array([row["scores"].pierceable for row in rows])
    return {
        "material_accuracy": float(np.trace(confusion) / max(1, confusion.sum())),
        "material_scan_accuracy": float(scan_hits / max(1, scan_total)),
        "material_objects": int(confusion.sum()),
        "material_per_class": per_material,
        "material_confusion": {
            "rows_true_cols_predicted": list(MATERIALS),
            "counts": confusion.tolist(),
        },  # fmt: skip
        "material_ece": expected_calibration_error(probabilities, truths),
        "phi_mat_mode": PHI_MODE,
        "phi_mat_accuracy": modes[PHI_MODE]["accuracy"],
        "phi_mat_auc": modes[PHI_MODE]["auc"],
        "phi_mat_objects": len(rows),
        "phi_mat": phi,
        "phi_mat_modes": {
            m: {"accuracy": v["accuracy"], "auc": v["auc"]} for m, v in modes.items()
        },
        "pierceability": binary_figures(pierce_truth, pierce_score),
        "unfamiliar_objects": sum(1 for row in rows if row["scores"].unfamiliar),
        "objects": {
            row["name"]: {
                "material": row["material"],
                "predicted": row["scores"].material,
                "pierceable": round(row["scores"].pierceable, 4),
                "prior_weight": round(row["scores"].prior_weight, 4),
                "phi_mat": {a: round(row["scores"].phi_mat[a], 4) for a in ACTIONS},
            }
            for row in rows
        },  # fmt: skip
    }


def _mode_score(phi: dict, mode: str, action: str) -> float:
    if mode == "mean":
        return 0.5 * (phi["expected"][action] + phi["dual"][action])
    return phi[mode][action]


def _mean(values: list) -> float | None:
    return float(np.mean(values)) if values else None


def simulator_split(scans: ScanSet) -> tuple[np.ndarray, dict]:
    """The scans the simulator's material model may train on (a mask), and the split
    for its card: the objects the simulated SCiO scans are held out, but those listed
    ``in_sample`` (a material with a single real object)."""
    reserved, in_sample = load_simulator_scans()
    names = {name for group in reserved.values() for name in group}
    unknown = sorted(names - set(scans.object_names()))
    if unknown:
        raise InputError(f"{SIMULATOR_SCANS_PATH}: no training scans of {', '.join(unknown)}")
    held_out = sorted(names - in_sample)
    split = {
        "file": {"path": SIMULATOR_SCANS_PATH.name, "sha256": sha256_file(SIMULATOR_SCANS_PATH)},
        "held_out_for_simulator": held_out,
        "in_sample_for_simulator": sorted(in_sample & names),
    }
    return ~np.isin(scans.objects, held_out), split


def train_material(
    data_root: Path,
    out_dir: Path,
    seed: int = 0,
    progress: ProgressFn | None = None,
    *,
    smm50: Path | None = None,
    table_path: Path | None = None,
    validate: bool = True,
    simulator: bool = False,
) -> dict:
    """Train the material model, validate it, write weights + card; return the card.

    ``simulator``: the model the simulator ranks with (``material_sim``): trained
    without the objects the simulated SCiO scans, and without dual networks.
    """
    table_file = Path(table_path) if table_path is not None else ACTION_MATERIALS_PATH
    table = load_action_materials(table_file)
    scans = load_scans(Path(data_root), smm50=smm50)
    split = None
    if simulator:
        keep, split = simulator_split(scans)
        scans = scans.subset(keep)
    metrics: dict = {}
    if validate:
        folds = object_folds(scans, VALIDATION_FOLDS, seed)
        summary = evaluate_held_out(scans, table, seed, folds, progress)
        summary.pop("objects")
        metrics = {"scheme": f"{len(folds)}-fold, grouped by object (seeded)", **summary}
    model = fit_material_model(scans, table, seed, progress, with_dual=not simulator)
    card = {
        "description": "material classifier ensemble (five materials and other) with "
        "familiarity; phi_mat and pierceability as expected values under its class "
        "distribution"
        + ("" if simulator else "; the paper's phi_mat dual networks per action")
        + "; on SCiO spectra (740-1070 nm)",
        "data": scans.sources,
        "split": split or {"held_out_for_simulator": [], "note": "trained on every object"},
        "action_materials_file": {"path": table_file.name, "sha256": sha256_file(table_file)},
        "action_materials": {a: sorted(m) for a, m in table.items()},
        "action_networks": model.action_networks,
        "materials": list(MATERIALS),
        "training_counts": _counts(scans),
        "seed": seed,
        "hyperparameters": hyperparameters(),
        "calibration": model.calibration,
        "validation": metrics,
    }
    name = SIM_MODEL_NAME if simulator else MODEL_NAME
    return modelio.save_model(name, model.to_payload(), card, out_dir)


def _counts(scans: ScanSet) -> dict:
    material_of = scans.object_material()
    counts: dict[str, dict[str, int]] = {}
    for material in sorted(set(material_of.values())):
        counts[material] = {
            "objects": sum(1 for m in material_of.values() if m == material),
            "scans": int((scans.materials == material).sum()),
        }
    return counts
