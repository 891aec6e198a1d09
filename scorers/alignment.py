"""PCA alignment of construction parts to a canonical tool of the action.

A construction ``(action_part, handle, ...)`` is scored in the configuration of a
canonical tool: the canonical cloud is split along its principal axis into a head
(the action part) and a handle, and each candidate part is rotated so its
principal axes match those of the canonical segment it stands in for. Parts keep
their own size; they are slid along the tool axis until they touch at the
canonical junction, because a real stick longer than the canonical handle would
otherwise pierce through the head and the closest points between the parts would
say nothing about where they can be joined. Across the axis, a part's offset from
the junction is the canonical segment's offset scaled by the part's size over the
segment's, so a small cup hangs off a ladle's handle as the canonical bowl does,
at its own scale, whatever the canonical tool's units.

Frames: the *tool frame* has its origin at the canonical tool's centroid and its
x axis along the tool's principal axis, pointing from the handle to the head.
Every :class:`PartPose` maps a part's own cloud frame into the tool frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scorers.actions import NARROW_HEAD_ACTIONS
from scorers.errors import InputError

# Fraction of the tool's length per slice when looking for the head/handle split.
_SLICES = 24
# Where the split goes when the cross-section never changes (a straight rod).
_DEFAULT_HEAD_FRACTION = 0.3
_MIN_POINTS = 5


@dataclass(frozen=True)
class PrincipalFrame:
    """Centroid and principal axes (columns, by decreasing variance) of a cloud."""

    centroid: np.ndarray
    axes: np.ndarray


def principal_frame(points: np.ndarray) -> PrincipalFrame:
    """PCA frame of a cloud with a deterministic, right-handed choice of axis signs.

    Eigenvectors have no sign of their own; the first two are turned so the cloud's
    third moment along them is non-negative (the heavier tail is on the + side), so
    two clouds of similar shape get matching axes, and the third is their cross
    product.
    """
    points = _checked(points, "cloud")
    centroid = points.mean(axis=0)
    centred = points - centroid
    values, vectors = np.linalg.eigh(centred.T @ centred)
    axes = vectors[:, np.argsort(values)[::-1]]
    for column in range(2):
        if np.sum((centred @ axes[:, column]) ** 3) < 0:
            axes[:, column] = -axes[:, column]
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return PrincipalFrame(centroid=centroid, axes=axes)


@dataclass(frozen=True)
class CanonicalTool:
    """A canonical tool in its tool frame, split into head and handle.

    ``junction`` is where the handle meets the head: the tool-frame x of the split
    plane, at the y, z centre of the handle's end.
    """

    action: str
    points: np.ndarray
    head_mask: np.ndarray
    head_frame: PrincipalFrame
    handle_frame: PrincipalFrame
    junction: np.ndarray

    @property
    def head_extent(self) -> float:
        """Length of the head along its own principal axis."""
        return float(np.ptp(self.head @ self.head_frame.axes[:, 0]))

    @property
    def handle_extent(self) -> float:
        return float(np.ptp(self.handle @ self.handle_frame.axes[:, 0]))

    @property
    def head(self) -> np.ndarray:
        return self.points[self.head_mask]

    @property
    def handle(self) -> np.ndarray:
        return self.points[~self.head_mask]

    @classmethod
    def from_cloud(
        cls, points: np.ndarray, *, action: str, head_mask: np.ndarray | None = None
    ) -> CanonicalTool:
        """Put a canonical tool cloud in its tool frame and split it (unless ``head_mask``)."""
        points = _checked(points, f"canonical tool of '{action}'")
        frame = principal_frame(points)
        local = (points - frame.centroid) @ frame.axes
        if head_mask is None:
            head_mask = split_head(local, narrow_head=action in NARROW_HEAD_ACTIONS)
        else:
            head_mask = np.asarray(head_mask, dtype=bool)
            if head_mask.shape != (points.shape[0],):
                raise InputError(f"canonical tool of '{action}': head mask has the wrong shape")
        if np.median(local[head_mask, 0]) < np.median(local[~head_mask, 0]):
            local = local * np.array([-1.0, -1.0, 1.0])  # x from handle to head, still proper
        head, handle = local[head_mask], local[~head_mask]
        if len(head) < _MIN_POINTS or len(handle) < _MIN_POINTS:
            raise InputError(f"canonical tool of '{action}': head or handle has too few points")
        split_x = 0.5 * (head[:, 0].min() + handle[:, 0].max())
        end = handle[handle[:, 0] >= handle[:, 0].max() - 0.1 * np.ptp(handle[:, 0])]
        junction = np.array([split_x, end[:, 1].mean(), end[:, 2].mean()])
        return cls(
            action=action,
            points=local,
            head_mask=head_mask,
            head_frame=principal_frame(head),
            handle_frame=principal_frame(handle),
            junction=junction,
        )


def split_head(local: np.ndarray, *, narrow_head: bool = False) -> np.ndarray:
    """Mask of the head points of a tool cloud given in its own principal frame.

    The cloud is cut into slices along x; each slice's width is the spread of its
    points across the axis. The head is the wider end (the narrower for
    ``narrow_head``), and the cut is where the width first crosses half-way between
    the head's and the handle's typical widths, walking in from the head end.
    """
    x = local[:, 0]
    edges = np.linspace(x.min(), x.max(), _SLICES + 1)
    slot = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, _SLICES - 1)
    width = np.zeros(_SLICES)
    for index in range(_SLICES):
        members = local[slot == index, 1:]
        if len(members) >= 2:
            width[index] = np.ptp(members, axis=0).max()
    quarter = max(1, _SLICES // 4)
    low_end, high_end = width[:quarter].mean(), width[-quarter:].mean()
    head_is_high = (high_end > low_end) != narrow_head
    profile = width[::-1] if head_is_high else width
    head_width, handle_width = profile[:quarter].mean(), np.median(profile[quarter:])
    crossing = _first_crossing(profile, 0.5 * (head_width + handle_width), head_width)
    if crossing is None:
        crossing = int(round(_DEFAULT_HEAD_FRACTION * _SLICES))
    cut_slots = np.arange(_SLICES)[::-1][:crossing] if head_is_high else np.arange(crossing)
    return np.isin(slot, cut_slots)


def _first_crossing(profile: np.ndarray, level: float, head_width: float) -> int | None:
    """First slice index (from the head end) whose width is on the handle's side of level."""
    wider_head = head_width >= level
    for index in range(1, len(profile) - 1):
        if (profile[index] < level) == wider_head and profile[index] != 0:
            return index
    return None


@dataclass(frozen=True)
class PartPose:
    """Rigid map of a part's own cloud frame into the tool frame: ``x' = R x + t``."""

    rotation: np.ndarray
    translation: np.ndarray

    def to_tool(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def to_own(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, dtype=np.float64) - self.translation) @ self.rotation

    def shifted(self, offset: np.ndarray) -> PartPose:
        return PartPose(self.rotation, self.translation + np.asarray(offset, dtype=np.float64))


def rotate_onto(points: np.ndarray, target: PrincipalFrame) -> PartPose:
    """Pose that puts a cloud's centroid at ``target``'s and its axes on ``target``'s."""
    frame = principal_frame(points)
    rotation = target.axes @ frame.axes.T
    return PartPose(rotation, target.centroid - rotation @ frame.centroid)


def _onto_segment(points: np.ndarray, segment: PrincipalFrame, extent: float, tool: CanonicalTool):
    """Rotate onto a canonical segment, its offset across the axis scaled to the part."""
    pose = rotate_onto(points, segment)
    placed = pose.to_tool(points)
    scale = np.ptp(placed @ segment.axes[:, 0]) / extent if extent > 0 else 1.0
    across = segment.centroid[1:] - tool.junction[1:]
    return pose.shifted([0.0, *(across * (scale - 1.0))]), placed[:, 0]


def head_pose(points: np.ndarray, tool: CanonicalTool) -> PartPose:
    """Pose of an action part: on the canonical head's axes, its near end at the junction."""
    pose, x = _onto_segment(points, tool.head_frame, tool.head_extent, tool)
    return pose.shifted([tool.junction[0] - x.min(), 0.0, 0.0])


def handle_pose(
    points: np.ndarray, tool: CanonicalTool, *, touch_x: float | None = None
) -> PartPose:
    """Pose of a handle part: on the canonical handle's axes, its far end touching ``touch_x``.

    ``touch_x`` defaults to the junction; for a chain of handle parts (m > 2) it is
    the far end of the previous handle part.
    """
    pose, x = _onto_segment(points, tool.handle_frame, tool.handle_extent, tool)
    target = tool.junction[0] if touch_x is None else touch_x
    return pose.shifted([target - x.max(), 0.0, 0.0])


def align_parts(parts: list[np.ndarray], tool: CanonicalTool) -> list[PartPose]:
    """Poses of ``[action_part, handle, ...]``: further handle parts extend the handle."""
    if len(parts) < 2:
        raise InputError(f"a construction needs at least 2 parts, got {len(parts)}")
    poses = [head_pose(parts[0], tool)]
    touch_x: float | None = None
    for part in parts[1:]:
        pose = handle_pose(part, tool, touch_x=touch_x)
        poses.append(pose)
        touch_x = float(pose.to_tool(part)[:, 0].min())
    return poses


def compose_aligned(parts: list[np.ndarray], tool: CanonicalTool) -> np.ndarray:
    """The composite cloud of aligned parts (for joint shape scoring)."""
    poses = align_parts(parts, tool)
    return np.concatenate([pose.to_tool(part) for pose, part in zip(poses, parts, strict=True)])


def _checked(points: np.ndarray, what: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{what}: points must have shape (N, 3), got {points.shape}")
    if points.shape[0] < _MIN_POINTS:
        raise InputError(f"{what}: needs at least {_MIN_POINTS} points, got {points.shape[0]}")
    if not np.isfinite(points).all():
        raise InputError(f"{what}: points contain NaN or infinite values")
    return points
