"""Training the shape scorers on the ToolWeb clouds (``toolweb/<action>/<name>.ply``).

Pipeline of :func:`train_shape`:

1. Hold out clouds: per action a seeded 20 % of its distinct clouds (at least 2) is
   the test set, listed in the model cards. ToolWeb files 14 clouds twice (6 of them
   under both poke and rake): identical clouds go to the same side, and a cloud filed
   under two actions is a positive for both. Nothing held out (nor any augmentation
   of it) is trained on.
2. Augment the training clouds (:func:`augment_cloud`): every one gets at least
   :data:`MIN_AUGMENTED_VIEWS` new views, the small actions more (screw 8 clouds,
   squeegee 7: 10 and 12 new views per training cloud), for about
   :data:`VIEWS_PER_ACTION` clouds per action. Every action is augmented the same
   way, so "looks augmented" cannot become a class cue.
3. Features: ESF (``scorers.esf.esf``, the run-time descriptor) of every view and of
   its head and handle (``scorers.parts.split_tool``; confident splits only), cached
   under :func:`cache_dir`, computed in two worker processes.
4. Joint phi'_shape: one dual network per action (positives: the action's clouds,
   negatives: the other actions'), E = mean f(x) over the positives.
5. Independent phi_shape: one classifier per action part and one for ``handle``
   (positives: heads of the action's tools / all handles; negatives: the rest).
6. Validation on the held-out originals: per-action AUC and accuracy (threshold 0.5),
   per-part AUC; a canonical tool per action; model cards.

Torch runs with one intra-op thread meanwhile (restored afterwards): for networks this
small a second thread on two busy shared cores made an epoch 5x slower.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
import zlib
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import ConvexHull, QhullError
from scipy.special import expit

from scorers import modelio
from scorers.actions import ACTIONS
from scorers.errors import InputError
from scorers.esf import esf
from scorers.io.ply import read_points
from scorers.metrics import auc  # noqa: F401 (re-exported for older imports)
from scorers.nets import (
    DualNetwork,
    MLPClassifier,
    configure_torch,
    positive_embedding,
    seed_everything,
    train_classifier,
    train_dual,
)
from scorers.parts import (
    MIN_POINTS,
    PROCEDURAL_KINDS,
    method_agreement,
    principal_frame,
    procedural_tool,
    split_tool,
)
from scorers.shape import (
    CANONICAL_FILE,
    ESF_SIZE,
    HANDLE,
    JOINT_NAME,
    PART_TYPES,
    PARTS_NAME,
    FeatureScaler,
)
from scorers.training import sha256_file

Progress = Callable[..., Iterable]

#: Bump when augmentation or feature extraction changes, to invalidate the cache.
RECIPE_VERSION = 4
TEST_FRACTION = 0.2
MIN_TEST_TOOLS = 2
VIEWS_PER_ACTION = 64
MIN_AUGMENTED_VIEWS = 2
SPARSE_POINTS = 150
SPARSE_PART_POINTS = 50
CANONICAL_POINTS = 512
#: The canonical tools are stored at this length (m) along their principal axis.
CANONICAL_LENGTH_M = 0.30
WORKERS = 2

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


@dataclass(frozen=True)
class Tool:
    """One ToolWeb cloud: its file relative to ``toolweb/`` and the action it is filed under.

    ``content`` is the file's sha256 and ``affords`` every action under which the same
    cloud is filed: ToolWeb holds 14 clouds twice, 6 of them under two actions (poke
    and rake), so such a cloud is a positive for both and never a negative for either.
    """

    file: str
    action: str
    path: Path
    content: str
    affords: frozenset[str]


def list_tools(data_root: Path) -> list[Tool]:
    """Every ``toolweb/<action>/*.ply`` for the known actions, sorted by action and file."""
    root = Path(data_root) / "toolweb"
    if not root.is_dir():
        raise InputError(f"{root}: ToolWeb folder not found (is --data the data folder?)")
    found = []
    for action in ACTIONS:
        paths = sorted((root / action).glob("*.ply"))
        if not paths:
            raise InputError(f"{root / action}: no .ply clouds for action {action!r}")
        found += [(action, path, sha256_file(path)) for path in paths]
    affords: dict[str, set[str]] = {}
    for action, _, content in found:
        affords.setdefault(content, set()).add(action)
    return [
        Tool(f"{action}/{path.name}", action, path, content, frozenset(affords[content]))
        for action, path, content in found
    ]


def primary_action(tool: Tool) -> str:
    """The first of ACTIONS the cloud affords (groups duplicates for the split)."""
    return next(action for action in ACTIONS if action in tool.affords)


def holdout_split(tools: list[Tool], seed: int) -> tuple[list[Tool], list[Tool]]:
    """Hold out a seeded TEST_FRACTION (at least MIN_TEST_TOOLS) of each action's clouds.

    Identical clouds are held out together (by content), so no test cloud is trained on.
    """
    rng = np.random.default_rng([seed, 7])
    held: set[str] = set()
    for action in ACTIONS:
        contents = list(dict.fromkeys(t.content for t in tools if primary_action(t) == action))
        count = max(MIN_TEST_TOOLS, int(round(TEST_FRACTION * len(contents))))
        held |= {contents[i] for i in rng.choice(len(contents), size=count, replace=False)}
    train = [t for t in tools if t.content not in held]
    test = [t for t in tools if t.content in held]
    return train, test


def unique_clouds(tools: list[Tool]) -> list[Tool]:
    """One tool per distinct cloud (the first filed), for whole-cloud features."""
    seen: dict[str, Tool] = {}
    for tool in tools:
        seen.setdefault(tool.content, tool)
    return list(seen.values())


def unique_parts(tools: list[Tool]) -> list[Tool]:
    """One tool per distinct (cloud, action): parts depend on the action (head side)."""
    seen: dict[tuple[str, str], Tool] = {}
    for tool in tools:
        seen.setdefault((tool.content, tool.action), tool)
    return list(seen.values())


def augmented_views(train: list[Tool]) -> dict[str, int]:
    """New views per training cloud of each action, for about VIEWS_PER_ACTION clouds."""
    counts = {}
    for action in ACTIONS:
        clouds = sum(action in tool.affords for tool in unique_clouds(train))
        counts[action] = max(MIN_AUGMENTED_VIEWS, int(np.ceil(VIEWS_PER_ACTION / clouds)) - 1)
    return counts


# -- augmentation -------------------------------------------------------------------


def hidden_point_removal(points: np.ndarray, viewpoint: np.ndarray, exponent: float) -> np.ndarray:
    """Indices of the points visible from ``viewpoint`` (Katz, Tal & Basri 2007).

    Spherical flipping about the viewpoint with radius 10**exponent times the farthest
    point's distance, then the convex hull: the points on the hull are visible.
    """
    relative = points - viewpoint
    norms = np.maximum(np.linalg.norm(relative, axis=1), 1e-12)
    radius = norms.max() * 10.0**exponent
    flipped = relative + 2.0 * (radius - norms)[:, None] * relative / norms[:, None]
    hull = ConvexHull(np.vstack([flipped, np.zeros((1, 3))]))
    return hull.vertices[hull.vertices < len(points)]


def _new_view(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A partial view: hidden-point removal from a random viewpoint, or a side trim.

    The trim removes a slab of 5-20 % of the points on one side, cut by a plane
    parallel to the principal axis, so head and handle both survive.
    """
    centroid, axes = principal_frame(points)
    diameter = float(np.linalg.norm(np.ptp(points, axis=0)))
    if rng.random() < 0.5:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        try:
            visible = hidden_point_removal(
                points, centroid + 2.0 * diameter * direction, rng.uniform(1.5, 3.0)
            )
        except QhullError:
            visible = np.arange(len(points))
        if len(visible) >= max(MIN_POINTS * 2, 0.4 * len(points)):
            return points[np.sort(visible)]
    angle = rng.uniform(0.0, 2.0 * np.pi)
    normal = np.cos(angle) * axes[1] + np.sin(angle) * axes[2]
    height = (points - centroid) @ normal
    return points[height <= np.quantile(height, 1.0 - rng.uniform(0.05, 0.20))]


def _dropout_count(count: int, rng: np.random.Generator) -> int:
    """How many points a view keeps: mild (50-90 %) or down to a sparse scan.

    Real clouds range from about 100 to 10,000 points (the substitution objects from
    109 to 10,852; ToolWeb from under 500 to 8192), and ESF of a sparse cloud differs
    from a dense one's, so half the views are thinned to a log-uniform 150..N points.
    """
    if rng.random() < 0.5 or count <= SPARSE_POINTS:
        return max(min(count, 60), int(rng.uniform(0.5, 0.9) * count))
    return int(np.exp(rng.uniform(np.log(SPARSE_POINTS), np.log(count))))


def augment_cloud(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A new cloud of the same tool: new partial view, scaling, point dropout, noise.

    - new view (:func:`_new_view`);
    - non-uniform scaling: each principal axis by a factor in [0.85, 1.18] (log-uniform);
    - point dropout (:func:`_dropout_count`);
    - Gaussian noise of 0.4 % of the cloud's diameter (a quarter of an ESF voxel).
    """
    view = _new_view(points, rng)
    centroid, axes = principal_frame(view)
    factors = np.exp(rng.uniform(-0.16, 0.16, size=3))
    scaled = ((view - centroid) @ axes.T * factors) @ axes + centroid
    keep = _dropout_count(len(scaled), rng)
    kept = scaled[np.sort(rng.choice(len(scaled), size=keep, replace=False))]
    diameter = float(np.linalg.norm(np.ptp(kept, axis=0)))
    return kept + rng.normal(scale=0.004 * diameter, size=kept.shape)


# -- features -----------------------------------------------------------------------


def cache_dir() -> Path:
    """Where computed ESF features are cached: $MACGYVER_CACHE/shape or the temp dir."""
    base = os.environ.get("MACGYVER_CACHE")
    root = Path(base) if base else Path(tempfile.gettempdir()) / "macgyver-cache"
    return root / "shape"


@dataclass(frozen=True)
class ToolFeatures:
    """ESF of a tool's views (row 0: the original cloud) and of their parts.

    ``head`` and ``handle`` rows are NaN where the view's split was not confident.
    """

    whole: np.ndarray
    head: np.ndarray
    handle: np.ndarray
    contrast: np.ndarray


def _view_rng(seed: int, file: str, view: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(file.encode()), view, RECIPE_VERSION])


def _thinned_part(part: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    """With probability 0.5, the part thinned to a log-uniform SPARSE_PART_POINTS..N points.

    A part has a fraction of its tool's points, so parts of sparse scans are very
    sparse (a 284-point squeegee's blade: 115 points); ESF of such a part differs
    from a dense part's, and the part classifiers must have seen both.
    """
    if rng is None or rng.random() < 0.5 or len(part) <= SPARSE_PART_POINTS:
        return part
    count = int(np.exp(rng.uniform(np.log(SPARSE_PART_POINTS), np.log(len(part)))))
    return part[np.sort(rng.choice(len(part), size=count, replace=False))]


def _part_features(
    points: np.ndarray, action: str, esf_seed: int, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray, float]:
    """ESF of the head and of the handle of a view (NaN rows for an unsure split)."""
    nan = np.full(ESF_SIZE, np.nan)
    try:
        split = split_tool(points, action)
    except InputError:
        return nan, nan, 0.0
    head, handle = split.head_points(points), split.handle_points(points)
    if not split.confident or min(len(head), len(handle)) < MIN_POINTS:
        return nan, nan, split.contrast
    head, handle = _thinned_part(head, rng), _thinned_part(handle, rng)
    try:
        return esf(head, seed=esf_seed), esf(handle, seed=esf_seed + 1), split.contrast
    except InputError:  # a degenerate (collinear) part
        return nan, nan, split.contrast


def compute_tool_features(path: str, file: str, action: str, views: int, seed: int) -> dict:
    """ESF of the original cloud and ``views - 1`` augmented views, with their parts."""
    points = read_points(path)
    whole, head, handle, contrast = [], [], [], []
    for view in range(views):
        rng = _view_rng(seed, file, view)
        cloud = points if view == 0 else augment_cloud(points, rng)
        esf_seed = 0 if view == 0 else int(rng.integers(2**31 - 2))
        whole.append(esf(cloud, seed=esf_seed))
        h, g, c = _part_features(cloud, action, esf_seed, None if view == 0 else rng)
        head.append(h)
        handle.append(g)
        contrast.append(c)
    return {
        "whole": np.stack(whole),
        "head": np.stack(head),
        "handle": np.stack(handle),
        "contrast": np.array(contrast),
    }


def _job(arguments: tuple) -> dict:
    return compute_tool_features(*arguments)


def _feature_key(tool: Tool) -> str:
    return f"{tool.content}:{tool.action}"


def tool_features(
    tools: list[Tool],
    views: dict[str, int],
    seed: int,
    *,
    cache: Path | None = None,
    progress: Progress | None = None,
    workers: int = WORKERS,
) -> dict[str, ToolFeatures]:
    """Features of ``views[file]`` views of each distinct (cloud, action), cached.

    Returns them keyed by every tool's file (duplicates share one entry).
    """
    cache = cache if cache is not None else cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    computed: dict[str, dict] = {}
    missing: list[tuple[Tool, Path]] = []
    for tool in unique_parts(tools):
        key = hashlib.sha256(f"{_feature_key(tool)}:{seed}:{RECIPE_VERSION}".encode())
        file = cache / f"{key.hexdigest()[:24]}_{views[tool.file]}.npz"
        if file.is_file():
            with np.load(file) as data:
                computed[_feature_key(tool)] = {name: data[name] for name in data.files}
        else:
            missing.append((tool, file))
    jobs = [(str(t.path), _feature_key(t), t.action, views[t.file], seed) for t, _ in missing]
    if jobs:
        results: Iterable[dict]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = pool.map(_job, jobs, chunksize=4)
            if progress is not None:
                results = progress(results, total=len(jobs), label="ESF of ToolWeb clouds")
            for (tool, file), result in zip(missing, results, strict=True):
                _save_npz(file, result)
                computed[_feature_key(tool)] = result
    return {tool.file: ToolFeatures(**computed[_feature_key(tool)]) for tool in tools}


def _save_npz(file: Path, arrays: dict) -> None:
    # Write then rename, so an interrupted run never leaves a truncated cache entry.
    partial = file.with_suffix(".partial.npz")
    np.savez(partial, **arrays)
    partial.replace(file)


# -- training -----------------------------------------------------------------------


def _whole_rows(
    tools: list[Tool], features: dict[str, ToolFeatures], originals_only: bool
) -> tuple[np.ndarray, list[frozenset[str]]]:
    """Whole-cloud ESF rows of each distinct cloud and the actions each row affords."""
    rows, affords = [], []
    for tool in unique_clouds(tools):
        block = features[tool.file].whole
        block = block[:1] if originals_only else block
        rows.append(block)
        affords += [tool.affords] * len(block)
    return np.concatenate(rows), affords


def _positives(affords: list[frozenset[str]], action: str) -> np.ndarray:
    return np.array([action in labels for labels in affords])


def _part_block(
    tools: list[Tool], features: dict[str, ToolFeatures], part: str, originals_only: bool
) -> tuple[np.ndarray, np.ndarray]:
    rows, actions = [], []
    for tool in unique_parts(tools):
        block = getattr(features[tool.file], part)
        block = block[:1] if originals_only else block
        block = block[np.isfinite(block).all(axis=1)]
        rows.append(block)
        actions += [tool.action] * len(block)
    return np.concatenate(rows), np.array(actions)


def _finite_or_none(value: float) -> float | None:
    """Cards are strict JSON: an undefined metric (no test positives) is null."""
    return value if np.isfinite(value) else None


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
        positive = _positives(affords, action)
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


def _part_rows(
    tools: list[Tool], features: dict[str, ToolFeatures], originals_only: bool
) -> tuple[np.ndarray, np.ndarray]:
    heads, head_actions = _part_block(tools, features, "head", originals_only)
    handles, _ = _part_block(tools, features, "handle", originals_only)
    x = np.concatenate([heads, handles])
    labels = np.concatenate([head_actions, np.full(len(handles), HANDLE)])
    return x, labels


@torch.no_grad()
def _joint_scores(networks, embeddings, x: np.ndarray, action: str) -> np.ndarray:
    network = networks[action]
    network.eval()
    anchor = torch.as_tensor(embeddings[action])
    return expit(network.anchor_logits(anchor, torch.from_numpy(x)).double().numpy())


def evaluate_joint(networks, embeddings, x: np.ndarray, affords: list[frozenset[str]]) -> dict:
    """Per action: AUC, accuracy at 0.5, mean score of positives and of negatives."""
    metrics = {}
    for action in ACTIONS:
        scores = _joint_scores(networks, embeddings, x, action)
        positive = _positives(affords, action)
        metrics[action] = {
            "auc": _finite_or_none(auc(scores, positive)),
            "accuracy": float(((scores >= 0.5) == positive).mean()),
            "mean_positive": float(scores[positive].mean()),
            "mean_negative": float(scores[~positive].mean()),
            "test_positives": int(positive.sum()),
            "test_negatives": int((~positive).sum()),
        }
    return metrics


def evaluate_parts(classifiers, x: np.ndarray, labels: np.ndarray) -> dict:
    """Per part type: AUC and accuracy at 0.5 on held-out parts."""
    metrics = {}
    for part in PART_TYPES:
        with torch.no_grad():
            logits = classifiers[part](torch.from_numpy(x)).double().numpy()
        scores = expit(logits)
        positive = labels == part
        metrics[part] = {
            "auc": _finite_or_none(auc(scores, positive)),
            "accuracy": float(((scores >= 0.5) == positive).mean()),
            "test_positives": int(positive.sum()),
            "test_negatives": int((~positive).sum()),
        }
    return metrics


def part_label_quality(tools: list[Tool]) -> dict:
    """Per action: share of confident splits and step/steepest point-wise agreement."""
    quality = {}
    for action in ACTIONS:
        contrasts, agreements = [], []
        for tool in (t for t in unique_parts(tools) if t.action == action):
            points = read_points(tool.path)
            contrasts.append(split_tool(points, action).contrast)
            agreements.append(method_agreement(points, action))
        contrasts_arr = np.array(contrasts)
        quality[action] = {
            "tools": len(contrasts),
            "confident_fraction": float((contrasts_arr >= 1.3).mean()),
            "median_contrast": float(np.median(contrasts_arr)),
            "method_agreement": float(np.mean(agreements)),
        }
    return quality


def procedural_label_accuracy(seed: int, per_kind: int = 20) -> dict:
    """Share of points the split labels right on generated tools with known parts."""
    rng = np.random.default_rng([seed, 11])
    accuracy = {}
    for kind, action in PROCEDURAL_KINDS.items():
        right = []
        for _ in range(per_kind):
            points, truth = procedural_tool(kind, rng)
            right.append(float((split_tool(points, action).head == truth).mean()))
        accuracy[kind] = {"mean": float(np.mean(right)), "min": float(np.min(right))}
    return accuracy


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
    features = tool_features(tools, _views(train, test), seed, progress=progress)
    esf_seconds = time.monotonic() - started

    x_train, a_train = _whole_rows(train, features, originals_only=False)
    scaler = FeatureScaler.fit(x_train).rounded()
    networks, embeddings = train_joint(scaler.transform(x_train), a_train, seed, progress)
    x_test, a_test = _whole_rows(test, features, originals_only=True)
    joint_metrics = evaluate_joint(networks, embeddings, scaler.transform(x_test), a_test)

    p_train, l_train = _part_rows(train, features, originals_only=False)
    part_scaler = FeatureScaler.fit(p_train).rounded()
    classifiers = train_parts(part_scaler.transform(p_train), l_train, seed, progress)
    p_test, l_test = _part_rows(test, features, originals_only=True)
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


def _views(train: list[Tool], test: list[Tool]) -> dict[str, int]:
    """Views per file: the original plus the augmentations, none for held-out clouds."""
    per_action = augmented_views(train)
    views = {t.file: 1 + max(per_action[a] for a in t.affords) for t in train}
    views.update({t.file: 1 for t in test})
    return views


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
        features = tool_features(tools, _views(train, test), seed, progress=progress)
        return {a: _cross_validate(a, train, test, features, seed) for a in actions}
    finally:
        configure_torch(threads)


def _cross_validate(action: str, train, test, features, seed: int) -> dict:
    x_neg, a_neg = _whole_rows([t for t in test if action not in t.affords], features, True)
    p_neg, l_neg = _part_rows(test, features, originals_only=True)
    p_neg = p_neg[l_neg != action]
    folds = []
    for left_out in (t for t in unique_clouds(train) if action in t.affords):
        rest = [t for t in train if t.content != left_out.content]
        x, affords = _whole_rows(rest, features, originals_only=False)
        scaler = FeatureScaler.fit(x).rounded()
        networks, embeddings = train_joint(scaler.transform(x), affords, seed, actions=(action,))
        own = _joint_scores(
            networks, embeddings, scaler.transform(features[left_out.file].whole[:1]), action
        )[0]
        others = _joint_scores(networks, embeddings, scaler.transform(x_neg), action)
        fold = {
            "cloud": left_out.file,
            "joint": float(own),
            "joint_auc": float((others < own).mean()),
        }
        head = features[left_out.file].head[:1]
        if np.isfinite(head).all():
            xp, labels = _part_rows(rest, features, originals_only=False)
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
