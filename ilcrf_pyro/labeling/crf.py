"""The labeler head: a log-linear CRF over segments, trained max-margin (Eq. 1).

The score of a labeling ``y`` of a scene's segments is

    score(y) = sum_i theta_o^{y_i} . phi_o(x_i)
               + sum_{(i, j) in E} theta_oo^{y_i y_j} . phi_oo(x_i, x_j)

with node features ``phi_o`` (appearance, optionally extended with the affordance
topic proportions of Algorithm 1) and edge features ``phi_oo`` (Koppula et al. 2011).
Edge weights (``context``):

* ``"none"``: node-only; the edges are ignored and inference is exact (per segment).
* ``"full"``: a weight vector per ordered class pair (k, l) on every edge feature.
* ``"parsimonious"``: the first ``num_assoc`` ("associative") edge features only carry
  weights for class pairs that are parts of one object (``same_object``, from
  ``objectmap.txt``; the diagonal included); the other edge features carry weights for
  every pair, as in ``"full"``.

Training minimises the structured hinge (n-slack, margin rescaling)

    J(W) = 1/2 ||W||^2 + C / n * sum_g [ max_y (score_g(y) + Delta_g(y, y_g)) - score_g(y_g) ]

over the training graphs g, n being the number of labeled segments, with the Hamming
loss Delta = sum_i w_i [y_i != y_g,i]: ``loss="micro"`` weighs every segment 1,
``loss="macro"`` weighs a segment of class k by n / (K_seen n_k), so that every class
carries the same total weight (as the macro measures do), and ``loss="graph"`` weighs a
segment of graph g by n / (G n_g), so that every graph carries the same total weight,
as Koppula et al.'s loss does (the Hamming distance of the class indicators over N_g K).

The problem is solved by block-coordinate Frank-Wolfe on its dual
(Lacoste-Julien et al., ICML 2013; the solver of pystruct's ``FrankWolfeSSVM``): one
block per training graph; each step decodes the graph's loss-augmented argmax and moves
the weights towards it with the exact line search, so there is no step size to tune, the
objective decreases monotonically for exact decoding, and the duality gap bounds the
distance to the optimum (the run stops when it is below ``tolerance`` times the
objective, or after ``max_epochs`` passes). The loss-augmented argmax is exact for
``context="none"`` and :func:`~ilcrf_pyro.labeling.inference.approximate_map` otherwise
(started from the true labels too, so the hinge is never below its value there;
``inference="exact"`` enumerates, for tiny graphs and the tests). ``inference="lp"``
trains on the relaxed hinge instead: the loss-augmented maximum over the local polytope
(:mod:`~ilcrf_pyro.labeling.relaxation`, Finley & Joachims 2008), whose fractional
marginals enter the joint features and the loss; it predicts by rounding the LP.
``inference="qpbo"`` trains on Koppula et al.'s relaxation (the roof dual, no
one-class-per-segment constraint) with their loss, half the L1 distance between the
class indicators (the Hamming loss on one-hot labelings); it gives no labeling, so
prediction uses BP + ICM. ``inference="mip"`` finds the exact MAP by an integer program
(:func:`~ilcrf_pyro.labeling.relaxation.mip_map`, Koppula et al.'s decoding) in training
and prediction; it costs seconds per Cornell scene, so it is mostly a decoder.
``solver="one_slack"`` solves the same problem by svm-struct's one-slack cutting plane
(Joachims, Finley & Yu, MLJ 2009), the solver of Koppula et al.'s published run: each
iteration decodes every graph's loss-augmented argmax once, adds their sum as one
constraint of the one-slack primal (a single slack for all graphs), and solves the dual
over the constraints so far (Clarabel's interior point); it stops when the
duality gap, the most violated constraint's excess over the working set's slack, is
below ``C * epsilon`` (``epsilon`` in units of the mean per-segment loss, as svm-struct's
stop ``-e`` is in units of its per-graph averaged loss), or after ``max_epochs``
iterations.

Unlabeled segments (label ``UNLABELED``) are removed from the training graphs with their
edges; they are still labelled by :meth:`CRFLabeler.predict`.

Everything random (ICM restarts) is seeded by ``seed``; the same graphs and settings
give the same weights.
"""

from __future__ import annotations

import math
import os
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import clarabel
import numpy as np
import torch
from scipy import sparse
from sklearn.base import BaseEstimator
from torch import Tensor
from tqdm.auto import tqdm

from ilcrf_pyro.checks import check_choice
from ilcrf_pyro.io import atomic_output
from ilcrf_pyro.labeling.graphs import UNLABELED, SegmentGraph, check_consistent
from ilcrf_pyro.labeling.inference import (
    approximate_map,
    exact_map_graphs,
    graph_scores,
    greedy_colouring,
)
from ilcrf_pyro.labeling.relaxation import local_polytope_lp, lp_map, mip_map, roof_dual

CONTEXTS = ("none", "full", "parsimonious")
#: Training solvers of the structured hinge (module docstring): block-coordinate
#: Frank-Wolfe on the n-slack dual, or the one-slack cutting plane of svm-struct.
SOLVERS = ("bcfw", "one_slack")
LOSSES = ("micro", "macro", "graph")
INFERENCES = ("approximate", "exact", "lp", "qpbo", "mip")
_FORMAT = "ilcrf_pyro.CRFLabeler"
_VERSION = 1


@dataclass(frozen=True)
class GraphBatch:
    """Graphs as one disjoint union, in tensors.

    Attributes:
        nodes: ``(N, D + 1)`` node features with a trailing bias column of ones.
        edges: ``(E, 2)`` long node indices into the union.
        edge_features: ``(E, F)``.
        labels: ``(N,)`` long (``UNLABELED`` where unknown).
        node_graph: ``(N,)`` long graph index of each node.
        colours: ``(N,)`` long greedy colouring (no edge within a colour).
        num_graphs: G.
    """

    nodes: Tensor
    edges: Tensor
    edge_features: Tensor
    labels: Tensor
    node_graph: Tensor
    colours: Tensor
    num_graphs: int

    @classmethod
    def from_graphs(cls, graphs: Sequence[SegmentGraph], *, use_edges: bool,
                    dtype: torch.dtype, device: torch.device,
                    edge_scale: float = 1.0) -> GraphBatch:
        """The union of ``graphs``; edge features times ``edge_scale``."""
        offsets = np.cumsum([0] + [g.num_nodes for g in graphs])
        nodes = np.concatenate([g.node_features for g in graphs])
        nodes = np.hstack([nodes, np.ones((len(nodes), 1))])
        if use_edges:
            edges = np.concatenate([g.edges + offset
                                    for g, offset in zip(graphs, offsets[:-1], strict=True)])
            edge_features = edge_scale * np.concatenate([g.edge_features for g in graphs])
        else:
            edges = np.zeros((0, 2), dtype=np.int64)
            edge_features = np.zeros((0, graphs[0].edge_features.shape[1]))
        labels = np.concatenate([g.labels if g.labels is not None
                                 else np.full(g.num_nodes, UNLABELED) for g in graphs])
        node_graph = np.repeat(np.arange(len(graphs)), [g.num_nodes for g in graphs])
        colours = greedy_colouring(len(nodes), edges)

        def tensor(array, kind):
            return torch.as_tensor(np.array(array), dtype=kind, device=device)

        return cls(tensor(nodes, dtype), tensor(edges, torch.long),
                   tensor(edge_features, dtype), tensor(labels, torch.long),
                   tensor(node_graph, torch.long), tensor(colours, torch.long), len(graphs))


def structured_hinge(unary: Tensor, pairwise: Tensor, edges: Tensor, labels: Tensor,
                     loss_weights: Tensor, *, inference: str = "exact",
                     colours: Tensor | None = None, node_graph: Tensor | None = None,
                     num_graphs: int = 1, seed: int = 0) -> Tensor:
    """Sum over graphs of max_y [score(y) + Delta(y)] - score(labels), a 0-d tensor.

    ``unary`` ``(N, K)``, ``pairwise`` ``(E, K, K)``, ``edges`` ``(E, 2)``, ``labels``
    ``(N,)``, ``loss_weights`` ``(N,)`` (the Hamming weights w_i). The loss-augmented
    argmax is found without gradient; the result is differentiable in ``unary`` and
    ``pairwise`` (its gradient is a subgradient of the hinge).
    """
    with torch.no_grad():
        worst, loss = loss_augmented_argmax(unary, pairwise, edges, labels, loss_weights,
                                            inference=inference, colours=colours,
                                            node_graph=node_graph, num_graphs=num_graphs,
                                            seed=seed)
    node_graph = (torch.zeros(len(unary), dtype=torch.long, device=unary.device)
                  if node_graph is None else node_graph)
    return (graph_scores(unary, pairwise, edges, worst, node_graph, num_graphs).sum() + loss
            - graph_scores(unary, pairwise, edges, labels, node_graph, num_graphs).sum())


def loss_augmented_argmax(unary: Tensor, pairwise: Tensor, edges: Tensor, labels: Tensor,
                          loss_weights: Tensor, *, inference: str, colours: Tensor | None,
                          node_graph: Tensor | None = None, num_graphs: int = 1,
                          seed: int = 0) -> tuple[Tensor, Tensor]:
    """argmax_y [score(y) + Delta(y)] ``(N,)`` and its Hamming loss Delta (0-d).

    The approximate search starts from the true ``labels`` too, so the hinge is never
    below its value there.
    """
    augmented = hamming_augmented(unary, labels, loss_weights)
    worst = _argmax(augmented, pairwise, edges, inference, colours, node_graph, num_graphs,
                    seed, restarts=0, extra_starts=(labels,))
    return worst, (loss_weights * (worst != labels).to(loss_weights.dtype)).sum()


def hamming_weights(labels: Sequence[Tensor], loss: str, num_classes: int, *,
                    dtype: torch.dtype = torch.float64) -> list[Tensor]:
    """The Hamming weights w_i of the training segments under ``loss`` (module docstring):
    per graph, a ``(n_g,)`` tensor of ``dtype`` for its ``(n_g,)`` labels (classes in
    ``0..num_classes-1``, no unlabeled segment). Over all graphs they sum to n."""
    check_choice("loss", loss, LOSSES)
    sizes = [len(graph) for graph in labels]
    n = sum(sizes)
    pooled = torch.cat(list(labels))
    if loss == "micro":
        weights = torch.ones(n, dtype=dtype, device=pooled.device)
    elif loss == "graph":
        per_graph = n / (len(sizes) * torch.as_tensor(sizes, dtype=dtype))
        weights = per_graph.to(pooled.device).repeat_interleave(
            torch.as_tensor(sizes, device=pooled.device))
    else:
        counts = torch.bincount(pooled, minlength=num_classes).to(dtype)
        weights = (n / (int((counts > 0).sum()) * counts))[pooled]
    return list(weights.split(sizes))


def hamming_augmented(unary: Tensor, labels: Tensor, loss_weights: Tensor) -> Tensor:
    """``(N, K)`` unary potentials plus the Hamming loss: ``unary[i, k] + w_i [k != y_i]``."""
    return unary + loss_weights[:, None] * (
        1.0 - torch.nn.functional.one_hot(labels, unary.shape[1]).to(unary.dtype))


def _one_slack_dual(psis: Tensor, deltas: np.ndarray, bound: float) -> np.ndarray:
    """The one-slack dual over a working set of J constraints: ``(J,)`` a >= 0 with
    sum a <= ``bound`` maximising a . deltas - 1/2 ||a @ psis||^2 (``psis`` ``(J, P)``,
    ``deltas`` ``(J,)``), by Clarabel's interior point, solved for b = a / bound."""
    gram = bound * (psis @ psis.T).to(torch.float64).cpu().numpy()
    count = len(deltas)
    constraints = sparse.csc_matrix(np.vstack([-np.eye(count), np.ones((1, count))]))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(sparse.triu(sparse.csc_matrix(gram)).tocsc(),
                                    -np.asarray(deltas, dtype=float), constraints,
                                    np.append(np.zeros(count), 1.0),
                                    [clarabel.NonnegativeConeT(count + 1)], settings)
    solution = solver.solve()
    if str(solution.status) not in ("Solved", "AlmostSolved"):
        raise RuntimeError(f"one-slack dual: Clarabel stopped with {solution.status}")
    return bound * np.clip(np.asarray(solution.x), 0.0, None)


def _argmax(unary: Tensor, pairwise: Tensor, edges: Tensor, inference: str,
            colours: Tensor | None, node_graph: Tensor | None, num_graphs: int,
            seed: int, **approximate) -> Tensor:
    if not len(edges):
        return unary.argmax(1)
    if inference == "exact":
        return exact_map_graphs(unary, pairwise, edges, node_graph, num_graphs)
    if inference == "mip":
        return mip_map(unary, pairwise, edges, node_graph, num_graphs)
    if colours is None:
        colours = torch.as_tensor(greedy_colouring(len(unary), edges.cpu().numpy()),
                                  device=unary.device)
    if inference == "lp":
        return lp_map(unary, pairwise, edges, colours, node_graph, num_graphs)
    return approximate_map(unary, pairwise, edges, colours, node_graph, num_graphs, seed=seed,
                           **approximate)


class CRFLabeler(BaseEstimator):
    """Log-linear CRF labeler head, a scikit-learn estimator (module docstring for the
    model): ``get_params`` / ``set_params`` / ``sklearn.base.clone`` see the constructor
    arguments, :meth:`fit` takes a list of graphs.

    Args:
        context: ``"none"`` (node-only), ``"full"`` or ``"parsimonious"``.
        num_classes: K; default: 1 + the largest label seen in :meth:`fit`.
        same_object: ``(K, K)`` bool, class pairs that are parts of one object (needed
            by ``"parsimonious"``).
        num_assoc: leading associative edge feature columns (``"parsimonious"``).
        C: weight of the average per-segment hinge against 1/2 ||W||^2, > 0.
        edge_C: the same for the edge weights alone (default ``C``): the regulariser is
            1/2 ||W_node||^2 + 1/2 (C / edge_C) ||W_edge||^2, so ``edge_C < C`` shrinks
            the many edge weights (K^2 per edge feature) more than the node weights.
        loss: ``"micro"``, ``"macro"`` or ``"graph"`` Hamming loss weights.
        max_epochs: passes over the training graphs (each decodes every graph once;
            with ``solver="one_slack"``, its cutting-plane iterations).
        tolerance: (``"bcfw"``) stop when the duality gap is below ``tolerance`` times
            the objective.
        solver: ``"bcfw"`` (block-coordinate Frank-Wolfe) or ``"one_slack"`` (the
            cutting plane of svm-struct; module docstring).
        epsilon: (``"one_slack"``) stop when the duality gap is below ``C * epsilon``,
            > 0.
        inference: ``"approximate"`` (BP + ICM), ``"exact"`` (enumeration; tiny graphs),
            ``"lp"`` (the LP relaxation in training, the rounded LP in prediction),
            ``"qpbo"`` (the roof dual in training, BP + ICM in prediction) or ``"mip"``
            (the exact MAP by an integer program, in both).
        seed: seeds the ICM restarts.
        progress: show a tqdm bar over epochs.
        dtype: ``"float32"`` or ``"float64"``; device: where tensors live (default CPU).

    Attributes (after :meth:`fit`):
        classes_: ``(K,)`` class indices ``0..K-1``.
        n_features_in_: D, node feature columns; n_edge_features_in_: F.
        weights_: ``{"node": (D + 1, K), "edge": (F - A, K K), "assoc": (A, K K)}``
            (the last row of ``"node"`` is the bias; edge tensors absent for node-only).
        objective_trace_: J at the start of each pass (from that pass's decodings).
        duality_gap_trace_: the duality gap of each pass, in units of J (one-slack: J at
            the pass's weights minus the working set's dual optimum).
    """

    def __init__(self, context: str = "none", *, num_classes: int | None = None,
                 same_object=None, num_assoc: int = 0, C: float = 1.0,
                 edge_C: float | None = None, loss: str = "micro",
                 max_epochs: int = 100, tolerance: float = 1e-3, solver: str = "bcfw",
                 epsilon: float = 0.01, inference: str = "approximate", seed: int = 0,
                 progress: bool = False,
                 dtype: str = "float32", device: str | None = None):
        self.context = context
        self.num_classes = num_classes
        self.same_object = same_object
        self.num_assoc = num_assoc
        self.C = C
        self.edge_C = edge_C
        self.loss = loss
        self.max_epochs = max_epochs
        self.tolerance = tolerance
        self.solver = solver
        self.epsilon = epsilon
        self.inference = inference
        self.seed = seed
        self.progress = progress
        self.dtype = dtype
        self.device = device

    def __repr__(self, N_CHAR_MAX: int = 700) -> str:
        """The arguments that differ from the defaults (``same_object`` as its shape)."""
        defaults = CRFLabeler().get_params()
        parts = [f"{k}={v!r}" for k, v in self.get_params().items()
                 if k != "same_object" and v != defaults[k]]
        if self.same_object is not None:
            parts.append(f"same_object=<{np.shape(self.same_object)} mask>")
        return f"CRFLabeler({', '.join(parts)})"

    # ------------------------------------------------------------------ fitting
    def fit(self, graphs: Sequence[SegmentGraph]) -> CRFLabeler:
        """Learn the weights from labeled graphs; returns ``self``."""
        graphs = list(graphs)
        num_node, num_edge = check_consistent(graphs, "CRFLabeler.fit")
        self._check_settings(num_edge)
        unlabeled = [g.name for g in graphs if g.labels is None]
        if unlabeled:
            raise ValueError(f"CRFLabeler.fit: graphs {unlabeled[:5]} have no labels")
        seen = [int(g.labels.max()) for g in graphs if g.labeled.any()]
        if not seen:
            raise ValueError("CRFLabeler.fit: no labeled segment in any graph")
        num_classes = self.num_classes if self.num_classes is not None else max(seen) + 1
        _check_labels(graphs, num_classes)
        self.classes_ = np.arange(num_classes)
        self.n_features_in_, self.n_edge_features_in_ = num_node, num_edge
        self._same_object = self._object_mask(num_classes)
        train = [g.labeled_subgraph() for g in graphs if g.labeled.any()]
        dtype, device = self._torch_dtype(), self._device()
        use_edges = self.context != "none"
        # Training sees the edge features times sqrt(edge_C / C); the weights learned for
        # them are rescaled below, so weights_ act on the features as given.
        scale = math.sqrt((self.edge_C or self.C) / self.C)
        batches = [GraphBatch.from_graphs([g], use_edges=use_edges, dtype=dtype, device=device,
                                          edge_scale=scale) for g in train]
        weights = hamming_weights([b.labels for b in batches], self.loss, num_classes,
                                  dtype=dtype)
        self.weights_ = self._initial_weights(num_node, num_edge, num_classes)
        # the joint features of the true labels do not change with the weights
        truth = [self._joint_features(batch, *self._indicators(batch)) for batch in batches]
        if self.solver == "bcfw":
            self._block_frank_wolfe(batches, truth, list(weights))
        else:
            self._one_slack(batches, truth, list(weights))
        for name in ("edge", "assoc"):
            if name in self.weights_:
                self.weights_[name] = self.weights_[name] * scale
        return self

    def _block_frank_wolfe(self, batches: list[GraphBatch], truth: list[Tensor],
                           loss_weights: list[Tensor]) -> None:
        """Minimise J by BCFW (module docstring); sets ``weights_`` and the traces.
        ``truth``: per graph, the ``(P,)`` joint features of its true labels.

        In BCFW's form J / (C n / N) = lambda/2 ||w||^2 + 1/n sum_g H_g(w), n the number
        of graphs, N the labeled segments and lambda = N / (C n); each graph keeps its
        share ``w_g`` of ``w = sum_g w_g`` and ``l_g`` of the loss term.
        """
        size, unflatten = self._flat_layout()
        n = len(batches)
        total = float(sum(len(w) for w in loss_weights))
        lam = total / (self.C * n)
        to_j = self.C * n / total
        w = torch.zeros(size, dtype=self._torch_dtype(), device=self._device())
        w_g = torch.zeros(n, len(w), dtype=w.dtype, device=w.device)
        loss_g = torch.zeros(n, dtype=w.dtype, device=w.device)
        rng = np.random.default_rng(self.seed)
        objectives, gaps = [], []
        bar = tqdm(range(self.max_epochs), desc="training labeler", disable=not self.progress)
        for _ in bar:
            hinge_sum, gap = 0.0, 0.0
            for g in rng.permutation(n):
                self.weights_ = unflatten(w)
                *worst, loss = self._loss_augmented(batches[g], loss_weights[g])
                psi = truth[g] - self._joint_features(batches[g], *worst)
                w_s, loss_s = psi / (lam * n), loss / n
                hinge_sum += float(loss - psi @ w)
                difference = w_g[g] - w_s
                gap_g = float(lam * (difference @ w) - loss_g[g] + loss_s)
                gap += gap_g
                norm = float(difference @ difference)
                step = min(max(gap_g / (lam * norm), 0.0), 1.0) if norm > 0 else 0.0
                new = (1 - step) * w_g[g] + step * w_s
                w += new - w_g[g]
                w_g[g] = new
                loss_g[g] = (1 - step) * loss_g[g] + step * loss_s
            objectives.append(to_j * (0.5 * lam * float(w @ w) + hinge_sum / n))
            gaps.append(to_j * gap)
            bar.set_postfix(objective=f"{objectives[-1]:.4f}", gap=f"{gaps[-1]:.2e}")
            if gaps[-1] <= self.tolerance * max(objectives[-1], 1e-12):
                break
        self.weights_ = {name: block.clone() for name, block in unflatten(w).items()}
        self.objective_trace_, self.duality_gap_trace_ = objectives, gaps

    def _flat_layout(self) -> tuple[int, Callable[[Tensor], dict[str, Tensor]]]:
        """The solvers' flat weight vector: its length and the map back to the named
        blocks of ``weights_``."""
        names = list(self.weights_)
        shapes = [self.weights_[name].shape for name in names]
        sizes = [int(np.prod(shape)) for shape in shapes]

        def unflatten(flat: Tensor) -> dict[str, Tensor]:
            return {name: block.reshape(shape) for name, block, shape in
                    zip(names, flat.split(sizes), shapes, strict=True)}

        return sum(sizes), unflatten

    def _one_slack(self, batches: list[GraphBatch], truth: list[Tensor],
                   loss_weights: list[Tensor]) -> None:
        """Minimise J by the one-slack cutting plane (module docstring); sets ``weights_``
        and the traces.

        J = 1/2 ||w||^2 + (C / n) xi with one slack xi >= sum_g [Delta_g - w . dPsi_g]
        for every joint labeling of the graphs (n the total Hamming weight), dPsi_g the
        joint features of the truth minus those of the labeling. The dual over the
        working set, max_a a . Delta - 1/2 ||sum_j a_j dPsi_j||^2 with a >= 0 and
        sum_j a_j <= C / n, is solved after each new constraint; w = sum_j a_j dPsi_j.
        ``truth``: per graph, the ``(P,)`` joint features of its true labels.
        """
        size, unflatten = self._flat_layout()
        total = float(sum(float(w.sum()) for w in loss_weights))
        bound = self.C / total
        w = torch.zeros(size, dtype=self._torch_dtype(), device=self._device())
        psis, deltas, slack = [], [], 0.0
        objectives, gaps = [], []
        bar = tqdm(range(self.max_epochs), desc="training labeler", disable=not self.progress)
        for _ in bar:
            self.weights_ = unflatten(w)
            psi, delta = torch.zeros_like(w), 0.0
            for batch, features, weights in zip(batches, truth, loss_weights, strict=True):
                *worst, loss = self._loss_augmented(batch, weights)
                psi += features - self._joint_features(batch, *worst)
                delta += float(loss)
            hinge = delta - float(psi @ w)
            objectives.append(0.5 * float(w @ w) + bound * max(hinge, 0.0))
            gaps.append(bound * (hinge - slack))
            bar.set_postfix(objective=f"{objectives[-1]:.4f}", gap=f"{gaps[-1]:.2e}")
            if gaps[-1] <= self.C * self.epsilon:
                break
            psis.append(psi)
            deltas.append(delta)
            stacked = torch.stack(psis)
            alpha = _one_slack_dual(stacked, np.asarray(deltas), bound)
            w = torch.as_tensor(alpha, dtype=w.dtype, device=w.device) @ stacked
            slack = max(0.0, float((stacked.new_tensor(deltas) - stacked @ w).max()))
        self.weights_ = {name: block.clone() for name, block in unflatten(w).items()}
        self.objective_trace_, self.duality_gap_trace_ = objectives, gaps

    def _loss_augmented(self, batch: GraphBatch,
                        weights: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """One graph's loss-augmented optimum as marginals, node ``(N, K)`` and pair
        ``(E, K K)``, and its Hamming loss (0-d): the indicators of the argmax, or the
        relaxation's optimum with ``inference="lp"`` (loss sum_i w_i (1 - mu_i(y_i))) or
        ``"qpbo"`` (loss sum_i w_i / 2 sum_k |mu_i(k) - [k = y_i]|)."""
        unary, pairwise = self._potentials(batch)
        if self.inference not in ("lp", "qpbo") or not len(batch.edges):
            worst, loss = loss_augmented_argmax(unary, pairwise, batch.edges, batch.labels,
                                                weights, inference=self.inference,
                                                colours=batch.colours, seed=self.seed)
            return *self._indicators(batch, worst), loss
        if self.inference == "lp":
            relaxed = local_polytope_lp(hamming_augmented(unary, batch.labels, weights),
                                        pairwise, batch.edges)
            right = relaxed.nodes.gather(1, batch.labels[:, None]).squeeze(1)
            loss = (weights * (1.0 - right)).sum()
        else:
            truth = torch.nn.functional.one_hot(batch.labels, unary.shape[1]).to(unary.dtype)
            relaxed = roof_dual(unary + 0.5 * weights[:, None] * (1.0 - 2.0 * truth),
                                pairwise, batch.edges)
            loss = (0.5 * weights * (relaxed.nodes - truth).abs().sum(1)).sum()
        return relaxed.nodes, relaxed.edges.reshape(len(batch.edges), -1), loss

    def _indicators(self, batch: GraphBatch, labels: Tensor | None = None
                    ) -> tuple[Tensor, Tensor]:
        """One-hot node ``(N, K)`` and pair ``(E, K K)`` marginals of ``labels`` (default:
        the batch's true labels)."""
        k = len(self.classes_)
        labels = batch.labels if labels is None else labels
        dtype = batch.nodes.dtype
        pairs = labels[batch.edges[:, 0]] * k + labels[batch.edges[:, 1]]
        return (torch.nn.functional.one_hot(labels, k).to(dtype),
                torch.nn.functional.one_hot(pairs, k * k).to(dtype))

    def _joint_features(self, batch: GraphBatch, nodes: Tensor, pair: Tensor) -> Tensor:
        """Psi(x, mu) ``(P,)``, flat like the weights, of node marginals ``nodes``
        ``(N, K)`` and pair marginals ``pair`` ``(E, K K)``: score = <w, Psi(x, mu)>."""
        dtype = batch.nodes.dtype
        parts = [batch.nodes.T @ nodes]
        if self.context != "none":
            a = self._assoc_columns()
            parts.append(batch.edge_features[:, a:].T @ pair)
            if a:
                mask = self._same_object.reshape(1, -1).to(dtype)
                parts.append((batch.edge_features[:, :a].T @ pair) * mask)
        return torch.cat([part.reshape(-1) for part in parts])

    # ------------------------------------------------------------------ prediction
    def predict(self, graphs: Sequence[SegmentGraph]) -> list[np.ndarray]:
        """Per graph, the ``(N,)`` predicted class index of every segment."""
        graphs = self._checked(graphs, "CRFLabeler.predict")
        batch = GraphBatch.from_graphs(graphs, use_edges=self.context != "none",
                                       dtype=self._torch_dtype(), device=self._device())
        with torch.no_grad():
            unary, pairwise = self._potentials(batch)
            labels = _argmax(unary, pairwise, batch.edges, self.inference, batch.colours,
                             batch.node_graph, batch.num_graphs, self.seed).cpu().numpy()
        return np.split(labels, np.cumsum([g.num_nodes for g in graphs])[:-1])

    def score(self, graphs: Sequence[SegmentGraph]) -> float:
        """Accuracy (micro P/R) over the labeled segments of ``graphs``."""
        graphs = self._checked(graphs, "CRFLabeler.score")
        _check_labels(graphs, len(self.classes_))
        predicted = np.concatenate(self.predict(graphs))
        truth = np.concatenate([g.labels if g.labels is not None
                                else np.full(g.num_nodes, UNLABELED) for g in graphs])
        keep = truth != UNLABELED
        if not keep.any():
            raise ValueError("CRFLabeler.score: no labeled segment to score")
        return float(np.mean(predicted[keep] == truth[keep]))

    def _checked(self, graphs: Sequence[SegmentGraph], what: str) -> list[SegmentGraph]:
        if not hasattr(self, "weights_"):
            raise ValueError(f"{what}: this CRFLabeler is not fitted; call fit(graphs) first")
        graphs = list(graphs)
        dims = check_consistent(graphs, what)
        if dims != (self.n_features_in_, self.n_edge_features_in_):
            raise ValueError(f"{what}: graphs have {dims[0]} node and {dims[1]} edge feature "
                             f"columns; the labeler was fitted on {self.n_features_in_} and "
                             f"{self.n_edge_features_in_}")
        return graphs

    # ------------------------------------------------------------------ the model
    def _potentials(self, batch: GraphBatch) -> tuple[Tensor, Tensor]:
        """``unary (N, K)`` and ``pairwise (E, K, K)`` of the batch under ``weights_``."""
        k = len(self.classes_)
        unary = batch.nodes @ self.weights_["node"]
        if self.context == "none" or not len(batch.edges):
            return unary, unary.new_zeros(0, k, k)
        a = self._assoc_columns()
        pairwise = batch.edge_features[:, a:] @ self.weights_["edge"]
        if a:
            mask = self._same_object.reshape(1, -1).to(unary.dtype)
            pairwise = pairwise + (batch.edge_features[:, :a] @ self.weights_["assoc"]) * mask
        return unary, pairwise.reshape(-1, k, k)

    def _assoc_columns(self) -> int:
        return self.num_assoc if self.context == "parsimonious" else 0

    def _initial_weights(self, num_node: int, num_edge: int, k: int) -> dict[str, Tensor]:
        dtype, device = self._torch_dtype(), self._device()
        weights = {"node": torch.zeros(num_node + 1, k, dtype=dtype, device=device)}
        if self.context != "none":
            a = self._assoc_columns()
            weights["edge"] = torch.zeros(num_edge - a, k * k, dtype=dtype, device=device)
            if a:
                weights["assoc"] = torch.zeros(a, k * k, dtype=dtype, device=device)
        return weights

    def _object_mask(self, k: int) -> Tensor:
        if self.context != "parsimonious":
            return torch.ones(k, k, dtype=torch.bool, device=self._device())
        mask = np.asarray(self.same_object, dtype=bool) | np.eye(k, dtype=bool)
        return torch.as_tensor(mask, device=self._device())

    def _check_settings(self, num_edge: int) -> None:
        for name, allowed in (("context", CONTEXTS), ("loss", LOSSES), ("solver", SOLVERS),
                              ("inference", INFERENCES), ("dtype", ("float32", "float64"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"CRFLabeler: {name} must be one of {allowed}, got "
                                 f"{getattr(self, name)!r}")
        for name in ("C", "edge_C", "epsilon"):
            value = getattr(self, name)
            if name == "edge_C" and value is None:
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"CRFLabeler: {name} must be a finite number > 0, got "
                                 f"{value!r}")
        if not isinstance(self.max_epochs, int) or self.max_epochs < 1:
            raise ValueError(f"CRFLabeler: max_epochs must be an integer >= 1, got "
                             f"{self.max_epochs!r}")
        if self.context == "parsimonious":
            if not isinstance(self.num_assoc, int) or not 0 <= self.num_assoc <= num_edge:
                raise ValueError(f"CRFLabeler: num_assoc must be an integer in 0..{num_edge} "
                                 f"(the edge feature columns), got {self.num_assoc!r}")
            if self.same_object is None:
                raise ValueError("CRFLabeler: context='parsimonious' needs same_object, the "
                                 "(K, K) class pairs that are parts of one object")
            k = self.num_classes
            shape = np.shape(self.same_object)
            if len(shape) != 2 or shape[0] != shape[1] or (k is not None and shape[0] != k):
                raise ValueError(f"CRFLabeler: same_object must be (K, K), got shape {shape}")

    def _torch_dtype(self) -> torch.dtype:
        return getattr(torch, self.dtype)

    def _device(self) -> torch.device:
        return torch.device(self.device or "cpu")

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write the fitted labeler to ``path`` (``torch.save``, atomically)."""
        if not hasattr(self, "weights_"):
            raise ValueError("CRFLabeler.save: not fitted")
        params = self.get_params()
        if params["same_object"] is not None:
            params["same_object"] = np.asarray(params["same_object"], dtype=bool).tolist()
        data = {"format": _FORMAT, "version": _VERSION, "params": params,
                "num_classes": len(self.classes_), "n_features_in_": self.n_features_in_,
                "n_edge_features_in_": self.n_edge_features_in_,
                "weights": {k: v.cpu() for k, v in self.weights_.items()},
                "objective_trace": list(self.objective_trace_)}
        with atomic_output(path) as tmp:
            torch.save(data, tmp)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> CRFLabeler:
        """Read a labeler written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"labeler file not found: {path}")
        try:
            data = torch.load(path, weights_only=True)
            if data.get("format") != _FORMAT or data.get("version") != _VERSION:
                raise ValueError(f"not a {_FORMAT} version {_VERSION} file")
            labeler = cls(**data["params"])
            labeler.classes_ = np.arange(int(data["num_classes"]))
            labeler.n_features_in_ = int(data["n_features_in_"])
            labeler.n_edge_features_in_ = int(data["n_edge_features_in_"])
            labeler._same_object = labeler._object_mask(len(labeler.classes_))
            labeler.weights_ = {k: v.to(labeler._device(), labeler._torch_dtype())
                                for k, v in data["weights"].items()}
            labeler.objective_trace_ = list(data["objective_trace"])
        except (KeyError, TypeError, AttributeError, RuntimeError, ValueError, EOFError,
                pickle.UnpicklingError) as error:
            raise ValueError(f"{str(path)!r}: not a readable CRFLabeler file "
                             f"({type(error).__name__}: {error})") from None
        return labeler


def _check_labels(graphs: Sequence[SegmentGraph], num_classes: int) -> None:
    """``ValueError`` naming the first graph and segment with a label >= ``num_classes``."""
    for graph in graphs:
        if graph.labels is None:
            continue
        bad = np.flatnonzero(graph.labels >= num_classes)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"graph {graph.name!r}: segment {graph.segment_ids[i]} has unknown "
                             f"class {graph.labels[i]}; the labeler knows {num_classes} classes "
                             f"(0..{num_classes - 1})")
