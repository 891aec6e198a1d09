"""Synthetic RGB-D frames of a tabletop, ray-cast analytically, with ground truth.

A pinhole camera (OpenCV axes) looks down at a rectangular table top at z = 0 (world
z up) with a floor below it; boxes, upright cylinders and bowls stand on the table.
Every pixel's ray is intersected exactly with every surface; the nearest hit gives
the noiseless depth and the label of what was hit. Gaussian depth noise and random
missing pixels are then added. Ground truth for an object is the centroid of its
noiseless visible points (those whose pixel is present in the noisy frame and that
stand higher than a given cut above the table, as the segmentation sees them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from scorers.rgbd import CameraIntrinsics, RGBDFrame

TABLE = -1  # label of table pixels
FLOOR = -2  # label of floor pixels
NOTHING = -3  # label of rays that hit nothing (depth missing)


def _miss(count: int) -> np.ndarray:
    return np.full(count, np.inf)


@dataclass(frozen=True)
class Box:
    """A box: footprint centre (x, y), size (sx, sy, sz), yaw (rad), its bottom ``lift``
    above the table (0: resting on it)."""

    x: float
    y: float
    size: tuple[float, float, float]
    yaw: float = 0.0
    lift: float = 0.0

    def intersect(self, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit per ray (inf on a miss), by the slab method."""
        cos, sin = math.cos(self.yaw), math.sin(self.yaw)
        to_local = np.array([[cos, sin, 0.0], [-sin, cos, 0.0], [0.0, 0.0, 1.0]])
        half = np.asarray(self.size) / 2
        start = to_local @ (origin - np.array([self.x, self.y, self.lift + half[2]]))
        local = rays @ to_local.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - start) / local
            t2 = (half - start) / local
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
        return np.where((near <= far) & (near > 0), near, np.inf)


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder on the table: axis at (x, y), radius, height."""

    x: float
    y: float
    radius: float
    height: float

    def intersect(self, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
        """First hit: the near root on the side wall or the top cap (the solid is convex)."""
        ox, oy, oz = origin - np.array([self.x, self.y, 0.0])
        dx, dy, dz = rays.T
        a = dx**2 + dy**2
        b = 2 * (ox * dx + oy * dy)
        c = ox**2 + oy**2 - self.radius**2
        disc = b**2 - 4 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            side = (-b - np.sqrt(disc)) / (2 * a)
            side_z = oz + side * dz
            side = np.where(
                (disc >= 0) & (side > 0) & (side_z >= 0) & (side_z <= self.height), side, np.inf
            )
            cap = (self.height - oz) / dz
        cap_x, cap_y = ox + cap * dx, oy + cap * dy
        on_cap = (cap > 0) & (cap_x**2 + cap_y**2 <= self.radius**2)
        return np.minimum(side, np.where(on_cap, cap, np.inf))


@dataclass(frozen=True)
class Bowl:
    """A hemispherical bowl (outer radius, wall thickness) whose bottom touches the table
    at (x, y): the shell between two concentric spheres, below the rim plane."""

    x: float
    y: float
    radius: float
    wall: float

    def intersect(self, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
        """First boundary crossing among the outer and inner lower hemispheres and the rim."""
        centre = np.array([self.x, self.y, self.radius])
        start = origin - centre
        candidates = [self._rim(start, rays)]
        for sphere in (self.radius, self.radius - self.wall):
            for t in _sphere_roots(start, rays, sphere):
                below_rim = start[2] + t * rays[:, 2] <= 1e-12
                candidates.append(np.where(below_rim & (t > 0), t, np.inf))
        return np.min(np.stack(candidates), axis=0)

    def _rim(self, start: np.ndarray, rays: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -start[2] / rays[:, 2]
        radial = np.hypot(start[0] + t * rays[:, 0], start[1] + t * rays[:, 1])
        hit = (t > 0) & (radial >= self.radius - self.wall) & (radial <= self.radius)
        return np.where(hit, t, np.inf)


def _sphere_roots(start: np.ndarray, rays: np.ndarray, radius: float) -> list[np.ndarray]:
    a = np.einsum("ij,ij->i", rays, rays)
    b = 2 * rays @ start
    c = start @ start - radius**2
    disc = b**2 - 4 * a * c
    root = np.sqrt(np.where(disc >= 0, disc, np.nan))
    near, far = (-b - root) / (2 * a), (-b + root) / (2 * a)
    return [np.nan_to_num(near, nan=np.inf), np.nan_to_num(far, nan=np.inf)]


Shape = Box | Cylinder | Bowl


@dataclass(frozen=True)
class Scene:
    """A table top (centre, half-sizes) at z = 0 over a floor, with shapes on it."""

    shapes: list[Shape] = field(default_factory=list)
    table_center: tuple[float, float] = (0.0, 0.0)
    table_half_size: tuple[float, float] = (0.5, 0.35)
    floor_z: float = -0.75


@dataclass(frozen=True)
class SyntheticCamera:
    """A pinhole camera at ``eye`` looking at ``target`` (world z up)."""

    width: int = 640
    height: int = 480
    focal: float = 525.0
    eye: tuple[float, float, float] = (0.0, -0.55, 0.75)
    target: tuple[float, float, float] = (0.0, 0.02, 0.0)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """fx = fy = focal, principal point at the image centre."""
        return CameraIntrinsics(self.focal, self.focal, (self.width - 1) / 2, (self.height - 1) / 2)

    @property
    def camera_to_world(self) -> np.ndarray:
        """Look-at pose, OpenCV axes: x right, y down, z along the view direction."""
        eye, target = np.asarray(self.eye, float), np.asarray(self.target, float)
        forward = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        pose = np.eye(4)
        pose[:3, :3] = np.stack([right, down, forward], axis=1)
        pose[:3, 3] = eye
        return pose


@dataclass(frozen=True)
class SyntheticFrame:
    """A rendered frame with its ground truth.

    ``labels`` (H, W): shape index, or TABLE / FLOOR / NOTHING; ``clean_points``
    (H, W, 3) the noiseless world point of each pixel (NaN where nothing was hit).
    """

    frame: RGBDFrame
    labels: np.ndarray
    clean_points: np.ndarray
    scene: Scene

    @property
    def present(self) -> np.ndarray:
        """(H, W) pixels with a depth value in the noisy frame."""
        depth = self.frame.depth
        return np.isfinite(depth) & (depth > 0)

    def visible(self, index: int, min_height: float) -> np.ndarray:
        """(H, W) pixels of shape ``index`` present in the frame, above ``min_height``."""
        return (
            (self.labels == index)
            & self.present
            & (np.nan_to_num(self.clean_points[..., 2], nan=-1.0) > min_height)
        )

    def truth_centroids(self, min_height: float) -> np.ndarray:
        """(K, 3): centroid of each shape's noiseless visible points above ``min_height``."""
        return np.stack(
            [
                self.clean_points[self.visible(i, min_height)].mean(axis=0)
                for i in range(len(self.scene.shapes))
            ]
        )


def render(
    scene: Scene,
    camera: SyntheticCamera | None = None,
    *,
    noise_std: float = 0.0015,
    missing_fraction: float = 0.05,
    seed: int = 0,
) -> SyntheticFrame:
    """Ray-cast ``scene``: depth with gaussian noise (m) and missing pixels set to NaN."""
    camera = camera or SyntheticCamera()
    pose = camera.camera_to_world
    origin = pose[:3, 3]
    k = camera.intrinsics
    rows, cols = np.mgrid[0 : camera.height, 0 : camera.width]
    in_camera = np.stack(
        [(cols.ravel() - k.cx) / k.fx, (rows.ravel() - k.cy) / k.fy, np.ones(rows.size)], axis=1
    )
    # The camera-frame ray has z = 1, so its parameter at a hit is the depth itself.
    rays = in_camera @ pose[:3, :3].T
    hits = [_table(scene, origin, rays), _plane(scene.floor_z, origin, rays)]
    hits += [shape.intersect(origin, rays) for shape in scene.shapes]
    hits = np.stack(hits)
    nearest = np.argmin(hits, axis=0)
    depth = hits[nearest, np.arange(rays.shape[0])]
    labels = np.where(nearest == 0, TABLE, np.where(nearest == 1, FLOOR, nearest - 2))
    labels = np.where(np.isfinite(depth), labels, NOTHING)
    clean = origin + rays * np.where(np.isfinite(depth), depth, np.nan)[:, None]
    rng = np.random.default_rng(seed)
    noisy = depth + rng.normal(0.0, noise_std, size=depth.shape)
    noisy[(rng.random(depth.shape) < missing_fraction) | ~np.isfinite(depth)] = np.nan
    shape = (camera.height, camera.width)
    labels = labels.reshape(shape)
    frame = RGBDFrame(
        depth=noisy.reshape(shape),
        intrinsics=k,
        camera_to_world=pose,
        rgb=_colours(labels),
    )
    return SyntheticFrame(frame, labels, clean.reshape(*shape, 3), scene)


def _plane(z: float, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - origin[2]) / rays[:, 2]
    return np.where(t > 0, t, np.inf)


def _table(scene: Scene, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
    t = _plane(0.0, origin, rays)
    x = origin[0] + t * rays[:, 0] - scene.table_center[0]
    y = origin[1] + t * rays[:, 1] - scene.table_center[1]
    on_top = (np.abs(x) <= scene.table_half_size[0]) & (np.abs(y) <= scene.table_half_size[1])
    return np.where(on_top, t, np.inf)


def _colours(labels: np.ndarray) -> np.ndarray:
    """A flat colour per label, so that frames carry an RGB image like a real camera's."""
    palette = np.array([[200, 60, 60], [60, 160, 60], [60, 60, 200], [200, 160, 40]])
    rgb = palette[np.mod(labels, len(palette))].astype(np.uint8)
    rgb[labels == TABLE] = (150, 120, 90)
    rgb[labels == FLOOR] = (90, 90, 90)
    rgb[labels == NOTHING] = 0
    return rgb


def tabletop_scene() -> Scene:
    """Two boxes, two cylinders and a bowl, well apart, on a 1 m x 0.7 m table."""
    return Scene(
        shapes=[
            Box(-0.25, 0.05, (0.10, 0.06, 0.05), yaw=math.radians(20)),
            Box(0.05, 0.17, (0.08, 0.08, 0.12), yaw=math.radians(-10)),
            Cylinder(0.25, 0.05, radius=0.035, height=0.11),
            Cylinder(-0.08, -0.13, radius=0.012, height=0.03),
            Bowl(0.05, -0.08, radius=0.07, wall=0.004),
        ]
    )


def gap_scene(gap: float = 0.02, *, along_view: bool = False) -> Scene:
    """Two boxes ``gap`` apart: side by side across the view, or one behind the other
    along it (the far one taller, so that both are seen)."""
    if along_view:
        return Scene(
            shapes=[
                Box(0.0, -0.05, (0.08, 0.08, 0.05)),
                Box(0.0, 0.03 + gap, (0.08, 0.08, 0.09)),
            ]
        )
    return Scene(
        shapes=[
            Box(-0.04 - gap / 2, 0.0, (0.08, 0.08, 0.06)),
            Box(0.04 + gap / 2, 0.0, (0.08, 0.08, 0.06)),
        ]
    )
