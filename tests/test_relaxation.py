"""The LP relaxation of the labeler's MAP: a point of the local polytope, an upper bound
on the exact score, tight on trees, and relaxed training equal to exact training there."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from ilcrf_pyro.labeling.crf import CRFLabeler
from ilcrf_pyro.labeling.graphs import SegmentGraph
from ilcrf_pyro.labeling.inference import exact_map, greedy_colouring, labeling_score
from ilcrf_pyro.labeling.relaxation import local_polytope_lp, lp_map, mip_map, roof_dual


def _potentials(seed, n, k, edges):
    gen = torch.Generator().manual_seed(seed)
    return (torch.randn(n, k, generator=gen, dtype=torch.float64),
            torch.randn(len(edges), k, k, generator=gen, dtype=torch.float64))


def _loopy(seed, n=6, p=0.6):
    rng = np.random.default_rng(seed)
    pairs = np.array([pair for pair in itertools.combinations(range(n), 2)
                      if rng.random() < p], dtype=np.int64).reshape(-1, 2)
    return torch.as_tensor(np.concatenate([pairs, pairs[:, ::-1]]))


def _chain(n):
    pairs = torch.tensor([[i, i + 1] for i in range(n - 1)])
    return torch.cat([pairs, pairs.flip(1)])


@pytest.mark.parametrize("seed", range(8))
def test_the_optimum_lies_in_the_local_polytope_and_bounds_the_map_score(seed):
    edges = _loopy(seed)
    unary, pairwise = _potentials(seed, 6, 3, edges)
    relaxed = local_polytope_lp(unary, pairwise, edges)
    nodes, pair = relaxed.nodes, relaxed.edges
    assert (nodes >= 0).all() and (pair >= 0).all()
    assert torch.allclose(nodes.sum(1), torch.ones(6, dtype=torch.float64), atol=1e-7)
    assert torch.allclose(pair.sum(2), nodes[edges[:, 0]], atol=1e-7)
    assert torch.allclose(pair.sum(1), nodes[edges[:, 1]], atol=1e-7)
    objective = float((unary * nodes).sum() + (pairwise * pair).sum())
    assert relaxed.value == pytest.approx(objective, abs=1e-7)
    exact = float(labeling_score(unary, pairwise, edges, exact_map(unary, pairwise, edges)))
    assert relaxed.value >= exact - 1e-7


@pytest.mark.parametrize("seed", range(6))
def test_on_a_chain_the_relaxation_is_tight_and_its_rounding_is_the_map(seed):
    edges = _chain(7)
    unary, pairwise = _potentials(100 + seed, 7, 4, edges)
    relaxed = local_polytope_lp(unary, pairwise, edges)
    exact = exact_map(unary, pairwise, edges)
    assert relaxed.value == pytest.approx(float(labeling_score(unary, pairwise, edges, exact)),
                                          abs=1e-7)
    assert torch.equal(relaxed.nodes.argmax(1), exact)
    assert torch.allclose(relaxed.nodes, torch.nn.functional.one_hot(exact, 4).double(),
                          atol=1e-7)
    colours = torch.as_tensor(greedy_colouring(7, edges.numpy()))
    assert torch.equal(lp_map(unary, pairwise, edges, colours), exact)


def test_a_frustrated_cycle_has_a_fractional_optimum_above_every_labeling():
    # three nodes that each want to differ from both neighbours, two labels: no labeling
    # satisfies all three edges, the uniform half-half point does
    edges = torch.tensor([[0, 1], [1, 2], [2, 0]])
    unary = torch.zeros(3, 2, dtype=torch.float64)
    pairwise = (1.0 - torch.eye(2, dtype=torch.float64)).expand(3, 2, 2)
    relaxed = local_polytope_lp(unary, pairwise, edges)
    assert relaxed.value == pytest.approx(3.0)
    assert torch.allclose(relaxed.nodes, torch.full((3, 2), 0.5, dtype=torch.float64))
    exact = float(labeling_score(unary, pairwise, edges, exact_map(unary, pairwise, edges)))
    assert exact == pytest.approx(2.0)


def test_lp_map_solves_each_graph_of_a_union_on_its_own():
    graphs = [_chain(5), _loopy(3, n=5), _chain(5)]
    edges = torch.cat([e + 5 * i for i, e in enumerate(graphs)])
    unary, pairwise = _potentials(7, 15, 3, edges)
    node_graph = torch.arange(3).repeat_interleave(5)
    colours = torch.as_tensor(greedy_colouring(15, edges.numpy()))
    union = lp_map(unary, pairwise, edges, colours, node_graph, 3)
    start = 0
    for i, own in enumerate(graphs):
        mine = slice(start, start + len(own))
        alone = lp_map(unary[5 * i:5 * i + 5], pairwise[mine], own,
                       torch.as_tensor(greedy_colouring(5, own.numpy())))
        assert torch.equal(union[5 * i:5 * i + 5], alone)
        start += len(own)


@pytest.mark.parametrize("seed", range(8))
def test_mip_map_is_the_exact_map_on_loopy_graphs(seed):
    """The integer program gives the enumerated MAP's score on loopy graphs, where the
    LP relaxation need not be tight, and on the frustrated cycle whose LP optimum is
    fractional."""
    edges = _loopy(seed)
    unary, pairwise = _potentials(200 + seed, 6, 3, edges)
    exact = exact_map(unary, pairwise, edges)
    found = mip_map(unary, pairwise, edges)
    assert float(labeling_score(unary, pairwise, edges, found)) == pytest.approx(
        float(labeling_score(unary, pairwise, edges, exact)), abs=1e-9)
    cycle = torch.tensor([[0, 1], [1, 2], [2, 0]])
    repel = (1.0 - torch.eye(2, dtype=torch.float64)).expand(3, 2, 2)
    labels = mip_map(torch.zeros(3, 2, dtype=torch.float64), repel, cycle)
    assert float(labeling_score(torch.zeros(3, 2, dtype=torch.float64), repel, cycle,
                                labels)) == pytest.approx(2.0)


def test_mip_map_solves_each_graph_of_a_union_and_keeps_isolated_nodes_at_their_argmax():
    graphs = [_loopy(4, n=5), _chain(5)]
    edges = torch.cat([e + 5 * i for i, e in enumerate(graphs)])
    unary, pairwise = _potentials(9, 12, 3, edges)  # nodes 10, 11: no edges
    node_graph = torch.tensor([0] * 5 + [1] * 5 + [2, 3])
    union = mip_map(unary, pairwise, edges, node_graph, 4)
    start = 0
    for i, own in enumerate(graphs):
        mine = slice(start, start + len(own))
        part = unary[5 * i:5 * i + 5]
        assert torch.equal(union[5 * i:5 * i + 5],
                           exact_map(part, pairwise[mine], own))
        start += len(own)
    assert torch.equal(union[10:], unary[10:].argmax(1))


def _random_chains(seed, num_graphs=5, n=6):
    rng = np.random.default_rng(seed)
    edges = _chain(n).numpy()
    return [SegmentGraph(f"chain{g}", rng.normal(size=(n, 3)), edges,
                         rng.normal(size=(len(edges), 2)), rng.integers(0, 2, n))
            for g in range(num_graphs)]


def test_relaxed_training_equals_exact_training_on_chains():
    # on trees the loss-augmented LP is tight, so BCFW takes the same steps; two classes
    # keep the first step's argmax (every label flipped) unique
    graphs = _random_chains(0)
    fits = {inference: CRFLabeler("full", num_classes=2, C=10.0, max_epochs=8,
                                  inference=inference, dtype="float64").fit(graphs)
            for inference in ("exact", "lp")}
    for name, weights in fits["exact"].weights_.items():
        assert torch.allclose(weights, fits["lp"].weights_[name], atol=1e-6), name
    assert fits["lp"].objective_trace_ == pytest.approx(fits["exact"].objective_trace_,
                                                        abs=1e-6)
    for a, b in zip(fits["exact"].predict(graphs), fits["lp"].predict(graphs), strict=True):
        assert np.array_equal(a, b)


def test_mip_training_equals_exact_training_on_loopy_graphs():
    """The integer program is the exact MAP, so training and prediction with it take
    enumeration's steps on loopy graphs (where the LP need not be tight); two classes keep
    the first step's argmax (every label flipped) unique."""
    rng = np.random.default_rng(4)
    graphs = []
    for g in range(4):
        edges = _loopy(20 + g, n=5).numpy()
        graphs.append(SegmentGraph(f"loopy{g}", rng.normal(size=(5, 3)), edges,
                                   rng.normal(size=(len(edges), 2)), rng.integers(0, 2, 5)))
    fits = {inference: CRFLabeler("full", num_classes=2, C=10.0, max_epochs=6,
                                  inference=inference, dtype="float64").fit(graphs)
            for inference in ("exact", "mip")}
    for name, weights in fits["exact"].weights_.items():
        assert torch.allclose(weights, fits["mip"].weights_[name], atol=1e-6), name
    for a, b in zip(fits["exact"].predict(graphs), fits["mip"].predict(graphs), strict=True):
        assert np.array_equal(a, b)


def test_relaxed_training_on_loopy_graphs_is_deterministic_and_predicts_every_segment():
    rng = np.random.default_rng(4)
    graphs = []
    for g in range(4):
        edges = _loopy(g, n=7).numpy()
        graphs.append(SegmentGraph(f"loopy{g}", rng.normal(size=(7, 3)), edges,
                                   rng.normal(size=(len(edges), 2)), rng.integers(0, 3, 7)))
    first, second = (CRFLabeler("full", num_classes=3, C=10.0, max_epochs=4, inference="lp",
                                dtype="float64").fit(graphs) for _ in range(2))
    for name, weights in first.weights_.items():
        assert torch.equal(weights, second.weights_[name])
    predicted = first.predict(graphs)
    assert [len(p) for p in predicted] == [7] * 4
    assert all(((p >= 0) & (p < 3)).all() for p in predicted)


def _linearised_lp(unary, pairwise, edges):
    """max sum c_a y_a + sum c_ab z_ab over y in [0, 1], max(0, y_a + y_b - 1) <= z_ab <=
    min(y_a, y_b), by HiGHS: the relaxation the roof dual solves, stated directly."""
    from scipy.optimize import linprog

    from ilcrf_pyro.labeling.inference import merge_parallel_edges

    n, k = unary.shape
    merged, pairs = merge_parallel_edges(pairwise, edges)
    terms = [(int(s) * k + i, int(t) * k + j, float(merged[p, i, j]))
             for p, (s, t) in enumerate(pairs.tolist()) for i in range(k) for j in range(k)]
    num, rows = n * k, []
    for z, (a, b, _) in enumerate(terms):
        for coefficients, bound in (({num + z: 1, a: -1}, 0.0), ({num + z: 1, b: -1}, 0.0),
                                    ({a: 1, b: 1, num + z: -1}, 1.0)):
            row = np.zeros(num + len(terms))
            for column, value in coefficients.items():
                row[column] = value
            rows.append((row, bound))
    cost = -np.concatenate([unary.numpy().ravel(), [c for _, _, c in terms]])
    solution = linprog(cost, A_ub=np.array([r for r, _ in rows]),
                       b_ub=np.array([b for _, b in rows]), bounds=(0, 1), method="highs")
    return -solution.fun


@pytest.mark.parametrize("seed", range(8))
def test_the_roof_dual_is_the_linearised_lp_and_half_integral(seed):
    edges = _loopy(50 + seed, n=5)
    unary, pairwise = _potentials(50 + seed, 5, 3, edges)
    relaxed = roof_dual(unary, pairwise, edges)
    assert relaxed.value == pytest.approx(_linearised_lp(unary, pairwise, edges), rel=1e-9,
                                          abs=1e-9)
    assert set(np.unique(2 * relaxed.nodes.numpy())) <= {0.0, 1.0, 2.0}
    nodes, pair = relaxed.nodes, relaxed.edges
    objective = float((unary * nodes).sum() + (pairwise * pair).sum())
    assert relaxed.value == pytest.approx(objective, abs=1e-9)
    low = (nodes[edges[:, 0]][:, :, None] + nodes[edges[:, 1]][:, None, :] - 1).clamp(min=0)
    high = torch.minimum(nodes[edges[:, 0]][:, :, None], nodes[edges[:, 1]][:, None, :])
    assert (pair >= low - 1e-12).all() and (pair <= high + 1e-12).all()
    # without the one-class constraint the relaxation is looser than the local polytope
    assert relaxed.value >= local_polytope_lp(unary, pairwise, edges).value - 1e-7


def test_the_roof_dual_is_exact_on_attractive_potentials():
    # all pairwise terms >= 0 (submodular as a minimisation): the cut is the optimum
    edges = _loopy(9, n=5)
    unary, pairwise = _potentials(9, 5, 2, edges)
    pairwise = pairwise.abs()
    relaxed = roof_dual(unary, pairwise, edges)
    best = max(float((unary.reshape(-1) * y).sum()
                     + sum(float(pairwise[e].reshape(-1) @ torch.outer(
                         y.reshape(5, 2)[s], y.reshape(5, 2)[t]).reshape(-1))
                           for e, (s, t) in enumerate(edges.tolist())))
               for y in torch.cartesian_prod(*[torch.tensor([0.0, 1.0],
                                                            dtype=torch.float64)] * 10))
    assert relaxed.value == pytest.approx(best, abs=1e-9)
    assert set(np.unique(relaxed.nodes.numpy())) <= {0.0, 1.0}


def test_qpbo_training_is_deterministic_and_no_better_than_its_truth():
    graphs = _random_chains(3, num_graphs=4)
    first, second = (CRFLabeler("full", num_classes=2, C=10.0, max_epochs=6, inference="qpbo",
                                dtype="float64").fit(graphs) for _ in range(2))
    for name, weights in first.weights_.items():
        assert torch.equal(weights, second.weights_[name])
    # the relaxed hinge is >= 0 (the truth is feasible), so the objective is >= 0
    assert all(value >= -1e-9 for value in first.objective_trace_)
    assert [len(p) for p in first.predict(graphs)] == [6] * 4
