"""Held-out figures of the shape models and of the part labels they learn from.

Per action AUC and accuracy (threshold 0.5) of the joint model, per part type of the
part classifiers, and how well ``scorers.parts.split_tool`` labels heads and handles.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.special import expit

from scorers.actions import ACTIONS
from scorers.io.ply import read_points
from scorers.metrics import auc
from scorers.parts import PROCEDURAL_KINDS, method_agreement, procedural_tool, split_tool
from scorers.shape import PART_TYPES
from scorers.training.shape_features import positives
from scorers.training.toolweb import Tool, unique_parts


def _finite_or_none(value: float) -> float | None:
    """Cards are strict JSON: an undefined metric (no test positives) is null."""
    return value if np.isfinite(value) else None


@torch.no_grad()
def joint_scores(networks, embeddings, x: np.ndarray, action: str) -> np.ndarray:
    network = networks[action]
    network.eval()
    anchor = torch.as_tensor(embeddings[action])
    return expit(network.anchor_logits(anchor, torch.from_numpy(x)).double().numpy())


def evaluate_joint(networks, embeddings, x: np.ndarray, affords: list[frozenset[str]]) -> dict:
    """Per action: AUC, accuracy at 0.5, mean score of positives and of negatives."""
    metrics = {}
    for action in ACTIONS:
        scores = joint_scores(networks, embeddings, x, action)
        positive = positives(affords, action)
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
