"""Table 2's evaluations: the published majority rows, the Cornell graphs, the script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ilcrf_pyro.data.cornell import load_cornell
from ilcrf_pyro.labeling.cornell_evaluation import cornell_cv, run_row, scene_graph
from ilcrf_pyro.labeling.metrics import MEASURES

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@pytest.mark.cornell
@pytest.mark.parametrize("room, expected", [("home", (29.38, 29.38, 5.88)),
                                            ("office", (26.23, 26.23, 5.88))])
def test_majority_row_reproduces_the_published_numbers(room, expected):
    result = cornell_cv(load_cornell(room), rows=["majority"], progress=False)
    row = result["rows"]["majority"]
    assert tuple(round(row[m], 2) for m in MEASURES) == expected
    assert sum(row["support"]) == result["num_evaluated"]


@pytest.mark.cornell
def test_cornell_graphs_keep_unevaluated_segments_unlabeled():
    dataset = load_cornell("home")
    scene = dataset.scenes[0]
    graph = scene_graph(scene, "home", "svmstruct")
    assert graph.num_nodes == scene.num_segments
    assert np.array_equal(graph.labeled, scene.evaluated)
    assert graph.num_edges == len(scene.edges)
    assert np.isfinite(graph.node_features).all()
    raw = scene_graph(scene, "home", "raw")
    assert raw.node_features.shape == (scene.num_segments, 52) and raw.num_edges == 0
    with pytest.raises(ValueError, match="only home has them"):
        scene_graph(load_cornell("office").scenes[0], "office", "svmstruct")


@pytest.mark.cornell
def test_office_context_is_reported_as_impossible_not_faked():
    result = cornell_cv(load_cornell("office"), rows=["context"], progress=False)
    assert result["rows"]["context"] is None
    assert "no segment position" in result["rows_reason"]["context"]


@pytest.mark.cornell
def test_unknown_rows_are_rejected():
    with pytest.raises(ValueError, match="unknown rows"):
        cornell_cv(load_cornell("office"), rows=["svm"], progress=False)
    office = load_cornell("office")
    train, test = office.split(0)
    for row, message in (("svm", "unknown row 'svm'"), ("context", "no context row on office")):
        with pytest.raises(ValueError, match=message):
            run_row(row, "office", train, test, office.same_object, 10.0, 1.0, {}, 0)


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXPERIMENTS / "labeling.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.mark.cornell
def test_cornell_quick_run_writes_table2(tmp_path):
    done = _run("--dataset", "cornell", "--room", "office", "--quick", "--serial", "--out",
                str(tmp_path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    done = _run("--dataset", "cornell", "--room", "home", "--quick", "--serial", "--out",
                str(tmp_path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    table = json.loads((tmp_path / "table2.json").read_text())
    assert set(table) == {"home", "office"}  # the second run kept the first room
    for room in ("home", "office"):
        for row in ("majority", "node_only", "node_only_raw"):
            assert all(0.0 <= table[room][row][m] <= 100.0 for m in MEASURES)
        assert (tmp_path / f"confusion_{room}.png").stat().st_size > 10_000
        details = json.loads((tmp_path / f"cornell_{room}.json").read_text())
        assert len(details["rows"]["node_only"]["per_fold"]) == 2
    assert all(0.0 <= table["home"]["context"][m] <= 100.0 for m in MEASURES)
    assert table["office"]["context"] is None and table["office"]["context_reason"]
    # every choice and its validation scores are in table2.json (nested CV)
    for fold in table["home"]["context"]["selection"]:
        assert fold["C"]["chosen"] in fold["C"]["grid"] == [1.0, 10.0]
        assert len(fold["C"]["validation_micro"]) == 2 and fold["edge_C"]["chosen"] == 1.0
    assert table["home"]["settings"]["selected_by"] == "micro on the inner validation folds"
    assert set(table["home"]["paired"]) == {"context_vs_node_only", "node_only_vs_node_only_raw",
                                            "node_only_vs_majority"}
    assert set(table["office"]["paired"]) == {"node_only_vs_node_only_raw",
                                              "node_only_vs_majority"}
    assert 0 < table["home"]["paired"]["context_vs_node_only"]["p_mcnemar"] <= 1
    assert table["home"]["node_only"]["fold_se"]["micro"] >= 0
    markdown = (tmp_path / "table2.md").read_text()
    assert "home context: C per fold" in markdown and "McNemar p" in markdown
    assert "published: SVM node only" in markdown and "77.97" in markdown
    assert not list(tmp_path.glob(".*"))  # no temp files left behind
    assert len(list((tmp_path / "tasks" / "cornell_home").glob("room-home_*.json"))) == 8


@pytest.fixture(scope="module")
def thor_quick_run(tmp_path_factory) -> Path:
    """The output folder of one ``labeling.py --dataset thor --quick`` run (defaults)."""
    out = tmp_path_factory.mktemp("thor_quick")
    done = _run("--dataset", "thor", "--quick", "--serial", "--out", str(out), cwd=out)
    assert done.returncode == 0, done.stderr
    return out


def test_thor_quick_run_writes_its_table(thor_quick_run):
    tmp_path = thor_quick_run
    result = json.loads((tmp_path / "table2_thor.json").read_text())
    assert {"chance", "appearance", "appearance_context", "ilcrf"} <= set(result["rows"])
    for name in ("ilcrf", "appearance_context"):
        assert (tmp_path / f"confusion_thor_{name}.png").stat().st_size > 10_000
    assert "Cornell" in (tmp_path / "table2_thor.md").read_text()
    assert result["settings"]["sitting_share"] is None


def test_thor_set_reaches_the_settings_and_is_checked(tmp_path):
    done = _run("--dataset", "thor", "--quick", "--serial", "--out", str(tmp_path),
                "--set", "sitting_share=0.8", "--set", "num_sweeps=2", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "table2_thor.json").read_text())
    assert (result["settings"]["sitting_share"], result["settings"]["num_sweeps"]) == (0.8, 2)
    for args, message in ((("--dataset", "thor", "--set", "max_epoch=3"), "unknown settings"),
                          (("--dataset", "thor", "--set", "sitting_share"), "KEY=VALUE"),
                          (("--dataset", "cornell", "--set", "C=3"), "thor only")):
        done = _run(*args, "--quick", "--serial", "--out", str(tmp_path / "bad"), cwd=tmp_path)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert "Traceback" not in done.stderr


def _compare(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXPERIMENTS / "compare_labeling.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def test_compare_labeling_pairs_two_runs_segment_by_segment(thor_quick_run, tmp_path):
    """The defaults against the conditional estimator: rows without affordance features
    are the same segment for segment (no discordant pair), the others' differences are
    their tables' differences; runs on other segments are refused by name."""
    other = tmp_path / "conditional"
    done = _run("--dataset", "thor", "--quick", "--serial", "--out", str(other),
                "--set", "affordance_estimator=conditional", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    done = _compare(str(thor_quick_run), str(other), "--out", str(tmp_path / "c.json"),
                    cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "c.json").read_text())
    a = json.loads((thor_quick_run / "table2_thor.json").read_text())
    b = json.loads((other / "table2_thor.json").read_text())
    assert set(result["rows"]) == set(a["rows"]) and result["num_segments"] == a["num_segments"]
    for row in ("chance", "max_class", "appearance", "appearance_context"):
        entry = result["rows"][row]
        assert entry["mcnemar"]["a_only"] == entry["mcnemar"]["b_only"] == 0, row
        assert all(entry["difference"][m] == 0.0 for m in MEASURES), row
    for row, entry in result["rows"].items():
        for m in MEASURES:
            assert entry["difference"][m] == pytest.approx(b["rows"][row][m] - a["rows"][row][m])
        assert 0.0 <= entry["mcnemar"]["p"] <= 1.0
    assert f"{'ilcrf':24s} B - A micro" in done.stdout
    b["seed"] = 7
    (tmp_path / "other_seed").mkdir()
    (tmp_path / "other_seed" / "table2_thor.json").write_text(json.dumps(b))
    for bad, message in ((tmp_path / "other_seed", "differ in ['seed']"),
                         (tmp_path / "missing", "not a labeling.py")):
        done = _compare(str(thor_quick_run), str(bad), cwd=tmp_path)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert "Traceback" not in done.stderr


def test_bad_data_folder_is_one_clear_error(tmp_path):
    done = _run("--dataset", "cornell", "--room", "home", "--quick", "--out", str(tmp_path),
                "--cornell-root", str(tmp_path / "nowhere"), cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.startswith("error: Cornell RGB-D data folder not found")
    assert "Traceback" not in done.stderr


def test_confusion_figure_is_drawn_and_checks_its_input(tmp_path):
    from ilcrf_pyro.plots import save_confusion

    path = save_confusion([[3, 1], [0, 2]], ["wall", "floor"], tmp_path / "c.png", title="t")
    assert path.stat().st_size > 5_000
    with pytest.raises(ValueError, match="confusion must be"):
        save_confusion([[1, 2]], ["wall"], tmp_path / "bad.png")


@pytest.mark.cornell
def test_office_context_check_measures_what_node_features_give(tmp_path):
    done = subprocess.run([sys.executable, str(EXPERIMENTS / "office_context.py"), "--quick",
                           "--out", str(tmp_path)], capture_output=True, text=True,
                          cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "office_context.json").read_text())
    proximity = result["proximity"]
    assert 0 < proximity["edge_rate"] < proximity["precision_at_edge_count"] < 1
    assert 0.5 < proximity["auc"] <= 1  # better than chance, from node features alone
    for row in (result["home"]["true_edges"], result["home"]["predicted_edges"],
                result["office"]["predicted_edges"]):
        assert all(0 <= row[name][m] <= 100 for name in ("node_only", "context")
                   for m in MEASURES)
        assert 0 < row["paired"]["mcnemar"]["p"] <= 1
    assert result["settings"]["quick"] and result["settings"]["folds"] == [0, 1]
    assert not list(tmp_path.glob(".*"))  # written atomically
