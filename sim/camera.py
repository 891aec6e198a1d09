"""The simulated RGB-D camera: pybullet's software renderer with pinhole intrinsics.

Conventions (as in OpenCV and most RGB-D drivers): the camera frame has x to the right of
the image, y down and z forward along the optical axis; ``Frame.pose`` is the 4x4
camera-to-world transform; pixel (u, v) is column u, row v, with row 0 at the top of the
image and integer coordinates at pixel centres, so a camera-frame point (X, Y, Z) lands at
``u = fx X / Z + cx``, ``v = fy Y / Z + cy``. Depth is the z coordinate in metres (not the
ray length); pixels that see nothing are NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from scorers.errors import ConfigError


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Frame:
    """One RGB-D capture."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres along the optical axis, NaN where nothing is seen
    segmentation: np.ndarray  # (H, W) int32 pybullet body id, -1 for background
    intrinsics: Intrinsics
    pose: np.ndarray  # (4, 4) camera-to-world

    def points(self, mask: np.ndarray | None = None, *, frame: str = "world") -> np.ndarray:
        """Deproject the valid depth pixels (optionally only where ``mask``) to 3-D points.

        ``frame`` is ``"world"`` or ``"camera"``.
        """
        return deproject(self.depth, self.intrinsics, self.pose if frame == "world" else None, mask)

    def body_mask(self, body: int) -> np.ndarray:
        """Boolean mask of the pixels showing pybullet body ``body``."""
        return self.segmentation == body


def deproject(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    pose: np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Pixels with finite depth (and ``mask``) to (N, 3) points; world frame when ``pose`` given."""
    valid = np.isfinite(depth)
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float64)
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    points = np.stack([x, y, z], axis=1)
    if pose is not None:
        points = points @ pose[:3, :3].T + pose[:3, 3]
    return points


def look_at_pose(
    eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """Camera-to-world 4x4 (x right, y down, z forward) of a camera at ``eye`` facing ``target``."""
    eye_v, target_v, up_v = (np.asarray(v, dtype=float) for v in (eye, target, up))
    forward = target_v - eye_v
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up_v)
    if np.linalg.norm(right) < 1e-9:
        raise ConfigError(f"camera up vector {tuple(up)} is parallel to the viewing direction")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, eye_v
    return pose


class Camera:
    """A fixed RGB-D camera rendered with ``ER_TINY_RENDERER`` (works headless).

    ``fov`` is the vertical field of view in degrees; pixels are square.
    """

    def __init__(
        self,
        client: int,
        *,
        eye: Sequence[float],
        target: Sequence[float],
        up: Sequence[float] = (0.0, 0.0, 1.0),
        width: int = 640,
        height: int = 480,
        fov: float = 55.0,
        near: float = 0.05,
        far: float = 3.0,
    ) -> None:
        if width < 1 or height < 1 or not 0 < fov < 180 or not 0 < near < far:
            raise ConfigError(
                f"bad camera settings: {width}x{height}, fov {fov}, near {near}, far {far}"
            )
        self.client = client
        self.width, self.height = int(width), int(height)
        self.near, self.far, self.fov = float(near), float(far), float(fov)
        self.eye, self.target, self.up = tuple(eye), tuple(target), tuple(up)
        self.pose = look_at_pose(eye, target, up)
        self.view_matrix = p.computeViewMatrix(list(eye), list(target), list(up))
        self.projection_matrix = p.computeProjectionMatrixFOV(
            fov, self.width / self.height, self.near, self.far
        )
        self.intrinsics = intrinsics_from_projection(
            self.projection_matrix, self.width, self.height
        )

    def capture(self) -> Frame:
        """Render one RGB-D frame of the current world state."""
        _, _, rgba, depth_buffer, seg = p.getCameraImage(
            self.width,
            self.height,
            viewMatrix=self.view_matrix,
            projectionMatrix=self.projection_matrix,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )
        shape = (self.height, self.width)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(*shape, 4)[:, :, :3].copy()
        buffer = np.asarray(depth_buffer, dtype=np.float64).reshape(shape)
        depth = linearise_depth(buffer, self.near, self.far)
        segmentation = np.asarray(seg, dtype=np.int32).reshape(shape)
        return Frame(rgb, depth, segmentation, self.intrinsics, self.pose.copy())


def linearise_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth-buffer values in [0, 1] to metric z depth (float32); 1.0 (nothing) to NaN."""
    depth = far * near / (far - (far - near) * buffer)
    depth[buffer >= 1.0 - 1e-7] = np.nan
    return depth.astype(np.float32)


def intrinsics_from_projection(projection: Sequence[float], width: int, height: int) -> Intrinsics:
    """Pinhole intrinsics equivalent to an OpenGL projection matrix (column-major, 16 values)."""
    matrix = np.asarray(projection, dtype=float).reshape(4, 4).T  # to row-major
    fx = matrix[0, 0] * width / 2.0
    fy = matrix[1, 1] * height / 2.0
    # Off-centre frusta shift the principal point; -0.5 puts integer pixel indices at centres.
    cx = (1.0 - matrix[0, 2]) * width / 2.0 - 0.5
    cy = (1.0 + matrix[1, 2]) * height / 2.0 - 0.5
    if not (math.isfinite(fx) and math.isfinite(fy) and fx > 0 and fy > 0):
        raise ConfigError(f"projection matrix gives no valid focal length: {projection}")
    return Intrinsics(fx, fy, cx, cy, width, height)
