"""Augmenting ToolWeb clouds: new partial views, scaling, point dropout, noise.

Every training cloud gets at least :data:`MIN_AUGMENTED_VIEWS` new views, the small
actions more (screw 8 clouds, squeegee 7: 10 and 12 new views per training cloud), for
about :data:`VIEWS_PER_ACTION` clouds per action (:func:`augmented_views`). Every action
is augmented the same way, so "looks augmented" cannot become a class cue. Held-out
clouds are never augmented (:func:`views_per_file`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from scorers.actions import ACTIONS
from scorers.parts import MIN_POINTS, principal_frame
from scorers.training.toolweb import Tool, unique_clouds

VIEWS_PER_ACTION = 64
MIN_AUGMENTED_VIEWS = 2
SPARSE_POINTS = 150
SPARSE_PART_POINTS = 50


def augmented_views(train: list[Tool]) -> dict[str, int]:
    """New views per training cloud of each action, for about VIEWS_PER_ACTION clouds."""
    counts = {}
    for action in ACTIONS:
        clouds = sum(action in tool.affords for tool in unique_clouds(train))
        counts[action] = max(MIN_AUGMENTED_VIEWS, int(np.ceil(VIEWS_PER_ACTION / clouds)) - 1)
    return counts


def views_per_file(train: list[Tool], test: list[Tool]) -> dict[str, int]:
    """Views per file: the original plus the augmentations, none for held-out clouds."""
    per_action = augmented_views(train)
    views = {t.file: 1 + max(per_action[a] for a in t.affords) for t in train}
    views.update({t.file: 1 for t in test})
    return views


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


def thin_part(part: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    """With probability 0.5, the part thinned to a log-uniform SPARSE_PART_POINTS..N points.

    A part has a fraction of its tool's points, so parts of sparse scans are very
    sparse (a 284-point squeegee's blade: 115 points); ESF of such a part differs
    from a dense part's, and the part classifiers must have seen both.
    """
    if rng is None or rng.random() < 0.5 or len(part) <= SPARSE_PART_POINTS:
        return part
    count = int(np.exp(rng.uniform(np.log(SPARSE_PART_POINTS), np.log(len(part)))))
    return part[np.sort(rng.choice(len(part), size=count, replace=False))]
