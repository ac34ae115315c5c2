"""Arrangement task (Algorithm 2): candidate placements and object-object context.

- :mod:`~ilcrf_pyro.arrangement.placements`: :class:`SupportModel` and
  :func:`placement_candidates`, the finite placement set y is drawn from.
- :mod:`~ilcrf_pyro.arrangement.context`: :class:`ObjectContext`, the psi_oo
  Gaussians over the co-occurrence edges E_Y.
- :mod:`~ilcrf_pyro.arrangement.algorithm`: :class:`ArrangementModel` and
  :func:`arrange`, Algorithm 2.
"""

from ilcrf_pyro.arrangement.algorithm import (
    ArrangedObject,
    ArrangementModel,
    ArrangementResult,
    arrange,
    fit_arrangement_model,
    placements_to_scene,
)
from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.placements import (
    FLOOR,
    PlacementCandidates,
    SupportModel,
    placement_candidates,
    to_placements,
)

__all__ = [
    "FLOOR",
    "ArrangedObject",
    "ArrangementModel",
    "ArrangementResult",
    "ObjectContext",
    "PlacementCandidates",
    "SupportModel",
    "arrange",
    "fit_arrangement_model",
    "placement_candidates",
    "placements_to_scene",
    "to_placements",
]
