"""Relaxations of the labeler's MAP problem: the local polytope's LP, and the roof dual.

MAP in the pairwise CRF of :mod:`~ilcrf_pyro.labeling.inference`,

    max_y sum_i unary[i, y_i] + sum_e pairwise[e, y_{s_e}, y_{t_e}],

is the integer program ``max <theta, mu>`` over one-hot node and pair indicators. Its
relaxation lets ``mu`` be any point of the local polytope: node marginals ``mu_i``
``(K,)`` on the simplex and pair marginals ``mu_ij`` ``(K, K)`` >= 0 whose rows and
columns sum to ``mu_i`` and ``mu_j``. The LP's value is an upper bound on the MAP score,
equal to it wherever the optimum is integral (always on trees).

Finley & Joachims (ICML 2008) train structural SVMs on non-submodular models with this
relaxation in the loss-augmented inference: the relaxed hinge is convex in the weights
and never below the exact one, and a model trained on it is pushed towards potentials on
which the relaxation is tight. Koppula et al. (NIPS 2011) trained the Cornell context
model with a relaxation of the same kind. :class:`~ilcrf_pyro.labeling.crf.CRFLabeler`
uses it with ``inference="lp"``: training on the fractional optimum, prediction by
:func:`lp_map` (the LP's node marginals rounded by their argmax, then polished by ICM,
so that no single-segment change improves the labeling).

:func:`roof_dual` is the relaxation that Koppula et al. trained with (QPBO): every
(segment, class) indicator is a binary variable of its own, without the constraint that
a segment takes exactly one class, and ``y_a y_b`` is linearised (``max(0, y_a + y_b -
1) <= z_ab <= min(y_a, y_b)``). Its optimum is half-integral and is a minimum s-t cut
of the QPBO graph (Hammer, Hansen & Simeone 1984; Kolmogorov & Rother 2007), computed by
OR-Tools' max-flow on capacities scaled to int64 (their total 2^52, so the rounding is
~1e-16 of it; scipy's ``maximum_flow`` casts to int32, too coarse for this).

The LP is solved by HiGHS (``scipy.optimize.linprog``), one graph at a time; parallel
edges are merged first (:func:`~ilcrf_pyro.labeling.inference.merge_parallel_edges`),
so each unordered pair carries one ``(K, K)`` marginal, given back per directed edge.
On the Cornell home graphs (17 classes) an LP training pass costs about twenty BP + ICM
passes (``experiments/labeling_solvers.py`` at 20 passes: 1,237-1,916 s per fold task
against 68-86 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch
from ortools.graph.python import max_flow
from scipy.optimize import Bounds, LinearConstraint, linprog, milp
from torch import Tensor

from ilcrf_pyro.labeling.inference import (
    graph_slices,
    icm,
    merge_parallel_edges,
    per_directed_edge,
)

#: The roof dual's capacities are scaled so that their total is this (int64 max-flow).
_FLOW_SCALE = float(2 ** 52)


@dataclass(frozen=True)
class Relaxed:
    """An optimum of a relaxation and its objective.

    Attributes:
        nodes: ``(N, K)`` node marginals (rows sum to 1 in the local polytope; the roof
            dual's indicators need not).
        edges: ``(E, K, K)`` pair marginals per directed edge (``[e, k, l]``: source
            in k, target in l); their row sums are the source's marginal, their column
            sums the target's.
        value: the LP objective ``<theta, mu>`` (an upper bound on the MAP score).
    """

    nodes: Tensor
    edges: Tensor
    value: float


def local_polytope_lp(unary: Tensor, pairwise: Tensor, edges: Tensor) -> Relaxed:
    """The LP relaxation's optimum for one graph.

    ``unary`` ``(N, K)``, ``pairwise`` ``(E, K, K)``, ``edges`` ``(E, 2)`` long (module
    docstring for the LP).

    Raises:
        RuntimeError: HiGHS did not report an optimum (its message included).
    """
    n, k = unary.shape
    if not len(edges):
        labels = unary.argmax(1)
        nodes = torch.nn.functional.one_hot(labels, k).to(unary.dtype)
        return Relaxed(nodes, unary.new_zeros(0, k, k), float(unary.amax(1).sum()))
    cost, rows, right, pairs = _local_polytope(unary, pairwise, edges)
    p = len(pairs)
    solution = linprog(cost, A_eq=rows, b_eq=right, bounds=(0, 1), method="highs")
    if solution.status != 0:
        raise RuntimeError(f"local_polytope_lp: HiGHS found no optimum ({solution.message})")
    x = torch.as_tensor(solution.x, dtype=unary.dtype, device=unary.device).clamp(0, 1)
    return Relaxed(x[:n * k].reshape(n, k), per_directed_edge(x[n * k:].reshape(p, k, k), edges),
                   -float(solution.fun))


def roof_dual(unary: Tensor, pairwise: Tensor, edges: Tensor) -> Relaxed:
    """The optimum of Koppula et al.'s relaxation (module docstring) for one graph.

    ``unary`` ``(N, K)``, ``pairwise`` ``(E, K, K)``, ``edges`` ``(E, 2)``. The result's
    ``nodes`` ``(N, K)`` hold indicators in {0, 1/2, 1} whose rows need not sum to 1,
    ``edges`` the linearised products, ``value`` the relaxed objective, an upper bound
    on the MAP score.
    """
    n, k = unary.shape
    num = n * k
    merged, pairs = merge_parallel_edges(pairwise, edges)
    theta = unary.detach().cpu().double().numpy().ravel()
    c_unary = theta.copy()
    c_pair = merged.detach().cpu().double().numpy().reshape(-1)
    classes = np.arange(k)
    pr = pairs.cpu().numpy()
    a = np.broadcast_to((pr[:, 0, None] * k + classes)[:, :, None], (len(pr), k, k)).ravel()
    b = np.broadcast_to((pr[:, 1, None] * k + classes)[:, None, :], (len(pr), k, k)).ravel()
    attract = c_pair > 0
    # c y_a y_b with c > 0 is c y_a - c [y_a = 1, y_b = 0]: its unary part joins y_a's
    np.add.at(c_unary, a[attract], c_pair[attract])
    # nodes 0..num-1 are the literals y_a, num..2num-1 their complements, then s and t;
    # a cut edge u -> v (u with s, v with t) pays its capacity; each term enters twice,
    # halved, once on the literals and once on their complements (QPBO's symmetric graph)
    source, sink = 2 * num, 2 * num + 1
    lit, neg = np.arange(num), num + np.arange(num)
    # -c_a y_a costs loss = -c_a on [y_a = 1] when c_a < 0; when c_a > 0 it is -c_a plus
    # gain = c_a on [y_a = 0]
    gain, loss = np.clip(c_unary, 0, None), np.clip(-c_unary, 0, None)
    repel = c_pair < 0
    tails = [np.full(num, source), neg, lit, np.full(num, source),
             b[attract], num + a[attract], num + b[repel], num + a[repel]]
    heads = [lit, np.full(num, sink), np.full(num, sink), neg,
             a[attract], num + b[attract], a[repel], b[repel]]
    caps = [loss, loss, gain, gain, c_pair[attract], c_pair[attract], -c_pair[repel],
            -c_pair[repel]]
    capacity = 0.5 * np.concatenate(caps)
    scale = _FLOW_SCALE / max(float(capacity.sum()), 1e-300)
    flow = max_flow.SimpleMaxFlow()
    flow.add_arcs_with_capacity(np.concatenate(tails).astype(np.int64),
                                np.concatenate(heads).astype(np.int64),
                                np.round(capacity * scale).astype(np.int64))
    status = flow.solve(source, sink)
    if status != flow.OPTIMAL:
        raise RuntimeError(f"roof_dual: the max-flow solver returned status {status}")
    source_side = np.zeros(2 * num + 2, dtype=bool)
    source_side[flow.get_source_side_min_cut()] = True
    # y_a = 1 when its literal is cut off from s and its complement is not; 1/2 if both
    # or neither
    y = 0.5 * ((~source_side[lit]).astype(float) + source_side[neg].astype(float))
    ya, yb = y[a], y[b]
    z = np.where(attract, np.minimum(ya, yb), np.maximum(0.0, ya + yb - 1.0))
    value = float(theta @ y + c_pair @ z)
    nodes = torch.as_tensor(y.reshape(n, k), dtype=unary.dtype, device=unary.device)
    pair = torch.as_tensor(z.reshape(-1, k, k), dtype=unary.dtype, device=unary.device)
    return Relaxed(nodes, per_directed_edge(pair, edges), value)



def _local_polytope(unary: Tensor, pairwise: Tensor, edges: Tensor
                    ) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray, Tensor]:
    """One graph's MAP as ``min cost . x`` over the local polytope ``rows x = right``,
    0 <= x <= 1: x is the ``(N K,)`` node marginals, then the ``(P K K,)`` marginals of
    the P unordered ``pairs`` (parallel edges merged)."""
    n, k = unary.shape
    merged, pairs = merge_parallel_edges(pairwise, edges)
    cost = -torch.cat([unary.reshape(-1), merged.reshape(-1)]).detach().cpu().double().numpy()
    right = np.r_[np.ones(n), np.zeros(2 * len(pairs) * k)]
    return cost, _constraints(n, k, pairs.cpu().numpy()), right, pairs


def _constraints(n: int, k: int, pairs: np.ndarray) -> sp.csr_matrix:
    """The equality constraints: N normalisation rows, then for every pair (s, t) K rows
    ``sum_l mu_st[k, l] = mu_s[k]`` and K rows ``sum_k mu_st[k, l] = mu_t[l]``."""
    p = len(pairs)
    pair_columns = n * k + np.arange(p * k * k).reshape(p, k, k)
    classes = np.arange(k)
    source_rows = n + np.arange(p)[:, None] * k + classes          # (p, K): row of (s, k)
    target_rows = n + p * k + np.arange(p)[:, None] * k + classes  # (p, K): row of (t, l)
    rows = [np.repeat(np.arange(n), k),
            np.broadcast_to(source_rows[:, :, None], (p, k, k)).ravel(),
            np.broadcast_to(target_rows[:, None, :], (p, k, k)).ravel(),
            source_rows.ravel(), target_rows.ravel()]
    columns = [np.arange(n * k), pair_columns.ravel(), pair_columns.ravel(),
               (pairs[:, 0, None] * k + classes).ravel(), (pairs[:, 1, None] * k + classes).ravel()]
    values = [np.ones(n * k), np.ones(p * k * k), np.ones(p * k * k),
              -np.ones(p * k), -np.ones(p * k)]
    return sp.csr_matrix((np.concatenate(values), (np.concatenate(rows), np.concatenate(columns))),
                         shape=(n + 2 * p * k, n * k + p * k * k))


def mip_map(unary: Tensor, pairwise: Tensor, edges: Tensor,
            node_graph: Tensor | None = None, num_graphs: int = 1, *,
            time_limit: float | None = None) -> Tensor:
    """The exact MAP labeling ``(N,)``: the local polytope's LP with integral node
    marginals, solved by HiGHS' branch and bound (``scipy.optimize.milp``), one graph of
    the union at a time (``node_graph`` as in :func:`lp_map`). With one-hot node
    marginals the marginalisation rows force every pair marginal to the product of its
    two, so the program is MAP itself: Koppula et al. decoded the Cornell context model
    with such an integer program (GLPK's).

    ``time_limit``: seconds per graph (None: none); a graph whose search stops there
    raises ``RuntimeError`` rather than giving back a labeling that is not the MAP.
    """
    if not len(edges):
        return unary.argmax(1)
    if node_graph is None:
        node_graph = torch.zeros(len(unary), dtype=torch.long, device=unary.device)
    labels = unary.argmax(1)
    options = {} if time_limit is None else {"time_limit": float(time_limit)}
    for lo, hi, mine in graph_slices(edges, node_graph, num_graphs):
        if not bool(mine.any()):
            continue
        n, k = hi - lo, unary.shape[1]
        cost, rows, right, pairs = _local_polytope(unary[lo:hi], pairwise[mine],
                                                   edges[mine] - lo)
        integral = np.r_[np.ones(n * k), np.zeros(len(pairs) * k * k)]
        solution = milp(cost, constraints=LinearConstraint(rows, right, right),
                        integrality=integral, bounds=Bounds(0, 1), options=options)
        if solution.status != 0 or solution.x is None:
            raise RuntimeError(f"mip_map: HiGHS found no optimum for the graph of nodes "
                               f"{lo}..{hi - 1} ({solution.message})")
        nodes = torch.as_tensor(solution.x[:n * k].reshape(n, k), device=unary.device)
        labels[lo:hi] = nodes.argmax(1)
    return labels


def lp_map(unary: Tensor, pairwise: Tensor, edges: Tensor, colours: Tensor,
           node_graph: Tensor | None = None, num_graphs: int = 1) -> Tensor:
    """A labeling ``(N,)`` from the relaxation: each graph's LP node marginals rounded by
    their argmax, then ICM (``colours`` ``(N,)`` from
    :func:`~ilcrf_pyro.labeling.inference.greedy_colouring`). Exact wherever the LP's
    optimum is integral.

    ``node_graph`` ``(N,)`` non-decreasing graph index of each node of a disjoint union
    (default: one graph); each graph's LP is solved on its own.
    """
    if not len(edges):
        return unary.argmax(1)
    if node_graph is None:
        node_graph = torch.zeros(len(unary), dtype=torch.long, device=unary.device)
    rounded = unary.argmax(1)
    for lo, hi, mine in graph_slices(edges, node_graph, num_graphs):
        if bool(mine.any()):
            relaxed = local_polytope_lp(unary[lo:hi], pairwise[mine], edges[mine] - lo)
            rounded[lo:hi] = relaxed.nodes.argmax(1)
    return icm(unary, pairwise, edges, rounded, colours)
