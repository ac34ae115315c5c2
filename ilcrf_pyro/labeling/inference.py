"""MAP inference in the labeler's pairwise CRF (Eq. 1 of the paper).

A labeling ``y`` of N segments with K classes scores

    score(y) = sum_i unary[i, y_i] + sum_e pairwise[e, y_{s_e}, y_{t_e}],

``unary`` ``(N, K)``, ``pairwise`` ``(E, K, K)`` over the directed edges ``edges``
``(E, 2)`` = (s_e, t_e). Training (max-margin, :mod:`ilcrf_pyro.labeling.crf`) needs the
argmax of this score many times (with the Hamming loss added to ``unary``), prediction
once per scene.

* :func:`exact_map`: enumeration of all K^N labelings; tiny graphs only. It is the
  reference the approximate method is tested against.
* :func:`approximate_map`, the method used on real graphs: damped max-product loopy
  belief propagation (:func:`max_product_bp`, log domain, vectorised over edges) gives
  beliefs whose argmax starts iterated conditional modes (:func:`icm`); ICM is also
  started from the unary argmax, and each graph keeps the better of the two. ICM updates
  one colour class of a greedy graph colouring at a time: no two nodes of a class are
  neighbours, so every node of the class takes its exact best label given the rest at
  once, and the score never decreases. Why this and not an LP relaxation or graph cuts:
  the edge potentials are learned and not submodular (graph cuts do not apply), BP is a
  handful of batched tensor ops per iteration on a disjoint union of all training
  graphs, and the ICM polish guarantees a labeling that no single-segment change
  improves. Its gap to exact on small random graphs is measured by
  :func:`exact_agreement` (the tests require the same argmax on >= 95 % of them).

Several graphs are labelled at once as one disjoint union; ``node_graph`` ``(N,)``
names each node's graph so that the best start is chosen per graph.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence

import numpy as np
import torch
from torch import Tensor

#: Largest K^N that :func:`exact_map` enumerates.
EXACT_LIMIT = 1 << 20
#: A label changes in ICM only when it gains more than this (ties never oscillate).
_ICM_TOL = 1e-9


def labeling_score(unary: Tensor, pairwise: Tensor, edges: Tensor, labels: Tensor) -> Tensor:
    """score(labels), a 0-d tensor (differentiable in ``unary`` and ``pairwise``).

    ``unary`` ``(N, K)``, ``pairwise`` ``(E, K, K)``, ``edges`` ``(E, 2)`` long,
    ``labels`` ``(N,)`` long.
    """
    score = unary.gather(1, labels[:, None]).sum()
    if len(edges):
        score = score + pairwise[torch.arange(len(edges)), labels[edges[:, 0]],
                                 labels[edges[:, 1]]].sum()
    return score


def graph_scores(unary: Tensor, pairwise: Tensor, edges: Tensor, labels: Tensor,
                 node_graph: Tensor, num_graphs: int) -> Tensor:
    """``(G,)`` score of ``labels`` within each graph of a disjoint union."""
    scores = torch.zeros(num_graphs, dtype=unary.dtype, device=unary.device)
    scores.index_add_(0, node_graph, unary.gather(1, labels[:, None]).squeeze(1))
    if len(edges):
        terms = pairwise[torch.arange(len(edges)), labels[edges[:, 0]], labels[edges[:, 1]]]
        scores.index_add_(0, node_graph[edges[:, 0]], terms)
    return scores


def exact_map(unary: Tensor, pairwise: Tensor, edges: Tensor) -> Tensor:
    """The exact argmax ``(N,)`` by enumerating all K^N labelings (K^N <= ``EXACT_LIMIT``).

    Ties go to the labeling that comes first in lexicographic order.
    """
    n, k = unary.shape
    if k ** n > EXACT_LIMIT:
        raise ValueError(f"exact_map: {k}^{n} labelings exceed the limit {EXACT_LIMIT}; "
                         "use approximate_map")
    states = torch.tensor(list(itertools.product(range(k), repeat=n)), dtype=torch.long,
                          device=unary.device).reshape(-1, n)
    scores = unary[torch.arange(n), states].sum(1)
    if len(edges):
        scores = scores + pairwise[torch.arange(len(edges)), states[:, edges[:, 0]],
                                   states[:, edges[:, 1]]].sum(1)
    return states[int(torch.argmax(scores))]


def merge_parallel_edges(pairwise: Tensor, edges: Tensor) -> tuple[Tensor, Tensor]:
    """One factor per unordered pair: ``(P, K, K)`` potentials over ``(P, 2)`` pairs (s < t).

    The factors of i -> j and j -> i (transposed) are summed, so that BP does not pass
    messages around the two-cycle they would form.
    """
    pairs, index, flipped = unordered_pairs(edges)
    oriented = torch.where(flipped[:, None, None], pairwise.transpose(1, 2), pairwise)
    merged = pairwise.new_zeros(len(pairs), *pairwise.shape[1:])
    merged.index_add_(0, index, oriented)
    return merged, pairs


def unordered_pairs(edges: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The ``(P, 2)`` unordered pairs (s < t) of directed ``edges`` ``(E, 2)``, the
    ``(E,)`` pair of each edge and the ``(E,)`` bool: the edge runs from t to s."""
    low, high = edges.min(1).values, edges.max(1).values
    pairs, index = torch.unique(torch.stack([low, high], 1), dim=0, return_inverse=True)
    return pairs, index, edges[:, 0] > edges[:, 1]


def per_directed_edge(values: Tensor, edges: Tensor) -> Tensor:
    """``(E, K, K)``: the ``(P, K, K)`` values of :func:`merge_parallel_edges`'s pairs
    on each directed edge, transposed where the edge runs from t to s."""
    _, index, flipped = unordered_pairs(edges)
    return torch.where(flipped[:, None, None], values[index].transpose(1, 2), values[index])


def exact_map_graphs(unary: Tensor, pairwise: Tensor, edges: Tensor,
                     node_graph: Tensor | None = None, num_graphs: int = 1) -> Tensor:
    """:func:`exact_map` of each graph of a disjoint union whose nodes are contiguous by
    graph (``node_graph`` ``(N,)`` non-decreasing; default one graph)."""
    if node_graph is None or num_graphs == 1:
        return exact_map(unary, pairwise, edges)
    return torch.cat([exact_map(unary[lo:hi], pairwise[mine], edges[mine] - lo)
                      for lo, hi, mine in graph_slices(edges, node_graph, num_graphs)])


def graph_slices(edges: Tensor, node_graph: Tensor, num_graphs: int
                 ) -> Iterator[tuple[int, int, Tensor]]:
    """Per graph of a disjoint union whose nodes are contiguous by graph (``node_graph``
    ``(N,)`` non-decreasing): its nodes ``lo:hi`` and the ``(E,)`` bool mask of its
    edges."""
    starts = torch.searchsorted(node_graph, torch.arange(num_graphs + 1,
                                                         device=node_graph.device))
    edge_graph = node_graph[edges[:, 0]]
    for g in range(num_graphs):
        yield int(starts[g]), int(starts[g + 1]), edge_graph == g


def max_product_bp(unary: Tensor, pairwise: Tensor, edges: Tensor, *, num_iterations: int = 30,
                   damping: float = 0.5, tolerance: float = 1e-6) -> Tensor:
    """Max-marginal beliefs ``(N, K)`` of damped loopy max-product BP (log domain).

    Parallel edges are merged first (:func:`merge_parallel_edges`); the messages of every
    factor to both its nodes are updated in parallel, mixed with the previous ones by
    ``damping``, and normalised to a zero maximum. Stops early once no message moves by
    more than ``tolerance``.
    """
    pairwise, edges = merge_parallel_edges(pairwise, edges)
    source, target = edges[:, 0], edges[:, 1]
    to_target = unary.new_zeros(len(edges), unary.shape[1])
    to_source = torch.zeros_like(to_target)
    for _ in range(num_iterations):
        belief = _beliefs(unary, source, target, to_source, to_target)
        cavity_source = belief[source] - to_source
        cavity_target = belief[target] - to_target
        new_target = (pairwise + cavity_source[:, :, None]).amax(1)
        new_source = (pairwise + cavity_target[:, None, :]).amax(2)
        new_target = damping * to_target + (1 - damping) * (
            new_target - new_target.amax(1, keepdim=True))
        new_source = damping * to_source + (1 - damping) * (
            new_source - new_source.amax(1, keepdim=True))
        change = max(float((new_target - to_target).abs().max()),
                     float((new_source - to_source).abs().max()))
        to_target, to_source = new_target, new_source
        if change < tolerance:
            break
    return _beliefs(unary, source, target, to_source, to_target)


def _beliefs(unary: Tensor, source: Tensor, target: Tensor, to_source: Tensor,
             to_target: Tensor) -> Tensor:
    belief = unary.clone()
    belief.index_add_(0, target, to_target)
    belief.index_add_(0, source, to_source)
    return belief


def greedy_colouring(num_nodes: int, edges: np.ndarray) -> np.ndarray:
    """``(N,)`` colour of each node such that no edge joins two nodes of one colour.

    Greedy in node order (at most max degree + 1 colours); computed once per graph.
    """
    neighbours: list[set[int]] = [set() for _ in range(num_nodes)]
    for s, t in np.asarray(edges, dtype=np.int64).tolist():
        neighbours[s].add(t)
        neighbours[t].add(s)
    colour = np.full(num_nodes, -1, dtype=np.int64)
    for node in range(num_nodes):
        taken = {colour[other] for other in neighbours[node]}
        colour[node] = next(c for c in itertools.count() if c not in taken)
    return colour


def icm(unary: Tensor, pairwise: Tensor, edges: Tensor, labels: Tensor, colours: Tensor, *,
        max_rounds: int = 50) -> Tensor:
    """Iterated conditional modes from ``labels`` ``(N,)``, one colour class at a time.

    ``colours`` ``(N,)`` long from :func:`greedy_colouring`. Returns the local optimum
    ``(N,)`` reached (no node can gain by changing its label alone), or the labeling
    after ``max_rounds`` rounds.
    """
    labels = labels.clone()
    if not len(edges):
        return unary.argmax(1)
    source, target = edges[:, 0], edges[:, 1]
    rows = torch.arange(len(edges), device=unary.device)
    classes = [colours == c for c in range(int(colours.max()) + 1)]
    for _ in range(max_rounds):
        changed = False
        for members in classes:
            local = unary.clone()
            local.index_add_(0, source, pairwise[rows, :, labels[target]])
            local.index_add_(0, target, pairwise[rows, labels[source], :])
            best, best_label = local.max(1)
            gain = best - local.gather(1, labels[:, None]).squeeze(1)
            move = members & (gain > _ICM_TOL)
            if bool(move.any()):
                labels[move] = best_label[move]
                changed = True
        if not changed:
            break
    return labels


def approximate_map(unary: Tensor, pairwise: Tensor, edges: Tensor, colours: Tensor,
                    node_graph: Tensor | None = None, num_graphs: int = 1, *,
                    num_iterations: int = 100, damping: float = 0.5, restarts: int = 16,
                    seed: int = 0, extra_starts: Sequence[Tensor] = ()) -> Tensor:
    """Approximate argmax ``(N,)``: ICM from the BP beliefs, the unary argmax,
    ``restarts`` random labelings (drawn from a generator seeded with ``seed``) and
    ``extra_starts`` (e.g. the true labels in loss-augmented inference, so that the
    hinge is never below its value at the truth).

    ``node_graph`` ``(N,)`` (default: all nodes in graph 0) picks the best start per
    graph of a disjoint union of ``num_graphs`` graphs. Exact when there are no edges.
    """
    if not len(edges):
        return unary.argmax(1)
    if node_graph is None:
        node_graph = torch.zeros(len(unary), dtype=torch.long, device=unary.device)
    beliefs = max_product_bp(unary, pairwise, edges, num_iterations=num_iterations,
                             damping=damping)
    generator = torch.Generator(device=unary.device).manual_seed(seed)
    starts = [beliefs.argmax(1), unary.argmax(1)] + [
        torch.randint(unary.shape[1], (len(unary),), generator=generator, device=unary.device)
        for _ in range(restarts)] + list(extra_starts)
    best = best_score = None
    for start in starts:
        labels = icm(unary, pairwise, edges, start, colours)
        score = graph_scores(unary, pairwise, edges, labels, node_graph, num_graphs)
        if best is None:
            best, best_score = labels, score
            continue
        better = score > best_score + _ICM_TOL
        best = torch.where(better[node_graph], labels, best)
        best_score = torch.where(better, score, best_score)
    return best


def exact_agreement(num_graphs: int = 200, *, num_nodes: int = 6, num_classes: int = 3,
                    edge_probability: float = 0.5, pairwise_scale: float = 1.0,
                    seed: int = 0) -> dict[str, float]:
    """How often :func:`approximate_map` finds the exact argmax on random graphs.

    Each graph: ``num_nodes`` nodes, each undirected pair joined with
    ``edge_probability`` (as two directed edges with their own potentials), unary and
    pairwise potentials standard normal (pairwise times ``pairwise_scale``). Returns
    ``{"same_argmax": fraction, "mean_gap": mean score gap to exact, "max_gap": ...}``.
    """
    generator = torch.Generator().manual_seed(seed)
    same, gaps = 0, []
    pairs = np.array(list(itertools.combinations(range(num_nodes), 2)), dtype=np.int64)
    for _ in range(num_graphs):
        keep = torch.rand(len(pairs), generator=generator).numpy() < edge_probability
        undirected = pairs[keep]
        edges_np = np.concatenate([undirected, undirected[:, ::-1]]).reshape(-1, 2)
        edges = torch.as_tensor(edges_np, dtype=torch.long)
        unary = torch.randn(num_nodes, num_classes, generator=generator, dtype=torch.float64)
        pairwise = pairwise_scale * torch.randn(len(edges), num_classes, num_classes,
                                                generator=generator, dtype=torch.float64)
        colours = torch.as_tensor(greedy_colouring(num_nodes, edges_np))
        exact = exact_map(unary, pairwise, edges)
        approx = approximate_map(unary, pairwise, edges, colours)
        gap = float(labeling_score(unary, pairwise, edges, exact)
                    - labeling_score(unary, pairwise, edges, approx))
        same += int(gap <= 1e-9)
        gaps.append(gap)
    return {"same_argmax": same / num_graphs, "mean_gap": float(np.mean(gaps)),
            "max_gap": float(np.max(gaps))}
