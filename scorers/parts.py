"""Splitting a tool's point cloud into its action part (head) and its handle.

No labelled part dataset exists for the ToolWeb clouds, so part labels are derived
from geometry, the same way for every cloud:

1. Principal frame: PCA of the centred cloud. The first axis runs along the tool.
2. Width profile: the cloud is cut into ``bins`` equal slices along that axis; a
   slice's width is the larger of its 5-95 percentile extents along the second and
   third principal axes (robust to stray points; single views lose depth, so the
   larger of the two is the one the sensor saw). Empty slices (gaps in a partial
   view) take the width of the nearest filled slice.
3. Split (method ``"step"``): fit a two-level step function to log-width and put
   the split where the fit is best, i.e. where the width changes most between the
   two sides; each side keeps at least ``min_fraction`` of the length. A second,
   independent method (``"steepest"``: the largest jump between neighbouring
   slices of the median-smoothed profile) is used only to measure label quality
   (their point-wise agreement), see :func:`method_agreement`.
4. Which side is the head: the wider side, except for actions whose working end is
   the thin one (a screwdriver's blade, a poker's point): there the narrower side.

``contrast`` (wide-side / narrow-side mean width) says how clear the split is; a
tool of nearly uniform width (a stick, a ruler) has contrast near 1 and its labels
are unreliable, so the training set keeps only splits above
:data:`MIN_CONFIDENT_CONTRAST`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scorers.errors import InputError

#: Actions whose working end is the thinner end of the tool.
HEAD_IS_NARROWER = frozenset({"screw", "poke"})

#: Splits with a smaller wide/narrow width ratio are left out of the part dataset.
MIN_CONFIDENT_CONTRAST = 1.3

DEFAULT_BINS = 24
DEFAULT_MIN_FRACTION = 0.15
MIN_POINTS = 20
METHODS = ("step", "steepest")


@dataclass(frozen=True)
class PartSplit:
    """A cloud's split into head (action part) and handle.

    ``head`` is a boolean mask over the input points (True: head). ``axis`` is the
    unit principal axis pointing from the handle towards the head; ``split_at`` the
    split's coordinate along it, measured from the cloud's centroid.
    """

    head: np.ndarray
    centroid: np.ndarray
    axis: np.ndarray
    split_at: float
    contrast: float
    widths: np.ndarray
    split_bin: int

    @property
    def confident(self) -> bool:
        """Whether the width changes clearly enough for the labels to be trusted."""
        return self.contrast >= MIN_CONFIDENT_CONTRAST

    def head_points(self, points: np.ndarray) -> np.ndarray:
        """The head's points of ``points`` (the cloud this split was made from)."""
        return np.asarray(points)[self.head]

    def handle_points(self, points: np.ndarray) -> np.ndarray:
        """The handle's points of ``points``."""
        return np.asarray(points)[~self.head]


def principal_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and principal axes (rows, largest variance first) of a cloud.

    Each axis' sign is fixed so the cloud's third moment along it is non-negative,
    which makes the frame a function of the shape rather than of SVD's sign choice.
    """
    cloud = _validated(points)
    centroid = cloud.mean(axis=0)
    centred = cloud - centroid
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    skew = ((centred @ axes.T) ** 3).sum(axis=0)
    axes = axes * np.where(skew < 0, -1.0, 1.0)[:, None]
    return centroid, axes


def width_profile(
    points: np.ndarray, bins: int = DEFAULT_BINS
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Slice edges, widths and point counts along the principal axis, and the axes.

    Returns ``(edges (bins+1,), widths (bins,), counts (bins,), axes (3, 3))``; edges
    are coordinates along ``axes[0]`` from the centroid.
    """
    cloud = _validated(points)
    centroid, axes = principal_frame(cloud)
    local = (cloud - centroid) @ axes.T
    edges = np.linspace(local[:, 0].min(), local[:, 0].max(), bins + 1)
    slot = np.clip(np.searchsorted(edges, local[:, 0], side="right") - 1, 0, bins - 1)
    counts = np.bincount(slot, minlength=bins)
    widths = np.full(bins, np.nan)
    for index in np.flatnonzero(counts >= 3):
        cross = local[slot == index, 1:]
        low, high = np.percentile(cross, [5, 95], axis=0)
        widths[index] = float((high - low).max())
    return edges, _fill_gaps(widths), counts, axes


def _fill_gaps(widths: np.ndarray) -> np.ndarray:
    """Give slices without width the width of the nearest slice that has one."""
    known = np.flatnonzero(np.isfinite(widths))
    if known.size == 0:
        return np.zeros_like(widths)
    nearest = known[np.abs(np.arange(len(widths))[:, None] - known[None, :]).argmin(axis=1)]
    return widths[nearest]


def _log_widths(widths: np.ndarray, length: float) -> np.ndarray:
    # A floor of 1 % of the length keeps razor-thin slices from dominating log-width.
    return np.log(np.maximum(widths, 0.01 * max(length, 1e-12)))


def _allowed_splits(bins: int, min_fraction: float) -> range:
    """Split positions k (head/handle boundary after slice k-1) leaving both sides long."""
    first = max(1, int(np.ceil(min_fraction * bins)))
    return range(first, bins - first + 1)


def step_split(log_widths: np.ndarray, min_fraction: float = DEFAULT_MIN_FRACTION) -> int:
    """The boundary k minimising the squared error of a two-level fit to the profile."""
    best_k, best_cost = -1, np.inf
    for k in _allowed_splits(len(log_widths), min_fraction):
        left, right = log_widths[:k], log_widths[k:]
        cost = ((left - left.mean()) ** 2).sum() + ((right - right.mean()) ** 2).sum()
        if cost < best_cost - 1e-12:
            best_k, best_cost = k, cost
    return best_k


def steepest_split(log_widths: np.ndarray, min_fraction: float = DEFAULT_MIN_FRACTION) -> int:
    """The boundary k with the largest jump of the 3-slice median-smoothed profile."""
    padded = np.pad(log_widths, 1, mode="edge")
    smooth = np.median(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)
    allowed = list(_allowed_splits(len(log_widths), min_fraction))
    jumps = [abs(smooth[k] - smooth[k - 1]) for k in allowed]
    return allowed[int(np.argmax(jumps))]


def split_tool(
    points: np.ndarray,
    action: str,
    *,
    method: str = "step",
    bins: int = DEFAULT_BINS,
    min_fraction: float = DEFAULT_MIN_FRACTION,
) -> PartSplit:
    """Split a tool's cloud into head and handle (see the module docstring).

    Both parts are non-empty and together hold every input point. Raises InputError
    for a cloud with fewer than 20 points, NaN coordinates or an unknown method.
    """
    if method not in METHODS:
        raise InputError(f"unknown part-split method {method!r} (known: {', '.join(METHODS)})")
    cloud = _validated(points)
    edges, widths, _, axes = width_profile(cloud, bins)
    length = float(edges[-1] - edges[0])
    logs = _log_widths(widths, length)
    pick = step_split if method == "step" else steepest_split
    k = pick(logs, min_fraction)
    low_mean, high_mean = logs[:k].mean(), logs[k:].mean()
    contrast = float(np.exp(abs(high_mean - low_mean)))
    # The side beyond the split (coordinates >= edges[k]) is the "upper" side.
    upper_is_wider = high_mean >= low_mean
    head_is_upper = upper_is_wider != (action in HEAD_IS_NARROWER)
    centroid = cloud.mean(axis=0)
    along = (cloud - centroid) @ axes[0]
    split_at = float(edges[k])
    upper = along >= split_at
    head = upper if head_is_upper else ~upper
    if head.all() or not head.any():  # guard: percentile edges can leave a side empty
        order = np.argsort(along)
        head = np.zeros(len(cloud), dtype=bool)
        head[order[len(cloud) // 2 :] if head_is_upper else order[: len(cloud) // 2]] = True
    axis = axes[0] if head_is_upper else -axes[0]
    return PartSplit(
        head=head,
        centroid=centroid,
        axis=axis,
        split_at=split_at if head_is_upper else -split_at,
        contrast=contrast,
        widths=widths,
        split_bin=k,
    )


def method_agreement(points: np.ndarray, action: str) -> float:
    """Fraction of points the "step" and "steepest" methods label the same way."""
    first = split_tool(points, action, method="step")
    second = split_tool(points, action, method="steepest")
    return float((first.head == second.head).mean())


def _validated(points: np.ndarray) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"part split needs an (N, 3) array of points, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise InputError("part split got NaN or infinite coordinates; drop them first")
    if len(array) < MIN_POINTS:
        raise InputError(f"part split needs at least {MIN_POINTS} points, got {len(array)}")
    return array


# -- procedural tools with known parts (to measure the split's label quality) --------

#: Procedural tool kinds and the action each one's head serves.
PROCEDURAL_KINDS: dict[str, str] = {
    "hammer": "hit",
    "spatula": "flip",
    "spoon": "scoop",
    "screwdriver": "screw",
}


def _box_surface(rng: np.random.Generator, size: np.ndarray, count: int) -> np.ndarray:
    """Points uniformly on the surface of an axis-aligned box centred on the origin."""
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
    face_axis = rng.choice(3, size=count, p=np.repeat(areas, 1) / areas.sum())
    points = rng.uniform(-0.5, 0.5, size=(count, 3)) * size
    sign = rng.choice([-0.5, 0.5], size=count)
    points[np.arange(count), face_axis] = sign * size[face_axis]
    return points


def _cylinder_surface(
    rng: np.random.Generator, length: float, radius: float, count: int
) -> np.ndarray:
    """Points on the side of a cylinder along x from 0 to ``length``."""
    angle = rng.uniform(0, 2 * np.pi, count)
    x = rng.uniform(0, length, count)
    return np.stack([x, radius * np.cos(angle), radius * np.sin(angle)], axis=1)


def procedural_tool(kind: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A randomly sized tool of ``kind`` along x, and its true head mask.

    hammer: cylinder handle and a box head across its end; spatula: flat handle and
    a wide flat blade; spoon: thin handle and a shallow elliptic bowl; screwdriver:
    a thick handle and a thin shaft (the head). Sizes in metres, about 2000 points,
    randomly rotated.
    """
    if kind not in PROCEDURAL_KINDS:
        raise InputError(f"unknown procedural tool {kind!r} (known: {', '.join(PROCEDURAL_KINDS)})")
    handle_length = rng.uniform(0.15, 0.30)
    count = 2000
    if kind == "hammer":
        radius = rng.uniform(0.010, 0.018)
        head_size = np.array([rng.uniform(0.03, 0.05), rng.uniform(0.09, 0.14), 0.03])
        handle = _cylinder_surface(rng, handle_length, radius, count // 2)
        head = _box_surface(rng, head_size, count // 2) + [handle_length + head_size[0] / 2, 0, 0]
    elif kind == "spatula":
        handle_size = np.array([handle_length, rng.uniform(0.015, 0.025), 0.006])
        blade_size = np.array([rng.uniform(0.08, 0.12), rng.uniform(0.06, 0.09), 0.003])
        handle = _box_surface(rng, handle_size, count // 2) + [handle_length / 2, 0, 0]
        head = _box_surface(rng, blade_size, count // 2) + [handle_length + blade_size[0] / 2, 0, 0]
    elif kind == "spoon":
        handle_size = np.array([handle_length, rng.uniform(0.010, 0.016), 0.004])
        handle = _box_surface(rng, handle_size, count // 2) + [handle_length / 2, 0, 0]
        half_length, half_width = rng.uniform(0.03, 0.045), rng.uniform(0.02, 0.03)
        angle = rng.uniform(0, 2 * np.pi, count // 2)
        radial = np.sqrt(rng.uniform(0, 1, count // 2))
        x, y = radial * np.cos(angle), radial * np.sin(angle)
        depth = 0.015 * (x**2 + y**2)
        head = np.stack([handle_length + half_length * (1 + x), half_width * y, depth], axis=1)
    else:  # screwdriver: the thin shaft is the head
        handle = _cylinder_surface(rng, handle_length * 0.5, rng.uniform(0.012, 0.02), count // 2)
        shaft_length = rng.uniform(0.08, 0.15)
        head = _cylinder_surface(rng, shaft_length, rng.uniform(0.002, 0.004), count // 2)
        head += [handle_length * 0.5, 0, 0]
    points = np.vstack([head, handle])
    truth = np.zeros(len(points), dtype=bool)
    truth[: len(head)] = True
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return points @ rotation.T, truth
