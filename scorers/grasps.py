"""GPG-style antipodal grasp candidates on a point cloud, and their clusters.

Follows the candidate generator of ten Pas et al.'s GPG (Grasp Pose Generator):

1. Estimate surface normals (PCA of each point's nearest neighbours).
2. At sampled points, build a local reference frame from the normals of the
   neighbourhood: the normal is the dominant direction of the neighbours' normals
   and the hand axis is the direction they vary least along (the minor curvature
   axis), so the fingers close across the surface's most curved direction.
3. Rotate the hand about that axis (orientations in [-90, 90) degrees) and, in each
   hand frame (x approach, y closing, z hand axis), keep the points within the hand's
   height, place the two fingers where they collide with nothing and the closing
   region holds the sample, then push the hand in along the approach as deep as it
   goes collision free.
4. Label each grasp antipodal when the outermost points on both sides of the closing
   region have normals inside the friction cone of the closing direction (half
   antipodal when only one side does: a single view rarely shows both sides).

Grasps are then clustered by position: a cluster is one place the part can be held,
which is what the attachment score needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial import cKDTree

from scorers.errors import InputError


@dataclass(frozen=True)
class HandGeometry:
    """A two-finger hand, with GPG's default dimensions (metres)."""

    finger_width: float = 0.01
    outer_diameter: float = 0.12
    depth: float = 0.06
    height: float = 0.02
    init_bite: float = 0.01

    @property
    def aperture(self) -> float:
        """The widest object the hand closes around."""
        return self.outer_diameter - 2.0 * self.finger_width


@dataclass(frozen=True)
class GraspSearch:
    """Parameters of the candidate search (GPG's defaults where it has them)."""

    n_samples: int = 100
    n_orientations: int = 8
    n_finger_placements: int = 10
    depth_step: float = 0.005
    frame_radius: float = 0.01
    normal_neighbours: int = 12
    friction_deg: float = 20.0
    min_viable_points: int = 6
    contact_band: float = 0.003
    max_points: int = 2000
    body_length: float = 0.06


@dataclass(frozen=True)
class Grasp:
    """One collision-free hand placement.

    ``position`` is the centroid of the object points between the fingers (where the
    part is held); ``antipodal`` is 2 (both sides), 1 (one side) or 0.
    """

    position: np.ndarray
    approach: np.ndarray
    closing: np.ndarray
    axis: np.ndarray
    width: float
    antipodal: int


@dataclass(frozen=True)
class GraspCluster:
    """Grasps close to each other: one place to hold the part.

    ``width`` is the median of its grasps' widths: how far a gripper there must open.
    """

    center: np.ndarray
    size: int
    width: float = 0.0


def estimate_normals(points: np.ndarray, *, neighbours: int = 12) -> np.ndarray:
    """Unit normals by PCA of each point's neighbours, turned away from the centroid."""
    points = _checked(points)
    k = min(neighbours, len(points))
    _, index = cKDTree(points).query(points, k=k)
    local = points[index] - points[index].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    normals = vectors[:, :, 0]
    outward = np.einsum("ni,ni->n", normals, points - points.mean(axis=0)) < 0
    normals[outward] = -normals[outward]
    return normals


def local_frame(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(normal, hand axis) from the normals of a neighbourhood, or None if degenerate."""
    if len(normals) < 3:
        return None
    values, vectors = np.linalg.eigh(normals.T @ normals)
    normal, axis = vectors[:, 2], vectors[:, 0]
    if normals.sum(axis=0) @ normal < 0:
        normal = -normal
    return normal, axis


def grasp_candidates(
    points: np.ndarray,
    *,
    hand: HandGeometry | None = None,
    search: GraspSearch | None = None,
    normals: np.ndarray | None = None,
    seed: int = 0,
) -> list[Grasp]:
    """Collision-free grasps of ``hand`` on the cloud, GPG-style (see the module doc)."""
    hand, search = hand or HandGeometry(), search or GraspSearch()
    points = _checked(points)
    rng = np.random.default_rng(seed)
    if len(points) > search.max_points:
        keep = rng.choice(len(points), search.max_points, replace=False)
        points = points[keep]
        normals = None if normals is None else np.asarray(normals)[keep]
    if normals is None:
        normals = estimate_normals(points, neighbours=search.normal_neighbours)
    tree = cKDTree(points)
    reach = np.hypot(hand.aperture + hand.finger_width, hand.depth + hand.height)
    samples = rng.choice(len(points), min(search.n_samples, len(points)), replace=False)
    grasps: list[Grasp] = []
    for sample in samples:
        frame = local_frame(normals[tree.query_ball_point(points[sample], search.frame_radius)])
        if frame is None:
            continue
        near = np.asarray(tree.query_ball_point(points[sample], reach))
        rotations = _hand_rotations(*frame, search.n_orientations)
        grasps += _place_hands(points[sample], rotations, points[near], normals[near], hand, search)
    return grasps


def _hand_rotations(normal: np.ndarray, axis: np.ndarray, count: int) -> np.ndarray:
    """Hand frames (O, 3, 3), columns approach, closing, axis, rotated about the hand axis."""
    approach0 = -normal
    closing0 = np.cross(axis, approach0)
    angles = np.linspace(-np.pi / 2, np.pi / 2, count, endpoint=False)
    approach = np.cos(angles)[:, None] * approach0 + np.sin(angles)[:, None] * closing0
    closing = np.cross(axis[None, :], approach)
    return np.stack([approach, closing, np.broadcast_to(axis, approach.shape)], axis=2)


def _place_hands(
    sample: np.ndarray,
    rotations: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    hand: HandGeometry,
    search: GraspSearch,
) -> list[Grasp]:
    """Place the hand at one sample in every orientation at once; the placed grasps."""
    # Rotating about the hand axis keeps each point's height along it: crop once.
    within = np.abs((points - sample) @ rotations[0][:, 2]) <= hand.height / 2
    points, normals = points[within], normals[within]
    local = (points - sample)[None, :, :] @ rotations  # (O, M, 3)
    x, y = local[..., 0], local[..., 1]
    # Left finger's inner edge; every placement keeps the sample (y = 0) in the gap.
    lefts = np.linspace(-hand.aperture, 0.0, search.n_finger_placements)[None, :, None]
    fw, yy = hand.finger_width, y[:, None, :]
    in_left = (yy >= lefts - fw) & (yy < lefts)
    in_right = (yy > lefts + hand.aperture) & (yy <= lefts + hand.aperture + fw)
    fingers = (in_left | in_right).astype(np.float32)  # (O, P, M)
    whole_hand = ((yy >= lefts - fw) & (yy <= lefts + hand.aperture + fw)).astype(np.float32)
    tops = np.arange(hand.init_bite, hand.depth + 1e-9, search.depth_step)[None, :, None]
    bottoms, xx = tops - hand.depth, x[:, None, :]
    along = ((xx >= bottoms) & (xx <= tops)).astype(np.float32)  # (O, T, M)
    # The hand's body (palm and wrist) fills the hand's width behind the fingers; a thin
    # plate would slip between the sparse points of a real cloud.
    palm = ((xx >= bottoms - search.body_length) & (xx < bottoms)).astype(np.float32)
    along_t, palm_t = along.transpose(0, 2, 1), palm.transpose(0, 2, 1)
    collides = ((fingers @ along_t) > 0) | ((whole_hand @ palm_t) > 0)  # (O, P, T)
    grasps = []
    for orientation in range(len(rotations)):
        free = np.flatnonzero(~collides[orientation, :, 0])
        if free.size == 0:
            continue
        chosen = int(free[len(free) // 2])  # GPG keeps the middle free placement
        blocked = np.flatnonzero(collides[orientation, chosen])
        top = tops[0, (blocked[0] - 1) if blocked.size else tops.shape[1] - 1, 0]
        left = lefts[0, chosen, 0]
        ox, oy = x[orientation], y[orientation]
        inside = (ox >= top - hand.depth) & (ox <= top)
        inside &= (oy >= left) & (oy <= left + hand.aperture)
        if not inside.any():
            continue
        rotation = rotations[orientation]
        held = local[orientation, inside]
        grasps.append(
            Grasp(
                position=sample + rotation @ held.mean(axis=0),
                approach=rotation[:, 0].copy(),
                closing=rotation[:, 1].copy(),
                axis=rotation[:, 2].copy(),
                width=float(np.ptp(held[:, 1])),
                antipodal=_antipodal_sides(held, normals[inside] @ rotation, search),
            )
        )
    return grasps


def _antipodal_sides(held: np.ndarray, normals: np.ndarray, search: GraspSearch) -> int:
    """How many sides (0-2) have enough contact points inside the friction cone."""
    cone = np.cos(np.radians(search.friction_deg))
    y = held[:, 1]
    within = np.abs(normals[:, 1]) >= cone
    left = within & (y <= y.min() + search.contact_band)
    right = within & (y >= y.max() - search.contact_band)
    return int(left.sum() >= search.min_viable_points) + int(
        right.sum() >= search.min_viable_points
    )


def antipodal_grasps(grasps: list[Grasp], *, sides: int = 2) -> list[Grasp]:
    """The grasps antipodal on at least ``sides`` sides (2: both fingers' contacts)."""
    return [grasp for grasp in grasps if grasp.antipodal >= sides]


def cluster_grasps(
    grasps: list[Grasp], *, radius: float = 0.02, min_size: int = 1
) -> list[GraspCluster]:
    """Clusters of grasp positions, each at most ``2 * radius`` across, largest first.

    Complete linkage, not single: single linkage chains the grasps along a stick into
    one cluster whose centre says nothing about where the stick can be held.
    """
    if not grasps:
        return []
    positions = np.stack([grasp.position for grasp in grasps])
    if len(positions) == 1:
        labels = np.ones(1, dtype=int)
    else:
        labels = fcluster(
            linkage(positions, method="complete"), t=2.0 * radius, criterion="distance"
        )
    widths = np.array([grasp.width for grasp in grasps])
    clusters = [
        GraspCluster(
            center=positions[labels == label].mean(axis=0),
            size=int((labels == label).sum()),
            width=float(np.median(widths[labels == label])),
        )
        for label in np.unique(labels)
    ]
    clusters = [cluster for cluster in clusters if cluster.size >= min_size]
    return sorted(clusters, key=lambda cluster: -cluster.size)


#: Narrowest grasp (m) :func:`grasp_sites` keeps: thinner than any real part's cloud.
MIN_GRASP_WIDTH = 0.001


@dataclass(frozen=True)
class GraspSites:
    """Where a part can be held: cluster centres (k, 3) and the width (k,) each needs."""

    centres: np.ndarray
    widths: np.ndarray

    def joined(self, other: GraspSites) -> GraspSites:
        """Both sets of sites in one (this one's first)."""
        return GraspSites(
            np.concatenate([self.centres, other.centres]),
            np.concatenate([self.widths, other.widths]),
        )


def _sites(clusters: list[GraspCluster]) -> GraspSites:
    if not clusters:
        return GraspSites(np.zeros((0, 3)), np.zeros(0))
    return GraspSites(
        np.stack([cluster.center for cluster in clusters]),
        np.array([cluster.width for cluster in clusters]),
    )


def grasp_sites(
    points: np.ndarray, *, seed: int = 0, hand: HandGeometry | None = None
) -> GraspSites:
    """The antipodal grasp clusters on a part (none if it cannot be held).

    Grasps narrower than MIN_GRASP_WIDTH are left out: fingers "closing" on a single
    layer of points (an edge seen side-on) hold nothing a real gripper could feel.
    """
    grasps = antipodal_grasps(grasp_candidates(points, hand=hand, seed=seed))
    return _sites(cluster_grasps([grasp for grasp in grasps if grasp.width >= MIN_GRASP_WIDTH]))


def rim_sites(
    points: np.ndarray, up: np.ndarray, *, seed: int = 0, hand: HandGeometry | None = None
) -> GraspSites:
    """The rim grasp clusters of an open hollow object (none for anything else)."""
    return _sites(cluster_grasps(rim_grasps(points, up, hand=hand, seed=seed)))


def grasp_points(
    points: np.ndarray, *, seed: int = 0, hand: HandGeometry | None = None
) -> np.ndarray:
    """Centres (k, 3) of the antipodal grasp clusters on a part; (0, 3) if it cannot be held."""
    return grasp_sites(points, seed=seed, hand=hand).centres


def _checked(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
        raise InputError(f"grasp search needs an (N >= 3, 3) cloud, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise InputError("grasp search: the cloud contains NaN or infinite values")
    return points


@dataclass(frozen=True)
class RimSearch:
    """Parameters of the rim search (metres, degrees): see :func:`rim_grasps`.

    ``top_radius``: no point within this horizontal distance may stand higher than a
    rim point by more than ``top_tolerance``; ``wall_radius``: the neighbourhood whose
    normals give the wall's; ``max_tilt_deg``: the wall's normal at most this far from
    horizontal; ``gap``: the free space each finger needs beside the wall, whose
    unseen thickness it also covers; ``bite``: how far down the fingers slide over the
    wall (GPG's initial bite); ``min_wall_points``: the wall must carry at least this
    many points within the bite, and reach at least ``wall_reach`` of it down.
    """

    n_samples: int = 60
    top_radius: float = 0.02
    top_tolerance: float = 0.002
    wall_radius: float = 0.01
    max_tilt_deg: float = 45.0
    gap: float = 0.003
    bite: float = 0.01
    min_wall_points: int = 6
    wall_reach: float = 0.7


def rim_grasps(
    points: np.ndarray,
    up: np.ndarray,
    *,
    hand: HandGeometry | None = None,
    search: RimSearch | None = None,
    seed: int = 0,
) -> list[Grasp]:
    """Grasps on the rim of an open hollow object (a bowl, a cup, a bin), from above.

    A single view sees one side of a thin wall, so two-sided contacts never show there
    and the antipodal search finds nothing a pair of pliers could take. A rim grasp is
    placed instead where the evidence says the wall is thin and open on both sides:

    - the point is a local top (nothing near it stands higher);
    - the wall there is steep (its normal near horizontal) and goes on down below the
      rim for most of the fingers' bite (a coin's or a plate's edge does not);
    - on both sides of the wall, from just above the rim down to the bite, the space a
      finger takes (``gap`` to ``gap + finger width`` off the wall, one finger height
      along the rim) holds no point. A solid (a box's edge, a coin, a ball) has its own
      top face or its body there, so it gives none.

    The fingers close across the wall (``closing`` = the wall's normal) after
    approaching down along it; ``width`` is the gap the jaws must open to pass around
    the wall. ``up`` is the table's normal in the cloud's frame.
    """
    hand, search = hand or HandGeometry(), search or RimSearch()
    points = _checked(points)
    up = unit_vector(up)
    rng = np.random.default_rng(seed)
    if len(points) > GraspSearch.max_points:
        points = points[rng.choice(len(points), GraspSearch.max_points, replace=False)]
    normals = estimate_normals(points, neighbours=GraspSearch.normal_neighbours)
    tree = cKDTree(points)
    heights = points @ up
    flat = points - np.outer(heights, up)
    flat_tree = cKDTree(flat)
    centre = flat.mean(axis=0)
    steep = np.flatnonzero(np.abs(normals @ up) <= np.sin(np.radians(search.max_tilt_deg)))
    around = flat_tree.query_ball_point(flat[steep], search.top_radius)
    highest = np.array([heights[near].max() for near in around])
    tops = steep[highest <= heights[steep] + search.top_tolerance]
    grasps: list[Grasp] = []
    for index in rng.permutation(tops):
        grasp = _rim_grasp(index, points, normals, tree, up, centre, hand, search)
        if grasp is not None:
            grasps.append(grasp)
        if len(grasps) >= search.n_samples:
            break
    return grasps


def _rim_grasp(
    index: int,
    points: np.ndarray,
    normals: np.ndarray,
    tree: cKDTree,
    up: np.ndarray,
    centre: np.ndarray,
    hand: HandGeometry,
    search: RimSearch,
) -> Grasp | None:
    """The rim grasp at ``points[index]``, or None where the evidence is missing."""
    rim = points[index]
    frame = local_frame(normals[tree.query_ball_point(rim, search.wall_radius)])
    if frame is None:
        return None
    normal = frame[0]
    if abs(normal @ up) > np.sin(np.radians(search.max_tilt_deg)):
        return None
    outward = rim - (rim @ up) * up - centre
    normal = normal if normal @ outward >= 0 else -normal
    approach = unit_vector(-up - (-up @ normal) * normal)
    axis = np.cross(approach, normal)
    near = points[tree.query_ball_point(rim, hand.aperture)] - rim
    down, off, along = near @ approach, near @ normal, near @ axis
    beside = (np.abs(along) <= hand.height / 2) & (down >= -search.gap) & (down <= search.bite)
    finger = (np.abs(off) >= search.gap) & (np.abs(off) <= search.gap + hand.finger_width)
    wall = beside & (np.abs(off) < search.gap) & (down > 0)
    if (beside & finger).any() or wall.sum() < search.min_wall_points:
        return None
    if down[wall].max() < search.wall_reach * search.bite:
        return None  # an edge (a coin's, a plate's), not a wall the fingers can slide down
    return Grasp(
        position=rim + approach * float(np.median(down[wall])),
        approach=approach,
        closing=normal,
        axis=axis,
        width=2.0 * search.gap,
        antipodal=2,
    )


def unit_vector(vector) -> np.ndarray:
    """``vector`` scaled to length 1; InputError unless it is a finite non-zero 3-vector."""
    vector = np.asarray(vector, dtype=np.float64)
    norm = np.linalg.norm(vector)
    if vector.shape != (3,) or not np.isfinite(vector).all() or norm == 0:
        raise InputError(f"expected a finite non-zero 3-vector, got {vector!r}")
    return vector / norm
