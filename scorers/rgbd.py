"""RGB-D frames: one depth image with its pinhole intrinsics and camera pose.

What a camera driver returns (``drivers.camera``) and what segmentation takes
(``scorers.segmentation.segment_frame``). Frames are checked when made: a depth image
that is not a numeric (H, W) array, an rgb image of another size, non-finite or
non-positive focal lengths, or a pose that is not rigid raise ``InputError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scorers.errors import InputError

# Tolerance for accepting a camera-to-world matrix as a rigid transform.
_RIGID_TOLERANCE = 1e-4


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels (OpenCV convention: pixel (u, v) centres at integers)."""

    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        values = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}
        for name, value in values.items():
            if not math.isfinite(value):
                raise InputError(f"camera intrinsics: {name} is {value}, not a finite number")
        if self.fx <= 0 or self.fy <= 0:
            raise InputError(
                f"camera intrinsics: focal lengths must be positive (fx={self.fx}, fy={self.fy})"
            )


@dataclass(frozen=True)
class RGBDFrame:
    """One depth image with its camera model and pose.

    ``depth`` is (H, W) in metres; NaN, infinite or 0 marks a missing pixel.
    ``camera_to_world`` is the 4x4 rigid pose of the camera (OpenCV axes: x right,
    y down, z forward). ``rgb`` (H, W, 3) is optional and not used by the geometry.
    """

    depth: np.ndarray
    intrinsics: CameraIntrinsics
    camera_to_world: np.ndarray
    rgb: np.ndarray | None = None

    def __post_init__(self) -> None:
        depth = np.asarray(self.depth)
        if depth.ndim != 2:
            raise InputError(f"RGB-D frame: depth must be an (H, W) image, got shape {depth.shape}")
        if depth.size == 0:
            raise InputError(f"RGB-D frame: the depth image is empty (shape {depth.shape})")
        if not np.issubdtype(depth.dtype, np.number):
            raise InputError(f"RGB-D frame: depth must be numeric, got dtype {depth.dtype}")
        if self.rgb is not None:
            rgb = np.asarray(self.rgb)
            if rgb.shape[:2] != depth.shape or rgb.ndim != 3 or rgb.shape[2] != 3:
                raise InputError(
                    f"RGB-D frame: rgb shape {rgb.shape} does not match depth shape "
                    f"{depth.shape} (expected {(*depth.shape, 3)})"
                )
        _check_rigid(np.asarray(self.camera_to_world), "RGB-D frame: camera_to_world")

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the depth image."""
        return tuple(np.asarray(self.depth).shape)  # type: ignore[return-value]


def _check_rigid(pose: np.ndarray, what: str) -> None:
    if pose.shape != (4, 4):
        raise InputError(f"{what} must be a 4x4 matrix, got shape {pose.shape}")
    if not np.issubdtype(pose.dtype, np.number) or not np.isfinite(pose).all():
        raise InputError(f"{what} must hold finite numbers")
    rotation = pose[:3, :3]
    orthonormal = np.allclose(rotation.T @ rotation, np.eye(3), atol=_RIGID_TOLERANCE)
    if not orthonormal or np.linalg.det(rotation) < 0:
        raise InputError(f"{what} is not a rigid transform (rotation not orthonormal, det +1)")
    if not np.allclose(pose[3], [0, 0, 0, 1], atol=_RIGID_TOLERANCE):
        raise InputError(f"{what} must have last row [0, 0, 0, 1], got {pose[3].tolist()}")
