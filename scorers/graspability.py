"""Can a parallel gripper hold this object from above? A feasibility check on its cloud.

A candidate the hand cannot hold is not worth an attempt: a substitute is held by the
hand itself, and a construction by its handle. The check mirrors how a top-down
parallel gripper grasps: its fingers close across the object over a band as wide as a
finger pad, somewhere along the object's length but not at its very ends (the pads need
purchase), and the pads must meet the outline within their friction cone (antipodal,
as GPG requires): a round object is held only across its middle. The object's
footprint on the table (the cloud projected along ``up``) is sliced across each of its
two principal directions; it is graspable when some antipodal slice is no wider than
the gripper closes on.

A single top-down view sees the whole footprint of an object on the table, so widths
from it are not underestimated by self-occlusion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scorers.errors import InputError


@dataclass(frozen=True)
class Gripper:
    """The hand, as far as feasibility needs it.

    ``max_width`` (m): the widest cross-section the fingers close on (a Panda opens
    80 mm and holds up to about 75 mm); ``pad`` (m): the width of the band a finger pad
    covers along the object; ``margin``: the fraction of the object's length at each end
    where no grasp is tried (the pads need purchase);
    ``friction_deg``: the half-angle of the pads' friction cone (GPG's default); ``up``: the table's normal in the cloud's frame.
    """

    max_width: float = 0.075
    pad: float = 0.016
    margin: float = 0.05
    friction_deg: float = 20.0
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        if not (self.max_width > 0 and self.pad > 0 and 0 <= self.margin < 0.5):
            raise InputError(
                f"gripper: need max_width > 0, pad > 0 and 0 <= margin < 0.5, got {self}"
            )
        if not 0 < self.friction_deg < 90:
            raise InputError(f"gripper: friction_deg must be in (0, 90), got {self.friction_deg}")
        if not np.isfinite(self.up).all() or np.linalg.norm(self.up) == 0:
            raise InputError(f"gripper: 'up' must be a finite non-zero vector, got {self.up}")


#: Fewest cloud points in a slice for its width to count.
MIN_SLICE_POINTS = 8


@dataclass(frozen=True)
class Graspability:
    """The narrowest slice the gripper could close on, and whether it fits."""

    graspable: bool
    narrowest: float  # m; inf when no slice had enough points

    def reason(self, name: str, gripper: Gripper) -> str:
        """Why ``name`` cannot be held, for a person."""
        if not np.isfinite(self.narrowest):
            return f"{name}: too few points to find a grasp"
        return (
            f"{name}: no part of it is narrower than the {gripper.max_width * 1000:.0f} mm "
            f"the gripper closes on (narrowest {self.narrowest * 1000:.0f} mm)"
        )


def footprint(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The cloud projected on the plane normal to ``up``, in its principal axes (N, 2)."""
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    flat = points - np.outer(points @ up, up)
    centred = flat - flat.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    return centred @ axes[:2].T


def _edges(plane: np.ndarray, along: int, across: int, positions: np.ndarray, half: float):
    """The footprint's two edges across it at each position: (low, high, count)."""
    low = np.full(len(positions), np.nan)
    high = np.full(len(positions), np.nan)
    count = np.zeros(len(positions), dtype=int)
    for k, position in enumerate(positions):
        strip = plane[np.abs(plane[:, along] - position) <= half, across]
        count[k] = len(strip)
        if len(strip) >= 3:
            low[k], high[k] = strip.min(), strip.max()
    return low, high, count


def narrowest_slice(plane: np.ndarray, gripper: Gripper) -> float:
    """The narrowest antipodal cross-section (m) over slices along either principal
    direction: the fingers' pads must meet the outline within the friction cone, so a
    disc is held only across its middle, a box across any slice."""
    step = gripper.pad / 4  # edge profile spacing; a slice spans 5 steps
    slope_limit = np.tan(np.radians(gripper.friction_deg))
    narrowest = np.inf
    for along, across in ((0, 1), (1, 0)):
        low_end, high_end = plane[:, along].min(), plane[:, along].max()
        positions = np.arange(low_end, high_end + step, step)
        low, high, count = _edges(plane, along, across, positions, step / 2)
        length = high_end - low_end
        for k in range(2, len(positions) - 2):
            inside = low_end + gripper.margin * length <= positions[k]
            inside &= positions[k] <= high_end - gripper.margin * length
            window = slice(k - 2, k + 3)
            if not inside or count[window].sum() < MIN_SLICE_POINTS:
                continue
            slopes = np.array([high[k + 2] - high[k - 2], low[k + 2] - low[k - 2]]) / (4 * step)
            if not np.isfinite(slopes).all() or np.abs(slopes).max() > slope_limit:
                continue
            width = float(np.nanmax(high[window]) - np.nanmin(low[window]))
            narrowest = min(narrowest, width)
    return narrowest


def graspability(points: np.ndarray, gripper: Gripper | None = None) -> Graspability:
    """Whether ``gripper`` can hold the object whose cloud is ``points`` (N, 3)."""
    gripper = gripper or Gripper()
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.isfinite(points).all():
        raise InputError(f"graspability: points must be finite (N, 3), got {points.shape}")
    if len(points) < MIN_SLICE_POINTS:
        return Graspability(graspable=False, narrowest=np.inf)
    narrowest = narrowest_slice(footprint(points, np.asarray(gripper.up)), gripper)
    return Graspability(graspable=narrowest <= gripper.max_width, narrowest=narrowest)


def with_footprint(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The cloud plus its footprint at its lowest level along ``up`` (the unseen underside
    of an object lying on a table, seen from above)."""
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    heights = points @ up
    bottom = points - np.outer(heights - heights.min(), up)
    return np.vstack([points, bottom])
