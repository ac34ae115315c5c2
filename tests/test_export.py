"""3D export: scene parts, GLB / PLY round trips, the floor slab, errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from ilcrf_pyro.arrangement.algorithm import ArrangedObject
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.export import (
    BONES,
    HUMAN_COLOUR,
    PLACEMENT_COLOUR,
    export_scene,
    floor_slab,
    scene_mesh,
    skeleton_mesh,
)
from ilcrf_pyro.humans import JOINT_NAMES, human_candidates


@pytest.fixture(scope="module")
def scene():
    return make_synthetic(1, seed=50)[0]


@pytest.fixture(scope="module")
def parts(scene):
    candidates = human_candidates(scene, 0.5, 4)
    humans = candidates.subset([0, len(candidates) - 1])
    placed = [ArrangedObject("laptop", np.array([1.0, 1.0, 0.8]), 0.3, None,
                             np.array([0.35, 0.25, 0.03]))]
    return {"humans": humans, "placements": placed}


def _expected_names(scene, k_humans=2):
    return {"floor", *(o.id for o in scene.all_objects),
            *(f"human_{k}" for k in range(k_humans)), "placed_0_laptop"}


def test_scene_mesh_parts(scene, parts):
    mesh_scene = scene_mesh(scene, **parts)
    assert set(mesh_scene.geometry) == _expected_names(scene)
    assert len(mesh_scene.geometry) == 1 + len(scene.all_objects) + 2 + 1
    lo, hi = mesh_scene.bounds
    assert lo[2] == pytest.approx(-0.02)
    assert np.allclose(lo[:2], np.min(scene.extent, 0)) and np.allclose(
        hi[:2], np.max(scene.extent, 0))
    human = mesh_scene.geometry["human_0"]
    assert (human.visual.vertex_colors == HUMAN_COLOUR).all()
    assert (mesh_scene.geometry["placed_0_laptop"].visual.vertex_colors
            == PLACEMENT_COLOUR).all()
    # the placed box sits at its position, of its size
    assert np.allclose(mesh_scene.geometry["placed_0_laptop"].centroid, [1.0, 1.0, 0.8])
    # same category, same colour; no floor when asked
    by_category = {}
    for obj in scene.all_objects:
        rgba = tuple(mesh_scene.geometry[obj.id].visual.vertex_colors[0])
        assert by_category.setdefault(obj.category, rgba) == rgba
    assert "floor" not in scene_mesh(scene, floor=False).geometry


def test_glb_round_trip(tmp_path, scene, parts):
    path = export_scene(tmp_path / "room.glb", scene, **parts)
    assert path.exists() and [p.name for p in tmp_path.iterdir()] == ["room.glb"]
    loaded = trimesh.load(path)
    built = scene_mesh(scene, **parts)
    assert len(loaded.geometry) == len(built.geometry)
    assert set(loaded.geometry) == set(built.geometry)
    # glTF is y-up: the scene's (x, y, z) is the file's (x, z, -y)
    (x0, y0, z0), (x1, y1, z1) = built.bounds
    assert np.allclose(loaded.bounds, [[x0, z0, -y1], [x1, z1, -y0]], atol=1e-5)
    for name, geometry in loaded.geometry.items():
        assert geometry.visual.kind == "vertex", name
        assert np.array_equal(geometry.visual.vertex_colors[0],
                              built.geometry[name].visual.vertex_colors[0]), name


def test_glb_up_is_plus_y(tmp_path, scene, parts):
    """A viewer that follows glTF sees the room upright: the floor's top faces +y, the
    humans stand above it along +y, and the laptop placed at z = 0.8 m is 0.8 m up."""
    loaded = trimesh.load(export_scene(tmp_path / "room.glb", scene, **parts))
    world = {name: loaded.graph[name][0] for name in loaded.graph.nodes_geometry}
    floor = loaded.geometry["floor"].copy().apply_transform(world["floor"])
    top = floor.face_normals[floor.triangles_center[:, 1] > floor.bounds[1, 1] - 1e-6]
    assert len(top) and np.allclose(top, [0.0, 1.0, 0.0], atol=1e-6)
    human = loaded.geometry["human_1"].copy().apply_transform(world["human_1"])
    assert human.bounds[1, 1] > 1.0 > human.bounds[0, 1] >= floor.bounds[0, 1] - 1e-6
    laptop = loaded.geometry["placed_0_laptop"].copy().apply_transform(
        world["placed_0_laptop"])
    assert np.allclose(laptop.centroid, [1.0, 0.8, -1.0])


def test_ply_round_trip(tmp_path, scene, parts):
    path = export_scene(tmp_path / "room.ply", scene, **parts)
    loaded = trimesh.load(path, process=False)
    built = trimesh.util.concatenate(scene_mesh(scene, **parts).dump())
    assert loaded.vertices.shape == built.vertices.shape
    assert loaded.faces.shape == built.faces.shape
    assert np.allclose(loaded.bounds, built.bounds, atol=1e-5)
    assert loaded.visual.kind == "vertex"
    assert np.array_equal(loaded.visual.vertex_colors, built.visual.vertex_colors)
    assert (loaded.visual.vertex_colors == HUMAN_COLOUR).all(1).any()


def test_unknown_suffix_writes_nothing(tmp_path, scene):
    with pytest.raises(ValueError, match=r"room\.obj.*\.glb.*\.ply"):
        export_scene(tmp_path / "room.obj", scene)
    assert not list(tmp_path.iterdir())


def test_humans_as_joints_and_errors(scene, parts):
    joints = parts["humans"].joints().numpy()
    a = scene_mesh(scene, humans=joints, floor=False)
    b = scene_mesh(scene, humans=parts["humans"], floor=False)
    assert np.allclose(a.geometry["human_1"].vertices, b.geometry["human_1"].vertices)
    with pytest.raises(ValueError, match="humans"):
        scene_mesh(scene, humans=np.zeros((2, 14, 3)))
    with pytest.raises(ValueError, match="joints"):
        skeleton_mesh(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="placements"):
        scene_mesh(scene, placements=[object()])


def test_bones_are_a_tree_over_the_joints():
    assert BONES.shape == (len(JOINT_NAMES) - 1, 2)
    reached, frontier = {0}, [0]
    while frontier:
        j = frontier.pop()
        for a, b in BONES:
            for u, v in ((a, b), (b, a)):
                if u == j and v not in reached:
                    reached.add(v)
                    frontier.append(v)
    assert reached == set(range(len(JOINT_NAMES)))


@pytest.mark.parametrize("reverse", [False, True])
def test_floor_slab_concave(reverse):
    polygon = [(0, 0), (4, 0), (4, 2), (2, 2), (2, 3), (0, 3)]  # an L, area 10
    if reverse:
        polygon = polygon[::-1]
    slab = floor_slab(polygon, thickness=0.1)
    assert slab.is_watertight
    assert slab.volume == pytest.approx(10 * 0.1)
    assert np.allclose(slab.bounds, [[0, 0, -0.1], [4, 3, 0]])
