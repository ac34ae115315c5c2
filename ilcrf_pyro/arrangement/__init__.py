"""Arrangement task (Algorithm 2): candidate placements, object-object context, engines.

- :mod:`~ilcrf_pyro.arrangement.placements`: :class:`SupportModel` and
  :func:`placement_candidates`, the finite placement set y is drawn from.
- :mod:`~ilcrf_pyro.arrangement.context`: :class:`ObjectContext`, the psi_oo
  Gaussians over the co-occurrence edges E_Y.
- :mod:`~ilcrf_pyro.arrangement.baselines`: the Chance and Obj densities.
- :mod:`~ilcrf_pyro.arrangement.algorithm`: :func:`arrange` (Algorithm 2), its settings,
  task and result types.
- :mod:`~ilcrf_pyro.arrangement.engines`: the engines (Gibbs, Mix, SVI, NUTS, Chance, Obj)
  behind one protocol, and their registry.
- :mod:`~ilcrf_pyro.arrangement.fitted`: ``FittedModel``, a specification with its fitted
  parts; model files (not imported here: it reads :mod:`ilcrf_pyro.spec`, which reads
  this package).
- :mod:`~ilcrf_pyro.arrangement.evaluation`: scenarios, metrics, cross-validation.
"""

from ilcrf_pyro.arrangement.algorithm import (
    ArrangedObject,
    ArrangementResult,
    ArrangementSettings,
    arrange,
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
    "ArrangementResult",
    "ArrangementSettings",
    "ObjectContext",
    "PlacementCandidates",
    "SupportModel",
    "arrange",
    "placement_candidates",
    "placements_to_scene",
    "to_placements",
]
