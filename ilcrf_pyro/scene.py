"""Scene data: rooms, furniture and small objects in one coordinate convention.

Conventions (see the model notes): right-handed, metres, **z up**, the floor at
z = 0 (up to a loader's rounding), ``yaw`` = rotation about +z measured from +x,
in radians. Every loader converts its source once, at the edge.

A :class:`SceneObject` is an oriented box: ``position`` is the box *centre*,
``size`` its extents along the object's own x, y (after rotating by ``yaw``) and
z axes. Furniture additionally carries the flat faces that matter to the model:
``support_surfaces`` (top faces other objects rest on) and ``seats`` (faces a
sitting human can use). A surface is a height plus a horizontal polygon in world
coordinates.

Scenes are immutable values: ``Scene.from_json(scene.to_json()) == scene``
exactly, and :meth:`Scene.validate` (run by every constructor path that reads
user data) rejects bad input with a ``ValueError`` naming the scene, the object
and the field.

The JSON grammar: an object ``{"id", "room_type", "extent", "furniture", "objects"}``
(:meth:`Scene.to_dict`), every number finite and within +-:data:`MAX_MAGNITUDE`,
at most :data:`MAX_JSON_BYTES` of text; text that is neither JSON nor an existing file,
JSON nested too deeply, a 400-digit number, all give one ``SceneError`` line.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import MISSING, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ilcrf_pyro.geometry import Vec2, box_footprint, polygon_area, polygon_distances
from ilcrf_pyro.io import atomic_write_text

Vec3 = tuple[float, float, float]

#: How far (metres) an object centre may lie outside the room extent before
#: :meth:`Scene.validate` rejects it; AI2-THOR wall-mounted items sit just past
#: the floor polygon.
EXTENT_TOLERANCE = 0.5
#: The largest magnitude a scene number may have (coordinates and sizes in metres, yaws
#: in radians): a room is metres to tens of metres across, and larger values only
#: overflow the geometry (an area of 1e308 m squared is inf).
MAX_MAGNITUDE = 1e4
#: The largest scene JSON (bytes of a file, characters of a string) read.
MAX_JSON_BYTES = 64 * 2 ** 20

SHAPES = ("box", "cylinder")


class SceneError(ValueError):
    """Invalid scene data; the message names the scene, the object and the field."""


def wrap_angle(angle: float) -> float:
    """Wrap an angle in radians to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Surface:
    """A horizontal face: ``height`` (z, metres) and a ``polygon`` of (x, y) vertices.

    The polygon is in world coordinates, counter-clockwise, without repeating the
    first vertex. A seat may know its front: ``facing`` is the yaw (radians, from +x)
    that a person sitting on it looks along (a chair's or sofa's front, outwards across
    a bed's edge); None where no front is known (stools, seats read from a box whose
    front is unknown). Only seats are read for it; a seat that also carries objects
    keeps its facing in ``support_surfaces``.
    """

    height: float
    polygon: tuple[Vec2, ...]
    facing: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "height", _coerce_floats([self.height], 1, "surface", "height")[0])
        object.__setattr__(self, "polygon", tuple(_coerce_floats(v, 2, "surface", "polygon")
                                                  for v in self.polygon))
        if self.facing is not None:
            object.__setattr__(self, "facing",
                               _coerce_floats([self.facing], 1, "surface", "facing")[0])

    @property
    def area(self) -> float:
        """Polygon area in m^2 (shoelace formula)."""
        return polygon_area(np.asarray(self.polygon))

    @property
    def centroid(self) -> Vec2:
        """Vertex mean (x, y) of the polygon."""
        xy = np.asarray(self.polygon).mean(axis=0)
        return (float(xy[0]), float(xy[1]))


@dataclass(frozen=True)
class SceneObject:
    """One piece of furniture or one small object, as an oriented box.

    Attributes:
        id: unique within the scene.
        category: the model's class name (e.g. ``"laptop"``, ``"dishware"``).
        position: (x, y, z) box centre, metres.
        yaw: rotation about +z from +x, radians.
        size: (sx, sy, sz) positive box extents along the object's axes.
        support: id of what the object rests on, or None (the floor / unknown).
        support_surfaces: top faces that other objects can rest on (furniture).
        seats: faces that a sitting human can use (furniture).
        shape: ``"box"`` or ``"cylinder"`` (a cylinder inscribed in the box,
            axis along z); used when no mesh is given.
        mesh: optional path to a mesh file (anything trimesh reads), in object
            coordinates: centred on the box centre, x forward, z up.
        source_type: the type name in the source data (e.g. AI2-THOR ``"Mug"``).
    """

    id: str
    category: str
    position: Vec3
    yaw: float
    size: Vec3
    support: str | None = None
    support_surfaces: tuple[Surface, ...] = ()
    seats: tuple[Surface, ...] = ()
    shape: str = "box"
    mesh: str | None = None
    source_type: str | None = None

    def __post_init__(self) -> None:
        # Coerce numeric sequences (lists, numpy arrays) to float tuples so that
        # equality, hashing and the JSON round trip are exact.
        where = f"object {self.id!r}"
        object.__setattr__(self, "position", _coerce_floats(self.position, 3, where, "position"))
        object.__setattr__(self, "size", _coerce_floats(self.size, 3, where, "size"))
        object.__setattr__(self, "yaw", _coerce_floats([self.yaw], 1, where, "yaw")[0])
        object.__setattr__(self, "support_surfaces", tuple(self.support_surfaces))
        object.__setattr__(self, "seats", tuple(self.seats))

    @property
    def bottom(self) -> float:
        """z of the bottom face."""
        return self.position[2] - 0.5 * self.size[2]

    @property
    def top(self) -> float:
        """z of the top face."""
        return self.position[2] + 0.5 * self.size[2]

    def footprint(self) -> np.ndarray:
        """The box's four (x, y) corners, counter-clockwise. Shape ``(4, 2)``."""
        return box_footprint(self.position[:2], self.size[:2], self.yaw)

    def to_trimesh(self):
        """World-placed ``trimesh.Trimesh``: the mesh file if given (OBJ, GLB or PLY, read
        by :func:`ilcrf_pyro.pointcloud.read_mesh`: a GLB is y-up), else the primitive.

        Raises:
            SceneError: the mesh file is missing, of another type or holds no mesh (naming
                the object and the file).
        """
        import trimesh

        if self.mesh is not None:
            from ilcrf_pyro.pointcloud import read_mesh

            try:
                mesh = read_mesh(self.mesh)
            except (ValueError, OSError) as error:
                raise SceneError(f"object {self.id!r}: field 'mesh' {self.mesh!r}: "
                                 f"{error}") from None
        elif self.shape == "cylinder":
            radius = 0.5 * min(self.size[0], self.size[1])
            mesh = trimesh.creation.cylinder(radius=radius, height=self.size[2], sections=24)
            mesh.apply_scale([self.size[0] / (2 * radius), self.size[1] / (2 * radius), 1.0])
        else:
            mesh = trimesh.creation.box(extents=self.size)
        transform = trimesh.transformations.rotation_matrix(self.yaw, [0.0, 0.0, 1.0])
        transform[:3, 3] = self.position
        mesh.apply_transform(transform)
        return mesh


@dataclass(frozen=True)
class Scene:
    """A room: its floor ``extent`` polygon, its ``furniture`` and its small ``objects``.

    ``extent`` is the floor polygon, (x, y) vertices counter-clockwise (a box is
    four vertices). Ids are unique over furniture and objects together.
    """

    id: str
    room_type: str
    extent: tuple[Vec2, ...]
    furniture: tuple[SceneObject, ...] = ()
    objects: tuple[SceneObject, ...] = ()

    def __post_init__(self) -> None:
        where = f"scene {self.id!r}"
        object.__setattr__(self, "extent", tuple(_coerce_floats(v, 2, where, "extent")
                                                 for v in self.extent))
        object.__setattr__(self, "furniture", tuple(self.furniture))
        object.__setattr__(self, "objects", tuple(self.objects))

    # -- access ------------------------------------------------------------------
    @property
    def all_objects(self) -> tuple[SceneObject, ...]:
        """Furniture followed by small objects."""
        return self.furniture + self.objects

    def get(self, object_id: str) -> SceneObject:
        """The furniture piece or object with this id (``KeyError`` if absent)."""
        for obj in self.all_objects:
            if obj.id == object_id:
                return obj
        raise KeyError(f"scene {self.id!r} has no object {object_id!r}")

    @property
    def categories(self) -> list[str]:
        """Sorted distinct categories of the small objects."""
        return sorted({obj.category for obj in self.objects})

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the floor extent."""
        xy = np.asarray(self.extent)
        return (float(xy[:, 0].min()), float(xy[:, 1].min()),
                float(xy[:, 0].max()), float(xy[:, 1].max()))

    def without_objects(self, categories: set[str] | None = None) -> Scene:
        """A copy without the small objects of ``categories`` (all of them if None).

        Objects that rested on a removed object get ``support=None``.
        """
        keep = [o for o in self.objects if categories is not None and o.category not in categories]
        kept_ids = {o.id for o in self.furniture} | {o.id for o in keep}
        keep = [o if o.support is None or o.support in kept_ids else replace(o, support=None)
                for o in keep]
        return replace(self, objects=tuple(keep))

    # -- serialisation -----------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-compatible dict (tuples become lists)."""
        return _to_plain(self)

    def to_json(self, indent: int | None = None) -> str:
        """JSON text; ``Scene.from_json`` reads it back to an equal scene."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the JSON atomically (temp file in the same folder, then rename)."""
        return atomic_write_text(path, self.to_json(indent=1))

    @classmethod
    def from_dict(cls, data: Any, *, validate: bool = True) -> Scene:
        """Build a scene from a parsed JSON dict, checking every field's type."""
        scene = _parse_scene(data)
        if validate:
            scene.validate()
        return scene

    @classmethod
    def from_json(cls, text_or_path: str | os.PathLike, *, validate: bool = True) -> Scene:
        """Parse JSON text, or read a ``.json`` file, then validate.

        A string that does not start with ``{`` (after whitespace) is taken as a path.
        """
        if isinstance(text_or_path, os.PathLike) or not str(text_or_path).lstrip().startswith("{"):
            path = Path(text_or_path)
            try:
                found = path.is_file()
            except (OSError, ValueError):  # a name too long for the system, a NUL byte
                found = False
            if not found:
                if not isinstance(text_or_path, os.PathLike) and (
                        "\n" in str(text_or_path) or len(str(text_or_path)) > 1024):
                    raise SceneError(f"scene: neither JSON text (it does not start with "
                                     f"'{{') nor an existing file: {_short(str(text_or_path))}")
                raise FileNotFoundError(f"scene file not found: {_short(str(path), 200)}")
            if path.stat().st_size > MAX_JSON_BYTES:
                raise SceneError(f"{path}: {path.stat().st_size:,} bytes, over the limit of "
                                 f"{MAX_JSON_BYTES:,} for a scene file")
            text, where = path.read_text(encoding="utf-8"), str(path)
        else:
            text, where = str(text_or_path), "<json text>"
            if len(text) > MAX_JSON_BYTES:
                raise SceneError(f"{where}: {len(text):,} characters, over the limit of "
                                 f"{MAX_JSON_BYTES:,} for a scene")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise SceneError(f"{where}: malformed JSON at line {err.lineno} column {err.colno}: "
                             f"{err.msg}") from None
        except RecursionError:
            raise SceneError(f"{where}: JSON nested too deeply for a scene") from None
        return cls.from_dict(data, validate=validate)

    # -- validation --------------------------------------------------------------
    def validate(self, extent_tolerance: float = EXTENT_TOLERANCE) -> Scene:
        """Check values (types are checked on parsing); return ``self`` or raise ``SceneError``.

        Rejects: empty ids or categories, non-finite numbers, non-positive sizes,
        an extent with fewer than 3 vertices or zero area, duplicate ids, a
        support id that does not exist (or is the object itself), an unknown
        shape, degenerate surfaces, and an object centre outside the extent by
        more than ``extent_tolerance`` metres.
        """
        if not self.id:
            raise SceneError("scene with empty field 'id'")
        where = f"scene {self.id!r}"
        if not self.room_type:
            raise SceneError(f"{where}: empty field 'room_type'")
        extent = np.asarray(self.extent, dtype=float)
        if extent.ndim != 2 or extent.shape[0] < 3 or extent.shape[1] != 2:
            raise SceneError(f"{where}: field 'extent' needs at least 3 (x, y) vertices")
        if not np.isfinite(extent).all():
            raise SceneError(f"{where}: field 'extent' has non-finite vertices")
        if polygon_area(extent) <= 0.0:
            raise SceneError(f"{where}: field 'extent' has zero area")
        ids = [o.id for o in self.all_objects]
        seen: set[str] = set()
        for obj in self.all_objects:
            if obj.id in seen:
                raise SceneError(f"{where}: duplicate object id {obj.id!r}")
            seen.add(obj.id)
            _validate_object(obj, where)
        known = set(ids)
        centres = np.array([o.position[:2] for o in self.all_objects]).reshape(-1, 2)
        for obj, outside in zip(self.all_objects, polygon_distances(extent, centres), strict=True):
            if obj.support is not None and (obj.support not in known or obj.support == obj.id):
                raise SceneError(f"{where}: object {obj.id!r} field 'support' refers to "
                                 f"unknown object {obj.support!r}")
            if outside > extent_tolerance:
                raise SceneError(f"{where}: object {obj.id!r} field 'position' "
                                 f"{list(obj.position)} lies {outside:.2f} m outside the room "
                                 f"extent (tolerance {extent_tolerance} m)")
        return self


# -- value checks ----------------------------------------------------------------------
def _validate_object(obj: SceneObject, where: str) -> None:
    if not obj.id:
        raise SceneError(f"{where}: an object of category {obj.category!r} has empty field 'id'")
    here = f"{where}: object {obj.id!r}"
    if not obj.category.strip():
        raise SceneError(f"{here}: empty field 'category'")
    for name in ("position", "size"):
        value = getattr(obj, name)
        if not all(math.isfinite(v) for v in value):
            raise SceneError(f"{here}: field {name!r} has non-finite value {list(value)}")
    if not math.isfinite(obj.yaw):
        raise SceneError(f"{here}: field 'yaw' has non-finite value {obj.yaw}")
    if min(obj.size) <= 0.0:
        raise SceneError(f"{here}: field 'size' must be positive, got {list(obj.size)}")
    if obj.shape not in SHAPES:
        raise SceneError(f"{here}: field 'shape' is {obj.shape!r}, expected one of {SHAPES}")
    for name in ("support_surfaces", "seats"):
        for k, surface in enumerate(getattr(obj, name)):
            poly = np.asarray(surface.polygon, dtype=float)
            facing = 0.0 if surface.facing is None else surface.facing
            if (not math.isfinite(surface.height) or not np.isfinite(poly).all()
                    or not math.isfinite(facing)):
                raise SceneError(f"{here}: field '{name}[{k}]' has non-finite values")
            if poly.shape[0] < 3 or polygon_area(poly) <= 0.0:
                raise SceneError(f"{here}: field '{name}[{k}]' polygon needs 3+ vertices "
                                 "and a positive area")


def _coerce_floats(values: Any, length: int, where: str, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        out = ()
    if len(out) != length:
        raise SceneError(f"{where}: field {name!r} must be {length} numbers, got {values!r}")
    return out


# -- parsing (types) -------------------------------------------------------------------
def _to_plain(value: Any) -> Any:
    if hasattr(value, "__dataclass_fields__"):
        return {f.name: _to_plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (tuple, list)):
        return [_to_plain(v) for v in value]
    return value


def _fail(where: str, name: str, message: str) -> SceneError:
    return SceneError(f"{where}: field {name!r} {message}")


def _check_keys(data: Any, cls: type, where: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise SceneError(f"{where}: expected a JSON object, got {type(data).__name__}")
    names = {f.name for f in fields(cls)}
    required = {f.name for f in fields(cls) if _is_required(f)}
    missing = sorted(required - set(data))
    if missing:
        raise SceneError(f"{where}: missing field {missing[0]!r}")
    unknown = sorted(set(data) - names)
    if unknown:
        raise SceneError(f"{where}: unknown field {unknown[0]!r} (known: {sorted(names)})")
    return data


def _is_required(f) -> bool:
    return f.default is MISSING and f.default_factory is MISSING


def _number(value: Any, where: str, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(where, name, f"must be a number, got {_short(value)}")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number) or abs(number) > MAX_MAGNITUDE:
        raise _fail(where, name, f"must be a finite number within +-{MAX_MAGNITUDE:g} "
                                 f"(metres, radians), got {_short(value)}")
    return number


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (a 400-digit number stays readable)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _string(value: Any, where: str, name: str, optional: bool = False) -> str | None:
    if value is None and optional:
        return None
    if not isinstance(value, str):
        raise _fail(where, name, f"must be a string, got {value!r}")
    return value


def _vector(value: Any, length: int, where: str, name: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != length:
        raise _fail(where, name, f"must be a list of {length} numbers, got {value!r}")
    return tuple(_number(v, where, name) for v in value)


def _polygon(value: Any, where: str, name: str) -> tuple[Vec2, ...]:
    if not isinstance(value, list):
        raise _fail(where, name, f"must be a list of [x, y] vertices, got {value!r}")
    return tuple(_vector(v, 2, where, name) for v in value)


def _list(value: Any, where: str, name: str) -> list:
    if not isinstance(value, list):
        raise _fail(where, name, f"must be a list, got {type(value).__name__}")
    return value


def _parse_surface(data: Any, where: str) -> Surface:
    data = _check_keys(data, Surface, where)
    facing = data.get("facing")
    return Surface(height=_number(data["height"], where, "height"),
                   polygon=_polygon(data["polygon"], where, "polygon"),
                   facing=None if facing is None else _number(facing, where, "facing"))


def _parse_object(data: Any, where: str, index: int, group: str) -> SceneObject:
    label = data.get("id") if isinstance(data, dict) else None
    here = f"{where}: object {label!r}" if isinstance(label, str) else f"{where}: {group}[{index}]"
    data = _check_keys(data, SceneObject, here)
    surfaces = {
        name: tuple(_parse_surface(s, f"{here} {name}[{k}]")
                    for k, s in enumerate(_list(data.get(name, []), here, name)))
        for name in ("support_surfaces", "seats")
    }
    return SceneObject(
        id=_string(data["id"], here, "id"),
        category=_string(data["category"], here, "category"),
        position=_vector(data["position"], 3, here, "position"),
        yaw=_number(data["yaw"], here, "yaw"),
        size=_vector(data["size"], 3, here, "size"),
        support=_string(data.get("support"), here, "support", optional=True),
        shape=_string(data.get("shape", "box"), here, "shape"),
        mesh=_string(data.get("mesh"), here, "mesh", optional=True),
        source_type=_string(data.get("source_type"), here, "source_type", optional=True),
        **surfaces,
    )


def _parse_scene(data: Any) -> Scene:
    label = data.get("id") if isinstance(data, dict) else None
    where = f"scene {label!r}" if isinstance(label, str) else "scene"
    data = _check_keys(data, Scene, where)
    groups = {
        name: tuple(_parse_object(o, where, k, name)
                    for k, o in enumerate(_list(data.get(name, []), where, name)))
        for name in ("furniture", "objects")
    }
    return Scene(id=_string(data["id"], where, "id"),
                 room_type=_string(data["room_type"], where, "room_type"),
                 extent=_polygon(data["extent"], where, "extent"),
                 **groups)


__all__ = [
    "EXTENT_TOLERANCE",
    "Scene",
    "SceneError",
    "SceneObject",
    "Surface",
    "wrap_angle",
]
