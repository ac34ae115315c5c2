"""Point clouds of scenes: sampling, segmentation, per-segment features and file IO.

Pipeline
--------
1. :func:`scene_to_pointcloud` turns a :class:`~ilcrf_pyro.scene.Scene` into a
   labelled cloud (:class:`LabeledCloud`): the surface of every furniture piece
   and small object (``SceneObject.to_trimesh``) is sampled with
   ``trimesh.sample.sample_surface`` at ``points_per_m2`` (at least ``min_points``
   per object), one segment per object, plus an optional floor segment. Normals
   are the normals of the sampled faces; positions get seeded Gaussian noise;
   colours are a per-category base colour (derived from a hash of the category
   name, so the same in every run and scene) with per-object and per-point
   jitter, so colour carries information about the class without giving it away.
   Downward-facing faces are left out by default: a sensor above the floor
   hardly sees them, and the bottom of a resting object coincides with the top of
   its support, which would make the two touch in the cloud.
2. :func:`segment_cloud` segments a raw cloud without labels: iterative RANSAC
   (``PointCloud.segment_plane``) takes out large planes (the floor, big table
   tops), keeping only inliers whose normal agrees with the plane and splitting
   each plane into connected patches; then DBSCAN (``cluster_dbscan``) clusters
   the remaining points. Removing the supporting planes first is what separates
   objects that stand on them; DBSCAN alone would join everything through the
   floor.
3. :func:`segment_features` computes per-segment shape and colour features in
   the spirit of the Cornell RGB-D scene features (Koppula et al. 2011): centroid,
   heights and extents, normal verticality, linearness / planarness / scatter from
   the covariance eigenvalues, point count, HSV histograms and means.
4. :func:`read_pointcloud` / :func:`write_pointcloud` (PLY, PCD through open3d)
   and :func:`read_mesh` / :func:`write_mesh` (OBJ, GLB, PLY through trimesh);
   writes are atomic (a temp file beside the target, then ``os.replace``).

Conventions follow :mod:`ilcrf_pyro.scene`: metres, z up, floor at z = 0.
Segment ids are ints ``>= 0``; ``-1`` marks unsegmented (noise) points. Bad input
raises ``ValueError`` naming the argument; no output ever holds NaN or inf.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from matplotlib.colors import hsv_to_rgb, rgb_to_hsv
from matplotlib.path import Path as MplPath
from scipy.spatial import QhullError

from ilcrf_pyro.geometry import Z_UP_TO_Y_UP, polygon_area
from ilcrf_pyro.io import atomic_output, atomic_write_bytes
from ilcrf_pyro.scene import Scene

#: Label (category) of the floor segment.
FLOOR_LABEL = "floor"
POINTCLOUD_SUFFIXES = (".pcd", ".ply")
MESH_SUFFIXES = (".glb", ".obj", ".ply")
#: Faces whose normal z is below this count as facing down (see ``include_bottoms``).
DOWNWARD_NORMAL_Z = -0.99
#: Covariance features need a 3D spread; segments with fewer points are rejected.
MIN_SEGMENT_POINTS = 3
#: Largest covariance eigenvalue (m^2) below which a segment counts as one point
#: (spread under a micrometre); it then gets the equal-eigenvalue shape (0, 0, 1).
POINT_LIKE_VARIANCE = 1e-12

SHAPE_FEATURES = (
    "centroid_x", "centroid_y", "centroid_z", "z_min", "z_max", "z_extent",
    "horizontal_extent", "horizontal_width", "normal_z", "plane_normal_z",
    "linearness", "planarness", "scatter", "point_count",
)


@dataclass
class LabeledCloud:
    """A sampled scene: an open3d cloud and which object each point came from.

    Attributes:
        cloud: ``open3d.geometry.PointCloud`` with points, colours (RGB in [0, 1])
            and unit normals, P points.
        segment_ids: ``(P,)`` int64, the segment of each point, in
            ``range(num_segments)``.
        segment_objects: per segment, the id of the scene object it samples, or
            None for the floor segment.
        labels: per segment, the object's category (``FLOOR_LABEL`` for the floor).
    """

    cloud: o3d.geometry.PointCloud
    segment_ids: np.ndarray
    segment_objects: list[str | None]
    labels: list[str]

    @property
    def num_segments(self) -> int:
        return len(self.labels)

    @property
    def points(self) -> np.ndarray:
        """``(P, 3)`` float64 positions (a copy)."""
        return np.asarray(self.cloud.points).copy()


@dataclass(frozen=True)
class SegmentFeatures:
    """Per-segment features: ``values[i]`` describes segment ``segments[i]``.

    Attributes:
        values: ``(S, F)`` float64, all finite.
        feature_names: the F column names.
        segments: ``(S,)`` int64 segment ids, sorted (those present, ``-1`` excluded).
    """

    values: np.ndarray
    feature_names: list[str]
    segments: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """The ``(S,)`` column called ``name``."""
        return self.values[:, self.feature_names.index(name)]


# -- building and checking clouds -----------------------------------------------------
def make_pointcloud(points, colors=None, normals=None) -> o3d.geometry.PointCloud:
    """An open3d cloud from ``(P, 3)`` points and optional ``(P, 3)`` colours / normals.

    Colours are RGB in [0, 1]. Raises ``ValueError`` naming the bad argument.
    """
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(_check_xyz(points, "points"))
    count = len(cloud.points)
    if colors is not None:
        cloud.colors = o3d.utility.Vector3dVector(_check_colors(colors, count, "colors"))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(_check_xyz(normals, "normals", count))
    return cloud


def _check_xyz(values, name: str, count: int | None = None) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (P, 3), got {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty: the cloud has no points")
    if count is not None and array.shape[0] != count:
        raise ValueError(f"{name} has {array.shape[0]} rows for {count} points")
    if not np.isfinite(array).all():
        bad = int((~np.isfinite(array)).any(axis=1).sum())
        raise ValueError(f"{name} has {bad} rows with NaN or inf")
    return np.ascontiguousarray(array)


def _check_colors(values, count: int, name: str) -> np.ndarray:
    array = _check_xyz(values, name, count)
    if array.min() < 0.0 or array.max() > 1.0:
        raise ValueError(f"{name} must be RGB in [0, 1], got range "
                         f"[{array.min():.3g}, {array.max():.3g}]")
    return array


def _as_cloud(cloud) -> o3d.geometry.PointCloud:
    """Accept an open3d cloud or a ``(P, 3)`` array; check the cloud's arrays."""
    if not isinstance(cloud, o3d.geometry.PointCloud):
        return make_pointcloud(cloud)
    points = _check_xyz(np.asarray(cloud.points), "cloud.points")
    if cloud.has_colors():
        _check_colors(np.asarray(cloud.colors), len(points), "cloud.colors")
    if cloud.has_normals():
        _check_xyz(np.asarray(cloud.normals), "cloud.normals", len(points))
    return cloud


def _check_positive(value: float, name: str, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        relation = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {relation}, got {value}")
    return value


def _check_count(value: int, name: str, minimum: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# -- sampling -------------------------------------------------------------------------
def sample_mesh(mesh: trimesh.Trimesh, points_per_m2: float, *, noise: float = 0.0,
                seed: int | np.random.Generator | None = None, min_points: int = 20,
                include_bottoms: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Sample a mesh surface uniformly by area.

    Takes ``max(min_points, round(area * points_per_m2))`` points, where ``area``
    excludes downward-facing faces unless ``include_bottoms``. ``noise`` is the std
    (metres) of isotropic Gaussian noise added to the positions; normals stay the
    exact face normals.

    Returns:
        ``(points, normals)``, both ``(N, 3)`` float64.
    """
    points_per_m2 = _check_positive(points_per_m2, "points_per_m2")
    noise = _check_positive(noise, "noise", allow_zero=True)
    min_points = _check_count(min_points, "min_points", 1)
    weights = np.asarray(mesh.area_faces, dtype=np.float64)
    if not include_bottoms:
        weights = np.where(mesh.face_normals[:, 2] < DOWNWARD_NORMAL_Z, 0.0, weights)
    area = float(weights.sum())
    if not area > 0.0:
        raise ValueError("mesh has no surface area to sample")
    count = max(min_points, round(area * points_per_m2))
    rng = np.random.default_rng(seed)
    points, faces = trimesh.sample.sample_surface(mesh, count, face_weight=weights, seed=rng)
    points = np.asarray(points, dtype=np.float64)
    if noise > 0.0:
        points = points + rng.normal(0.0, noise, size=points.shape)
    return points, np.asarray(mesh.face_normals[faces], dtype=np.float64)


def sample_polygon(polygon, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` uniform (x, y) samples inside a simple polygon ``(V, 2)``. Shape ``(count, 2)``.

    Rejection sampling in the bounding box, so that non-convex rooms work
    without a triangulator.
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    path = MplPath(polygon)
    low, high = polygon.min(axis=0), polygon.max(axis=0)
    fill = polygon_area(polygon) / float(np.prod(high - low))
    batches, found = [], 0
    while found < count:
        draw = math.ceil(1.2 * (count - found) / fill) + 16
        candidates = rng.uniform(low, high, size=(draw, 2))
        inside = candidates[path.contains_points(candidates)]
        batches.append(inside)
        found += len(inside)
    return np.concatenate(batches)[:count]


def category_colour(category: str) -> np.ndarray:
    """Deterministic HSV base colour ``(3,)`` of a category, from a hash of its name.

    Hue is uniform over [0, 1); saturation and value are kept in mid ranges so that
    hue stays meaningful. Different categories can land on similar colours, as
    real ones do.
    """
    digest = hashlib.blake2b(category.encode("utf-8"), digest_size=6).digest()
    hue, sat, val = (int.from_bytes(digest[k:k + 2], "big") / 65536.0 for k in (0, 2, 4))
    return np.array([hue, 0.35 + 0.5 * sat, 0.35 + 0.55 * val])


def _object_colours(category: str, count: int, rng: np.random.Generator,
                    colour_jitter: float, colour_noise: float) -> np.ndarray:
    """RGB ``(count, 3)``: the category colour, jittered per object (HSV) then per point."""
    hsv = category_colour(category) + rng.normal(0.0, colour_jitter, size=3) * [0.5, 1.0, 1.0]
    hsv = np.array([hsv[0] % 1.0, np.clip(hsv[1], 0.0, 1.0), np.clip(hsv[2], 0.0, 1.0)])
    rgb = hsv_to_rgb(hsv) + rng.normal(0.0, colour_noise, size=(count, 3))
    return np.clip(rgb, 0.0, 1.0)


def scene_to_pointcloud(scene: Scene, points_per_m2: float = 1000.0, noise: float = 0.005,
                        seed: int | None = 0, include_floor: bool = True, *,
                        include_bottoms: bool = False, min_points: int = 20,
                        colour_jitter: float = 0.05, colour_noise: float = 0.02) -> LabeledCloud:
    """Sample a scene into a labelled point cloud, one segment per object.

    Args:
        scene: the scene (validated first; a ``SceneError`` is a ``ValueError``).
        points_per_m2: sampling density of surfaces, > 0. The default (about 3 cm
            spacing) gives a few tens of thousands of points for a room.
        noise: std (metres) of Gaussian noise on positions, >= 0.
        seed: same seed, same arrays. Each object draws from its own child of the
            seed, so adding an object does not change the others' points.
        include_floor: add a ``FLOOR_LABEL`` segment sampled over ``scene.extent``
            at z = 0 (normals +z).
        include_bottoms: also sample downward-facing faces (see the module notes).
        min_points: points per object at least (>= 3, as features need them).
        colour_jitter: std of the per-object HSV offset (hue at half of it), >= 0.
        colour_noise: std of the per-point RGB noise, >= 0.

    Returns:
        A :class:`LabeledCloud`; segment ``i`` is ``scene.all_objects[i]``
        (furniture then objects), the floor segment comes last.
    """
    scene.validate()
    points_per_m2 = _check_positive(points_per_m2, "points_per_m2")
    noise = _check_positive(noise, "noise", allow_zero=True)
    min_points = _check_count(min_points, "min_points", MIN_SEGMENT_POINTS)
    colour_jitter = _check_positive(colour_jitter, "colour_jitter", allow_zero=True)
    colour_noise = _check_positive(colour_noise, "colour_noise", allow_zero=True)
    objects = scene.all_objects
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(objects) + 1)]
    parts, objects_out, labels = [], [], []
    for obj, rng in zip(objects, rngs[:-1], strict=True):
        try:
            points, normals = sample_mesh(obj.to_trimesh(), points_per_m2, noise=noise, seed=rng,
                                          min_points=min_points, include_bottoms=include_bottoms)
        except ValueError as err:
            raise ValueError(f"scene {scene.id!r} object {obj.id!r}: {err}") from None
        colours = _object_colours(obj.category, len(points), rng, colour_jitter, colour_noise)
        parts.append((points, normals, colours))
        objects_out.append(obj.id)
        labels.append(obj.category)
    if include_floor:
        parts.append(_sample_floor(scene, points_per_m2, noise, min_points, rngs[-1],
                                   colour_jitter, colour_noise))
        objects_out.append(None)
        labels.append(FLOOR_LABEL)
    if not parts:
        raise ValueError(f"scene {scene.id!r} has no objects and include_floor is False: "
                         "nothing to sample")
    points, normals, colours = (np.concatenate(a) for a in zip(*parts, strict=True))
    segment_ids = np.repeat(np.arange(len(parts), dtype=np.int64), [len(p[0]) for p in parts])
    return LabeledCloud(make_pointcloud(points, colours, normals), segment_ids, objects_out,
                        labels)


def _sample_floor(scene: Scene, points_per_m2: float, noise: float, min_points: int,
                  rng: np.random.Generator, colour_jitter: float,
                  colour_noise: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    count = max(min_points, round(polygon_area(np.asarray(scene.extent)) * points_per_m2))
    points = np.column_stack([sample_polygon(scene.extent, count, rng), np.zeros(count)])
    if noise > 0.0:
        points = points + rng.normal(0.0, noise, size=points.shape)
    normals = np.tile([0.0, 0.0, 1.0], (count, 1))
    return points, normals, _object_colours(FLOOR_LABEL, count, rng, colour_jitter, colour_noise)


# -- segmentation ---------------------------------------------------------------------
def segment_cloud(cloud, *, plane_distance: float = 0.02, plane_angle_deg: float = 30.0,
                  min_plane_fraction: float = 0.05, max_planes: int = 4,
                  eps: float | None = None, min_points: int = 10, normal_neighbours: int = 20,
                  seed: int = 0) -> np.ndarray:
    """Segment a cloud without labels: RANSAC planes first, then DBSCAN on the rest.

    1. Up to ``max_planes`` times, RANSAC (:func:`ransac_plane`) fits the plane with
       most inliers among the unassigned points. Inliers are points within
       ``plane_distance`` metres whose normal is within ``plane_angle_deg`` of the
       plane normal (so the lowest rim of a box standing on the floor stays with
       the box). The inliers are split into connected patches by DBSCAN; each
       patch with at least ``min_plane_fraction`` of all points becomes a segment.
       Stops early when no patch is large enough.
    2. DBSCAN (``cluster_dbscan(eps, min_points)``) clusters the remaining points;
       its noise points get ``-1``.

    Args:
        cloud: open3d cloud or ``(P, 3)`` points; normals are estimated (on a
            copy, from ``normal_neighbours`` nearest points) if it has none.
        eps: DBSCAN neighbourhood radius (metres); None picks 5 x the median
            nearest-neighbour distance, which keeps about 15-20 neighbours on a
            uniformly sampled surface. Objects closer than ``eps`` merge.
        seed: seed of the RANSAC draws, so the result is reproducible.

    Returns:
        ``(P,)`` int64 segment ids: planes first (``0 .. planes-1``), then clusters;
        ``-1`` for noise.
    """
    cloud = _as_cloud(cloud)
    plane_distance = _check_positive(plane_distance, "plane_distance")
    min_plane_fraction = _check_positive(min_plane_fraction, "min_plane_fraction")
    max_planes = _check_count(max_planes, "max_planes", 0)
    min_points = _check_count(min_points, "min_points", 1)
    if not 0.0 <= plane_angle_deg <= 90.0:
        raise ValueError(f"plane_angle_deg must be in [0, 90], got {plane_angle_deg}")
    if eps is None:
        eps = 5.0 * float(np.median(np.asarray(cloud.compute_nearest_neighbor_distance())))
        if not eps > 0.0:
            raise ValueError("eps: no default, the median nearest-neighbour distance is 0 "
                             "(duplicate points); pass eps")
    eps = _check_positive(eps, "eps")
    cloud = _with_normals(cloud, normal_neighbours)
    rng = np.random.default_rng(int(seed))
    points = np.asarray(cloud.points)
    normals = np.asarray(cloud.normals)
    labels = np.full(len(points), -1, dtype=np.int64)
    # RANSAC needs 3 points to fit a plane.
    min_plane = max(min_points, 3, math.ceil(min_plane_fraction * len(points)))
    cos_angle = math.cos(math.radians(plane_angle_deg))
    next_id = 0
    for _ in range(max_planes):
        free = np.flatnonzero(labels < 0)
        if len(free) < min_plane:
            break
        patches = _plane_patches(points, free, normals, plane_distance, cos_angle, eps,
                                 min_points, min_plane, rng)
        if not patches:
            break
        for patch in patches:
            labels[patch] = next_id
            next_id += 1
    free = np.flatnonzero(labels < 0)
    if len(free):
        clusters = _dbscan(points[free], eps, min_points)
        labels[free] = np.where(clusters >= 0, clusters + next_id, -1)
    return labels


def ransac_plane(points: np.ndarray, distance: float, rng: np.random.Generator, *,
                 num_iterations: int = 1000, chunk: int = 64,
                 probability: float = 0.99999999,
                 ) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane with the most points within ``distance``, by RANSAC over point triples.

    open3d's ``segment_plane`` runs its iterations in threads and keeps whichever best
    model a thread reports first, so equal-fitness planes make it irreproducible under
    load even with a fixed seed (isl-org/Open3D#5647, #7270); here the ``num_iterations``
    triples come from ``rng``, are scored in vectorised chunks, and ties go to the first.
    As in open3d, the run stops once log(1 - ``probability``) / log(1 - fitness^3)
    triples have been tried (a plane holding 40 % of the points needs about 280).

    Args:
        points: ``(P, 3)``, P >= 3; distance: inlier threshold (m).

    Returns:
        ``normal (3,)``, ``offset`` of the plane n . x + offset = 0 (unit n), and the
        inlier indices ``(K,)``, ascending.
    """
    triples = rng.integers(0, len(points), size=(num_iterations, 3))
    points = np.asarray(points, dtype=np.float64)
    best, best_count, needed = None, -1, num_iterations
    for start in range(0, num_iterations, chunk):
        if start >= needed:
            break
        a, b, c = (points[triples[start:start + chunk, k]] for k in range(3))
        normal = np.cross(b - a, c - a)
        length = np.linalg.norm(normal, axis=1)
        ok = length > 1e-12
        normal = normal[ok] / length[ok, None]
        offset = -(normal * a[ok]).sum(1)
        counts = (np.abs(points @ normal.T + offset) <= distance).sum(0)
        if len(counts) and counts.max() > best_count:
            k = int(np.argmax(counts))
            best, best_count = (normal[k], float(offset[k])), int(counts[k])
            fitness = best_count / len(points)
            if fitness >= 1.0:
                break
            miss = math.log1p(-(fitness ** 3)) if fitness > 0 else 0.0
            if miss < 0:
                needed = min(num_iterations, math.ceil(math.log1p(-probability) / miss))
    if best is None:
        raise ValueError("ransac_plane: every sampled triple is degenerate (collinear points)")
    normal, offset = best
    return normal, offset, np.flatnonzero(np.abs(points @ normal + offset) <= distance)


def _plane_patches(points: np.ndarray, free: np.ndarray, normals: np.ndarray,
                   distance: float, cos_angle: float, eps: float, min_points: int,
                   min_plane: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Connected patches (index arrays into ``points``) of the best RANSAC plane among
    ``free``."""
    try:
        normal, _, inliers = ransac_plane(points[free], distance, rng)
    except ValueError:
        return []
    inliers = free[inliers]
    inliers = inliers[np.abs(normals[inliers] @ normal) >= cos_angle]
    if len(inliers) < min_plane:
        return []
    patch_ids = _dbscan(points[inliers], eps, min_points)
    sizes = np.bincount(patch_ids[patch_ids >= 0]) if (patch_ids >= 0).any() else np.zeros(0)
    return [inliers[patch_ids == k] for k in np.flatnonzero(sizes >= min_plane)]


def _dbscan(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """DBSCAN labels ``(N,)`` (``-1`` noise), renumbered so ids follow the points' order."""
    labels = np.asarray(make_pointcloud(points).cluster_dbscan(eps, min_points), dtype=np.int64)
    found = labels >= 0
    _, first, inverse = np.unique(labels[found], return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))
    labels[found] = order[inverse]
    return labels


def _with_normals(cloud: o3d.geometry.PointCloud, neighbours: int) -> o3d.geometry.PointCloud:
    """The cloud itself if it has normals, else a copy with normals estimated by PCA.

    ``neighbours`` nearest points (not a radius) so that it works at any density.
    """
    if cloud.has_normals():
        return cloud
    neighbours = _check_count(neighbours, "normal_neighbours", 3)
    copy = o3d.geometry.PointCloud(cloud)
    copy.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=neighbours))
    _check_xyz(np.asarray(copy.normals), "estimated normals", len(copy.points))
    return copy


# -- features -------------------------------------------------------------------------
def segment_features(cloud, segment_ids, *, hue_bins: int = 6, sat_bins: int = 2,
                     val_bins: int = 2, normal_neighbours: int = 20) -> SegmentFeatures:
    """Shape and colour features of each segment (ids ``>= 0``; ``-1`` points are ignored).

    Shape columns (``SHAPE_FEATURES``), with ``c`` the segment's points:

    - ``centroid_x/y/z``: mean of ``c``; ``centroid_z`` is the centroid height
      above the floor (z = 0).
    - ``z_min``, ``z_max``, ``z_extent = z_max - z_min`` (vertical extent).
    - ``horizontal_extent`` / ``horizontal_width``: long / short side of the
      minimum-area rectangle around the (x, y) of ``c`` (yaw independent).
    - ``normal_z``: mean of ``|n_z|`` over the point normals (1 = horizontal
      surface, 0 = vertical).
    - ``plane_normal_z``: ``|z|`` of the covariance eigenvector of the smallest
      eigenvalue (normal of the best-fit plane).
    - from the covariance eigenvalues ``l1 >= l2 >= l3``:
      ``linearness = (l1 - l2) / l1``, ``planarness = (l2 - l3) / l1``,
      ``scatter = l3 / l1`` (they sum to 1, and do not depend on scale). The
      saliency features of Lalonde et al. (2006), which the Cornell features follow,
      are the unnormalised ``l1 - l2``, ``l2 - l3``, ``l3``; the exact form in
      Cornell's code was not checked and may differ. A segment whose spread is below
      ``POINT_LIKE_VARIANCE`` (all points coincident) gets the equal-eigenvalue
      limit ``(0, 0, 1)``.
    - ``point_count``: number of points.

    Colour columns (the cloud must have colours): ``hue_hist_k`` (``hue_bins``),
    ``sat_hist_k``, ``val_hist_k``: fractions of the segment's points per HSV bin
    (each histogram sums to 1); ``hue_mean`` (circular mean, in [0, 1)),
    ``sat_mean``, ``val_mean``.

    Args:
        cloud: open3d cloud (or ``(P, 3)`` points, then without colour it raises).
            Normals are estimated on a copy (``normal_neighbours`` nearest points)
            if missing.
        segment_ids: ``(P,)`` integers ``>= -1``.

    Raises:
        ValueError: bad cloud, ``segment_ids`` of the wrong length / type, no
            segment at all, or a segment with fewer than ``MIN_SEGMENT_POINTS``
            points (relabel such points ``-1`` first).
    """
    cloud = _as_cloud(cloud)
    if not cloud.has_colors():
        raise ValueError("cloud has no colors: the colour features need RGB per point")
    bins = [_check_count(b, name, 1) for b, name in
            ((hue_bins, "hue_bins"), (sat_bins, "sat_bins"), (val_bins, "val_bins"))]
    cloud = _with_normals(cloud, normal_neighbours)
    ids = _check_segment_ids(segment_ids, len(cloud.points))
    keep = np.flatnonzero(ids >= 0)
    order = keep[np.argsort(ids[keep], kind="stable")]
    segments, starts, counts = np.unique(ids[order], return_index=True, return_counts=True)
    small = segments[counts < MIN_SEGMENT_POINTS]
    if small.size:
        raise ValueError(f"segment_ids: segments {small[:10].tolist()} have fewer than "
                         f"{MIN_SEGMENT_POINTS} points; covariance features need "
                         f"{MIN_SEGMENT_POINTS} (relabel them -1)")
    grouped = _Grouped(order, starts, counts)
    shape = _shape_features(grouped, np.asarray(cloud.points), np.asarray(cloud.normals))
    colour, colour_names = _colour_features(grouped, np.asarray(cloud.colors), *bins)
    values = np.column_stack([shape, colour])
    return SegmentFeatures(values, list(SHAPE_FEATURES) + colour_names, segments)


def _check_segment_ids(segment_ids, count: int) -> np.ndarray:
    ids = np.asarray(segment_ids)
    if ids.ndim != 1 or ids.shape[0] != count:
        raise ValueError(f"segment_ids must have shape ({count},) to match the cloud, "
                         f"got {ids.shape}")
    if not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"segment_ids must be integers, got dtype {ids.dtype}")
    if ids.min() < -1:
        raise ValueError(f"segment_ids must be >= -1 (-1 = unsegmented), got {ids.min()}")
    if not (ids >= 0).any():
        raise ValueError("segment_ids has no segment: every point is -1")
    return ids.astype(np.int64)


@dataclass(frozen=True)
class _Grouped:
    """Points grouped by segment: ``order`` sorts them, segment ``s`` is
    ``order[starts[s]:starts[s] + counts[s]]``; reductions use ``ufunc.reduceat``."""

    order: np.ndarray
    starts: np.ndarray
    counts: np.ndarray

    @property
    def point_segment(self) -> np.ndarray:
        """Segment row of each sorted point, ``(N,)``."""
        return np.repeat(np.arange(len(self.counts)), self.counts)

    def mean(self, values: np.ndarray) -> np.ndarray:
        """Per-segment mean of sorted ``values`` ``(N, ...)`` -> ``(S, ...)``."""
        sums = np.add.reduceat(values, self.starts, axis=0)
        return sums / self.counts.reshape((-1,) + (1,) * (values.ndim - 1))

    def range(self, values: np.ndarray) -> np.ndarray:
        """Per-segment max - min of sorted ``values`` ``(N, ...)``."""
        return (np.maximum.reduceat(values, self.starts, axis=0)
                - np.minimum.reduceat(values, self.starts, axis=0))


def _shape_features(grouped: _Grouped, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(S, len(SHAPE_FEATURES))`` shape features (see :func:`segment_features`)."""
    xyz = points[grouped.order]
    centroid = grouped.mean(xyz)
    centred = xyz - centroid[grouped.point_segment]
    cov = grouped.mean(centred[:, :, None] * centred[:, None, :])
    eigvals, eigvecs = np.linalg.eigh(cov)  # ascending: l3, l2, l1
    l3, l2, l1 = np.clip(eigvals, 0.0, None).T
    point_like = l1 <= POINT_LIKE_VARIANCE
    safe_l1 = np.where(point_like, 1.0, l1)
    linearness = np.where(point_like, 0.0, (l1 - l2) / safe_l1)
    planarness = np.where(point_like, 0.0, (l2 - l3) / safe_l1)
    scatter = np.where(point_like, 1.0, l3 / safe_l1)
    z_min = np.minimum.reduceat(xyz[:, 2], grouped.starts)
    z_max = np.maximum.reduceat(xyz[:, 2], grouped.starts)
    extent, width = _horizontal_extents(grouped, xyz[:, :2])
    normal_z = grouped.mean(np.abs(normals[grouped.order, 2]))
    return np.column_stack([
        centroid, z_min, z_max, z_max - z_min, extent, width, normal_z,
        np.abs(eigvecs[:, 2, 0]), linearness, planarness, scatter,
        grouped.counts.astype(np.float64),
    ])


def _horizontal_extents(grouped: _Grouped, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Long and short sides ``(S,)`` of each segment's minimum-area (x, y) rectangle."""
    sides = np.array([min_area_rectangle(xy[s:s + n])[1]
                      for s, n in zip(grouped.starts, grouped.counts, strict=True)])
    return sides.max(axis=1), sides.min(axis=1)


def min_area_rectangle(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre ``(2,)``, sides ``(2,)`` and yaw of the minimum-area rectangle of ``(N, 2)``."""
    try:
        transform, sides = trimesh.bounds.oriented_bounds_2D(xy)
        inverse = np.linalg.inv(transform)
        return inverse[:2, 2], np.asarray(sides, dtype=float), math.atan2(inverse[1, 0],
                                                                          inverse[0, 0])
    except QhullError:
        # Collinear or coincident (x, y) (e.g. a noiseless vertical face seen from
        # above): the rectangle degenerates to the ranges along the principal axes.
        mean = xy.mean(axis=0)
        _, axes = np.linalg.eigh((xy - mean).T @ (xy - mean))
        local = (xy - mean) @ axes
        low, high = local.min(axis=0), local.max(axis=0)
        return mean + axes @ (0.5 * (low + high)), high - low, math.atan2(axes[1, 0], axes[0, 0])


def _colour_features(grouped: _Grouped, colors: np.ndarray, hue_bins: int, sat_bins: int,
                     val_bins: int) -> tuple[np.ndarray, list[str]]:
    """HSV histograms and means, ``(S, hue_bins + sat_bins + val_bins + 3)`` and names."""
    hsv = rgb_to_hsv(colors[grouped.order])
    rows = grouped.point_segment
    columns, names = [], []
    for channel, (name, num_bins) in enumerate((("hue", hue_bins), ("sat", sat_bins),
                                                ("val", val_bins))):
        which = np.minimum((hsv[:, channel] * num_bins).astype(np.int64), num_bins - 1)
        hist = np.zeros((len(grouped.counts), num_bins))
        np.add.at(hist, (rows, which), 1.0)
        columns.append(hist / grouped.counts[:, None])
        names += [f"{name}_hist_{k}" for k in range(num_bins)]
    # Hue is an angle: average it on the circle so that red (0.99 and 0.01) means red.
    angle = 2.0 * np.pi * hsv[:, 0]
    mean_cos, mean_sin = grouped.mean(np.column_stack([np.cos(angle), np.sin(angle)])).T
    hue_mean = (np.arctan2(mean_sin, mean_cos) / (2.0 * np.pi)) % 1.0
    columns.append(np.column_stack([hue_mean, grouped.mean(hsv[:, 1:])]))
    names += ["hue_mean", "sat_mean", "val_mean"]
    return np.column_stack(columns), names


# -- IO -------------------------------------------------------------------------------
def read_pointcloud(path: str | os.PathLike) -> o3d.geometry.PointCloud:
    """Read a PLY or PCD point cloud; checks it has finite points."""
    path = _existing(path, POINTCLOUD_SUFFIXES, "point cloud")
    cloud = o3d.io.read_point_cloud(str(path))
    try:
        return _as_cloud(cloud)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


def write_pointcloud(path: str | os.PathLike, cloud: o3d.geometry.PointCloud) -> Path:
    """Write a cloud as PLY or PCD (binary, by suffix), atomically. Returns the path."""
    path = _suffix_checked(path, POINTCLOUD_SUFFIXES, "point cloud")
    cloud = _as_cloud(cloud)
    with atomic_output(path) as tmp:
        if not o3d.io.write_point_cloud(str(tmp), cloud):
            raise OSError(f"open3d could not write the point cloud to {path}")
    return path


def read_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """Read an OBJ, GLB or PLY mesh as one ``trimesh.Trimesh`` (scenes are concatenated),
    in the scenes' z-up frame: a GLB (y-up, as glTF specifies) is turned back by the
    inverse of :data:`~ilcrf_pyro.geometry.Z_UP_TO_Y_UP`; OBJ and PLY are read as they are."""
    path = _existing(path, MESH_SUFFIXES, "mesh")
    mesh = trimesh.load(path, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: file holds no triangle mesh")
    if path.suffix.lower() == ".glb":
        mesh.apply_transform(Z_UP_TO_Y_UP.T)  # a rotation: its inverse is its transpose
    return mesh


def write_mesh(path: str | os.PathLike, mesh: trimesh.Trimesh) -> Path:
    """Write a mesh as OBJ, GLB or PLY (by suffix), atomically. Returns the path.

    OBJ is written without material files, so the temp-then-rename stays one file. A GLB
    is written y-up (turned by :data:`~ilcrf_pyro.geometry.Z_UP_TO_Y_UP`); OBJ and PLY
    keep the scene's z-up coordinates.
    """
    path = _suffix_checked(path, MESH_SUFFIXES, "mesh")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh must be a trimesh.Trimesh with faces, got {type(mesh).__name__}")
    _check_xyz(mesh.vertices, "mesh.vertices")
    suffix = path.suffix.lower()
    if suffix == ".glb":
        mesh = mesh.copy().apply_transform(Z_UP_TO_Y_UP)
    data = mesh.export(file_type=suffix[1:])
    atomic_write_bytes(path, data.encode("utf-8") if isinstance(data, str) else data)
    return path


def _suffix_checked(path: str | os.PathLike, suffixes: tuple[str, ...], kind: str) -> Path:
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ValueError(f"path {str(path)!r}: unknown {kind} suffix {path.suffix!r}; "
                         f"supported: {', '.join(suffixes)}")
    return path


def _existing(path: str | os.PathLike, suffixes: tuple[str, ...], kind: str) -> Path:
    path = _suffix_checked(path, suffixes, kind)
    if not path.is_file():
        raise FileNotFoundError(f"{kind} file not found: {path}")
    return path


__all__ = [
    "FLOOR_LABEL",
    "MESH_SUFFIXES",
    "MIN_SEGMENT_POINTS",
    "POINTCLOUD_SUFFIXES",
    "SHAPE_FEATURES",
    "LabeledCloud",
    "SegmentFeatures",
    "category_colour",
    "make_pointcloud",
    "read_mesh",
    "read_pointcloud",
    "sample_mesh",
    "sample_polygon",
    "scene_to_pointcloud",
    "segment_cloud",
    "segment_features",
    "write_mesh",
    "write_pointcloud",
]
