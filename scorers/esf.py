"""ESF (Ensemble of Shape Functions), the 640-value shape descriptor of a point cloud.

Same algorithm, bins, weights and layout as PCL 1.13's
``pcl::ESFEstimation<PointXYZ, ESFSignature640>`` (Wohlkinger & Vincze, ROBIO 2011),
vectorised with numpy instead of PCL's loop over point triples:

1. Centre the cloud on its centroid and scale it so its farthest point lies 32 voxel
   units away: it then fits a 64^3 voxel grid centred on the origin.
2. Mark every occupied voxel and its 3x3x3 neighbourhood.
3. Draw 20,000 random point triples (distinct indices, non-degenerate triangle) and
   walk each of the three sides through the grid with PCL's integer 3D Bresenham
   line, counting the voxels crossed and how many of them are marked.
4. Histogram, 64 bins each, split by whether the lines lie on the surface (in), off
   it (out) or both (mixed): A3 (triangle angles, weighted by the voxel count of the
   opposite side), D3 (square root of the triangle area), D2 (point distances), and
   the in-ratio of mixed lines. The ten histograms are weighted as PCL does and
   normalised to sum 1.

Layout of the result (64 values each): A3 in, out, mixed; D3 in, out, mixed;
D2 in, out, mixed; D2 ratio.

PCL seeds its sampler from the clock; here the sampler is a numpy Generator, so a
given ``seed`` always gives the same descriptor. Arithmetic that decides a bin is
done in float32 as in PCL, so ties round the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from scorers.errors import InputError

GRID_SIZE = 64
GRID_HALF = GRID_SIZE // 2
SAMPLE_SIZE = 20_000
BINS = 64
DESCRIPTOR_SIZE = 10 * BINS

# PCL's weights of the ten histograms, with the extra 0.5 it applies to D2-in and to
# the ratio histogram folded in.
HISTOGRAM_WEIGHTS = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 0.5, 2.0, 2.0, 1.0])

# Classes of a line (PCL's lci return value) and of a triangle.
IN, OUT, MIXED = 0, 1, 2

# PCL rejects a triangle whose squared area (Heron) is at most this, in voxel units.
MIN_SQUARED_AREA = np.float32(0.001)

# Triples are drawn in batches, the first a little larger than needed. A cloud that
# needs more triples than MAX_TRIPLES to yield 20,000 valid triangles is (nearly)
# collinear; PCL would loop forever on it.
FIRST_BATCH = SAMPLE_SIZE + SAMPLE_SIZE // 40
MAX_TRIPLES = 50 * SAMPLE_SIZE

# A cloud whose second principal variance is below this fraction of the first lies
# on a line (up to float32 rounding).
COLLINEAR_VARIANCE_RATIO = 1e-10

# The grid is stored with one empty voxel of padding on each side: float rounding can
# put the farthest point on voxel -1 or 64, which PCL's bounds checks leave unmarked.
_PAD = 1
_SIDE = GRID_SIZE + 2 * _PAD
_STRIDES = (_SIDE * _SIDE, _SIDE, 1)
_LONGEST_LINE = _SIDE - 1

_F32 = np.float32
_HALF_PI = _F32(np.pi) / _F32(2.0)
_LAST_BIN = _F32(BINS - 1)


@dataclass(frozen=True)
class GridCloud:
    """A cloud scaled to the voxel grid, with each point's (padded) voxel."""

    xyz: np.ndarray  # (3, N) float32 coordinates, farthest point 32 from the origin
    voxel: np.ndarray  # (3, N) int32 voxel coordinates plus the padding
    voxel_flat: np.ndarray  # (N,) int32 index of the voxel in the flattened grid


@dataclass(frozen=True)
class Triangles:
    """Accepted point triples and what PCL histograms of each."""

    corners: np.ndarray  # (3, T) int32 point indices
    sides: np.ndarray  # (3, T) float32 lengths of sides 1-2, 1-3, 2-3
    angle_bins: np.ndarray  # (3, T) A3 bins of the angles at corners 1, 3, 2
    root_area: np.ndarray  # (T,) float32 square root of the area (D3)


@dataclass(frozen=True)
class LineTests:
    """PCL's voxel line test of sides 1->2, 1->3 and 2->3 of every triangle."""

    occupied: np.ndarray  # (3, T) marked voxels crossed
    crossed: np.ndarray  # (3, T) voxels crossed
    kind: np.ndarray  # (3, T) IN, OUT or MIXED


def esf(points: np.ndarray, *, seed: int | None = None) -> np.ndarray:
    """The 640-value ESF descriptor of a point cloud, laid out as PCL 1.13 writes it.

    ``points`` is an (N, 3) array of finite coordinates in any unit (the descriptor
    does not depend on position or scale). ``seed`` fixes the random triples.
    Raises InputError for a cloud ESF is not defined on: wrong shape, NaN or
    infinite values, fewer than 3 distinct points, or all points on one line.
    """
    cloud = _validated(points)
    grid_cloud = to_grid(cloud)
    _require_not_collinear(grid_cloud, cloud)
    occupancy = occupancy_grid(grid_cloud)
    triangles = sample_triangles(grid_cloud, np.random.default_rng(seed))
    lines = line_tests(grid_cloud, triangles, occupancy)
    return descriptor(triangles, lines)


def _validated(points: np.ndarray) -> np.ndarray:
    """The cloud as (N, 3) float32, or InputError saying why ESF cannot use it."""
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"ESF needs an (N, 3) array of points, got shape {array.shape}")
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise InputError(f"ESF needs numeric points, got dtype {array.dtype}")
    finite = np.isfinite(array).all(axis=1)
    if not finite.all():
        raise InputError(
            f"ESF got {int((~finite).sum())} of {len(array)} points with NaN or infinite "
            "coordinates; drop them first"
        )
    with np.errstate(over="ignore"):
        cloud = np.ascontiguousarray(array, dtype=_F32)
    if not np.isfinite(cloud).all():
        raise InputError("ESF got coordinates too large for float32 (PCL's point type)")
    if len(cloud) < 3:
        raise InputError(
            f"ESF needs at least 3 distinct points, got {len(np.unique(cloud, axis=0))}"
        )
    return cloud


def _require_not_collinear(grid_cloud: GridCloud, cloud: np.ndarray) -> None:
    """InputError when the points lie on one line (or are fewer than 3 distinct ones).

    The test: the second principal variance of the centred cloud is ~0.
    """
    xyz = grid_cloud.xyz.astype(np.float64)
    mean = xyz.mean(axis=1)
    scatter = xyz @ xyz.T / xyz.shape[1] - np.outer(mean, mean)
    variances = np.linalg.eigvalsh(scatter)
    if variances[1] > COLLINEAR_VARIANCE_RATIO * variances[2]:
        return
    distinct = len(np.unique(cloud, axis=0))
    if distinct < 3:
        raise InputError(f"ESF needs at least 3 distinct points, got {distinct}")
    raise InputError(f"ESF got a degenerate cloud: all {distinct} distinct points lie on a line")


def to_grid(cloud: np.ndarray) -> GridCloud:
    """Centre and scale (N, 3) float32 points onto the voxel grid, as PCL does.

    PCL accumulates the centroid point by point in float32, subtracts it, and scales
    by 32 / (largest distance to it).
    """
    centroid = np.cumsum(cloud, axis=0, dtype=_F32)[-1] / _F32(len(cloud))
    xyz = np.ascontiguousarray((cloud - centroid).T)
    farthest = np.sqrt(_squared_length(xyz)).max()
    if farthest == 0:
        raise InputError("ESF needs at least 3 distinct points, got 1")
    xyz *= _F32(1.0) / farthest * _F32(GRID_HALF)
    voxel = voxel_coordinates(xyz) + _PAD
    np.clip(voxel, 0, _SIDE - 1, out=voxel)
    voxel_flat = voxel[0] * _STRIDES[0] + voxel[1] * _STRIDES[1] + voxel[2]
    return GridCloud(xyz=xyz, voxel=voxel, voxel_flat=voxel_flat)


def voxel_coordinates(xyz: np.ndarray) -> np.ndarray:
    """PCL's voxel (int32, unpadded) of grid-scaled float32 coordinates.

    floor(x) + 32 below zero and ceil(x) + 31 from zero on, so 0 falls in voxel 31
    and (0, 1] in voxel 32.
    """
    below = np.floor(xyz) + _F32(GRID_HALF)
    above = np.ceil(xyz) + _F32(GRID_HALF - 1)
    return np.where(xyz < 0, below, above).astype(np.int32)


def occupancy_grid(grid_cloud: GridCloud) -> np.ndarray:
    """The flattened padded grid (uint8 0/1), each point's 3x3x3 neighbourhood set.

    Only voxels inside the 64^3 grid are set, as PCL's bounds check does.
    """
    grid = np.zeros(_SIDE**3, dtype=bool)
    grid[grid_cloud.voxel_flat] = True
    grid = grid.reshape(_SIDE, _SIDE, _SIDE)
    for axis in range(3):
        grid = _dilated_along(grid, axis)
    occupancy = np.zeros((_SIDE, _SIDE, _SIDE), dtype=np.uint8)
    core = slice(_PAD, _PAD + GRID_SIZE)
    occupancy[core, core, core] = grid[core, core, core]
    return occupancy.reshape(-1)


def _dilated_along(grid: np.ndarray, axis: int) -> np.ndarray:
    """The grid with a voxel set when it or a neighbour along ``axis`` is set."""
    out = grid.copy()
    lower: list[slice] = [slice(None)] * 3
    upper: list[slice] = [slice(None)] * 3
    lower[axis] = slice(0, -1)
    upper[axis] = slice(1, None)
    out[tuple(lower)] |= grid[tuple(upper)]
    out[tuple(upper)] |= grid[tuple(lower)]
    return out


def sample_triangles(grid_cloud: GridCloud, rng: np.random.Generator) -> Triangles:
    """Draw random point triples in batches until 20,000 pass PCL's tests.

    PCL redraws a triple when two indices are equal, when the squared area is at
    most 0.001, or when an angle bin is not a number. After the first batch, each
    batch is sized from the acceptance rate seen so far.
    """
    count = grid_cloud.xyz.shape[1]
    kept: list[Triangles] = []
    found = drawn = 0
    size = FIRST_BATCH
    while drawn < MAX_TRIPLES:
        corners = rng.integers(0, count, size=(3, size), dtype=np.int32)
        batch = _accepted_triangles(grid_cloud.xyz, corners, SAMPLE_SIZE - found)
        kept.append(batch)
        found += batch.root_area.size
        drawn += size
        if found == SAMPLE_SIZE:
            return kept[0] if len(kept) == 1 else _concatenated(kept)
        acceptance = max(found / drawn, 1e-3)
        size = min(int((SAMPLE_SIZE - found) * 1.2 / acceptance) + 256, MAX_TRIPLES - drawn)
    raise InputError(
        f"ESF found only {found} non-degenerate triangles in {drawn} random point "
        "triples: the cloud is (nearly) collinear"
    )


def _accepted_triangles(xyz: np.ndarray, corners: np.ndarray, wanted: int) -> Triangles:
    """The first ``wanted`` triples of ``corners`` (3, M) that PCL accepts."""
    size = corners.shape[1]
    p = np.take(xyz, corners.reshape(-1), axis=1).reshape(3, 3, size)  # coordinate, corner
    # Sides 1-2, 1-3 and 2-3 as PCL's v21, v31, v23; shape (coordinate, side, triple).
    v = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 1] - p[:, 2]], axis=1)
    sides = np.sqrt((v * v).sum(axis=0))
    a, b, c = sides
    s = (a + b + c) * _F32(0.5)
    squared_area = s * (s - a) * (s - b) * (s - c)
    with np.errstate(invalid="ignore", divide="ignore"):
        u21, u31, u23 = (v / sides).transpose(1, 0, 2)
        # Angles between v21 and v31 (corner 1), v23 and v31 (corner 3), v23 and v21.
        cosines = np.abs(np.stack([_dot(u21, u31), _dot(u23, u31), _dot(u23, u21)]))
        angle_bins = _round(np.arccos(cosines) / _HALF_PI * _LAST_BIN)
    i1, i2, i3 = corners
    # acos of a |cosine| rounded above 1 is NaN, which PCL's int cast turns into a
    # negative bin and rejects.
    valid = (squared_area > MIN_SQUARED_AREA) & ~np.isnan(angle_bins).any(axis=0)
    valid &= (i1 != i2) & (i1 != i3) & (i2 != i3)
    chosen = np.flatnonzero(valid)[:wanted]
    return Triangles(
        corners=np.take(corners, chosen, axis=1),
        sides=np.take(sides, chosen, axis=1),
        angle_bins=np.take(angle_bins, chosen, axis=1).astype(np.intp),
        root_area=np.sqrt(np.sqrt(np.take(squared_area, chosen))),
    )


def _squared_length(v: np.ndarray) -> np.ndarray:
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _round(values: np.ndarray) -> np.ndarray:
    """pcl_round of non-negative float32 values: floor(x + 0.5) in float32."""
    return np.floor(values + _F32(0.5))


def _concatenated(parts: list[Triangles]) -> Triangles:
    return Triangles(
        corners=np.concatenate([p.corners for p in parts], axis=1),
        sides=np.concatenate([p.sides for p in parts], axis=1),
        angle_bins=np.concatenate([p.angle_bins for p in parts], axis=1),
        root_area=np.concatenate([p.root_area for p in parts]),
    )


def line_tests(grid_cloud: GridCloud, triangles: Triangles, occupancy: np.ndarray) -> LineTests:
    """PCL's line test (``lci``) of sides 1->2, 1->3 and 2->3 of every triangle.

    A side is in when at most one voxel it crosses is unmarked, out when at most 7
    are marked, mixed otherwise.
    """
    corners = triangles.corners
    starts = np.concatenate([corners[0], corners[0], corners[1]])
    ends = np.concatenate([corners[1], corners[2], corners[2]])
    occupied, crossed = trace_lines(grid_cloud, starts, ends, occupancy)
    # IN = 0, OUT = 1, MIXED = 2 without masked assignments.
    kind = (occupied < crossed - 1) * ((occupied > 7) + 1)
    shape = corners.shape
    return LineTests(
        occupied=occupied.reshape(shape), crossed=crossed.reshape(shape), kind=kind.reshape(shape)
    )


def trace_lines(
    grid_cloud: GridCloud, starts: np.ndarray, ends: np.ndarray, occupancy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Marked and crossed voxel counts (int32) of the lines from point ``starts`` to ``ends``.

    PCL walks from the start voxel with an integer 3D Bresenham step along the axis
    of largest extent L and looks at max(L, 1) voxels: the start voxel and every
    voxel before the end one. Lines are grouped by L; within a group, the voxels of
    all lines come from one table lookup per axis (see ``_bresenham_offsets``).
    """
    voxel = grid_cloud.voxel
    delta = np.take(voxel, ends, axis=1) - np.take(voxel, starts, axis=1)
    extent = np.abs(delta)
    crossed = np.maximum(np.maximum(extent[0], extent[1]), extent[2])
    np.maximum(crossed, 1, out=crossed)
    # A stable sort of int16 keys is a radix sort: linear time.
    order = np.argsort(crossed.astype(np.int16), kind="stable")
    sorted_crossed = np.take(crossed, order)
    group_bounds = np.searchsorted(sorted_crossed, np.arange(1, _LONGEST_LINE + 2))
    # Row of each line in the offset tables: its signed extent plus L.
    rows = np.take(delta, order, axis=1)
    rows += sorted_crossed
    first_voxel = np.take(grid_cloud.voxel_flat, np.take(starts, order))
    occupied_sorted = np.empty(len(order), dtype=_F32)
    for length in range(1, _LONGEST_LINE + 1):
        lo, hi = group_bounds[length - 1], group_bounds[length]
        if lo == hi:
            continue
        table = _bresenham_offsets(length)
        voxels = np.take(table[0], rows[0, lo:hi], axis=0)
        voxels += np.take(table[1], rows[1, lo:hi], axis=0)
        voxels += np.take(table[2], rows[2, lo:hi], axis=0)
        voxels += first_voxel[lo:hi, None]
        marked = np.take(occupancy, voxels).astype(_F32)
        # A matrix-vector product sums short rows far faster than .sum(axis=1). The
        # rows hold only 0 and 1; some OpenBLAS kernels still raise the FE_INVALID
        # flag (numpy issue 24067), which numpy would report as a spurious warning.
        with np.errstate(invalid="ignore"):
            occupied_sorted[lo:hi] = marked @ np.ones(length, dtype=_F32)
    occupied = np.empty(len(order), dtype=np.int32)
    occupied[order] = occupied_sorted
    return occupied, crossed


@cache
def _bresenham_offsets(length: int) -> np.ndarray:
    """Flat-index offsets of PCL's Bresenham walk for lines of largest extent ``length``.

    Entry [axis, d + length, k] is how far, in flattened-grid units, step k of the
    walk has moved along ``axis`` for a signed extent d on that axis. PCL's integer
    error term has a closed form: after k steps an axis of extent |d| has moved
    ceil((2 |d| k - L) / (2 L)) = floor((2 |d| k + L - 1) / (2 L)) voxels (k for
    the longest axis itself).
    """
    signed = np.arange(-length, length + 1)
    steps = np.arange(length)
    moved = (2 * np.abs(signed)[:, None] * steps + length - 1) // (2 * length)
    moved *= np.sign(signed)[:, None]
    table = np.stack([moved * stride for stride in _STRIDES]).astype(np.int32)
    table.flags.writeable = False  # shared by every call through the cache
    return table


def descriptor(triangles: Triangles, lines: LineTests) -> np.ndarray:
    """The ten weighted histograms of PCL's ESF, normalised to sum 1."""
    triangle_kind = _triangle_kind(lines)
    # A3: the angle at a corner counts the voxels of the opposite side / 32:
    # corner 1 side 2-3, corner 3 side 1-2, corner 2 side 1-3.
    a3_keys = (triangles.angle_bins + triangle_kind * BINS).reshape(-1)
    a3_weights = lines.crossed[[2, 0, 1]].reshape(-1) / 32.0
    a3 = np.bincount(a3_keys, weights=a3_weights, minlength=3 * BINS)
    # D3, D2 and the ratio are counts: one bincount with each histogram's offset.
    # Lines that are not mixed get the key DESCRIPTOR_SIZE, a bin dropped at the end.
    ratio = lines.occupied.astype(_F32) / lines.crossed.astype(_F32)
    ratio_bins = _round(ratio * _LAST_BIN).astype(np.intp)
    ratio_keys = np.where(lines.kind == MIXED, ratio_bins + 9 * BINS, DESCRIPTOR_SIZE)
    keys = np.concatenate(
        [
            _scaled_bins(triangles.root_area) + (triangle_kind + 3) * BINS,
            (_scaled_bins(triangles.sides) + (lines.kind + 6) * BINS).reshape(-1),
            ratio_keys.reshape(-1),
        ]
    )
    histograms = np.bincount(keys, minlength=DESCRIPTOR_SIZE + 1)[:DESCRIPTOR_SIZE]
    histograms = histograms.astype(np.float64)
    histograms[: 3 * BINS] = a3
    weighted = histograms.reshape(10, BINS) * HISTOGRAM_WEIGHTS[:, None]
    return (weighted / weighted.sum()).reshape(-1)


def _triangle_kind(lines: LineTests) -> np.ndarray:
    """PCL's class of a triangle (for A3 and D3) from its three sides' counts.

    At most 21 marked voxels in all: out; fewer than 4 unmarked: in; else mixed.
    """
    occupied = lines.occupied.sum(axis=0)
    out = occupied <= 21
    inside = lines.crossed.sum(axis=0) - occupied < 4
    # IN = 0, OUT = 1, MIXED = 2.
    return out + 2 * ~(out | inside)


def _scaled_bins(values: np.ndarray) -> np.ndarray:
    """round(value / max * 63) in float32, as PCL bins D2 and D3."""
    return _round(values / values.max() * _LAST_BIN).astype(np.intp)
