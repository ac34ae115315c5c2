"""AI2-THOR rooms as labeling graphs, built from point clouds (Section 6.1 on THOR data).

Each room is sampled into a point cloud (:func:`~ilcrf_pyro.pointcloud.scene_to_pointcloud`,
one segment per object, the floor last) and everything the labeler and Algorithm 1 see
is computed from the points alone:

* node features ``phi_o(x_i)``: the appearance columns of
  :func:`~ilcrf_pyro.pointcloud.segment_features`, without ``centroid_x`` / ``centroid_y``
  (where a segment sits in the room is not its appearance; the Cornell features carry no
  x / y either) and ``point_count`` (it follows the sampling density);
* edges: both directions of every pair of segments whose point sets come within
  ``edge_distance``, with the directional geometric relations :data:`EDGE_FEATURES`;
* the segments' 3D positions (centroids of their points), which Algorithm 1 scores
  against imagined humans;
* a *label-free* :class:`~ilcrf_pyro.scene.Scene` for B_h: every segment that stands
  above the floor becomes an obstacle box of the neutral category
  :data:`NEUTRAL_CATEGORY` (min-area rectangle footprint, z range of its points), with a
  seat where its top is a flat surface at seat height (:data:`SEAT_HEIGHT_RANGE`,
  :data:`SEAT_MIN_AREA`, :data:`SEAT_MAX_BOTTOM`, :data:`HORIZONTAL_NORMAL_Z`,
  :data:`HORIZONTAL_FRACTION`); the
  room outline is ``scene.extent`` (observable geometry).

Labels enter only ``SegmentGraph.labels`` (for training and scoring) and
:meth:`RoomSegments.training_scene`, the training-time variant whose ``objects`` are the
labeled segments (category = class name, position = centroid, yaw 0: the points give no
orientation), so that ``fit_affordances([r.training_scene() for r in train], classes=...)``
learns one affordance per class on exactly the representation used at test time.

Seats from points. THOR furniture is sampled as its bounding box, so a chair or a sofa
shows its backrest height (0.8-1.1 m) as its top and no seat face: seats are found only
on low flat boxes (stools, ottomans, beds, coffee and side tables, bathtubs). That some
tables afford sitting is what the paper reports too (cpuTop confused with chairBase).

Colour. ``scene_to_pointcloud`` colours a segment by a hash colour of its category; at its
default per-object jitter (0.05) colour nearly names the class. Labeling uses
:data:`LABEL_COLOUR_JITTER` = 0.3 (hue std 0.15 of the colour circle, saturation and value
std 0.3, clipped): objects of a class then vary in colour about as much as real ones do,
and colour is only weakly informative. Measured with a quick probe (LinearSVC on
10-quantile one-hot bins of the node features, 60 train / 30 test THOR rooms, classes
with >= 20 segments, 400 points per m^2): appearance alone labels 71 % of the test
segments correctly (72 classes; colour columns only: 14 %; shape columns only: 68 %; the
most frequent class: 8 %).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from ilcrf_pyro.geometry import box_footprint
from ilcrf_pyro.labeling.graphs import UNLABELED, SegmentGraph
from ilcrf_pyro.pointcloud import (
    FLOOR_LABEL,
    min_area_rectangle,
    scene_to_pointcloud,
    segment_features,
)
from ilcrf_pyro.scene import Scene, SceneObject, Surface

#: Default of :func:`thor_label_classes`: a class needs this many segments over the rooms.
DEFAULT_MIN_COUNT = 20
#: Per-object HSV colour jitter of the labeling clouds (module docstring).
LABEL_COLOUR_JITTER = 0.3
#: Default sampling density (points per m^2, about 5 cm spacing; >= 20 points per object).
LABEL_POINTS_PER_M2 = 400.0
#: Node feature columns of ``segment_features`` left out (module docstring).
EXCLUDED_FEATURES = ("centroid_x", "centroid_y", "point_count")
#: Directed edge features of (i, j), in column order.
EDGE_FEATURES = (
    "centroid_dz",          # z of i's centroid minus j's
    "horizontal_distance",  # xy distance of the centroids
    "closest_distance",     # smallest point-to-point distance
    "bottom_minus_top",     # z_min of i minus z_max of j: ~0 when i rests on j
    "footprint_overlap",    # fraction of i's xy points inside j's footprint rectangle
    "normal_z_difference",  # mean |n_z| of i minus that of j
    "normal_angle",         # angle between the best-fit plane normals, [0, pi/2]
    "log_size_ratio",       # log of the ratio of the bounding-box diagonals
)
#: Category of every obstacle in the label-free scene.
NEUTRAL_CATEGORY = "segment"
#: A segment whose points all lie below this height (m) is floor-like: not an obstacle.
FLOOR_HEIGHT = 0.05
#: Seat tops lie between these heights (m): chairs' seats are ~0.45 m, bar stools ~0.75 m,
#: dining tables (~0.75 m) and counters (~0.9 m) are above.
SEAT_HEIGHT_RANGE = (0.3, 0.7)
#: A seat's footprint (min-area rectangle) covers at least this much (m^2): a person's seat.
SEAT_MIN_AREA = 0.1
#: A seat stands on the floor: its lowest point is at most this high (m). Drawers inside a
#: cabinet, cushions on a sofa and books on a table have flat tops too, but carry no one.
SEAT_MAX_BOTTOM = 0.15
#: Thickness (m) of the top layer of a segment's points examined for a flat top (covers
#: +-3 sigma of the default 1 cm noise).
TOP_LAYER = 0.06
#: A point faces up when its normal's |z| is at least this.
HORIZONTAL_NORMAL_Z = 0.9
#: A top is flat when at least this fraction of its top-layer points face up.
HORIZONTAL_FRACTION = 0.5
#: Points per segment used for the footprint overlap (evenly spaced in the segment).
OVERLAP_SAMPLES = 64
#: Smallest obstacle box side (m): a box must have positive size.
MIN_BOX_SIDE = 0.01


@dataclass(frozen=True, eq=False)
class RoomSegments:
    """One room's segments: the labeling graph, positions and the label-free scene.

    Attributes:
        graph: the :class:`SegmentGraph` (name = scene id, ``segment_ids`` 0..S-1 in
            ``scene.all_objects`` order, then the floor).
        positions: ``(S, 3)`` float64 centroids of the segments' points (read-only).
        scene: the label-free scene of B_h (module docstring); ``objects`` is empty.
        classes: the class names that ``graph.labels`` index.
    """

    graph: SegmentGraph
    positions: np.ndarray
    scene: Scene
    classes: tuple[str, ...]

    @property
    def num_segments(self) -> int:
        return self.graph.num_nodes

    def training_scene(self) -> Scene:
        """The label-free scene plus the labeled segments as ``objects`` (training only).

        Object ``object_<i>`` is segment i: category ``classes[label]``, position its
        centroid, yaw 0, size its obstacle box's (floor-like segments: their footprint
        with a thin height).
        """
        labeled = np.flatnonzero(self.graph.labeled)
        extents = self.graph.node_features[:, [self.graph.feature_names.index(name) for name in
                                                ("horizontal_extent", "horizontal_width",
                                                 "z_extent")]]
        objects = tuple(
            SceneObject(f"object_{i:03d}", self.classes[self.graph.labels[i]],
                        tuple(self.positions[i]), 0.0,
                        tuple(np.maximum(extents[i], MIN_BOX_SIDE)))
            for i in labeled)
        scene = Scene(self.scene.id, self.scene.room_type, self.scene.extent,
                      self.scene.furniture, objects)
        return scene.validate()


def thor_label_classes(scenes: Sequence[Scene], min_count: int = DEFAULT_MIN_COUNT
                       ) -> tuple[str, ...]:
    """Sorted class names with at least ``min_count`` segments over ``scenes``.

    Every furniture piece and object is one segment, plus one floor segment per room; the
    floor is always a class. The default 20 keeps 71 of THOR's 92 categories (72 classes
with the floor) over the 195 rooms: with
    4-fold cross-validation a class then has ~15 training segments, enough for the 8
    affordance parameters and the labeler's weights, while rarer ones (a monitor: 2, a
    dumbbell: 5) can be neither learned nor scored reliably.
    """
    if isinstance(min_count, bool) or not isinstance(min_count, int) or min_count < 1:
        raise ValueError(f"thor_label_classes: min_count must be an integer >= 1, got "
                         f"{min_count!r}")
    scenes = list(scenes)
    if not scenes:
        raise ValueError("thor_label_classes: no scenes")
    counts = Counter(obj.category for scene in scenes for obj in scene.all_objects)
    names = {name for name, count in counts.items() if count >= min_count}
    return tuple(sorted(names | {FLOOR_LABEL}))


def room_segments(scene: Scene, classes: Sequence[str], *,
                  points_per_m2: float = LABEL_POINTS_PER_M2, noise: float = 0.01,
                  colour_jitter: float = LABEL_COLOUR_JITTER, seed: int = 0,
                  edge_distance: float = 0.15) -> RoomSegments:
    """Sample ``scene`` into a point cloud and build its :class:`RoomSegments`.

    Args:
        scene: the room (validated by the sampler).
        classes: class names; a segment of another category is ``UNLABELED``.
        points_per_m2, noise, colour_jitter, seed: of ``scene_to_pointcloud``.
        edge_distance: segments whose points come this close (m) are joined, > 0.

    Raises:
        ValueError: naming the scene and the field (bad classes, edge_distance, or a
            scene the sampler rejects).
    """
    where = f"scene {getattr(scene, 'id', scene)!r}"
    if not isinstance(scene, Scene):
        raise ValueError(f"{where}: field 'scene' must be a Scene, got {type(scene).__name__}")
    classes = _check_classes(classes, where)
    if not (isinstance(edge_distance, (int, float)) and math.isfinite(edge_distance)
            and edge_distance > 0):
        raise ValueError(f"{where}: field 'edge_distance' must be a finite number > 0, got "
                         f"{edge_distance!r}")
    try:
        cloud = scene_to_pointcloud(scene, points_per_m2, noise, seed, include_floor=True,
                                    colour_jitter=colour_jitter)
        features = segment_features(cloud.cloud, cloud.segment_ids)
    except ValueError as error:
        message = str(error)
        raise ValueError(message if message.startswith(where) else f"{where}: {message}"
                         ) from None
    geometry = _Geometry.of(np.asarray(cloud.cloud.points), np.asarray(cloud.cloud.normals),
                            cloud.segment_ids)
    keep = [k for k, name in enumerate(features.feature_names) if name not in EXCLUDED_FEATURES]
    edges, closest = _edges(geometry, float(edge_distance))
    index = {name: m for m, name in enumerate(classes)}
    labels = np.array([index.get(label, UNLABELED) for label in cloud.labels], dtype=np.int64)
    graph = SegmentGraph(scene.id, features.values[:, keep], edges,
                         _edge_features(geometry, edges, closest), labels,
                         feature_names=tuple(features.feature_names[k] for k in keep))
    positions = geometry.centroid.copy()
    positions.setflags(write=False)
    return RoomSegments(graph, positions, _label_free_scene(scene, geometry), classes)


def thor_label_dataset(scenes: Sequence[Scene], classes: Sequence[str] | None = None,
                       seed: int = 0, progress: bool | None = None,
                       **kwargs) -> list[RoomSegments]:
    """:func:`room_segments` of every room, deterministic.

    Room k is sampled with the seed ``SeedSequence([seed, k])`` derives, so a room's
    cloud depends on its index and ``seed`` only. ``classes`` default:
    :func:`thor_label_classes` of ``scenes``. ``progress``: a tqdm bar (default: with
    10 rooms or more). ``kwargs`` go to :func:`room_segments`.
    """
    scenes = list(scenes)
    if not scenes:
        raise ValueError("thor_label_dataset: no scenes")
    classes = thor_label_classes(scenes) if classes is None else tuple(classes)
    if progress is None:
        progress = len(scenes) >= 10
    bar = tqdm(scenes, desc="segment graphs", disable=not progress)
    return [room_segments(scene, classes, seed=room_seed(seed, k), **kwargs)
            for k, scene in enumerate(bar)]


def room_seed(seed: int, index: int) -> int:
    """The sampling seed of room ``index`` under the dataset ``seed``."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def _check_classes(classes: Sequence[str], where: str) -> tuple[str, ...]:
    if isinstance(classes, str):
        raise ValueError(f"{where}: field 'classes' must be a sequence of names, not a string")
    classes = tuple(classes)
    if not classes or not all(isinstance(name, str) and name for name in classes):
        raise ValueError(f"{where}: field 'classes' must be non-empty names, got {classes!r}")
    if len(set(classes)) != len(classes):
        duplicate = next(name for name in classes if classes.count(name) > 1)
        raise ValueError(f"{where}: field 'classes' lists {duplicate!r} twice")
    return classes


# -- per-segment geometry ---------------------------------------------------------------
@dataclass(frozen=True)
class _Geometry:
    """Points grouped by segment and their per-segment geometry, S segments.

    ``points`` / ``normals`` ``(P, 3)`` sorted by segment; segment s is
    ``starts[s]:starts[s] + counts[s]``. Per segment: ``centroid`` ``(S, 3)``, ``z_min``,
    ``z_max``, ``normal_z`` (mean |n_z|), ``plane_normal`` ``(S, 3)`` (covariance
    eigenvector of the smallest eigenvalue), the min-area xy rectangle ``centre``
    ``(S, 2)``, ``sides`` ``(S, 2)`` and ``yaw`` ``(S,)``.
    """

    points: np.ndarray
    normals: np.ndarray
    starts: np.ndarray
    counts: np.ndarray
    centroid: np.ndarray
    z_min: np.ndarray
    z_max: np.ndarray
    normal_z: np.ndarray
    plane_normal: np.ndarray
    centre: np.ndarray
    sides: np.ndarray
    yaw: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, normals: np.ndarray, segment_ids: np.ndarray) -> _Geometry:
        order = np.argsort(segment_ids, kind="stable")
        points, normals = points[order], normals[order]
        _, starts, counts = np.unique(segment_ids[order], return_index=True, return_counts=True)
        row = np.repeat(np.arange(len(counts)), counts)
        centroid = np.add.reduceat(points, starts) / counts[:, None]
        centred = points - centroid[row]
        cov = np.add.reduceat(centred[:, :, None] * centred[:, None, :], starts) / counts[:, None,
                                                                                         None]
        plane_normal = np.linalg.eigh(cov)[1][:, :, 0]
        rectangles = [min_area_rectangle(points[s:s + n, :2]) for s, n in
                      zip(starts, counts, strict=True)]
        centre, sides, yaw = (np.array(column) for column in zip(*rectangles, strict=True))
        return cls(points, normals, starts, counts, centroid,
                   np.minimum.reduceat(points[:, 2], starts),
                   np.maximum.reduceat(points[:, 2], starts),
                   np.add.reduceat(np.abs(normals[:, 2]), starts) / counts,
                   plane_normal, centre, sides, yaw)

    @property
    def num_segments(self) -> int:
        return len(self.counts)

    @property
    def row(self) -> np.ndarray:
        """Segment of each sorted point, ``(P,)``."""
        return np.repeat(np.arange(self.num_segments), self.counts)

    @property
    def diagonal(self) -> np.ndarray:
        """``(S,)`` diagonal of each segment's bounding box (rectangle sides, z range)."""
        return np.linalg.norm(np.column_stack([self.sides, self.z_max - self.z_min]), axis=1)


# -- edges ------------------------------------------------------------------------------
def _edges(geometry: _Geometry, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Directed edges ``(E, 2)`` (both directions, sorted) of the segment pairs whose points
    come within ``radius``, and the ``(S, S)`` closest-point distances (inf beyond radius).

    Per segment j, one KD-tree query of the points of the segments whose bounding boxes
    come within ``radius`` of j's (a vectorised prefilter), reduced per segment.
    """
    s = geometry.num_segments
    low = np.minimum.reduceat(geometry.points, geometry.starts)
    high = np.maximum.reduceat(geometry.points, geometry.starts)
    gap = np.maximum(0.0, np.maximum(low[:, None] - high[None], low[None] - high[:, None]))
    near = np.linalg.norm(gap, axis=-1) <= radius
    closest = np.full((s, s), np.inf)
    row = geometry.row
    for j in range(s):
        partners = near[j] & (np.arange(s) > j)
        if not partners.any():
            continue
        chosen = partners[row]
        segment_points = geometry.points[geometry.starts[j]:geometry.starts[j]
                                         + geometry.counts[j]]
        distance, _ = cKDTree(segment_points).query(geometry.points[chosen],
                                                    distance_upper_bound=radius)
        np.minimum.at(closest[j], row[chosen], distance)
    closest = np.minimum(closest, closest.T)
    edges = np.argwhere(closest <= radius)
    return edges.astype(np.int64), closest


def _edge_features(geometry: _Geometry, edges: np.ndarray, closest: np.ndarray) -> np.ndarray:
    """``(E, len(EDGE_FEATURES))`` directed relations of each edge (i, j)."""
    i, j = edges[:, 0], edges[:, 1]
    c = geometry.centroid
    cosine = np.abs((geometry.plane_normal[i] * geometry.plane_normal[j]).sum(1))
    return np.column_stack([
        c[i, 2] - c[j, 2],
        np.linalg.norm(c[i, :2] - c[j, :2], axis=1),
        closest[i, j],
        geometry.z_min[i] - geometry.z_max[j],
        _footprint_overlap(geometry, i, j),
        geometry.normal_z[i] - geometry.normal_z[j],
        np.arccos(np.clip(cosine, 0.0, 1.0)),
        np.log(np.maximum(geometry.diagonal[i], MIN_BOX_SIDE)
               / np.maximum(geometry.diagonal[j], MIN_BOX_SIDE)),
    ]).reshape(len(edges), len(EDGE_FEATURES))


def _footprint_overlap(geometry: _Geometry, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """``(E,)`` fraction of segment i's (x, y) samples inside segment j's rectangle."""
    k = np.arange(OVERLAP_SAMPLES)
    samples = geometry.starts[:, None] + (k * geometry.counts[:, None]) // OVERLAP_SAMPLES
    xy = geometry.points[samples, :2]  # (S, K, 2), evenly spaced through each segment
    d = xy[i] - geometry.centre[j][:, None]  # (E, K, 2)
    cos, sin = np.cos(geometry.yaw[j])[:, None], np.sin(geometry.yaw[j])[:, None]
    local = np.stack([cos * d[..., 0] + sin * d[..., 1], -sin * d[..., 0] + cos * d[..., 1]], -1)
    inside = (np.abs(local) <= 0.5 * geometry.sides[j][:, None]).all(-1)
    return inside.mean(axis=1)


# -- the label-free scene ---------------------------------------------------------------
def _label_free_scene(scene: Scene, geometry: _Geometry) -> Scene:
    """The B_h scene: obstacle boxes (with seats) of the segments above the floor."""
    seat_height = _seat_heights(geometry)
    obstacles = []
    for s in np.flatnonzero(geometry.z_max >= FLOOR_HEIGHT):
        size = np.maximum([*geometry.sides[s], geometry.z_max[s] - geometry.z_min[s]],
                          MIN_BOX_SIDE)
        centre = (*geometry.centre[s], 0.5 * (geometry.z_min[s] + geometry.z_max[s]))
        seats = ()
        if np.isfinite(seat_height[s]):
            footprint = box_footprint(geometry.centre[s], geometry.sides[s], geometry.yaw[s])
            seats = (Surface(float(seat_height[s]), tuple(map(tuple, footprint))),)
        obstacles.append(SceneObject(f"segment_{s:03d}", NEUTRAL_CATEGORY, centre,
                                     float(geometry.yaw[s]), tuple(size), seats=seats))
    return Scene(scene.id, "unknown", scene.extent, tuple(obstacles)).validate()


def _seat_heights(geometry: _Geometry) -> np.ndarray:
    """``(S,)`` seat height of each segment with a flat top at seat height, else nan.

    The top layer is the points within :data:`TOP_LAYER` of the segment's highest point;
    the top is flat when :data:`HORIZONTAL_FRACTION` of them face up, and its height is
    the mean z of those that do. The segment must also reach down to the floor
    (:data:`SEAT_MAX_BOTTOM`) and cover :data:`SEAT_MIN_AREA`.
    """
    row = geometry.row
    layer = geometry.points[:, 2] >= geometry.z_max[row] - TOP_LAYER
    up = layer & (np.abs(geometry.normals[:, 2]) >= HORIZONTAL_NORMAL_Z)
    s = geometry.num_segments
    layer_count = np.bincount(row, weights=layer, minlength=s)
    up_count = np.bincount(row, weights=up, minlength=s)
    height = np.bincount(row, weights=np.where(up, geometry.points[:, 2], 0.0),
                         minlength=s) / np.maximum(up_count, 1)
    low, high = SEAT_HEIGHT_RANGE
    seat = ((up_count >= HORIZONTAL_FRACTION * layer_count) & (up_count > 0)
            & (height >= low) & (height <= high)
            & (geometry.sides.prod(axis=1) >= SEAT_MIN_AREA)
            & (geometry.z_min <= SEAT_MAX_BOTTOM))
    return np.where(seat, height, np.nan)


__all__ = [
    "DEFAULT_MIN_COUNT",
    "EDGE_FEATURES",
    "EXCLUDED_FEATURES",
    "LABEL_COLOUR_JITTER",
    "NEUTRAL_CATEGORY",
    "SEAT_HEIGHT_RANGE",
    "SEAT_MAX_BOTTOM",
    "SEAT_MIN_AREA",
    "RoomSegments",
    "room_seed",
    "room_segments",
    "thor_label_classes",
    "thor_label_dataset",
]
