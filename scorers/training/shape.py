"""Training the shape scorers on the ToolWeb clouds (``toolweb/<action>/<name>.ply``).

Pipeline of :func:`train_shape`, one module per step:

1. Hold out clouds (``scorers.training.toolweb``): per action a seeded 20 % of its
   distinct clouds (at least 2) is the test set, listed in the model cards; identical
   clouds go to the same side. Nothing held out (nor any augmentation of it) is
   trained on.
2. Augment the training clouds (``scorers.training.cloud_augmentation``): new partial
   views, scaling, point dropout and noise, for about the same number of clouds per
   action.
3. Features (``scorers.training.shape_features``): ESF of every view and of its head
   and handle, cached on disk, computed in two worker processes.
4. Joint phi'_shape (:func:`train_joint`): one dual network per action (positives: the
   action's clouds, negatives: the other actions'), E = mean f(x) over the positives.
5. Independent phi_shape (:func:`train_parts`): one classifier per action part and one
   for ``handle`` (positives: heads of the action's tools / all handles; negatives:
   the rest).
6. Validation on the held-out originals (``scorers.training.shape_evaluation``):
   per-action AUC and accuracy (threshold 0.5), per-part AUC; a canonical tool per
   action (:func:`canonical_tools`); model cards.

:func:`small_action_cross_validation` retrains the networks of the actions with few
tools, one left-out cloud at a time (a bench figure, not training).

Torch runs with one intra-op thread meanwhile (restored afterwards): for networks this
small a second thread on two busy shared cores made an epoch 5x slower.
"""

from __future__ import annotations

import hashlib
import time
import zlib
from pathlib import Path

import numpy as np
import torch
from scipy.special import expit

from scorers import modelio
from scorers.actions import ACTIONS
from scorers.io.ply import read_points
from scorers.nets import (
    DualNetwork,
    MLPClassifier,
    configure_torch,
    positive_embedding,
    seed_everything,
    train_classifier,
    train_dual,
)
from scorers.parts import principal_frame, split_tool
from scorers.shape import (
    CANONICAL_FILE,
    HANDLE,
    JOINT_NAME,
    PART_TYPES,
    PARTS_NAME,
    FeatureScaler,
)
from scorers.training import sha256_file
from scorers.training.cloud_augmentation import augmented_views, views_per_file
from scorers.training.shape_evaluation import (
    evaluate_joint,
    evaluate_parts,
    joint_scores,
    part_label_quality,
    procedural_label_accuracy,
)
from scorers.training.shape_features import (
    RECIPE_VERSION,
    Progress,
    ToolFeatures,
    part_rows,
    positives,
    tool_features,
    whole_rows,
)
from scorers.training.toolweb import (
    TEST_FRACTION,
    Tool,
    holdout_split,
    list_tools,
    unique_clouds,
    unique_parts,
)

CANONICAL_POINTS = 512
#: The canonical tools are stored at this length (m) along their principal axis.
CANONICAL_LENGTH_M = 0.30

JOINT_HYPER = {
    "hidden": [100, 100],
    "embed_dim": 25,
    "activation": "tanh",
    "dropout": 0.5,
    "distance": "squared",
    "epochs": 60,
    "pairs_per_epoch": 4096,
    "batch_size": 128,
    "lr": 1e-3,
    "weight_decay": 1e-4,
}
PART_HYPER = {
    "hidden": [64],
    "activation": "tanh",
    "dropout": 0.5,
    "epochs": 80,
    "batch_size": 64,
    "lr": 1e-3,
    "weight_decay": 1e-4,
}


def train_joint(
    x: np.ndarray,
    affords: list[frozenset[str]],
    seed: int,
    progress: Progress | None = None,
    hyper: dict | None = None,
    actions: tuple[str, ...] = ACTIONS,
) -> tuple[dict[str, DualNetwork], dict[str, np.ndarray]]:
    """One dual network and embedding E per action (of ``actions``) on scaled ``x``.

    ``affords[i]`` is the set of actions row i is a positive for.
    ``hyper`` overrides entries of :data:`JOINT_HYPER` (tests use fewer epochs).
    """
    networks, embeddings = {}, {}
    h = {**JOINT_HYPER, **(hyper or {})}
    for action in actions:
        index = ACTIONS.index(action)
        seed_everything(seed * 1000 + index)
        network = DualNetwork(
            x.shape[1], h["hidden"], h["embed_dim"], activation=h["activation"],
            dropout=h["dropout"], distance=h["distance"],
        )  # fmt: skip
        positive = positives(affords, action)
        train_dual(
            network, x, positive, epochs=h["epochs"], pairs_per_epoch=h["pairs_per_epoch"],
            batch_size=h["batch_size"], lr=h["lr"], weight_decay=h["weight_decay"],
            seed=seed * 1000 + index, progress=progress, label=f"joint shape: {action}",
        )  # fmt: skip
        # Evaluate (and embed with) the weights exactly as they ship.
        networks[action] = modelio.round_like_storage(network)
        embedding = positive_embedding(network, x[positive])
        embeddings[action] = embedding.to(modelio.STORAGE_DTYPE).float().numpy()
    return networks, embeddings


def train_parts(
    x: np.ndarray,
    labels: np.ndarray,
    seed: int,
    progress: Progress | None = None,
    hyper: dict | None = None,
    part_types: tuple[str, ...] = PART_TYPES,
) -> dict[str, MLPClassifier]:
    """One binary classifier per part type; ``labels`` holds each row's part type.

    ``hyper`` overrides entries of :data:`PART_HYPER`.
    """
    classifiers = {}
    h = {**PART_HYPER, **(hyper or {})}
    for part in part_types:
        index = PART_TYPES.index(part)
        seed_everything(seed * 1000 + 100 + index)
        classifier = MLPClassifier(
            x.shape[1], h["hidden"], 1, activation=h["activation"], dropout=h["dropout"]
        )
        y = (labels == part).astype(np.float64)
        balance = np.array([1.0, max(1.0, (y == 0).sum() / max(1.0, (y == 1).sum()))])
        train_classifier(
            classifier, x, y, epochs=h["epochs"], batch_size=h["batch_size"], lr=h["lr"],
            weight_decay=h["weight_decay"], seed=seed * 1000 + 100 + index,
            class_weight=balance, progress=progress, label=f"part shape: {part}",
        )  # fmt: skip
        classifiers[part] = modelio.round_like_storage(classifier)
    return classifiers


def canonical_tools(
    train: list[Tool], features: dict[str, ToolFeatures], networks, embeddings,
    scaler: FeatureScaler, seed: int,
) -> tuple[dict[str, np.ndarray], dict[str, str]]:  # fmt: skip
    """Per action the training tool nearest E (confident split), 512 points, 0.3 m long."""
    arrays, sources = {}, {}
    for action in ACTIONS:
        mine = [t for t in unique_parts(train) if t.action == action]
        members = [t for t in mine if features[t.file].contrast[0] >= 1.3] or mine
        x = scaler.transform(np.stack([features[t.file].whole[0] for t in members]))
        with torch.no_grad():
            network = networks[action]
            network.eval()
            embedded = network.embed(torch.from_numpy(x)).numpy()
        best = members[int(np.argmin(((embedded - embeddings[action]) ** 2).sum(axis=1)))]
        points = read_points(best.path)
        rng = np.random.default_rng([seed, zlib.crc32(best.file.encode())])
        if len(points) > CANONICAL_POINTS:
            points = points[np.sort(rng.choice(len(points), CANONICAL_POINTS, replace=False))]
        centroid, axes = principal_frame(points)
        along = (points - centroid) @ axes[0]
        points = (points - centroid) * (CANONICAL_LENGTH_M / float(np.ptp(along)))
        arrays[f"{action}_points"] = points.astype(np.float32)
        arrays[f"{action}_head"] = split_tool(points, action).head
        arrays[f"{action}_source"] = np.array(best.file)
        sources[action] = best.file
    return arrays, sources


def train_shape(
    data_root: Path, out_dir: Path, seed: int = 0, progress: Progress | None = None
) -> dict:
    """Train the joint and part shape models; write weights, cards, canonical tools.

    Returns ``{"joint": card, "parts": card}`` (the model cards written).
    """
    started = time.monotonic()
    threads = torch.get_num_threads()
    # One intra-op thread: these networks are small, and on two shared cores a second
    # thread mostly waits (measured 5x slower per epoch when the cores were busy).
    configure_torch(1)
    try:
        return _train_shape(Path(data_root), Path(out_dir), seed, progress, started)
    finally:
        configure_torch(threads)


def _train_shape(
    data_root: Path, out_dir: Path, seed: int, progress: Progress | None, started: float
) -> dict:
    tools = list_tools(data_root)
    train, test = holdout_split(tools, seed)
    per_action = augmented_views(train)
    features = tool_features(tools, views_per_file(train, test), seed, progress=progress)
    esf_seconds = time.monotonic() - started

    x_train, a_train = whole_rows(train, features, originals_only=False)
    scaler = FeatureScaler.fit(x_train).rounded()
    networks, embeddings = train_joint(scaler.transform(x_train), a_train, seed, progress)
    x_test, a_test = whole_rows(test, features, originals_only=True)
    joint_metrics = evaluate_joint(networks, embeddings, scaler.transform(x_test), a_test)

    p_train, l_train = part_rows(train, features, originals_only=False)
    part_scaler = FeatureScaler.fit(p_train).rounded()
    classifiers = train_parts(part_scaler.transform(p_train), l_train, seed, progress)
    p_test, l_test = part_rows(test, features, originals_only=True)
    part_metrics = evaluate_parts(classifiers, part_scaler.transform(p_test), l_test)

    canonical, sources = canonical_tools(train, features, networks, embeddings, scaler, seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out_dir / CANONICAL_FILE, **canonical)

    common = _card_common(data_root, tools, train, test, per_action, seed)
    joint_card = {
        **common,
        "model": "joint shape phi'_shape: dual network per action on ESF",
        "hyper_parameters": JOINT_HYPER,
        "training_clouds": int(len(x_train)),
        "validation": {"held_out_tools": joint_metrics},
        "canonical_tools": sources,
    }
    parts_card = {
        **common,
        "model": "independent shape phi_shape: classifier per part type on ESF of parts",
        "part_types": list(PART_TYPES),
        "hyper_parameters": PART_HYPER,
        "training_parts": int(len(p_train)),
        "part_labels": {
            "method": "scorers.parts.split_tool (PCA axis, width profile, two-level step fit)",
            "min_contrast": 1.3,
            "quality": part_label_quality(tools),
            "procedural_accuracy": procedural_label_accuracy(seed),
        },
        "validation": {"held_out_tool_parts": part_metrics},
    }
    joint_card["timing_s"] = parts_card["timing_s"] = {
        "features": round(esf_seconds, 1),
        "total": round(time.monotonic() - started, 1),
    }
    joint_payload = {
        "config": networks[ACTIONS[0]].config(),
        "state": {a: n.state_dict() for a, n in networks.items()},
        "embedding": {a: torch.as_tensor(e, dtype=torch.float32) for a, e in embeddings.items()},
        **scaler.to_tensors(),
    }
    parts_payload = {
        "config": classifiers[HANDLE].config(),
        "state": {p: c.state_dict() for p, c in classifiers.items()},
        **part_scaler.to_tensors(),
    }
    written_joint = modelio.save_model(JOINT_NAME, joint_payload, joint_card, out_dir)
    written_parts = modelio.save_model(PARTS_NAME, parts_payload, parts_card, out_dir)
    return {"joint": written_joint, "parts": written_parts}


def small_action_cross_validation(
    data_root: Path,
    seed: int = 0,
    actions: tuple[str, ...] = ("screw", "squeegee"),
    progress: Progress | None = None,
) -> dict:
    """Leave-one-cloud-out estimates for actions with few tools (bench, not training).

    The held-out split leaves screw and squeegee 2 test tools each. Here each of their
    training clouds in turn is left out (with its augmentations), that action's dual
    network and part classifier are retrained on the rest, and the left-out original
    is scored against the held-out negatives. Per fold: the score and the share of
    negatives it beats (one positive's AUC). Uses the feature cache of training.
    """
    threads = torch.get_num_threads()
    configure_torch(1)
    try:
        tools = list_tools(Path(data_root))
        train, test = holdout_split(tools, seed)
        features = tool_features(tools, views_per_file(train, test), seed, progress=progress)
        return {a: _cross_validate(a, train, test, features, seed) for a in actions}
    finally:
        configure_torch(threads)


def _cross_validate(action: str, train, test, features, seed: int) -> dict:
    x_neg, a_neg = whole_rows([t for t in test if action not in t.affords], features, True)
    p_neg, l_neg = part_rows(test, features, originals_only=True)
    p_neg = p_neg[l_neg != action]
    folds = []
    for left_out in (t for t in unique_clouds(train) if action in t.affords):
        rest = [t for t in train if t.content != left_out.content]
        x, affords = whole_rows(rest, features, originals_only=False)
        scaler = FeatureScaler.fit(x).rounded()
        networks, embeddings = train_joint(scaler.transform(x), affords, seed, actions=(action,))
        own = joint_scores(
            networks, embeddings, scaler.transform(features[left_out.file].whole[:1]), action
        )[0]
        others = joint_scores(networks, embeddings, scaler.transform(x_neg), action)
        fold = {
            "cloud": left_out.file,
            "joint": float(own),
            "joint_auc": float((others < own).mean()),
        }
        head = features[left_out.file].head[:1]
        if np.isfinite(head).all():
            xp, labels = part_rows(rest, features, originals_only=False)
            part_scaler = FeatureScaler.fit(xp).rounded()
            classifier = train_parts(part_scaler.transform(xp), labels, seed, part_types=(action,))[
                action
            ]
            with torch.no_grad():
                own_p = expit(
                    classifier(torch.from_numpy(part_scaler.transform(head))).double().numpy()
                )[0]
                others_p = expit(
                    classifier(torch.from_numpy(part_scaler.transform(p_neg))).double().numpy()
                )
            fold.update({"part": float(own_p), "part_auc": float((others_p < own_p).mean())})
        folds.append(fold)
    return {"folds": folds, "negatives": int(len(x_neg)), "part_negatives": int(len(p_neg))}


def _card_common(data_root, tools, train, test, per_action, seed) -> dict:
    index = Path(data_root) / "toolweb" / "index.csv"
    files = [{"path": "toolweb/index.csv", "sha256": sha256_file(index)}] if index.is_file() else []
    digest = hashlib.sha256()
    for tool in tools:
        digest.update(f"{tool.file}:{tool.content}\n".encode())
    return {
        "seed": seed,
        "data": {
            "files": files,
            "toolweb_clouds": len(tools),
            "toolweb_clouds_sha256": digest.hexdigest(),
        },
        "features": "scorers.esf.esf (PCL 1.13 ESF, 640 values), sqrt + standardised",
        "split": {
            "by": "distinct cloud (file content), seeded, per action",
            "test_fraction": TEST_FRACTION,
            "held_out": sorted(t.file for t in test),
            "held_out_clouds": {t.file: sorted(t.affords) for t in unique_clouds(test)},
            "train_tools": len(train),
        },
        "augmentation": {
            "recipe_version": RECIPE_VERSION,
            "new_views_per_train_tool": per_action,
            "steps": [
                "new partial view: half the views by hidden-point removal (Katz 2007) "
                "from a random viewpoint 2 diameters away (radius exponent 1.5-3); the "
                "others (and HPR views keeping under 40 % of the points) by a side trim "
                "of 5-20 % of the points with a plane parallel to the principal axis",
                "non-uniform scaling of each principal axis by 0.85-1.18",
                "point dropout: half the views keep 50-90 % of the points (at least 60), "
                "the other half a log-uniform 150..N points (sparse scans)",
                "Gaussian noise, sigma 0.4 % of the diameter",
                "parts of a new view: half are thinned to a log-uniform 50..N points",
                "ESF with a fresh random seed per view",
            ],
        },
    }
