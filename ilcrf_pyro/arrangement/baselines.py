"""The placement densities of the non-human baselines (Section 6.2): Chance and Obj.

* Chance: uniform over an object's candidate placements.
* Obj: each requested object, in order, is placed from one *reference*: among the
  objects already in the room (and the requested ones placed before it) whose
  category forms an edge of E_Y with its own, the one whose psi_oo Gaussian has the
  smallest location variance (:meth:`ObjectContext.variance`; ties: the first in
  scene order). Its density over the candidates is that Gaussian,
  psi_oo(y | reference), normalised; with no reference it is uniform. The object is
  then put at the candidate of the model's answer rule (by default the density's
  neighbourhood mode) and becomes a possible reference for the next ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.placements import PlacementCandidates
from ilcrf_pyro.scene import Scene


def uniform_density(candidates: PlacementCandidates) -> np.ndarray:
    """``(P,)`` the Chance density, 1 / P everywhere."""
    return np.full(len(candidates), 1.0 / len(candidates))


def obj_densities(scene: Scene, categories: Sequence[str],
                  candidates: Sequence[PlacementCandidates], context: ObjectContext,
                  choose: Callable[[PlacementCandidates, np.ndarray], int],
                  weight: float = 1.0) -> tuple[list[np.ndarray], list[int]]:
    """The Obj baseline's densities and choices (module docstring).

    Args:
        scene: the room; its small objects are possible references.
        categories: the requested categories, in placing order.
        candidates: their candidate placements.
        context: the fitted psi_oo Gaussians.
        choose: ``(candidates, density) -> index``, the answer rule
            (:meth:`~ilcrf_pyro.arrangement.algorithm.ArrangementTask.answer`).
        weight: lambda, the density proportional to psi_oo^lambda of the reference
            (:attr:`~ilcrf_pyro.arrangement.algorithm.ArrangementSettings.context_weight`;
            0: uniform).

    Returns:
        per requested object, its density ``(P_i,)`` and the chosen candidate index.
    """
    placed = [(obj.category, np.asarray(obj.position, float), float(obj.yaw))
              for obj in scene.objects]
    densities, chosen = [], []
    for category, cands in zip(categories, candidates, strict=True):
        reference = _reference(category, placed, context)
        if reference is None:
            density = uniform_density(cands)
        else:
            ref_category, ref_position, ref_yaw = reference
            log_p = context.log_potential(
                ref_category, torch.as_tensor(ref_position, dtype=torch.float64),
                torch.tensor(ref_yaw, dtype=torch.float64), category,
                torch.as_tensor(cands.position, dtype=torch.float64),
                torch.as_tensor(cands.yaw, dtype=torch.float64))
            density = torch.softmax(weight * log_p, 0).numpy()
        index = choose(cands, density)
        densities.append(density)
        chosen.append(index)
        placed.append((category, cands.position[index].copy(), float(cands.yaw[index])))
    return densities, chosen


def _reference(category: str, placed: list[tuple[str, np.ndarray, float]],
               context: ObjectContext) -> tuple[str, np.ndarray, float] | None:
    """The placed object joined to ``category`` with the smallest edge variance."""
    best, best_variance = None, np.inf
    for item in placed:
        if context.has_edge(item[0], category):
            variance = context.variance(item[0], category)
            if variance < best_variance:
                best, best_variance = item, variance
    return best


__all__ = ["obj_densities", "uniform_density"]
