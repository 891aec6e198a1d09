"""ESF features of the ToolWeb clouds and their augmented views, cached on disk.

ESF (``scorers.esf.esf``, the run-time descriptor) of every view and of its head and
handle (``scorers.parts.split_tool``; confident splits only), cached under
:func:`cache_dir`, computed in :data:`WORKERS` worker processes; and the rows the
trainers take from them (:func:`whole_rows`, :func:`part_rows`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zlib
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scorers.errors import InputError
from scorers.esf import esf
from scorers.io.ply import read_points
from scorers.parts import MIN_POINTS, split_tool
from scorers.shape import ESF_SIZE, HANDLE
from scorers.training.cloud_augmentation import augment_cloud, thin_part
from scorers.training.toolweb import Tool, unique_clouds, unique_parts

Progress = Callable[..., Iterable]

#: Bump when augmentation or feature extraction changes, to invalidate the cache.
RECIPE_VERSION = 4
WORKERS = 2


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
    head, handle = thin_part(head, rng), thin_part(handle, rng)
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


def whole_rows(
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


def positives(affords: list[frozenset[str]], action: str) -> np.ndarray:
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


def part_rows(
    tools: list[Tool], features: dict[str, ToolFeatures], originals_only: bool
) -> tuple[np.ndarray, np.ndarray]:
    heads, head_actions = _part_block(tools, features, "head", originals_only)
    handles, _ = _part_block(tools, features, "handle", originals_only)
    x = np.concatenate([heads, handles])
    labels = np.concatenate([head_actions, np.full(len(handles), HANDLE)])
    return x, labels
