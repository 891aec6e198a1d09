"""Can a parallel gripper hold this object from above? A feasibility check on its cloud.

A candidate the hand cannot hold is not worth an attempt: a substitute is held by the
hand itself, and a construction by its handle. The check mirrors how a top-down
parallel gripper grasps: its fingers close across the object over a band as wide as a
finger pad, somewhere along the object's length but not at its very ends (the pads need
purchase). The object's footprint on the table (the cloud projected along ``up``) is
sliced across each of its two principal directions; it is graspable when some slice is
no wider than the gripper closes on.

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
    where no grasp is tried (a grasp there holds a thin sliver: a lid by its rim slips); ``up``: the table's normal in the cloud's frame.
    """

    max_width: float = 0.075
    pad: float = 0.016
    margin: float = 0.2
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        if not (self.max_width > 0 and self.pad > 0 and 0 <= self.margin < 0.5):
            raise InputError(
                f"gripper: need max_width > 0, pad > 0 and 0 <= margin < 0.5, got {self}"
            )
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


def narrowest_slice(plane: np.ndarray, gripper: Gripper) -> float:
    """The narrowest cross-section (m) over slices along either principal direction."""
    narrowest = np.inf
    for along, across in ((0, 1), (1, 0)):
        low, high = plane[:, along].min(), plane[:, along].max()
        length = high - low
        start, stop = low + gripper.margin * length, high - gripper.margin * length
        count = max(int(np.ceil((stop - start) / (gripper.pad / 2))) + 1, 1)
        for centre in np.linspace(start, stop, count):
            band = plane[np.abs(plane[:, along] - centre) <= gripper.pad / 2, across]
            if len(band) >= MIN_SLICE_POINTS:
                narrowest = min(narrowest, float(np.ptp(band)))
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
