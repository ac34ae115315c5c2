"""Candidate placements y of a small object on support surfaces (arrangement, Eq. 17).

The y-update of the arrangement task is a categorical draw over a finite set of
candidate placements (the notes' Gibbs updates). This module builds that set.

Choices (documented here, once):

* :class:`SupportModel` learns, per small-object category, the *support types* it
  rests on in the training scenes: the category of its ``support`` furniture, or
  ``"floor"`` when ``support`` is None and the object's bottom is within
  ``floor_tolerance`` (3 cm) of z = 0. Objects resting on another small object, and
  objects with no support that float above the floor (wall-mounted items in
  AI2-THOR), are not counted. It also keeps the median box size per category, the
  size a candidate footprint is tested with.
* :func:`placement_candidates` puts a regular grid (``grid_step``, centred on the
  polygon's bounding box, world axes) on every support surface of every piece of
  furniture whose category the object's category uses, or on the floor extent for
  floor objects, times ``num_yaws`` yaws evenly spaced from the support's yaw (the
  room's x axis for the floor), so that a box aligned with its desk is a candidate.
  A placement is kept when its four footprint corners lie in the polygon (exact for
  the convex surfaces the loaders produce); on a surface where no footprint fits,
  the placements whose centre lies in it are kept instead. A box centre sits at the
  surface height plus half the object height.
* Collisions: a placement is dropped when its box overlaps (separating-axis test on
  the footprints, strictly more than ``1 mm``, and overlapping height intervals) a
  small object already in the scene (except ``exclude``) or, for floor placements,
  a piece of furniture. Boxes that merely touch are not collisions. Shelf boards
  are not tested against the board above.

Everything is vectorised over candidates (loops run over surfaces and
obstacle groups only) and deterministic: there is no randomness.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ilcrf_pyro.geometry import footprints, polygon_distances, rectangles_overlap
from ilcrf_pyro.inference.problem import PairLogPotential, Placements
from ilcrf_pyro.scene import Scene, SceneObject, wrap_angle

FLOOR = "floor"

#: Overlap (metres) below which two boxes count as touching, not colliding.
COLLISION_TOLERANCE = 1e-3


class SupportModel:
    """Which support types each small-object category rests on, learned from scenes.

    Args:
        floor_tolerance: an unsupported object whose bottom is within this many metres
            of z = 0 rests on the floor.

    Learned attributes:
        support_counts_: ``{category: Counter({support_category: count})}``.
        support_types_: ``{category: {support_category: probability}}``.
        size_: ``{category: (3,) array}``, median box size (sx, sy, sz).
        categories_: sorted known categories.
    """

    def __init__(self, floor_tolerance: float = 0.03):
        self.floor_tolerance = floor_tolerance

    def fit(self, train_scenes: Iterable[Scene]) -> SupportModel:
        """Count the support type of every small object of ``train_scenes``; return self."""
        counts: dict[str, Counter] = {}
        sizes: dict[str, list] = {}
        for scene in train_scenes:
            furniture = {f.id: f.category for f in scene.furniture}
            for obj in scene.objects:
                support = self._support_type(obj, furniture)
                if support is not None:
                    counts.setdefault(obj.category, Counter())[support] += 1
                    sizes.setdefault(obj.category, []).append(obj.size)
        if not counts:
            raise ValueError("SupportModel.fit: no small object with a known support in the "
                             "training scenes")
        return self._learned(counts, {cat: np.median(np.asarray(s), axis=0)
                                      for cat, s in sizes.items()})

    def _learned(self, counts: dict[str, Counter], size: dict[str, np.ndarray]) -> SupportModel:
        """Set the learned attributes from the counts and the median sizes; return self."""
        self.support_counts_ = counts
        self.support_types_ = {
            cat: {sup: n / sum(c.values()) for sup, n in sorted(c.items())}
            for cat, c in counts.items()}
        self.size_ = size
        self.categories_ = sorted(counts)
        return self

    def to_dict(self) -> dict:
        """The fitted model as plain dicts and lists (loadable with ``weights_only=True``)."""
        return {"floor_tolerance": self.floor_tolerance,
                "counts": {cat: dict(c) for cat, c in self.support_counts_.items()},
                "size": {cat: [float(v) for v in s] for cat, s in self.size_.items()}}

    @classmethod
    def from_dict(cls, data: dict) -> SupportModel:
        """The model that :meth:`to_dict` described."""
        return cls(data["floor_tolerance"])._learned(
            {cat: Counter(c) for cat, c in data["counts"].items()},
            {cat: np.asarray(s, dtype=float) for cat, s in data["size"].items()})

    def _support_type(self, obj: SceneObject, furniture: dict[str, str]) -> str | None:
        if obj.support is None:
            return FLOOR if abs(obj.bottom) <= self.floor_tolerance else None
        return furniture.get(obj.support)

    def support_types(self, category: str) -> dict[str, float]:
        """``{support_category: probability}`` of ``category``; ``ValueError`` if unknown."""
        self._check(category)
        return self.support_types_[category]

    def size(self, category: str) -> np.ndarray:
        """Median ``(3,)`` box size of ``category``; ``ValueError`` if unknown."""
        self._check(category)
        return self.size_[category]

    def log_prior(self, category: str, candidates: PlacementCandidates) -> np.ndarray:
        """psi_o of Eq. 17: ``(P,)`` log prior of each candidate placement of ``category``.

        The learned support-type probabilities, renormalised over the types the room has
        candidates on, each spread evenly over that type's candidates:
        log p(type) - log(number of candidates of the type). Without it a placement is
        uniform over candidates, so a big surface (a bed) outweighs the small one the
        category usually rests on (a desk) by its area.
        """
        types = self.support_types(category)
        kinds = candidates.support_category
        present = sorted(set(kinds.tolist()))
        total = sum(types[kind] for kind in present)
        out = np.empty(len(candidates))
        for kind in present:
            mask = kinds == kind
            out[mask] = math.log(types[kind] / total) - math.log(int(mask.sum()))
        return out

    def _check(self, category: str) -> None:
        if not hasattr(self, "support_types_"):
            raise ValueError("SupportModel is not fitted; call fit(train_scenes) first")
        if category not in self.support_types_:
            raise ValueError(f"unknown object category {category!r}; the support model knows "
                             f"{self.categories_}")


@dataclass(frozen=True, eq=False)
class PlacementCandidates:
    """Candidate placements of one object.

    Attributes:
        position: ``(P, 3)`` box centres (z = surface height + half the object height).
        yaw: ``(P,)`` yaws in [-pi, pi).
        support_index: ``(P,)`` index into ``support_ids`` / ``support_categories``,
            one entry per support surface used (a shelf appears once per board).
        support_ids: furniture id of each surface's piece (None for the floor).
        support_categories: category of each surface's piece (``"floor"`` for the floor).
    """

    position: np.ndarray
    yaw: np.ndarray
    support_index: np.ndarray
    support_ids: tuple[str | None, ...]
    support_categories: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.yaw.shape[0])

    @property
    def support_category(self) -> np.ndarray:
        """``(P,)`` support category of each candidate."""
        return np.asarray(self.support_categories, dtype=object)[self.support_index]


def placement_candidates(scene: Scene, category: str, support_model: SupportModel, *,
                         grid_step: float = 0.1, num_yaws: int = 8,
                         size: Sequence[float] | None = None, exclude: Iterable[str] = (),
                         min_probability: float = 0.0) -> PlacementCandidates:
    """Collision-free placements of a ``category`` object on its support types in ``scene``.

    Args:
        scene: the room; its small objects (minus ``exclude`` ids) are obstacles.
        category: the object's category (known to ``support_model``).
        support_model: a fitted :class:`SupportModel`.
        grid_step: grid spacing on each surface, metres (> 0).
        num_yaws: yaws per grid point (>= 1).
        size: ``(3,)`` box size; default the model's median size for the category.
        exclude: ids of small objects that are not obstacles (e.g. the one being placed).
        min_probability: support types of lower learned probability are not used
            (e.g. 0.05 drops the rare floor-standing laptops of AI2-THOR).

    Raises ``ValueError`` for an unknown category, bad settings, or a scene with no
    support surface of the category's support types (or no free placement on them).
    """
    types = {sup: p for sup, p in support_model.support_types(category).items()
             if p >= min_probability}
    if not (grid_step > 0 and math.isfinite(grid_step)):
        raise ValueError(f"grid_step must be a finite number > 0, got {grid_step!r}")
    if not (isinstance(num_yaws, int) and num_yaws >= 1):
        raise ValueError(f"num_yaws must be an integer >= 1, got {num_yaws!r}")
    size = np.asarray(support_model.size(category) if size is None else size, dtype=float)
    exclude = set(exclude)
    obstacles = _Boxes.of([o for o in scene.objects if o.id not in exclude])
    furniture = _Boxes.of(scene.furniture)
    parts, ids, cats = [], [], []
    for support_id, support_cat, height, polygon, base_yaw in _surfaces(scene, types):
        position, yaw = _surface_grid(polygon, height, base_yaw, size, grid_step, num_yaws)
        blocked = obstacles.collide(position, yaw, size)
        if support_id is None:
            blocked |= furniture.collide(position, yaw, size)
        parts.append((position[~blocked], yaw[~blocked], len(ids)))
        ids.append(support_id)
        cats.append(support_cat)
    total = sum(len(yaw) for _, yaw, _ in parts)
    if total == 0:
        what = "no free placement on" if parts else "no"
        raise ValueError(f"scene {scene.id!r}: {what} support surface for category "
                         f"{category!r} (support types {sorted(types)})")
    return PlacementCandidates(
        position=np.concatenate([p for p, _, _ in parts]),
        yaw=np.concatenate([y for _, y, _ in parts]),
        support_index=np.concatenate([np.full(len(y), k) for _, y, k in parts]),
        support_ids=tuple(ids), support_categories=tuple(cats))


def to_placements(candidate_lists: Sequence[PlacementCandidates | None], movable, *,
                  pair_log_potential: PairLogPotential | None = None,
                  log_priors: Sequence[np.ndarray | None] | None = None,
                  dtype: torch.dtype = torch.float64,
                  device: torch.device | str | None = None) -> Placements:
    """Pad per-object candidate sets into :class:`~ilcrf_pyro.inference.problem.Placements`
    on ``device`` (default CPU).

    Args:
        candidate_lists: length N, the candidates of each object (None: none, fixed).
        movable: ``(N,)`` bool, the objects whose placement is sampled.
        pair_log_potential: the psi_oo closure passed through to ``Placements``.
        log_priors: optional, length N, each ``(P_i,)`` psi_o of the candidates
            (:meth:`SupportModel.log_prior`) or None (uniform).

    Returns ``Placements`` with ``position (N, P_max, 3)``, ``yaw (N, P_max)`` and
    ``valid (N, P_max)``; padding entries are zeros and not valid.
    """
    n = len(candidate_lists)
    p_max = max([1, *(len(c) for c in candidate_lists if c is not None)])
    position = torch.zeros(n, p_max, 3, dtype=dtype)
    yaw = torch.zeros(n, p_max, dtype=dtype)
    valid = torch.zeros(n, p_max, dtype=torch.bool)
    for i, cands in enumerate(candidate_lists):
        if cands is not None:
            p = len(cands)
            position[i, :p] = torch.as_tensor(cands.position, dtype=dtype)
            yaw[i, :p] = torch.as_tensor(cands.yaw, dtype=dtype)
            valid[i, :p] = True
    movable = torch.as_tensor(movable, dtype=torch.bool).reshape(n)
    log_prior = None
    if log_priors is not None and any(v is not None for v in log_priors):
        log_prior = torch.zeros(n, p_max, dtype=dtype)
        for i, values in enumerate(log_priors):
            if values is not None:
                log_prior[i, :len(values)] = torch.as_tensor(values, dtype=dtype)
    return Placements(position.to(device), yaw.to(device), valid.to(device),
                      movable.to(device), pair_log_potential,
                      None if log_prior is None else log_prior.to(device))


# ------------------------------------------------------------------------------ helpers
def _surfaces(scene: Scene, types: dict[str, float]):
    """``(support_id, category, height, polygon (V, 2), yaw)`` of every usable surface."""
    if FLOOR in types:
        yield None, FLOOR, 0.0, np.asarray(scene.extent), 0.0
    for piece in scene.furniture:
        if piece.category in types:
            for surface in piece.support_surfaces:
                yield (piece.id, piece.category, surface.height, np.asarray(surface.polygon),
                       piece.yaw)


def _grid_axis(low: float, high: float, step: float) -> np.ndarray:
    count = math.floor((high - low) / step + 1e-9)
    return low + 0.5 * (high - low - count * step) + step * np.arange(count + 1)


def _surface_grid(polygon: np.ndarray, height: float, base_yaw: float, size: np.ndarray,
                  step: float, num_yaws: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid x yaws on one polygon: ``(Q, 3)`` centres and ``(Q,)`` yaws (module docstring)."""
    xs = _grid_axis(polygon[:, 0].min(), polygon[:, 0].max(), step)
    ys = _grid_axis(polygon[:, 1].min(), polygon[:, 1].max(), step)
    xy = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    yaws = np.array([wrap_angle(base_yaw + 2 * math.pi * k / num_yaws) for k in range(num_yaws)])
    xy, yaw = np.repeat(xy, num_yaws, axis=0), np.tile(yaws, len(xy))
    corners = footprints(xy, size[:2], yaw)  # (Q, 4, 2)
    inside = polygon_distances(polygon, corners.reshape(-1, 2)).reshape(-1, 4) <= 1e-9
    keep = inside.all(1)
    if not keep.any():
        keep = polygon_distances(polygon, xy) <= 1e-9
    z = np.full(int(keep.sum()), height + 0.5 * size[2])
    return np.column_stack([xy[keep], z]), yaw[keep]


@dataclass(frozen=True)
class _Boxes:
    """Obstacle boxes: ``corners (M, 4, 2)``, ``bottom (M,)``, ``top (M,)``."""

    corners: np.ndarray
    bottom: np.ndarray
    top: np.ndarray

    @classmethod
    def of(cls, objects: Sequence[SceneObject]) -> _Boxes:
        corners = np.array([o.footprint() for o in objects]).reshape(-1, 4, 2)
        return cls(corners, np.array([o.bottom for o in objects]),
                   np.array([o.top for o in objects]))

    def collide(self, position: np.ndarray, yaw: np.ndarray, size: np.ndarray) -> np.ndarray:
        """``(Q,)`` bool: which candidate boxes overlap any obstacle box."""
        hit = np.zeros(len(yaw), dtype=bool)
        if len(self.bottom) == 0 or len(yaw) == 0:
            return hit
        low, high = position[:, 2] - 0.5 * size[2], position[:, 2] + 0.5 * size[2]
        vertical = ((low[:, None] < self.top[None] - COLLISION_TOLERANCE)
                    & (self.bottom[None] < high[:, None] - COLLISION_TOLERANCE))
        centres = self.corners.mean(1)
        radius = np.linalg.norm(self.corners - centres[:, None], axis=-1).max(1)
        near = (np.linalg.norm(position[:, None, :2] - centres[None], axis=-1)
                < radius[None] + 0.5 * float(np.hypot(*size[:2])))
        q, m = np.nonzero(vertical & near)
        if len(q):
            cand = footprints(position[q, :2], size[:2], yaw[q])
            hit[q[rectangles_overlap(cand, self.corners[m], COLLISION_TOLERANCE)]] = True
        return hit


__all__ = [
    "FLOOR",
    "PlacementCandidates",
    "SupportModel",
    "placement_candidates",
    "to_placements",
]
