"""The labeler head: inference against enumeration, the hinge's gradient, training,
unlabeled segments, errors, files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ilcrf_pyro.labeling.binning import QuantileStumps
from ilcrf_pyro.labeling.crf import CRFLabeler, hamming_weights, structured_hinge
from ilcrf_pyro.labeling.graphs import UNLABELED, SegmentGraph
from ilcrf_pyro.labeling.inference import (
    approximate_map,
    exact_agreement,
    exact_map,
    greedy_colouring,
    icm,
    labeling_score,
    merge_parallel_edges,
)
from ilcrf_pyro.labeling.metrics import labeling_metrics, most_confused


def _random_graph(rng, n, k, name="g", p=0.5):
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)
                      if rng.random() < p], dtype=np.int64).reshape(-1, 2)
    edges = np.concatenate([pairs, pairs[:, ::-1]])
    return SegmentGraph(name, rng.normal(size=(n, 3)), edges, rng.normal(size=(len(edges), 2)),
                        rng.integers(0, k, n))


# ----------------------------------------------------------------------- inference
@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0])
def test_approximate_map_matches_exact_on_small_random_graphs(scale):
    result = exact_agreement(100, num_nodes=6, num_classes=3, pairwise_scale=scale, seed=1)
    assert result["same_argmax"] >= 0.95, result


def test_approximate_map_matches_exact_on_denser_graphs_with_more_classes():
    result = exact_agreement(60, num_nodes=7, num_classes=4, edge_probability=0.6, seed=2)
    assert result["same_argmax"] >= 0.95, result


def test_exact_map_is_the_argmax_of_the_score():
    gen = torch.Generator().manual_seed(0)
    unary = torch.randn(4, 3, generator=gen, dtype=torch.float64)
    edges = torch.tensor([[0, 1], [1, 2], [2, 3], [3, 0], [1, 0]])
    pairwise = torch.randn(5, 3, 3, generator=gen, dtype=torch.float64)
    best = exact_map(unary, pairwise, edges)
    grid = torch.cartesian_prod(*[torch.arange(3)] * 4)
    scores = torch.stack([labeling_score(unary, pairwise, edges, y) for y in grid])
    assert labeling_score(unary, pairwise, edges, best) == pytest.approx(float(scores.max()))


def test_icm_reaches_a_local_optimum_and_never_lowers_the_score():
    rng = np.random.default_rng(3)
    graph = _random_graph(rng, 12, 4, p=0.4)
    edges = torch.as_tensor(np.array(graph.edges))
    gen = torch.Generator().manual_seed(3)
    unary = torch.randn(12, 4, generator=gen, dtype=torch.float64)
    pairwise = torch.randn(len(edges), 4, 4, generator=gen, dtype=torch.float64)
    colours = torch.as_tensor(greedy_colouring(12, graph.edges))
    assert not (colours[edges[:, 0]] == colours[edges[:, 1]]).any()
    start = torch.zeros(12, dtype=torch.long)
    result = icm(unary, pairwise, edges, start, colours)
    best = labeling_score(unary, pairwise, edges, result)
    assert best >= labeling_score(unary, pairwise, edges, start)
    for i in range(12):
        for label in range(4):
            moved = result.clone()
            moved[i] = label
            assert labeling_score(unary, pairwise, edges, moved) <= best + 1e-9


def test_merging_parallel_edges_keeps_every_score():
    gen = torch.Generator().manual_seed(4)
    edges = torch.tensor([[0, 1], [1, 0], [2, 1], [0, 2]])
    pairwise = torch.randn(4, 3, 3, generator=gen, dtype=torch.float64)
    merged, pairs = merge_parallel_edges(pairwise, edges)
    assert pairs.tolist() == [[0, 1], [0, 2], [1, 2]]
    unary = torch.zeros(3, 3, dtype=torch.float64)
    for y in torch.cartesian_prod(*[torch.arange(3)] * 3):
        assert labeling_score(unary, merged, pairs, y) == pytest.approx(
            float(labeling_score(unary, pairwise, edges, y)))


def test_approximate_map_picks_the_best_start_per_graph_of_a_union():
    rng = np.random.default_rng(5)
    graphs = [_random_graph(rng, 5, 3, name=f"g{i}") for i in range(6)]
    gen = torch.Generator().manual_seed(5)
    unary = [torch.randn(5, 3, generator=gen, dtype=torch.float64) for _ in graphs]
    pairwise = [torch.randn(g.num_edges, 3, 3, generator=gen, dtype=torch.float64)
                for g in graphs]
    edges = torch.cat([torch.as_tensor(np.array(g.edges)) + 5 * i for i, g in enumerate(graphs)])
    node_graph = torch.arange(6).repeat_interleave(5)
    colours = torch.as_tensor(greedy_colouring(30, edges.numpy()))
    union = approximate_map(torch.cat(unary), torch.cat(pairwise), edges, colours, node_graph, 6)
    for i, graph in enumerate(graphs):
        e = torch.as_tensor(np.array(graph.edges))
        assert labeling_score(unary[i], pairwise[i], e, union[5 * i:5 * i + 5]) == pytest.approx(
            float(labeling_score(unary[i], pairwise[i], e, exact_map(unary[i], pairwise[i], e))))


# ----------------------------------------------------------------------- the hinge
def test_structured_hinge_gradient_passes_gradcheck():
    gen = torch.Generator().manual_seed(6)
    unary = torch.randn(3, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    pairwise = torch.randn(4, 3, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    edges = torch.tensor([[0, 1], [1, 0], [1, 2], [2, 0]])
    labels = torch.tensor([0, 2, 1])
    weights = torch.tensor([1.0, 0.5, 2.0], dtype=torch.float64)

    def hinge(u, p):
        return structured_hinge(u, p, edges, labels, weights, inference="exact")

    assert torch.autograd.gradcheck(hinge, (unary, pairwise), eps=1e-6, atol=1e-6)


def test_structured_hinge_is_the_enumerated_maximum():
    gen = torch.Generator().manual_seed(7)
    unary = torch.randn(3, 2, generator=gen, dtype=torch.float64)
    pairwise = torch.randn(2, 2, 2, generator=gen, dtype=torch.float64)
    edges = torch.tensor([[0, 1], [2, 1]])
    labels = torch.tensor([1, 0, 1])
    weights = torch.ones(3, dtype=torch.float64)
    truth = float(labeling_score(unary, pairwise, edges, labels))
    worst = max(float(labeling_score(unary, pairwise, edges, y)) + float((y != labels).sum())
                for y in torch.cartesian_prod(*[torch.arange(2)] * 3))
    hinge = structured_hinge(unary, pairwise, edges, labels, weights, inference="exact")
    assert float(hinge) == pytest.approx(worst - truth)


# ----------------------------------------------------------------------- training
def _separable(rng, num_graphs=6, n=8, k=3):
    graphs = []
    for g in range(num_graphs):
        labels = rng.integers(0, k, n)
        features = np.eye(k)[labels] * 2.0 + rng.normal(0.0, 0.3, size=(n, k))
        graphs.append(SegmentGraph(f"toy{g}", features, np.zeros((0, 2), np.int64),
                                   np.zeros((0, 1)), labels))
    return graphs


def test_node_only_training_separates_a_separable_toy():
    graphs = _separable(np.random.default_rng(8))
    labeler = CRFLabeler("none", C=10.0, max_epochs=50).fit(graphs)
    assert labeler.score(graphs) == 1.0
    assert labeler.score(_separable(np.random.default_rng(9))) == 1.0
    trace, gaps = labeler.objective_trace_, labeler.duality_gap_trace_
    assert trace[-1] < 0.25 * trace[0]
    # the duality gap bounds the distance to the optimum and shrinks as BCFW goes on
    assert gaps[-1] < 0.05 * trace[-1] < gaps[0]


def _context_toy(rng, num_graphs, k=2):
    """Chains whose node features say nothing; an edge feature says 'same class'."""
    graphs = []
    for g in range(num_graphs):
        n = 6
        labels = np.repeat(rng.integers(0, k, 2), 3)
        labels[0] = 0  # the first node is always class 0 and says so
        labels[:3] = 0
        nodes = np.zeros((n, 2))
        nodes[0, 0] = 1.0
        pairs = np.array([[i, i + 1] for i in range(n - 1)])
        edges = np.concatenate([pairs, pairs[:, ::-1]])
        same = (labels[edges[:, 0]] == labels[edges[:, 1]]).astype(float)
        graphs.append(SegmentGraph(f"chain{g}", nodes, edges,
                                   np.column_stack([same, 1.0 - same]), labels))
    return graphs


@pytest.mark.parametrize("context", ["full", "parsimonious"])
def test_context_training_solves_what_node_features_cannot(context):
    train = _context_toy(np.random.default_rng(10), 12)
    test = _context_toy(np.random.default_rng(11), 12)
    node_only = CRFLabeler("none", num_classes=2, C=1000.0, max_epochs=30).fit(train)
    labeler = CRFLabeler(context, num_classes=2, C=1000.0, max_epochs=60,
                         same_object=np.eye(2), num_assoc=1).fit(train)
    assert labeler.score(train) == 1.0
    assert labeler.score(test) == 1.0
    assert node_only.score(test) < 0.9


def test_exact_and_approximate_training_agree_on_small_graphs():
    train = _context_toy(np.random.default_rng(12), 6)
    exact = CRFLabeler("full", num_classes=2, C=1000.0, max_epochs=20,
                       inference="exact").fit(train)
    approx = CRFLabeler("full", num_classes=2, C=1000.0, max_epochs=20).fit(train)
    test = _context_toy(np.random.default_rng(21), 6)
    for graphs in (train, test):
        for a, b in zip(exact.predict(graphs), approx.predict(graphs), strict=True):
            assert np.array_equal(a, b)


def test_training_is_deterministic():
    graphs = _context_toy(np.random.default_rng(13), 6)
    a = CRFLabeler("full", num_classes=2, max_epochs=5, seed=3).fit(graphs)
    b = CRFLabeler("full", num_classes=2, max_epochs=5, seed=3).fit(graphs)
    assert all(torch.equal(a.weights_[k], b.weights_[k]) for k in a.weights_)


def test_unlabeled_segments_are_ignored_in_training_but_predicted():
    rng = np.random.default_rng(14)
    graphs = _separable(rng, num_graphs=4)
    padded = []
    for graph in graphs:
        extra = rng.normal(5.0, 3.0, size=(3, graph.node_features.shape[1]))
        padded.append(SegmentGraph(graph.name, np.vstack([graph.node_features, extra]),
                                   graph.edges, graph.edge_features,
                                   np.concatenate([graph.labels, [UNLABELED] * 3])))
    plain = CRFLabeler("none", num_classes=3, max_epochs=20).fit(graphs)
    with_unlabeled = CRFLabeler("none", num_classes=3, max_epochs=20).fit(padded)
    assert torch.allclose(plain.weights_["node"], with_unlabeled.weights_["node"])
    predictions = with_unlabeled.predict(padded)
    assert [len(p) for p in predictions] == [g.num_nodes for g in padded]
    assert with_unlabeled.score(padded) == plain.score(graphs)


def test_extra_node_columns_need_no_code_change():
    graphs = _separable(np.random.default_rng(15))
    extended = [g.with_node_features(np.ones((g.num_nodes, 2))) for g in graphs]
    labeler = CRFLabeler("none", max_epochs=20).fit(extended)
    assert labeler.n_features_in_ == 5
    assert labeler.weights_["node"].shape == (6, 3)
    with pytest.raises(ValueError, match="fitted on 5"):
        labeler.predict(graphs)


# ----------------------------------------------------------------------- errors
def test_graphs_reject_non_finite_features_naming_graph_and_segment():
    with pytest.raises(ValueError, match=r"graph 'room_1': segment 7 has non-finite node "
                                         r"feature 1 \(height\)"):
        SegmentGraph("room_1", [[0.0, 1.0], [0.0, np.nan]], np.zeros((0, 2), np.int64),
                     np.zeros((0, 0)), segment_ids=[3, 7], feature_names=("width", "height"))
    with pytest.raises(ValueError, match=r"edge 0 .* non-finite edge feature"):
        SegmentGraph("room_1", np.zeros((2, 1)), [[0, 1]], [[np.inf]])
    with pytest.raises(ValueError, match="must join two different segments"):
        SegmentGraph("room_1", np.zeros((2, 1)), [[0, 0]], [[1.0]])
    with pytest.raises(ValueError, match="labels must have shape"):
        SegmentGraph("room_1", np.zeros((2, 1)), np.zeros((0, 2), np.int64), np.zeros((0, 1)),
                     labels=[0])


def test_unknown_classes_are_named():
    graphs = _separable(np.random.default_rng(16))
    bad = SegmentGraph("odd", graphs[0].node_features, graphs[0].edges,
                       graphs[0].edge_features, np.full(graphs[0].num_nodes, 5))
    with pytest.raises(ValueError, match="graph 'odd': segment 0 has unknown class 5"):
        CRFLabeler("none", num_classes=3).fit([*graphs, bad])
    labeler = CRFLabeler("none", max_epochs=5).fit(graphs)
    with pytest.raises(ValueError, match="unknown class 5"):
        labeler.score([bad])


@pytest.mark.parametrize("settings, match", [
    ({"context": "crf"}, "context must be one of"),
    ({"loss": "hamming"}, "loss must be one of"),
    ({"C": 0.0}, "C must be"),
    ({"max_epochs": 0}, "max_epochs"),
    ({"solver": "cutting_plane"}, "solver must be one of"),
    ({"solver": "one_slack", "epsilon": 0.0}, "epsilon must be"),
    ({"context": "parsimonious"}, "needs same_object"),
])
def test_bad_settings_are_reported(settings, match):
    with pytest.raises(ValueError, match=match):
        CRFLabeler(**settings).fit(_separable(np.random.default_rng(17)))


def test_unfitted_and_unlabeled_inputs_are_reported():
    graphs = _separable(np.random.default_rng(18))
    with pytest.raises(ValueError, match="not fitted"):
        CRFLabeler().predict(graphs)
    bare = SegmentGraph("bare", np.zeros((2, 3)), np.zeros((0, 2), np.int64), np.zeros((0, 1)))
    with pytest.raises(ValueError, match="have no labels"):
        CRFLabeler().fit([bare])


def test_labeler_is_a_scikit_learn_estimator():
    import inspect

    from sklearn.base import clone
    from sklearn.model_selection import ParameterGrid

    graphs = _separable(np.random.default_rng(20))
    labeler = CRFLabeler("full", num_classes=3, C=5.0, max_epochs=8)
    assert set(labeler.get_params()) == set(inspect.signature(CRFLabeler).parameters)
    copy = clone(labeler)
    assert copy is not labeler and copy.get_params() == labeler.get_params()
    assert copy.set_params(C=2.0, seed=3) is copy and (copy.C, copy.seed) == (2.0, 3)
    assert labeler.C == 5.0
    fitted = clone(labeler).fit(graphs)
    assert not hasattr(clone(fitted), "weights_")  # a clone is unfitted
    # a grid over its arguments, as a user's model selection would run it
    scores = [labeling_metrics(np.concatenate([g.labels for g in graphs]), np.concatenate(
        clone(labeler).set_params(**p).fit(graphs).predict(graphs)), 3)["micro"]
              for p in ParameterGrid({"C": [0.1, 10.0]})]
    assert len(scores) == 2 and all(0.0 <= v <= 100.0 for v in scores)
    with pytest.raises(ValueError, match="Invalid parameter"):
        labeler.set_params(c=1.0)
    assert repr(CRFLabeler("full", C=5.0, same_object=np.eye(2, dtype=bool))) == \
        "CRFLabeler(C=5.0, context='full', same_object=<(2, 2) mask>)"


# ----------------------------------------------------------------------- files
def test_save_and_load_round_trip(tmp_path):
    graphs = _context_toy(np.random.default_rng(19), 6)
    labeler = CRFLabeler("parsimonious", num_classes=2, same_object=np.eye(2), num_assoc=1,
                         max_epochs=10).fit(graphs)
    path = labeler.save(tmp_path / "labeler.pt")
    loaded = CRFLabeler.load(path)
    assert loaded.get_params()["context"] == "parsimonious"
    for a, b in zip(labeler.predict(graphs), loaded.predict(graphs), strict=True):
        assert np.array_equal(a, b)
    assert list(tmp_path.iterdir()) == [path]
    (tmp_path / "junk.pt").write_bytes(b"not a labeler")
    with pytest.raises(ValueError, match="not a readable CRFLabeler file"):
        CRFLabeler.load(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError):
        CRFLabeler.load(tmp_path / "missing.pt")


# ----------------------------------------------------------------------- binning, metrics
def test_quantile_stumps_are_cumulative_and_fitted_on_training_graphs_only():
    rng = np.random.default_rng(20)
    train = [SegmentGraph("a", rng.normal(size=(200, 2)), np.zeros((0, 2), np.int64),
                          np.zeros((0, 1)), feature_names=("x", "y"))]
    stumps = QuantileStumps(5).fit(train)
    (binned,) = stumps.transform(train)
    bits = binned.node_features.reshape(200, 2, 4)
    assert np.all(np.diff(bits, axis=2) >= 0)  # non-decreasing in b
    assert np.allclose(bits.mean(0), [[0.2, 0.4, 0.6, 0.8]] * 2, atol=0.01)
    assert binned.feature_names[:2] == ("x<=q1", "x<=q2")
    far = SegmentGraph("b", np.full((1, 2), 100.0), np.zeros((0, 2), np.int64), np.zeros((0, 1)))
    assert stumps.transform([far])[0].node_features.sum() == 0


def test_metrics_follow_the_published_majority_row():
    truth = np.array([0] * 6 + [1] * 3 + [2] + [UNLABELED] * 4)
    predicted = np.zeros(len(truth), dtype=int)
    metrics = labeling_metrics(truth, predicted, 3)
    assert metrics["micro"] == pytest.approx(60.0)
    assert metrics["macro_precision"] == pytest.approx(60.0)  # only class 0 is predicted
    assert metrics["macro_recall"] == pytest.approx(100.0 / 3)
    assert metrics["num_segments"] == 10
    assert np.sum(metrics["confusion"]) == 10
    assert most_confused(metrics["confusion"], ["a", "b", "c"])[0] == {
        "truth": "b", "predicted": "a", "count": 3}


def test_hamming_weights_give_each_segment_class_or_graph_one_share():
    """micro: 1 per segment; macro: every class present the same total; graph: every graph
    the same total (Koppula et al.'s per-scene loss); each sums to the segment count."""
    labels = [torch.tensor([0, 0, 1]), torch.tensor([1, 2, 2, 2, 0, 0, 0]), torch.tensor([2])]
    n = 11
    micro, macro, graph = (hamming_weights(labels, loss, 4) for loss in ("micro", "macro",
                                                                          "graph"))
    for weights in (micro, macro, graph):
        assert [len(w) for w in weights] == [3, 7, 1]
        assert float(torch.cat(weights).sum()) == pytest.approx(n)
    assert all(bool((w == 1).all()) for w in micro)
    pooled, classes = torch.cat(macro), torch.cat(labels)
    totals = [float(pooled[classes == k].sum()) for k in range(3)]
    assert totals == pytest.approx([n / 3] * 3)
    assert [float(w.sum()) for w in graph] == pytest.approx([n / 3] * 3)
    assert all(torch.allclose(w, w[0].expand_as(w)) for w in graph)
    with pytest.raises(ValueError, match="loss"):
        hamming_weights(labels, "segments", 4)


def test_the_graph_loss_is_the_micro_loss_where_every_graph_has_one_size():
    graphs = [SegmentGraph(f"g{i}", np.random.default_rng(i).normal(size=(4, 3)),
                           np.zeros((0, 2), dtype=np.int64), np.zeros((0, 1)),
                           np.random.default_rng(10 + i).integers(0, 3, 4)) for i in range(5)]
    fits = [CRFLabeler(loss=loss, C=3.0, max_epochs=20, dtype="float64").fit(graphs)
            for loss in ("micro", "graph")]
    assert torch.equal(fits[0].weights_["node"], fits[1].weights_["node"])
    big = SegmentGraph("big", np.random.default_rng(7).normal(size=(12, 3)),
                       np.zeros((0, 2), dtype=np.int64), np.zeros((0, 1)),
                       np.random.default_rng(8).integers(0, 3, 12))
    unequal = [*graphs[:4], big]
    fits = [CRFLabeler(loss=loss, C=3.0, max_epochs=20, dtype="float64").fit(unequal)
            for loss in ("micro", "graph")]
    assert not torch.allclose(fits[0].weights_["node"], fits[1].weights_["node"])


# ------------------------------------------------------------ the one-slack cutting plane
def _objective(labeler, graphs):
    """J = 1/2 ||W||^2 + C / n sum_g hinge_g of a fitted labeler's ``weights_`` (micro
    loss, exact decoding), from the documented weight shapes."""
    hinge, count = 0.0, 0
    k = len(labeler.classes_)
    for graph in graphs:
        nodes = torch.as_tensor(np.hstack([graph.node_features, np.ones((graph.num_nodes, 1))]))
        unary = nodes @ labeler.weights_["node"]
        if "edge" in labeler.weights_:
            edges = torch.tensor(graph.edges)
            pairwise = (torch.tensor(graph.edge_features)
                        @ labeler.weights_["edge"]).reshape(-1, k, k)
        else:  # node-only: the edges do not count
            edges, pairwise = torch.zeros(0, 2, dtype=torch.long), unary.new_zeros(0, k, k)
        labels = torch.tensor(graph.labels)
        hinge += float(structured_hinge(unary, pairwise, edges, labels,
                                        torch.ones(len(labels), dtype=unary.dtype)))
        count += len(labels)
    norm = sum(float((w ** 2).sum()) for w in labeler.weights_.values())
    return 0.5 * norm + labeler.C / count * hinge


@pytest.mark.parametrize("context, inference", [("none", "exact"), ("full", "exact"),
                                                ("full", "approximate")])
def test_one_slack_reaches_the_objective_of_block_frank_wolfe(context, inference):
    """Both solvers minimise one J: the cutting plane, run to a tight stop, ends at least
    as low as 400 BCFW passes, within 0.1 % of them, in a few iterations, and labels alike."""
    train = _context_toy(np.random.default_rng(30), 8)
    settings = dict(num_classes=2, C=10.0, inference=inference, dtype="float64")
    bcfw = CRFLabeler(context, max_epochs=400, tolerance=1e-6, **settings).fit(train)
    one_slack = CRFLabeler(context, solver="one_slack", epsilon=1e-6, max_epochs=400,
                           **settings).fit(train)
    reached, reference = _objective(one_slack, train), _objective(bcfw, train)
    assert reference - 1e-3 * reference <= reached <= reference + 1e-9
    assert len(one_slack.objective_trace_) < 50
    assert one_slack.duality_gap_trace_[-1] <= 10.0 * 1e-6
    if inference == "exact":  # its trace is J at its own weights
        assert one_slack.objective_trace_[-1] == pytest.approx(reached, rel=1e-9)
    test = _context_toy(np.random.default_rng(31), 8)
    for a, b in zip(bcfw.predict(test), one_slack.predict(test), strict=True):
        assert np.array_equal(a, b)


def test_one_slack_stops_at_its_epsilon_and_is_deterministic():
    train = _separable(np.random.default_rng(32))
    loose = CRFLabeler("none", C=10.0, solver="one_slack", epsilon=0.05).fit(train)
    tight = CRFLabeler("none", C=10.0, solver="one_slack", epsilon=1e-5).fit(train)
    # the stop: the last pass's duality gap is below C * epsilon, the ones before are not
    assert loose.duality_gap_trace_[-1] <= 10.0 * 0.05 < min(loose.duality_gap_trace_[:-1])
    assert len(loose.objective_trace_) < len(tight.objective_trace_) <= 100
    # the working set's dual lower-bounds the optimum, so the gaps are never negative
    # with exact decoding, and J at the stop is within the gap of the tight run's
    assert min(tight.duality_gap_trace_) >= -1e-6
    assert loose.objective_trace_[-1] - loose.duality_gap_trace_[-1] <= (
        tight.objective_trace_[-1] + 1e-6)
    again = CRFLabeler("none", C=10.0, solver="one_slack", epsilon=0.05).fit(train)
    assert all(torch.equal(loose.weights_[k], again.weights_[k]) for k in loose.weights_)
