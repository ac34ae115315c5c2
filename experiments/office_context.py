"""Can the office get an object-object context row from its node features alone?

    python experiments/office_context.py --out DIR [--quick] [--cornell-root PATH]

The office features carry no x/y position and the data has no office edge graph (the
``context`` row of ``experiments/labeling.py`` is None there). Home has the same 52 node
features *and* its svm-struct edges (segments closer than 0.15 m), so home measures what
node features alone can give, on its original 4 folds:

1. ``"proximity"``: how well the node features predict the 0.15 m edges. A logistic
   regression on per-pair features (``|f_i - f_j|``, ``f_i + f_j`` of the 52 columns and
   the segment-number gap), fitted on the training scenes of each fold and scored on
   the test scenes: ROC AUC, average precision, and the precision when each test scene
   keeps as many top pairs as it has true edges.
2. ``"home"``: the ``full`` CRF on the raw node features binned into 10 quantile stumps
   (the office node-only row's features), with edge features of ten geometric and colour
   columns of both segments and their differences, binned the same way, on (a) home's
   true edges and (b) the predicted ones (each scene keeps the training scenes' edge
   rate of its pairs); against node-only on the same node features, paired
   (:func:`~ilcrf_pyro.labeling.metrics.paired_comparison`).
3. ``"office"``: (b) on office, the edge model fitted on all home scenes, against
   office node-only.

A feasibility check, not a Table 2 row: every fit uses ``C`` = 10 and ``edge_C`` = 1
(home node-only's and context's usual choices), nothing is chosen. Writes
``DIR/office_context.json`` atomically; ``--quick``: two folds, few passes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import average_precision_score, roc_auc_score
from sklearn.preprocessing import StandardScaler

from ilcrf_pyro.data.cornell import NUM_CLASSES, NUM_FOLDS, CornellScene, load_cornell
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.labeling.binning import QuantileStumps
from ilcrf_pyro.labeling.crf import CRFLabeler
from ilcrf_pyro.labeling.graphs import SegmentGraph
from ilcrf_pyro.labeling.metrics import labeling_metrics, paired_comparison, summary

#: The node columns whose pair values make the edge features.
EDGE_COLUMNS = ("centroid_z0", "normal_z0", "horizontalExtent0", "zExtent0",
                "distance_from_wall0", "HAvg0", "SAvg0", "VAvg0", "planarness0", "linearness0")
SETTINGS = {"C": 10.0, "edge_C": 1.0, "epochs": {"none": 100, "full": 40}}
QUICK = {"folds": (0, 1), "epochs": {"none": 10, "full": 3}}


def pair_features(scene: CornellScene) -> tuple[np.ndarray, np.ndarray]:
    """``(pairs (P, 2), features (P, 105))`` over all unordered segment pairs."""
    i, j = np.triu_indices(scene.num_segments, 1)
    f = scene.node_features
    gap = np.abs(scene.segment_ids[i] - scene.segment_ids[j])[:, None]
    return np.c_[i, j], np.hstack([np.abs(f[i] - f[j]), f[i] + f[j], gap])


def true_pairs(scene: CornellScene, pairs: np.ndarray) -> np.ndarray:
    """``(P,)`` bool: the pair is an svm-struct edge."""
    edges = {tuple(e) for e in np.sort(scene.edges, 1).tolist()}
    return np.array([tuple(p) in edges for p in pairs.tolist()])


class ProximityModel:
    """The logistic edge predictor of the module docstring, fitted on scenes with edges."""

    def __init__(self, scenes: list[CornellScene]):
        features, labels = [], []
        for scene in scenes:
            pairs, values = pair_features(scene)
            features.append(values)
            labels.append(true_pairs(scene, pairs))
        features, labels = np.concatenate(features), np.concatenate(labels)
        self.scaler = StandardScaler().fit(features)
        self.model = LogisticRegression(max_iter=3000).fit(self.scaler.transform(features),
                                                           labels)
        self.edge_rate = float(labels.mean())

    def scores(self, scene: CornellScene) -> tuple[np.ndarray, np.ndarray]:
        pairs, features = pair_features(scene)
        return pairs, self.model.predict_proba(self.scaler.transform(features))[:, 1]

    def edges(self, scene: CornellScene) -> np.ndarray:
        """``(E, 2)`` the scene's top pairs, ``edge_rate`` of them."""
        pairs, scores = self.scores(scene)
        keep = max(1, round(self.edge_rate * len(pairs)))
        return pairs[np.argsort(-scores, kind="stable")[:keep]]


def graph(scene: CornellScene, room: str, edges: np.ndarray, columns: list[int]) -> SegmentGraph:
    """The scene on ``edges`` (both directions) with the pair features of ``columns``."""
    edges = np.vstack([edges, edges[:, ::-1]]).astype(np.int64)
    f = scene.node_features[:, columns]
    a, b = f[edges[:, 0]], f[edges[:, 1]]
    return SegmentGraph(f"{room}/scene_{scene.scene}", scene.node_features, edges,
                        np.hstack([np.abs(a - b), a, b]), scene.labels, scene.segment_ids)


def run_fold(train, test, room, edges_of, columns, epochs, seed) -> dict:
    """Truth and the predictions of node-only and of the context CRF on one fold."""
    train_graphs = [graph(s, room, edges_of(s), columns) for s in train]
    test_graphs = [graph(s, room, edges_of(s), columns) for s in test]
    stumps = QuantileStumps(10, nodes=True, edges=True).fit(train_graphs)
    train_graphs, test_graphs = stumps.transform(train_graphs), stumps.transform(test_graphs)
    out = {"truth": np.concatenate([s.labels[s.evaluated] for s in test]),
           "scene": np.concatenate([np.full(int(s.evaluated.sum()), s.scene) for s in test])}
    for context in ("none", "full"):
        labeler = CRFLabeler(context, num_classes=NUM_CLASSES, C=SETTINGS["C"],
                             edge_C=SETTINGS["edge_C"], max_epochs=epochs[context],
                             seed=seed, dtype="float64")
        predicted = labeler.fit(train_graphs).predict(test_graphs)
        out[context] = np.concatenate([p[s.evaluated]
                                       for p, s in zip(predicted, test, strict=True)])
    return out


def compare(folds: list[dict], seed: int) -> dict:
    """Pooled measures of node-only and context, and their paired comparison."""
    pooled = {key: np.concatenate([fold[key] for fold in folds])
              for key in ("truth", "scene", "none", "full")}
    return {"node_only": summary(labeling_metrics(pooled["truth"], pooled["none"],
                                                  NUM_CLASSES)),
            "context": summary(labeling_metrics(pooled["truth"], pooled["full"], NUM_CLASSES)),
            "paired": paired_comparison(pooled["truth"], pooled["full"], pooled["none"],
                                        pooled["scene"], NUM_CLASSES, seed=seed)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--cornell-root", type=Path, default=None,
                        help="the Cornell data folder (default: load_cornell's search)")
    parser.add_argument("--quick", action="store_true", help="two folds, few passes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    torch.set_num_threads(1)
    try:
        home, office = (load_cornell(room, args.cornell_root) for room in ("home", "office"))
    except (FileNotFoundError, ValueError) as error:
        print(f"office_context.py: {error}", file=sys.stderr)
        return 2
    folds = QUICK["folds"] if args.quick else tuple(range(NUM_FOLDS))
    epochs = QUICK["epochs"] if args.quick else SETTINGS["epochs"]
    columns = [list(home.feature_names).index(name) for name in EDGE_COLUMNS]
    truth, scores, precision, runs = [], [], [], {"true": [], "predicted": []}
    for fold in folds:
        train, test = home.split(fold)
        model = ProximityModel(train)
        for scene in test:
            pairs, score = model.scores(scene)
            labels = true_pairs(scene, pairs)
            truth.append(labels)
            scores.append(score)
            top = np.argsort(-score, kind="stable")[:int(labels.sum())]
            precision.append(float(labels[top].mean()))
        runs["true"].append(run_fold(train, test, "home", lambda s: np.unique(
            np.sort(s.edges, 1), axis=0), columns, epochs, args.seed))
        runs["predicted"].append(run_fold(train, test, "home", model.edges, columns, epochs,
                                          args.seed))
    truth, scores = np.concatenate(truth), np.concatenate(scores)
    everywhere = ProximityModel(home.scenes)
    office_folds = [run_fold(*office.split(fold), "office", everywhere.edges, columns, epochs,
                             args.seed) for fold in folds]
    result = {
        "proximity": {"pairs": len(truth), "edges": int(truth.sum()),
                      "edge_rate": float(truth.mean()), "auc": float(roc_auc_score(truth, scores)),
                      "average_precision": float(average_precision_score(truth, scores)),
                      "precision_at_edge_count": float(np.mean(precision))},
        "home": {"true_edges": compare(runs["true"], args.seed),
                 "predicted_edges": compare(runs["predicted"], args.seed)},
        "office": {"predicted_edges": compare(office_folds, args.seed)},
        "settings": {**SETTINGS, "epochs": epochs, "folds": list(folds),
                     "edge_columns": list(EDGE_COLUMNS), "seed": args.seed,
                     "quick": args.quick},
        "seconds": time.perf_counter() - start,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "office_context.json", json.dumps(result, indent=1) + "\n")
    print(json.dumps({key: result[key] for key in ("proximity",)}, indent=1))
    for room, rows in (("home", result["home"]), ("office", result["office"])):
        for edges, row in rows.items():
            test = row["paired"]
            print(f"{room} {edges}: node-only {row['node_only']['micro']:.2f}, context "
                  f"{row['context']['micro']:.2f} micro (McNemar p {test['mcnemar']['p']:.2g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
