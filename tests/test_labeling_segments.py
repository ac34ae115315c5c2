"""AI2-THOR-style rooms as labeling graphs from point clouds (ilcrf_pyro.labeling.segments)."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from ilcrf_pyro.data.synthetic import make_synthetic
from ilcrf_pyro.data.thor import load_thor
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.labeling.graphs import UNLABELED, SegmentGraph
from ilcrf_pyro.labeling.segments import (
    EDGE_FEATURES,
    EXCLUDED_FEATURES,
    LABEL_COLOUR_JITTER,
    LABEL_POINTS_PER_M2,
    NEUTRAL_CATEGORY,
    RoomSegments,
    room_seed,
    room_segments,
    thor_label_classes,
    thor_label_dataset,
)
from ilcrf_pyro.pointcloud import FLOOR_LABEL, scene_to_pointcloud
from ilcrf_pyro.scene import Scene, SceneObject

CLASSES = ("chair", FLOOR_LABEL, "table")


def _box(oid: str, category: str, xy, size) -> SceneObject:
    return SceneObject(oid, category, (xy[0], xy[1], 0.5 * size[2]), 0.0, size)


def tiny_scene() -> Scene:
    """A chair-like box, a tall table with a mug on it, and a lamp apart."""
    return Scene("tiny", "office", ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)), (
        _box("chair", "chair", (1.0, 1.2), (0.5, 0.5, 0.45)),
        _box("table", "table", (1.0, 1.9), (1.2, 0.8, 0.75)),
        _box("lamp", "lamp", (3.5, 3.5), (0.3, 0.3, 1.5)),
    ), (SceneObject("mug", "mug", (1.0, 1.9, 0.8), 0.3, (0.1, 0.1, 0.1), support="table"),))


@pytest.fixture(scope="module")
def tiny() -> RoomSegments:
    return room_segments(tiny_scene(), CLASSES, seed=3)


def test_vocabulary_counts_segments_and_always_has_the_floor():
    scenes = make_synthetic(4)
    counts = {}
    for scene in scenes:
        for obj in scene.all_objects:
            counts[obj.category] = counts.get(obj.category, 0) + 1
    classes = thor_label_classes(scenes, min_count=3)
    assert classes == tuple(sorted({c for c, n in counts.items() if n >= 3} | {FLOOR_LABEL}))
    assert thor_label_classes(scenes, min_count=10 ** 6) == (FLOOR_LABEL,)
    with pytest.raises(ValueError, match="min_count"):
        thor_label_classes(scenes, min_count=0)
    with pytest.raises(ValueError, match="no scenes"):
        thor_label_classes([])


def test_labels_follow_the_classes_and_the_rest_is_unlabeled(tiny):
    graph = tiny.graph
    assert isinstance(graph, SegmentGraph) and graph.name == "tiny"
    # segments: furniture (chair, table, lamp), objects (mug), then the floor
    expected = [CLASSES.index("chair"), CLASSES.index("table"), UNLABELED, UNLABELED,
                CLASSES.index(FLOOR_LABEL)]
    np.testing.assert_array_equal(graph.labels, expected)
    assert tiny.classes == CLASSES and tiny.positions.shape == (5, 3)
    assert not tiny.positions.flags.writeable


def test_node_and_edge_features_are_finite_and_leave_out_position_and_density(tiny):
    graph = tiny.graph
    assert not set(EXCLUDED_FEATURES) & set(graph.feature_names)
    assert "centroid_z" in graph.feature_names and "hue_mean" in graph.feature_names
    assert graph.node_features.shape == (5, len(graph.feature_names))
    assert graph.edge_features.shape == (graph.num_edges, len(EDGE_FEATURES))
    assert np.isfinite(graph.node_features).all() and np.isfinite(graph.edge_features).all()


def test_edges_are_symmetric_and_exactly_the_pairs_within_edge_distance(tiny):
    cloud = scene_to_pointcloud(tiny_scene(), LABEL_POINTS_PER_M2, 0.01, 3, True,
                                colour_jitter=LABEL_COLOUR_JITTER)
    points, ids = cloud.points, cloud.segment_ids
    closest = np.array([[cdist(points[ids == i], points[ids == j]).min() for j in range(5)]
                        for i in range(5)])
    expected = {(i, j) for i in range(5) for j in range(5) if i != j and closest[i, j] <= 0.15}
    edges = {tuple(e) for e in tiny.graph.edges.tolist()}
    assert edges == expected
    assert edges == {(j, i) for i, j in edges}
    assert (0, 1) in edges and (3, 1) in edges  # chair-table, mug-table
    assert not any(2 in e and 4 not in e for e in edges)  # the lamp only touches the floor
    column = {name: k for k, name in enumerate(EDGE_FEATURES)}
    features = dict(zip(map(tuple, tiny.graph.edges.tolist()), tiny.graph.edge_features,
                        strict=True))
    np.testing.assert_allclose([f[column["closest_distance"]] for f in features.values()],
                               [closest[e] for e in features], atol=1e-9)
    mug_on_table = features[(3, 1)]
    assert abs(mug_on_table[column["bottom_minus_top"]]) < 0.05
    assert mug_on_table[column["footprint_overlap"]] == 1.0
    assert mug_on_table[column["centroid_dz"]] > 0
    np.testing.assert_allclose(mug_on_table[column["log_size_ratio"]],
                               -features[(1, 3)][column["log_size_ratio"]])


def test_label_free_scene_has_no_category_and_gives_humans(tiny):
    scene = tiny.scene
    assert scene.id == "tiny" and scene.objects == () and scene.extent == tiny_scene().extent
    assert {obj.category for obj in scene.furniture} == {NEUTRAL_CATEGORY}
    assert len(scene.furniture) == 4  # every segment but the floor
    assert all(obj.source_type is None for obj in scene.furniture)
    assert len(human_candidates(scene, 0.3, 8)) > 0


def test_seat_on_the_chair_like_box_and_not_on_the_tall_table(tiny):
    seats = {obj.id: obj.seats for obj in tiny.scene.furniture}
    (chair_seat,) = seats["segment_000"]
    assert chair_seat.height == pytest.approx(0.45, abs=0.02)
    assert chair_seat.area == pytest.approx(0.25, rel=0.25)  # noise widens it
    assert seats["segment_001"] == () and seats["segment_002"] == ()  # table, lamp
    assert seats["segment_003"] == ()  # the mug: too small, not on the floor
    sitting = human_candidates(tiny.scene, 0.3, 8).is_sitting
    assert bool(sitting.any())


def test_training_scene_holds_the_labeled_segments_at_their_centroids(tiny):
    scene = tiny.training_scene()
    assert scene.furniture == tiny.scene.furniture
    by_category = {obj.category: obj for obj in scene.objects}
    assert sorted(by_category) == sorted(CLASSES)
    np.testing.assert_allclose(by_category["chair"].position, tiny.positions[0])
    assert all(obj.yaw == 0.0 for obj in scene.objects)


def test_same_seed_same_graph_other_seed_other_points():
    a, b = (room_segments(tiny_scene(), CLASSES, seed=5) for _ in range(2))
    c = room_segments(tiny_scene(), CLASSES, seed=6)
    for name in ("node_features", "edges", "edge_features", "labels"):
        np.testing.assert_array_equal(getattr(a.graph, name), getattr(b.graph, name))
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.scene == b.scene
    assert not np.array_equal(a.graph.node_features, c.graph.node_features)


def test_dataset_is_deterministic_with_a_seed_per_room():
    scenes = make_synthetic(2)
    first, second = (thor_label_dataset(scenes, seed=1) for _ in range(2))
    assert [r.graph.name for r in first] == [s.id for s in scenes]
    assert first[0].classes == thor_label_classes(scenes)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.graph.node_features, b.graph.node_features)
    direct = room_segments(scenes[1], first[1].classes, seed=room_seed(1, 1))
    np.testing.assert_array_equal(direct.graph.node_features, first[1].graph.node_features)
    assert room_seed(1, 0) != room_seed(1, 1) != room_seed(2, 1)


def test_a_thor_room_builds():
    scene = load_thor("bedroom")[0]
    room = room_segments(scene, thor_label_classes([scene], min_count=1))
    assert room.num_segments == len(scene.all_objects) + 1
    assert (room.graph.labels >= 0).all()
    assert {obj.category for obj in room.scene.furniture} == {NEUTRAL_CATEGORY}
    assert len(human_candidates(room.scene, 0.3, 8)) > 0
    assert len(room.training_scene().objects) == room.num_segments


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"edge_distance": 0.0}, "edge_distance"),
    ({"edge_distance": float("nan")}, "edge_distance"),
    ({"classes": ()}, "classes"),
    ({"classes": "chair"}, "classes"),
    ({"classes": ("chair", "chair")}, "classes"),
    ({"points_per_m2": -1.0}, "points_per_m2"),
])
def test_bad_input_names_the_scene_and_the_field(kwargs, field):
    kwargs = {"classes": CLASSES, **kwargs}
    with pytest.raises(ValueError, match=rf"scene 'tiny'.*{field}"):
        room_segments(tiny_scene(), kwargs.pop("classes"), **kwargs)
