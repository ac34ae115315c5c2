"""Scene labeling (Section 2, Algorithm 1, Section 6.1): the labeler head and its data.

* :mod:`~ilcrf_pyro.labeling.graphs`: scenes as graphs of segments (``SegmentGraph``).
* :mod:`~ilcrf_pyro.labeling.crf`: the log-linear CRF labeler, trained max-margin.
* :mod:`~ilcrf_pyro.labeling.inference`: its MAP inference (exact; BP + ICM).
* :mod:`~ilcrf_pyro.labeling.binning`: quantile stumps of raw features.
* :mod:`~ilcrf_pyro.labeling.affordance_features`: Algorithm 1, the human context.
* :mod:`~ilcrf_pyro.labeling.segments`: AI2-THOR rooms as point-cloud segment graphs.
* :mod:`~ilcrf_pyro.labeling.metrics`: Table 2's measures.
* :mod:`~ilcrf_pyro.labeling.cornell_evaluation`, :mod:`~ilcrf_pyro.labeling.thor_evaluation`:
  the cross-validated Table 2 rows on each dataset.
* :mod:`~ilcrf_pyro.labeling.pipeline`: ``label_room``, one room labeled end to end (not
  imported here: it samples point clouds, which loads open3d).
"""

from ilcrf_pyro.labeling.affordance_features import affordance_features
from ilcrf_pyro.labeling.binning import QuantileStumps
from ilcrf_pyro.labeling.crf import CRFLabeler
from ilcrf_pyro.labeling.graphs import UNLABELED, SegmentGraph
from ilcrf_pyro.labeling.metrics import labeling_metrics

__all__ = ["UNLABELED", "CRFLabeler", "QuantileStumps", "SegmentGraph", "affordance_features",
           "labeling_metrics"]
