"""Repeated cross-validation on Cornell: shuffled splits by scene, each with its own nested
CV, and their spread beside the fixed split (``labeling.py --repeats``)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PathCollection

from ilcrf_pyro.data.cornell import load_cornell
from ilcrf_pyro.labeling import cornell_evaluation
from ilcrf_pyro.labeling.cornell_evaluation import cornell_cv, repeated_cv
from ilcrf_pyro.labeling.metrics import MEASURES
from ilcrf_pyro.plots import plot_split_spread, save_split_spread

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
#: Small settings: one C (no inner folds), a few passes, two of the four folds.
SMALL = {"C_grid": (10.0,), "epochs": {"none": 5}, "folds": (0, 1), "progress": False}


@pytest.fixture(scope="module")
def office():
    return load_cornell("office")


@pytest.fixture(scope="module")
def repeated(office):
    return repeated_cv(office, repeats=3, rows=("majority", "node_only"), **SMALL)


@pytest.mark.cornell
def test_each_split_is_the_cross_validation_of_its_shuffled_dataset(office, repeated):
    assert repeated["settings"]["repeats"] == 3 and repeated["settings"]["split_seeds"] == [0, 1, 2]
    assert repeated["failures"] == []
    for seed, split in enumerate(repeated["splits"]):
        shuffled = office.shuffled(seed)
        single = cornell_cv(shuffled, rows=("majority", "node_only"), **SMALL)
        assert split["fold_scenes"] == shuffled.folds
        assert single["settings"]["fold_scheme"] == f"shuffled:{seed}"
        for row in ("majority", "node_only"):
            for m in MEASURES:
                assert split["rows"][row][m] == pytest.approx(single["rows"][row][m], abs=1e-12)
            assert split["rows"][row]["fold_se"] == single["rows"][row]["fold_se"]
        assert split["rows"]["node_only"]["chosen"] == [{"C": 10.0}, {"C": 10.0}]
        assert split["rows"]["majority"]["chosen"] == [{}, {}]
    # the splits differ, so the measures do (three different test sets)
    assert len({split["rows"]["node_only"]["micro"] for split in repeated["splits"]}) == 3


@pytest.mark.cornell
def test_the_spread_is_the_statistics_of_the_splits(repeated):
    for row in ("majority", "node_only"):
        spread = repeated["rows"][row]
        assert spread["num_splits"] == 3
        for m in MEASURES:
            values = np.array([split["rows"][row][m] for split in repeated["splits"]])
            assert spread["mean"][m] == pytest.approx(values.mean())
            assert spread["sd"][m] == pytest.approx(values.std(ddof=1))
            assert spread["min"][m] == values.min() and spread["max"][m] == values.max()
    json.dumps(repeated, allow_nan=False)  # plain JSON


@pytest.mark.cornell
def test_a_failed_task_leaves_its_split_out_and_is_reported(office, monkeypatch):
    real = cornell_evaluation.evaluate_fold_row

    def flaky(row, room, train, test, *args, **kwargs):
        if row == "node_only" and [s.scene for s in test] == office.shuffled(1).folds[0]:
            raise RuntimeError("fold lost")
        return real(row, room, train, test, *args, **kwargs)

    monkeypatch.setattr(cornell_evaluation, "evaluate_fold_row", flaky)
    result = repeated_cv(office, repeats=2, rows=("node_only",), **SMALL)
    assert result["splits"][0]["rows"]["node_only"] is not None
    assert result["splits"][1]["rows"]["node_only"] is None
    spread = result["rows"]["node_only"]
    assert spread["num_splits"] == 1 and spread["sd"] == {m: None for m in MEASURES}
    assert spread["mean"]["micro"] == result["splits"][0]["rows"]["node_only"]["micro"]
    assert result["failures"] == [{"room": "office", "fold_scheme": "shuffled:1", "fold": 0,
                                   "model": "node_only", "seed": 0,
                                   "error": "RuntimeError: fold lost"}]


@pytest.mark.cornell
def test_rows_the_room_cannot_run_and_bad_arguments(office):
    result = repeated_cv(office, repeats=1, rows=("context",), **SMALL)
    assert result["rows"] == {"context": None}
    assert result["rows_reason"]["context"] == cornell_evaluation.NO_CONTEXT_REASON
    assert result["splits"][0]["rows"] == {"context": None}
    for repeats in (0, 1.5, True):
        with pytest.raises(ValueError, match=r"repeated_cv \(office\): repeats must be an "
                                             r"integer >= 1"):
            repeated_cv(office, repeats=repeats, **SMALL)
    with pytest.raises(ValueError, match="unknown rows"):
        repeated_cv(office, repeats=1, rows=("svm",), **SMALL)


@pytest.mark.cornell
def test_the_spread_figure(repeated, tmp_path):
    path = save_split_spread(repeated, tmp_path / "splits.png",
                             fixed={"node_only": {m: 50.0 for m in MEASURES}},
                             published={"node_only": (77.97, 69.44, 66.23)})
    assert path.stat().st_size > 10_000 and not list(tmp_path.glob(".*"))
    ax = plot_split_spread(repeated, "node_only", published=(77.97, 69.44, 66.23))
    dots = [c for c in ax.collections if isinstance(c, PathCollection)]
    for k, m in enumerate(MEASURES):  # split dots at x = k, then the published star
        x, y = dots[2 * k].get_offsets().T
        np.testing.assert_allclose(np.sort(y), sorted(s["rows"]["node_only"][m]
                                                      for s in repeated["splits"]))
        assert np.all(np.abs(x - k) < 0.3)
        assert dots[2 * k + 1].get_offsets()[0].tolist() == [k, (77.97, 69.44, 66.23)[k]]
    with pytest.raises(ValueError, match="row 'context' is not in the result"):
        plot_split_spread(repeated, "context")


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXPERIMENTS / "labeling.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.mark.cornell
def test_the_script_writes_the_spread_beside_the_fixed_split(office, tmp_path):
    done = _run("--dataset", "cornell", "--room", "office", "--quick", "--serial",
                "--repeats", "2", "--out", str(tmp_path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    table = json.loads((tmp_path / "table2.json").read_text())["office"]
    assert table["settings"]["fold_scheme"] == "contiguous"
    details = json.loads((tmp_path / "cornell_office_repeated.json").read_text())
    fixed = json.loads((tmp_path / "cornell_office.json").read_text())["rows"]
    compact = table["repeated"]
    assert compact["repeats"] == 2 and set(compact["rows"]) == {"majority", "node_only"}
    for row in ("majority", "node_only"):
        scores = [split["rows"][row] for split in details["splits"]]
        published = cornell_evaluation.published("office", row)
        for k, m in enumerate(MEASURES):
            assert compact["rows"][row]["mean"][m] == round(details["rows"][row]["mean"][m], 2)
            assert compact["rows"][row]["above_fixed_split"][m] == \
                sum(s[m] > fixed[row][m] for s in scores)
            assert compact["rows"][row]["at_least_published"][m] == \
                sum(s[m] >= published[k] for s in scores)
    assert (tmp_path / "splits_office.png").stat().st_size > 10_000
    markdown = (tmp_path / "table2.md").read_text()
    assert "office node_only over 2 shuffled splits by scene" in markdown
    assert "above the contiguous folds' row" in markdown


@pytest.mark.cornell
def test_failed_shuffled_tasks_keep_the_fixed_table_and_fail_the_exit_status(
        office, tmp_path, monkeypatch):
    script = _script()
    real = cornell_evaluation.evaluate_fold_row
    contiguous = [fold for fold in office.folds]

    def flaky(row, room, train, test, *args, **kwargs):
        if [s.scene for s in test] not in contiguous:  # every task of a shuffled split
            raise RuntimeError("split lost")
        return real(row, room, train, test, *args, **kwargs)

    monkeypatch.setattr(cornell_evaluation, "evaluate_fold_row", flaky)
    status = script.main(["--dataset", "cornell", "--room", "office", "--quick", "--serial",
                          "--repeats", "1", "--out", str(tmp_path)])
    assert status == 1
    table = json.loads((tmp_path / "table2.json").read_text())["office"]
    assert table["node_only"]["micro"] > 0 and "failures" not in table
    assert table["repeated"]["rows"] == {"majority": None, "node_only": None}
    assert len(table["repeated"]["failures"]) == 4  # 2 rows x 2 quick folds
    assert not (tmp_path / "splits_office.png").exists()


def _script():
    spec = importlib.util.spec_from_file_location("labeling_script", EXPERIMENTS / "labeling.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


@pytest.mark.parametrize("flags, message", [
    (["--room", "office", "--repeats", "-1"], "--repeats must be >= 0"),
    (["--room", "office", "--repeat-rows", "svm"], "unknown rows"),
    (["--dataset", "thor", "--repeats", "2"], "applies to --dataset cornell only")])
def test_the_script_refuses_bad_repeat_flags(tmp_path, capsys, flags, message):
    script = _script()
    try:
        status = script.main(["--dataset", "cornell", "--quick", "--out", str(tmp_path),
                              *flags])
    except SystemExit as stop:  # argparse's own exit
        status = stop.code
    assert status == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "table2.json").exists()
