"""The LP relaxation of the labeler's MAP problem over the local polytope.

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

The LP is solved by HiGHS (``scipy.optimize.linprog``), one graph at a time; parallel
edges are merged first (:func:`~ilcrf_pyro.labeling.inference.merge_parallel_edges`),
so each unordered pair carries one ``(K, K)`` marginal, given back per directed edge.
On the Cornell home graphs (up to 58 labeled segments, 17 classes) a loss-augmented LP
takes 0.02-7 s, ten to twenty times BP + ICM.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch
from scipy.optimize import linprog
from torch import Tensor

from ilcrf_pyro.labeling.inference import graph_slices, icm, merge_parallel_edges


@dataclass(frozen=True)
class Relaxed:
    """A point of the local polytope and its objective.

    Attributes:
        nodes: ``(N, K)`` node marginals (rows sum to 1).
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
    merged, pairs = merge_parallel_edges(pairwise, edges)
    p = len(pairs)
    cost = -torch.cat([unary.reshape(-1), merged.reshape(-1)]).detach().cpu().numpy()
    solution = linprog(cost, A_eq=_constraints(n, k, pairs.cpu().numpy()),
                       b_eq=np.r_[np.ones(n), np.zeros(2 * p * k)], bounds=(0, 1),
                       method="highs")
    if solution.status != 0:
        raise RuntimeError(f"local_polytope_lp: HiGHS found no optimum ({solution.message})")
    x = torch.as_tensor(solution.x, dtype=unary.dtype, device=unary.device).clamp(0, 1)
    pair_marginals = x[n * k:].reshape(p, k, k)
    low, high = edges.min(1).values, edges.max(1).values
    index = torch.unique(torch.stack([low, high], 1), dim=0, return_inverse=True)[1]
    per_edge = pair_marginals[index]
    per_edge = torch.where((edges[:, 0] > edges[:, 1])[:, None, None],
                           per_edge.transpose(1, 2), per_edge)
    return Relaxed(x[:n * k].reshape(n, k), per_edge, -float(solution.fun))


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
