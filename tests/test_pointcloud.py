"""Tests of ilcrf_pyro.pointcloud: sampling, segmentation, features, IO, bad input."""

from __future__ import annotations

import math
import os

import numpy as np
import open3d as o3d
import pytest
import trimesh

from ilcrf_pyro import pointcloud as pc
from ilcrf_pyro.scene import Scene, SceneObject

SQUARE_ROOM = ((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0))


def small_scene() -> Scene:
    """Two furniture pieces, a cylinder bin, and two objects on the table."""
    table = SceneObject(id="table", category="table", position=(-0.8, 0.5, 0.375), yaw=0.4,
                        size=(1.2, 0.8, 0.75))
    shelf = SceneObject(id="shelf", category="shelf", position=(1.2, -1.0, 0.9), yaw=-0.2,
                        size=(0.4, 1.0, 1.8))
    bin_ = SceneObject(id="bin", category="bin", position=(1.2, 1.2, 0.2), yaw=0.0,
                       size=(0.3, 0.3, 0.4), shape="cylinder")
    mug = SceneObject(id="mug", category="dishware", position=(-0.8, 0.5, 0.8), yaw=1.0,
                      size=(0.08, 0.08, 0.1), support="table", shape="cylinder")
    book = SceneObject(id="book", category="book", position=(-0.5, 0.6, 0.765), yaw=0.2,
                       size=(0.24, 0.17, 0.03), support="table")
    return Scene(id="small", room_type="test", extent=SQUARE_ROOM, furniture=(table, shelf),
                 objects=(bin_, mug, book))


def boxes_scene() -> Scene:
    """Four separated boxes standing on the floor, at different yaws and heights."""
    spec = [("table", -1.0, -1.0, 0.6, 0.3), ("chair", 1.0, -1.0, 0.5, 0.0),
            ("box", 1.0, 1.0, 0.3, 1.0), ("bin", -1.0, 1.0, 0.4, 0.7)]
    boxes = tuple(SceneObject(id=f"b{k}", category=cat, position=(x, y, h / 2), yaw=yaw,
                              size=(0.5, 0.4, h)) for k, (cat, x, y, h, yaw) in enumerate(spec))
    return Scene(id="boxes", room_type="test", extent=SQUARE_ROOM, furniture=boxes)


def box_distance(points: np.ndarray, obj: SceneObject) -> np.ndarray:
    """Unsigned distance of ``(N, 3)`` points to the surface of an oriented box object."""
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    local = (points - obj.position) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    q = np.abs(local) - 0.5 * np.asarray(obj.size)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    return np.abs(outside + np.minimum(q.max(axis=1), 0.0))


def visible_area(obj: SceneObject) -> float:
    """Area of a box object without its bottom face."""
    sx, sy, sz = obj.size
    return sx * sy + 2.0 * (sx + sy) * sz


def features_of(mesh: trimesh.Trimesh, noise: float = 0.0) -> dict[str, float]:
    points, normals = pc.sample_mesh(mesh, 20000.0, noise=noise, seed=1)
    cloud = pc.make_pointcloud(points, np.full_like(points, 0.5), normals)
    feats = pc.segment_features(cloud, np.zeros(len(points), dtype=int))
    return dict(zip(feats.feature_names, feats.values[0], strict=True))


# -- features on single shapes --------------------------------------------------------
def test_slab_is_planar_with_right_extents():
    slab = trimesh.creation.box(extents=[1.0, 1.0, 0.02])
    slab.apply_transform(trimesh.transformations.rotation_matrix(0.6, [0, 0, 1]))
    slab.apply_translation([0.3, -0.2, 0.74])
    f = features_of(slab, noise=0.001)
    assert f["planarness"] > 0.8 and f["scatter"] < 0.01 and f["linearness"] < 0.1
    assert f["linearness"] + f["planarness"] + f["scatter"] == pytest.approx(1.0)
    assert f["horizontal_extent"] == pytest.approx(1.0, rel=0.02)
    assert f["horizontal_width"] == pytest.approx(1.0, rel=0.02)
    assert f["z_extent"] == pytest.approx(0.02, abs=0.01)
    # No bottom face: the top (1 of 1.08 m^2, at +0.01) lifts the centroid.
    assert f["centroid_z"] == pytest.approx(0.74 + 0.01 / 1.08, abs=0.001)
    assert (f["centroid_x"], f["centroid_y"]) == pytest.approx((0.3, -0.2), abs=0.01)
    # Top face only (bottom dropped), plus thin sides: |n_z| = 1 on 1 of 1.08 m^2.
    assert f["normal_z"] == pytest.approx(1.0 / 1.08, abs=0.01)
    assert f["plane_normal_z"] == pytest.approx(1.0, abs=1e-3)


def test_long_thin_box_is_linear():
    rod = trimesh.creation.box(extents=[1.2, 0.03, 0.03])
    f = features_of(rod, noise=0.001)
    assert f["linearness"] > 0.95 and f["planarness"] < 0.05
    assert f["horizontal_extent"] == pytest.approx(1.2, rel=0.02)
    assert f["horizontal_width"] == pytest.approx(0.03, abs=0.01)


def test_points_lie_on_box_surface_within_noise():
    obj = SceneObject(id="b", category="box", position=(0.2, 0.1, 0.5), yaw=0.7,
                      size=(0.6, 0.3, 1.0))
    exact, _ = pc.sample_mesh(obj.to_trimesh(), 5000.0, seed=3)
    assert box_distance(exact, obj).max() < 1e-9
    noisy, _ = pc.sample_mesh(obj.to_trimesh(), 5000.0, noise=0.002, seed=3)
    assert box_distance(noisy, obj).max() < 5 * 0.002 * math.sqrt(3)
    assert (noisy - exact).std() == pytest.approx(0.002, rel=0.1)


def test_vertical_face_without_noise_has_defined_features():
    # A single noiseless vertical face is collinear from above (no 2D hull).
    face = np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.tile([0.0, 0.5], 25)])
    cloud = pc.make_pointcloud(face, np.full_like(face, 0.2))
    f = pc.segment_features(cloud, np.zeros(50, dtype=int))
    assert np.isfinite(f.values).all()
    assert f.column("horizontal_extent")[0] == pytest.approx(1.0)
    assert f.column("horizontal_width")[0] == pytest.approx(0.0, abs=1e-12)


def test_coincident_points_get_equal_eigenvalue_shape():
    points = np.tile([0.5, 0.5, 0.5], (4, 1))
    cloud = pc.make_pointcloud(points, np.full_like(points, 0.3), np.tile([0, 0, 1.0], (4, 1)))
    f = pc.segment_features(cloud, np.zeros(4, dtype=int))
    assert np.isfinite(f.values).all()
    shape = [f.column(n)[0] for n in ("linearness", "planarness", "scatter")]
    assert shape == [0.0, 0.0, 1.0]


def test_colour_features_histograms_and_circular_hue_mean():
    # Half pure red at hue 0.99, half at hue 0.01 (both red): circular mean is red.
    from matplotlib.colors import hsv_to_rgb

    hsv = np.array([[0.99, 0.9, 0.9]] * 5 + [[0.01, 0.9, 0.9]] * 5 + [[0.5, 0.2, 0.3]] * 4)
    points = np.random.default_rng(0).normal(size=(14, 3))
    ids = np.array([0] * 10 + [1] * 4)
    f = pc.segment_features(pc.make_pointcloud(points, hsv_to_rgb(hsv)), ids)
    hue_mean = f.column("hue_mean")
    assert min(hue_mean[0], 1.0 - hue_mean[0]) < 1e-6
    assert hue_mean[1] == pytest.approx(0.5, abs=1e-6)
    hist = f.values[:, [f.feature_names.index(f"hue_hist_{k}") for k in range(6)]]
    np.testing.assert_allclose(hist.sum(axis=1), 1.0)
    assert hist[0, 0] == pytest.approx(0.5) and hist[0, 5] == pytest.approx(0.5)
    assert f.column("sat_hist_1")[0] == 1.0 and f.column("val_hist_0")[1] == 1.0
    assert f.column("point_count").tolist() == [10.0, 4.0]


def test_features_ignore_unsegmented_and_estimate_normals():
    labeled = pc.scene_to_pointcloud(boxes_scene(), points_per_m2=400.0, seed=2)
    ids = labeled.segment_ids.copy()
    ids[::7] = -1
    bare = pc.make_pointcloud(labeled.points, np.asarray(labeled.cloud.colors))
    feats = pc.segment_features(bare, ids)
    assert feats.segments.tolist() == list(range(labeled.num_segments))
    assert feats.values.shape == (labeled.num_segments, len(feats.feature_names))
    assert np.isfinite(feats.values).all()
    assert not bare.has_normals()  # estimated on a copy
    floor = labeled.labels.index(pc.FLOOR_LABEL)
    assert feats.column("normal_z")[floor] > 0.95
    assert feats.column("centroid_z")[floor] == pytest.approx(0.0, abs=0.01)


# -- scene sampling -------------------------------------------------------------------
def test_scene_segments_labels_and_counts():
    scene = small_scene()
    density = 800.0
    labeled = pc.scene_to_pointcloud(scene, points_per_m2=density, noise=0.0, seed=5)
    ids = [o.id for o in scene.all_objects]
    assert labeled.segment_objects == [*ids, None]
    assert labeled.labels == [*(o.category for o in scene.all_objects), pc.FLOOR_LABEL]
    counts = np.bincount(labeled.segment_ids, minlength=labeled.num_segments)
    assert (counts >= 20).all() and labeled.segment_ids.dtype == np.int64
    for k, obj in enumerate(scene.all_objects):
        if obj.shape == "box":
            expected = max(20, visible_area(obj) * density)
            assert abs(counts[k] - expected) <= 1, obj.id
    assert counts[-1] == round(16.0 * density)


def test_noise_free_points_on_surfaces():
    scene = small_scene()
    labeled = pc.scene_to_pointcloud(scene, noise=0.0, seed=1)
    points = labeled.points
    for k, obj in enumerate(scene.all_objects):
        mine = points[labeled.segment_ids == k]
        if obj.shape == "box":
            assert box_distance(mine, obj).max() < 1e-9, obj.id
        else:  # a 24-gon prism inscribed in the box: on a cap or on the side wall
            radius = 0.5 * obj.size[0]
            rho = np.linalg.norm(mine[:, :2] - obj.position[:2], axis=1)
            on_cap = np.isclose(mine[:, 2], obj.top)
            on_side = (rho <= radius + 1e-9) & (rho >= radius * math.cos(math.pi / 24) - 1e-9)
            assert (on_cap | on_side).all(), obj.id
    floor = points[labeled.segment_ids == labeled.num_segments - 1]
    assert (floor[:, 2] == 0.0).all() and np.abs(floor[:, :2]).max() <= 2.0


def test_colours_normals_and_no_bottoms():
    labeled = pc.scene_to_pointcloud(small_scene(), seed=4)
    colours = np.asarray(labeled.cloud.colors)
    normals = np.asarray(labeled.cloud.normals)
    assert colours.min() >= 0.0 and colours.max() <= 1.0
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    assert normals[:, 2].min() > pc.DOWNWARD_NORMAL_Z
    with_bottoms = pc.scene_to_pointcloud(small_scene(), seed=4, include_bottoms=True)
    assert np.asarray(with_bottoms.cloud.normals)[:, 2].min() < -0.99
    assert len(with_bottoms.segment_ids) > len(labeled.segment_ids)


def test_colour_is_informative_but_not_perfect():
    labeled = pc.scene_to_pointcloud(small_scene(), seed=0)
    colours = np.asarray(labeled.cloud.colors)
    means = np.array([colours[labeled.segment_ids == k].mean(axis=0)
                      for k in range(labeled.num_segments)])
    spread = np.array([colours[labeled.segment_ids == k].std(axis=0).mean()
                       for k in range(labeled.num_segments)])
    assert (spread > 0.005).all()  # per-point noise: not a constant per segment
    distinct = np.linalg.norm(means[:, None] - means[None], axis=2)[np.triu_indices(len(means), 1)]
    assert distinct.min() > 0.02  # categories differ in colour
    np.testing.assert_allclose(pc.category_colour("mug"), pc.category_colour("mug"))


def test_same_category_objects_share_base_colour_with_jitter():
    objs = tuple(SceneObject(id=f"m{k}", category="dishware", position=(k * 0.5 - 1, 0, 0.05),
                             yaw=0.0, size=(0.1, 0.1, 0.1)) for k in range(4))
    scene = Scene(id="mugs", room_type="test", extent=SQUARE_ROOM, objects=objs)
    labeled = pc.scene_to_pointcloud(scene, include_floor=False, colour_noise=0.0)
    colours = np.asarray(labeled.cloud.colors)
    per_object = np.array([colours[labeled.segment_ids == k][0] for k in range(4)])
    assert np.ptp(per_object, axis=0).max() > 1e-3  # jittered per object
    assert np.ptp(per_object, axis=0).max() < 0.3  # around one base colour


def test_determinism():
    a = pc.scene_to_pointcloud(small_scene(), seed=11)
    b = pc.scene_to_pointcloud(small_scene(), seed=11)
    c = pc.scene_to_pointcloud(small_scene(), seed=12)
    for attr in ("points", "colors", "normals"):
        np.testing.assert_array_equal(np.asarray(getattr(a.cloud, attr)),
                                      np.asarray(getattr(b.cloud, attr)))
    np.testing.assert_array_equal(a.segment_ids, b.segment_ids)
    assert not np.array_equal(a.points, c.points)


def test_adding_an_object_keeps_earlier_points():
    scene = small_scene()
    fewer = Scene(id=scene.id, room_type=scene.room_type, extent=scene.extent,
                  furniture=scene.furniture, objects=scene.objects[:1])
    full = pc.scene_to_pointcloud(scene, seed=3, include_floor=False)
    part = pc.scene_to_pointcloud(fewer, seed=3, include_floor=False)
    np.testing.assert_array_equal(part.points, full.points[: len(part.points)])


def test_tiny_object_gets_min_points():
    crumb = SceneObject(id="crumb", category="crumb", position=(0, 0, 0.001), yaw=0.0,
                        size=(0.002, 0.002, 0.002))
    scene = Scene(id="tiny", room_type="test", extent=SQUARE_ROOM, objects=(crumb,))
    labeled = pc.scene_to_pointcloud(scene, include_floor=False, min_points=12)
    assert len(labeled.segment_ids) == 12


def test_non_convex_room_floor():
    l_room = ((0, 0), (4, 0), (4, 2), (2, 2), (2, 4), (0, 4))
    scene = Scene(id="l", room_type="test", extent=l_room)
    labeled = pc.scene_to_pointcloud(scene, points_per_m2=200.0, noise=0.0)
    xy = labeled.points[:, :2]
    assert len(xy) == round(12 * 200.0)
    assert not ((xy[:, 0] > 2) & (xy[:, 1] > 2)).any()


# -- segmentation ---------------------------------------------------------------------
def purity_and_completeness(true: np.ndarray, found: np.ndarray) -> tuple[float, float]:
    """Point-weighted purity of found segments and completeness of true ones."""
    mask = found >= 0
    purity = sum(np.bincount(true[found == s]).max() for s in np.unique(found[mask]))
    completeness = sum(np.bincount(found[(true == t) & mask]).max() for t in np.unique(true))
    return purity / mask.sum(), completeness / len(true)


@pytest.mark.parametrize("with_normals", [True, False])
def test_segmentation_recovers_separated_boxes(with_normals):
    labeled = pc.scene_to_pointcloud(boxes_scene(), seed=0)
    cloud = labeled.cloud if with_normals else pc.make_pointcloud(labeled.points)
    found = pc.segment_cloud(cloud)
    assert len(np.unique(found[found >= 0])) == labeled.num_segments
    purity, completeness = purity_and_completeness(labeled.segment_ids, found)
    assert purity > 0.98 and completeness > 0.97
    assert (found == -1).mean() < 0.02
    floor = labeled.segment_ids == labeled.num_segments - 1
    assert (found[floor] == 0).mean() > 0.97  # the floor is the first (RANSAC) segment
    np.testing.assert_array_equal(found, pc.segment_cloud(cloud))


def test_segmentation_without_planes_is_dbscan():
    rng = np.random.default_rng(0)
    blobs = np.concatenate([rng.normal(c, 0.02, size=(200, 3)) for c in ((0, 0, 0), (1, 0, 0))])
    found = pc.segment_cloud(blobs, max_planes=0, eps=0.05, min_points=5)
    assert sorted(np.unique(found[found >= 0]).tolist()) == [0, 1]
    assert len(set(found[:200])) == 1 and len(set(found[200:])) == 1


# -- IO -------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".PLY"])
def test_pointcloud_round_trip(tmp_path, suffix):
    labeled = pc.scene_to_pointcloud(small_scene(), points_per_m2=200.0)
    path = pc.write_pointcloud(tmp_path / "sub" / f"cloud{suffix}", labeled.cloud)
    back = pc.read_pointcloud(path)
    np.testing.assert_allclose(np.asarray(back.points), labeled.points, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.asarray(back.normals), np.asarray(labeled.cloud.normals),
                               atol=1e-6)
    np.testing.assert_allclose(np.asarray(back.colors), np.asarray(labeled.cloud.colors),
                               atol=1.0 / 255)  # stored as 8-bit
    assert os.listdir(path.parent) == [path.name]  # no temp file left


@pytest.mark.parametrize("suffix", [".obj", ".glb", ".ply"])
@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_mesh_round_trip(tmp_path, suffix, shape):
    mesh = SceneObject(id="m", category="c", position=(1.0, 2.0, 0.5), yaw=0.3,
                       size=(0.4, 0.6, 1.0), shape=shape).to_trimesh()
    path = pc.write_mesh(tmp_path / f"mesh{suffix}", mesh)
    back = pc.read_mesh(path)
    assert back.vertices.shape == mesh.vertices.shape and back.faces.shape == mesh.faces.shape
    np.testing.assert_allclose(back.bounds, mesh.bounds, atol=1e-6)
    assert os.listdir(tmp_path) == [path.name]
    stored = trimesh.load(path, force="mesh")  # as any other reader sees the file
    (x0, y0, z0), (x1, y1, z1) = mesh.bounds
    expected = [[x0, z0, -y1], [x1, z1, -y0]] if suffix == ".glb" else mesh.bounds
    np.testing.assert_allclose(stored.bounds, expected, atol=1e-6)


def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path, monkeypatch):
    cloud = pc.make_pointcloud(np.eye(3))
    path = pc.write_pointcloud(tmp_path / "c.ply", cloud)
    before = path.read_bytes()
    monkeypatch.setattr(o3d.io, "write_point_cloud", lambda *a, **k: False)
    with pytest.raises(OSError, match="could not write"):
        pc.write_pointcloud(path, pc.make_pointcloud(np.ones((5, 3))))
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["c.ply"]


def test_io_errors(tmp_path):
    cloud = pc.make_pointcloud(np.eye(3))
    mesh = trimesh.creation.box()
    with pytest.raises(ValueError, match=r"\.xyz.*supported: \.pcd, \.ply"):
        pc.write_pointcloud(tmp_path / "c.xyz", cloud)
    with pytest.raises(ValueError, match=r"supported: \.glb, \.obj, \.ply"):
        pc.write_mesh(tmp_path / "m.stl", mesh)
    with pytest.raises(ValueError, match="suffix"):
        pc.read_mesh(tmp_path / "m.fbx")
    with pytest.raises(FileNotFoundError):
        pc.read_pointcloud(tmp_path / "missing.ply")
    with pytest.raises(FileNotFoundError):
        pc.read_mesh(tmp_path / "missing.obj")
    (tmp_path / "empty.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    with pytest.raises(ValueError, match=r"empty\.ply.*no points"):
        pc.read_pointcloud(tmp_path / "empty.ply")
    with pytest.raises(ValueError, match=r"mesh must be a trimesh\.Trimesh"):
        pc.write_mesh(tmp_path / "m.obj", trimesh.Trimesh())


# -- bad input ------------------------------------------------------------------------
def test_bad_points():
    with pytest.raises(ValueError, match=r"points must have shape \(P, 3\)"):
        pc.make_pointcloud(np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"points must have shape \(P, 3\)"):
        pc.make_pointcloud(np.zeros(9))
    with pytest.raises(ValueError, match="points is empty"):
        pc.make_pointcloud(np.zeros((0, 3)))
    for bad in (np.nan, np.inf):
        points = np.zeros((4, 3))
        points[2, 1] = bad
        with pytest.raises(ValueError, match="points has 1 rows with NaN or inf"):
            pc.make_pointcloud(points)
    with pytest.raises(ValueError, match="colors must be RGB in"):
        pc.make_pointcloud(np.zeros((2, 3)), colors=np.full((2, 3), 2.0))
    with pytest.raises(ValueError, match="normals has 3 rows for 2 points"):
        pc.make_pointcloud(np.zeros((2, 3)), normals=np.zeros((3, 3)))


def test_bad_open3d_clouds():
    empty = o3d.geometry.PointCloud()
    with pytest.raises(ValueError, match=r"cloud\.points is empty"):
        pc.segment_cloud(empty)
    with pytest.raises(ValueError, match=r"cloud\.points is empty"):
        pc.segment_features(empty, np.zeros(0, dtype=int))
    nan_cloud = o3d.geometry.PointCloud()
    nan_cloud.points = o3d.utility.Vector3dVector(np.array([[0, 0, 0], [np.nan, 0, 0.0]]))
    with pytest.raises(ValueError, match=r"cloud\.points has 1 rows with NaN"):
        pc.segment_cloud(nan_cloud)
    with pytest.raises(ValueError, match=r"cloud\.points has 1 rows with NaN"):
        pc.write_pointcloud("never.ply", nan_cloud)
    with pytest.raises(ValueError, match="cloud has no colors"):
        pc.segment_features(pc.make_pointcloud(np.eye(3)), np.zeros(3, dtype=int))


def test_bad_segment_ids():
    cloud = pc.make_pointcloud(np.random.default_rng(0).normal(size=(6, 3)), np.full((6, 3), 0.5))
    with pytest.raises(ValueError, match=r"segment_ids must have shape \(6,\)"):
        pc.segment_features(cloud, np.zeros(5, dtype=int))
    with pytest.raises(ValueError, match=r"segment_ids must have shape \(6,\)"):
        pc.segment_features(cloud, np.zeros((6, 1), dtype=int))
    with pytest.raises(ValueError, match="segment_ids must be integers"):
        pc.segment_features(cloud, np.zeros(6))
    with pytest.raises(ValueError, match="segment_ids must be >= -1"):
        pc.segment_features(cloud, np.array([0, 0, 0, -2, 1, 1]))
    with pytest.raises(ValueError, match="segment_ids has no segment"):
        pc.segment_features(cloud, np.full(6, -1))
    with pytest.raises(ValueError, match=r"segment_ids: segments \[1\] have fewer than 3"):
        pc.segment_features(cloud, np.array([0, 0, 0, 0, 1, 1]))


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"points_per_m2": 0.0}, "points_per_m2"),
    ({"points_per_m2": -5.0}, "points_per_m2"),
    ({"points_per_m2": float("nan")}, "points_per_m2"),
    ({"noise": -0.01}, "noise"),
    ({"noise": float("inf")}, "noise"),
    ({"min_points": 2}, "min_points"),
    ({"colour_jitter": -1.0}, "colour_jitter"),
    ({"colour_noise": -1.0}, "colour_noise"),
])
def test_bad_sampling_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        pc.scene_to_pointcloud(small_scene(), **kwargs)


def test_bad_sample_mesh_and_segment_arguments():
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="points_per_m2"):
        pc.sample_mesh(box, 0.0)
    with pytest.raises(ValueError, match="noise"):
        pc.sample_mesh(box, 10.0, noise=-1.0)
    with pytest.raises(ValueError, match="no surface area"):
        pc.sample_mesh(trimesh.Trimesh(vertices=np.zeros((3, 3)), faces=[[0, 1, 2]]), 10.0)
    points = np.random.default_rng(0).normal(size=(50, 3))
    for kwargs, name in (({"eps": 0.0}, "eps"), ({"plane_distance": -1.0}, "plane_distance"),
                         ({"min_plane_fraction": 0.0}, "min_plane_fraction"),
                         ({"max_planes": -1}, "max_planes"), ({"min_points": 0}, "min_points"),
                         ({"plane_angle_deg": 120.0}, "plane_angle_deg")):
        with pytest.raises(ValueError, match=name):
            pc.segment_cloud(points, **kwargs)
    with pytest.raises(ValueError, match="eps: no default"):
        pc.segment_cloud(np.ones((20, 3)))


def test_invalid_scene_and_empty_scene():
    bad = SceneObject(id="x", category="c", position=(0, 0, 0), yaw=0.0, size=(1, 1, -1))
    scene = Scene(id="bad", room_type="test", extent=SQUARE_ROOM, objects=(bad,))
    with pytest.raises(ValueError, match="size"):
        pc.scene_to_pointcloud(scene)
    empty = Scene(id="empty", room_type="test", extent=SQUARE_ROOM)
    with pytest.raises(ValueError, match="nothing to sample"):
        pc.scene_to_pointcloud(empty, include_floor=False)
