"""Scenes as labeling graphs: segments (nodes) with features, and their edges.

A :class:`SegmentGraph` is what the labeler head (:mod:`ilcrf_pyro.labeling.crf`)
reads: the node features ``phi_o(x_i)`` of every segment, the directed edges of the
object-object graph with their features ``phi_oo(x_i, x_j)``, and, for training and
scoring, the class index of every segment (``UNLABELED`` = -1 for a segment outside the
evaluated classes: it is ignored in training and scoring, but still predicted).

Graphs are validated when built, so that a typo in a feature file fails here, naming
the graph, the segment and the feature, not deep inside an optimiser: non-finite
features, shapes that disagree, edges out of range or joining a segment to itself, and
labels below -1 all raise ``ValueError``. Arrays are stored read-only (copies of the
input); :meth:`SegmentGraph.with_node_features` appends columns (the affordance topic
proportions of Algorithm 1) without touching the original.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Label of a segment outside the evaluated classes.
UNLABELED = -1


@dataclass(frozen=True, eq=False)
class SegmentGraph:
    """One scene's segments as a CRF graph.

    Attributes:
        name: the scene's name, used in every error message.
        node_features: ``(N, D)`` float64, finite.
        edges: ``(E, 2)`` int64 directed (source, target) node indices; a pair may
            appear in both directions, each with its own features.
        edge_features: ``(E, F)`` float64, finite (``F`` may be 0).
        labels: ``(N,)`` int64 class indices, ``UNLABELED`` for unevaluated segments;
            None when the graph is unlabeled (prediction only).
        segment_ids: ``(N,)`` int64 ids used in messages (default ``0..N-1``).
        feature_names: ``D`` names of the node feature columns, or None.
    """

    name: str
    node_features: np.ndarray
    edges: np.ndarray
    edge_features: np.ndarray
    labels: np.ndarray | None = None
    segment_ids: np.ndarray | None = None
    feature_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        where = f"graph {self.name!r}"
        nodes = _float_matrix(self.node_features, where, "node_features")
        n = len(nodes)
        ids = (np.arange(n, dtype=np.int64) if self.segment_ids is None
               else _int_vector(self.segment_ids, where, "segment_ids", n))
        _check_finite(nodes, where, "node feature", ids, self.feature_names)
        edges = np.asarray(self.edges)
        if edges.size == 0:
            edges = np.zeros((0, 2), dtype=np.int64)
        if edges.ndim != 2 or edges.shape[1] != 2 or not np.issubdtype(edges.dtype, np.integer):
            raise ValueError(f"{where}: edges must be an (E, 2) integer array, got shape "
                             f"{edges.shape} of {edges.dtype}")
        edges = edges.astype(np.int64)
        outside = ((edges < 0) | (edges >= n)).any(axis=1)
        bad = np.flatnonzero(outside | (edges[:, 0] == edges[:, 1]))
        if bad.size:
            e = int(bad[0])
            raise ValueError(f"{where}: edge {e} ({edges[e, 0]} -> {edges[e, 1]}) must join two "
                             f"different segments among the {n} nodes")
        edge_features = _float_matrix(self.edge_features, where, "edge_features",
                                      rows=len(edges), allow_empty_columns=True)
        for e in np.flatnonzero(~np.isfinite(edge_features).all(axis=1))[:1]:
            column = int(np.flatnonzero(~np.isfinite(edge_features[e]))[0])
            s, t = ids[edges[e]]
            raise ValueError(f"{where}: edge {e} (segment {s} -> segment {t}) has non-finite "
                             f"edge feature {column}: {edge_features[e, column]}")
        if self.feature_names is not None and len(self.feature_names) != nodes.shape[1]:
            raise ValueError(f"{where}: {len(self.feature_names)} feature_names for "
                             f"{nodes.shape[1]} node feature columns")
        labels = None
        if self.labels is not None:
            labels = _int_vector(self.labels, where, "labels", n)
            low = np.flatnonzero(labels < UNLABELED)
            if low.size:
                raise ValueError(f"{where}: segment {ids[low[0]]} has label {labels[low[0]]}; "
                                 f"labels are class indices >= 0, or {UNLABELED} (unlabeled)")
        for name, value in (("node_features", nodes), ("edges", edges),
                            ("edge_features", edge_features), ("labels", labels),
                            ("segment_ids", ids)):
            if value is not None:
                value = np.array(value)
                value.setflags(write=False)
            object.__setattr__(self, name, value)
        if self.feature_names is not None:
            object.__setattr__(self, "feature_names", tuple(self.feature_names))

    @property
    def num_nodes(self) -> int:
        """N, the number of segments."""
        return len(self.node_features)

    @property
    def num_edges(self) -> int:
        """E, the number of directed edges."""
        return len(self.edges)

    @property
    def labeled(self) -> np.ndarray:
        """``(N,)`` bool: the segment has a class (all False for an unlabeled graph)."""
        if self.labels is None:
            return np.zeros(self.num_nodes, dtype=bool)
        return self.labels != UNLABELED

    def with_node_features(self, extra: np.ndarray,
                           names: Sequence[str] | None = None) -> SegmentGraph:
        """A copy with ``extra`` ``(N, D2)`` appended to the node features.

        ``names`` (``D2``) extend ``feature_names`` (both or neither must be named).
        """
        extra = _float_matrix(extra, f"graph {self.name!r}", "extra node features",
                              rows=self.num_nodes, allow_empty_columns=True)
        if (names is None) != (self.feature_names is None):
            raise ValueError(f"graph {self.name!r}: name the extra columns exactly when the "
                             "graph's feature columns are named")
        feature_names = None if names is None else (*self.feature_names, *names)
        return SegmentGraph(self.name, np.hstack([self.node_features, extra]), self.edges,
                            self.edge_features, self.labels, self.segment_ids, feature_names)

    def labeled_subgraph(self) -> SegmentGraph:
        """The graph induced by the labeled segments (edges to unlabeled ones dropped)."""
        keep = self.labeled
        new_index = np.full(self.num_nodes, -1, dtype=np.int64)
        new_index[keep] = np.arange(int(keep.sum()))
        edge_keep = keep[self.edges].all(axis=1) if self.num_edges else np.zeros(0, bool)
        return SegmentGraph(self.name, self.node_features[keep], new_index[self.edges[edge_keep]],
                            self.edge_features[edge_keep], self.labels[keep],
                            self.segment_ids[keep], self.feature_names)


def check_consistent(graphs: Sequence[SegmentGraph], what: str) -> tuple[int, int]:
    """``(D, F)`` shared by all ``graphs``; ``ValueError`` naming the first that differs."""
    graphs = list(graphs)
    if not graphs:
        raise ValueError(f"{what}: no graphs")
    for graph in graphs:
        if not isinstance(graph, SegmentGraph):
            raise ValueError(f"{what}: expected SegmentGraph objects, got {type(graph).__name__}")
    first = graphs[0]
    dims = (first.node_features.shape[1], first.edge_features.shape[1])
    for graph in graphs[1:]:
        other = (graph.node_features.shape[1], graph.edge_features.shape[1])
        if other != dims:
            raise ValueError(f"{what}: graph {graph.name!r} has {other[0]} node and {other[1]} "
                             f"edge feature columns, graph {first.name!r} {dims[0]} and {dims[1]}")
    return dims


def _float_matrix(value, where: str, name: str, rows: int | None = None,
                  allow_empty_columns: bool = False) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{where}: {name} must be a numeric matrix ({error})") from None
    if array.ndim == 2 and array.shape[0] == 0 and rows == 0:
        return array
    if array.ndim != 2 or (array.shape[1] == 0 and not allow_empty_columns):
        raise ValueError(f"{where}: {name} must be a 2-d (rows, columns) array, got shape "
                         f"{array.shape}")
    if rows is not None and array.shape[0] != rows:
        raise ValueError(f"{where}: {name} has {array.shape[0]} rows, expected {rows}")
    return array


def _int_vector(value, where: str, name: str, length: int) -> np.ndarray:
    array = np.asarray(value)
    if array.shape != (length,):
        raise ValueError(f"{where}: {name} must have shape ({length},), got {array.shape}")
    if array.size and not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"{where}: {name} must be integers, got {array.dtype}")
    return array.astype(np.int64)


def _check_finite(values: np.ndarray, where: str, what: str, ids: np.ndarray,
                  names: Sequence[str] | None) -> None:
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        row = int(bad[0])
        column = int(np.flatnonzero(~np.isfinite(values[row]))[0])
        label = f" ({names[column]})" if names is not None and column < len(names) else ""
        raise ValueError(f"{where}: segment {ids[row]} has non-finite {what} {column}{label}: "
                         f"{values[row, column]}")
