"""Arrangement task (Algorithm 2): candidate placements and object-object context.

- :mod:`~ilcrf_pyro.arrangement.placements`: :class:`SupportModel` and
  :func:`placement_candidates`, the finite placement set y is drawn from.
- :mod:`~ilcrf_pyro.arrangement.context`: :class:`ObjectContext`, the psi_oo
  Gaussians over the co-occurrence edges E_Y.
"""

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
    "ObjectContext",
    "PlacementCandidates",
    "SupportModel",
    "placement_candidates",
    "to_placements",
]
