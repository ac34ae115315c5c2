"""Quantile stumps: the binned features of the svm-struct labelers (Koppula et al. 2011).

A raw feature column x becomes ``num_bins - 1`` cumulative 0/1 stumps
``[x <= q_b]``, ``q_b`` the ``b / num_bins`` quantile of the column over the training
graphs (``b = 1 .. num_bins - 1``): the bits are non-decreasing in ``b`` and their count
falls as x rises, as in the binned Cornell home files. A linear model on stumps is a
monotone step function of each raw feature, which is what lets a log-linear CRF use
heights, extents and colours that are far from linear in the class. The quantiles come
from the training graphs only (no test information).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ilcrf_pyro.labeling.graphs import SegmentGraph, check_consistent


class QuantileStumps:
    """Fit quantile thresholds on training graphs; turn node (and edge) features into stumps.

    Args:
        num_bins: quantile bins per column (>= 2); each column gives ``num_bins - 1`` stumps.
        nodes, edges: which features to bin (the others pass through unchanged).

    Attributes (after :meth:`fit`): ``node_thresholds_`` ``(D, num_bins - 1)``,
    ``edge_thresholds_`` ``(F, num_bins - 1)`` (None when not binned).
    """

    def __init__(self, num_bins: int = 10, *, nodes: bool = True, edges: bool = False):
        self.num_bins = num_bins
        self.nodes = nodes
        self.edges = edges

    def fit(self, graphs: Sequence[SegmentGraph]) -> QuantileStumps:
        """Thresholds from the pooled features of ``graphs``; returns ``self``."""
        graphs = list(graphs)
        check_consistent(graphs, "QuantileStumps.fit")
        if isinstance(self.num_bins, bool) or not isinstance(self.num_bins, int) \
                or self.num_bins < 2:
            raise ValueError(f"QuantileStumps: num_bins must be an integer >= 2, got "
                             f"{self.num_bins!r}")
        levels = np.arange(1, self.num_bins) / self.num_bins
        self.node_thresholds_ = (_thresholds(np.concatenate([g.node_features for g in graphs]),
                                             levels, "node") if self.nodes else None)
        self.edge_thresholds_ = (_thresholds(np.concatenate([g.edge_features for g in graphs]),
                                             levels, "edge") if self.edges else None)
        return self

    def transform(self, graphs: Sequence[SegmentGraph]) -> list[SegmentGraph]:
        """The graphs with binned features (names ``"<name><=q<b>"`` when named)."""
        if not hasattr(self, "node_thresholds_"):
            raise ValueError("QuantileStumps.transform: not fitted; call fit(graphs) first")
        out = []
        for graph in graphs:
            nodes, names = graph.node_features, graph.feature_names
            if self.node_thresholds_ is not None:
                nodes = _stumps(nodes, self.node_thresholds_, graph.name, "node")
                if names is not None:
                    names = tuple(f"{name}<=q{b}" for name in names
                                  for b in range(1, self.num_bins))
            edge_features = graph.edge_features
            if self.edge_thresholds_ is not None:
                edge_features = _stumps(edge_features, self.edge_thresholds_, graph.name, "edge")
            out.append(SegmentGraph(graph.name, nodes, graph.edges, edge_features, graph.labels,
                                    graph.segment_ids, names))
        return out

    def fit_transform(self, graphs: Sequence[SegmentGraph]) -> list[SegmentGraph]:
        """:meth:`fit` then :meth:`transform` on the same graphs."""
        return self.fit(graphs).transform(graphs)


def _thresholds(values: np.ndarray, levels: np.ndarray, kind: str) -> np.ndarray:
    if not len(values):
        raise ValueError(f"QuantileStumps.fit: no {kind} rows to take quantiles of")
    return np.quantile(values, levels, axis=0).T


def _stumps(values: np.ndarray, thresholds: np.ndarray, name: str, kind: str) -> np.ndarray:
    """``(R, C)`` values -> ``(R, C (num_bins - 1))`` bits, column-major by raw column."""
    if values.shape[1] != len(thresholds):
        raise ValueError(f"graph {name!r}: {values.shape[1]} {kind} feature columns, the "
                         f"stumps were fitted on {len(thresholds)}")
    return (values[:, :, None] <= thresholds[None]).reshape(len(values), -1).astype(np.float64)
