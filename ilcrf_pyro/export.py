"""3D export of a scene with its imagined humans and arranged objects (GLB, PLY).

:func:`scene_mesh` builds a ``trimesh.Scene``: every furniture piece and small object
as its mesh (:meth:`~ilcrf_pyro.scene.SceneObject.to_trimesh`), coloured by category
(:func:`ilcrf_pyro.plots.category_colour`, the colours of the 2D figures), the floor
polygon as a thin grey slab whose top is z = 0, each human as a skeleton (a cylinder per
bone, a sphere per joint) and each arranged object as a box of its size in a highlight
colour. :func:`export_scene` writes it as ``.glb`` (one node per part, named by the
object id / ``human_<k>`` / ``placed_<k>_<category>`` / ``floor``) or ``.ply`` (one
concatenated mesh with per-vertex colours), atomically. Every part carries per-vertex
RGBA colours, so any viewer (Blender, MeshLab, three.js, Windows 3D Viewer) shows them.

Up axis: glTF is y-up by its specification, so the GLB's root carries the rotation
:data:`~ilcrf_pyro.geometry.Z_UP_TO_Y_UP` (scene (x, y, z) -> glTF (x, z, -y)) and a
viewer shows the room upright; PLY has no axis convention and keeps the scene's z-up
coordinates (Blender and MeshLab import it z-up).

Humans can be given as a :class:`~ilcrf_pyro.humans.HumanCandidates` (e.g.
``candidates.subset(result.sampled_humans["candidate"])`` after
:func:`~ilcrf_pyro.arrangement.algorithm.arrange`, or ``candidates.subset(state.h[z])``
of a Gibbs state) or directly as world joints ``(n, 15, 3)``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from ilcrf_pyro.geometry import Z_UP_TO_Y_UP
from ilcrf_pyro.humans import BONE_NAMES, BONES, JOINT_NAMES, HumanCandidates
from ilcrf_pyro.io import atomic_output
from ilcrf_pyro.scene import Scene

#: File suffixes :func:`export_scene` writes.
SUFFIXES = (".glb", ".ply")


#: RGBA (0-255) of the humans, the arranged objects and the floor.
HUMAN_COLOUR = (40, 110, 230, 255)
PLACEMENT_COLOUR = (255, 40, 200, 255)
FLOOR_COLOUR = (200, 200, 195, 255)
#: Floor slab thickness, bone radius and joint radius (metres).
FLOOR_THICKNESS = 0.02
BONE_RADIUS = 0.025
JOINT_RADIUS = 0.04


def scene_mesh(scene: Scene, *, humans=None, placements=None, floor: bool = True):
    """The scene as a ``trimesh.Scene`` (module docstring).

    Args:
        scene: the room.
        humans: None, a :class:`~ilcrf_pyro.humans.HumanCandidates` (every candidate in
            it is drawn) or world joints ``(n, 15, 3)`` (tensor or array).
        placements: None, an :class:`~ilcrf_pyro.arrangement.algorithm.ArrangementResult`
            or a sequence of :class:`~ilcrf_pyro.arrangement.algorithm.ArrangedObject`
            (anything with ``category``, ``position``, ``yaw``, ``size``).
        floor: add the floor polygon as a slab of :data:`FLOOR_THICKNESS` below z = 0.

    Returns:
        a ``trimesh.Scene`` whose geometries are named ``floor``, the object ids,
        ``human_<k>`` and ``placed_<k>_<category>``; all carry vertex colours.
    """
    import trimesh

    out = trimesh.Scene()

    def add(mesh, name: str, colour) -> None:
        rgba = np.tile(np.asarray(colour, dtype=np.uint8), (len(mesh.vertices), 1))
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=rgba)
        out.add_geometry(mesh, geom_name=name, node_name=name)

    if floor:
        add(floor_slab(scene.extent), "floor", FLOOR_COLOUR)
    for obj in scene.all_objects:
        add(obj.to_trimesh(), obj.id, _category_rgba(obj.category))
    for k, joints in enumerate(_human_joints(humans)):
        add(skeleton_mesh(joints), f"human_{k}", HUMAN_COLOUR)
    for k, placed in enumerate(_placed_objects(placements)):
        box = trimesh.creation.box(extents=np.asarray(placed.size, dtype=float))
        transform = trimesh.transformations.rotation_matrix(float(placed.yaw), [0.0, 0.0, 1.0])
        transform[:3, 3] = np.asarray(placed.position, dtype=float)
        box.apply_transform(transform)
        add(box, f"placed_{k}_{placed.category}", PLACEMENT_COLOUR)
    return out


def export_scene(path: str | os.PathLike, scene: Scene, *, humans=None, placements=None,
                 floor: bool = True) -> Path:
    """Write :func:`scene_mesh` to ``path`` (``.glb`` or ``.ply`` by suffix), atomically.

    GLB keeps one node per part under a root turned y-up; PLY
    holds one concatenated mesh in the scene's z-up coordinates with per-vertex RGBA
    colours (binary little-endian). Returns the path; ``ValueError`` for another suffix
    (checked before anything is built or written).
    """
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"export_scene: cannot write {str(path)!r}: the suffix must be one "
                         f"of {SUFFIXES}")
    mesh_scene = scene_mesh(scene, humans=humans, placements=placements, floor=floor)
    if suffix == ".glb":
        mesh_scene.apply_transform(Z_UP_TO_Y_UP)
        data = mesh_scene.export(file_type="glb")
    else:
        if not mesh_scene.geometry:
            raise ValueError(f"export_scene: nothing to write to {str(path)!r} (empty scene "
                             "and floor=False)")
        merged = trimesh.util.concatenate(mesh_scene.dump())
        data = merged.export(file_type="ply", encoding="binary")
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)
    return path


# ------------------------------------------------------------------------------ parts
def skeleton_mesh(joints, *, bone_radius: float = BONE_RADIUS,
                  joint_radius: float = JOINT_RADIUS):
    """One human ``(15, 3)`` world joints as a ``trimesh.Trimesh``: bones and joints."""
    import trimesh

    joints = np.asarray(joints, dtype=float)
    if joints.shape != (len(JOINT_NAMES), 3) or not np.isfinite(joints).all():
        raise ValueError(f"skeleton_mesh: joints must be finite ({len(JOINT_NAMES)}, 3), got "
                         f"shape {joints.shape}")
    parts = []
    for a, b in BONES:
        if np.linalg.norm(joints[b] - joints[a]) > 1e-9:
            parts.append(trimesh.creation.cylinder(radius=bone_radius, sections=8,
                                                   segment=np.stack([joints[a], joints[b]])))
    for point in joints:
        sphere = trimesh.creation.icosphere(subdivisions=1, radius=joint_radius)
        sphere.apply_translation(point)
        parts.append(sphere)
    return trimesh.util.concatenate(parts)


def floor_slab(extent: Sequence[Sequence[float]], thickness: float = FLOOR_THICKNESS):
    """The floor polygon (any simple polygon) as a closed slab from -``thickness`` to 0."""
    import trimesh

    polygon = np.asarray(extent, dtype=float)
    n = len(polygon)
    signed = 0.5 * np.sum(polygon[:, 0] * np.roll(polygon[:, 1], -1)
                          - np.roll(polygon[:, 0], -1) * polygon[:, 1])
    if signed < 0:  # make it counter-clockwise so that the top faces point up
        polygon = polygon[::-1]
    cap = _ear_clip(polygon)  # (n - 2, 3) counter-clockwise triangles
    vertices = np.concatenate([np.column_stack([polygon, np.zeros(n)]),
                               np.column_stack([polygon, np.full(n, -thickness)])])
    sides = []
    for i in range(n):
        j = (i + 1) % n
        sides += [[i, n + i, n + j], [i, n + j, j]]
    faces = np.concatenate([cap, cap[:, ::-1] + n, np.array(sides)])
    return trimesh.Trimesh(vertices, faces, process=False)


def _ear_clip(polygon: np.ndarray) -> np.ndarray:
    """Triangles ``(n - 2, 3)`` of a simple counter-clockwise polygon (ear clipping)."""
    remaining = list(range(len(polygon)))
    triangles = []

    def cross(o, a, b) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    while len(remaining) > 3:
        m = len(remaining)
        for k in range(m):
            i, j, q = remaining[k - 1], remaining[k], remaining[(k + 1) % m]
            a, b, c = polygon[i], polygon[j], polygon[q]
            if cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate corner
            others = [polygon[v] for v in remaining if v not in (i, j, q)]
            if any(cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0
                   for p in others):
                continue
            triangles.append([i, j, q])
            del remaining[k]
            break
        else:  # no ear (numerically degenerate polygon): fan the rest
            triangles += [[remaining[0], remaining[k], remaining[k + 1]]
                          for k in range(1, len(remaining) - 1)]
            remaining = remaining[:3]
            break
    if len(remaining) == 3:
        triangles.append(remaining)
    return np.array(triangles, dtype=np.int64)[: len(polygon) - 2]


def _category_rgba(category: str) -> np.ndarray:
    from ilcrf_pyro.plots import category_colour

    return np.round(np.asarray(category_colour(category)) * 255).astype(np.uint8)


def _human_joints(humans) -> np.ndarray:
    if humans is None:
        return np.zeros((0, len(JOINT_NAMES), 3))
    if isinstance(humans, HumanCandidates):
        humans = humans.joints()
    if isinstance(humans, torch.Tensor):
        humans = humans.detach().cpu().numpy()
    joints = np.asarray(humans, dtype=float)
    if joints.ndim == 2:
        joints = joints[None]
    if joints.ndim != 3 or joints.shape[1:] != (len(JOINT_NAMES), 3):
        raise ValueError(f"humans: expected HumanCandidates or joints (n, {len(JOINT_NAMES)}, "
                         f"3), got shape {joints.shape}")
    return joints


def _placed_objects(placements) -> list:
    if placements is None:
        return []
    placed = list(getattr(placements, "placements", placements))
    for k, item in enumerate(placed):
        missing = [name for name in ("category", "position", "yaw", "size")
                   if not hasattr(item, name)]
        if missing:
            raise ValueError(f"placements[{k}] lacks {missing}: pass an ArrangementResult or "
                             "ArrangedObject items")
    return placed


__all__ = [
    "BONES",
    "BONE_NAMES",
    "SUFFIXES",
    "export_scene",
    "floor_slab",
    "scene_mesh",
    "skeleton_mesh",
]
