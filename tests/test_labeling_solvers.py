"""The home context row with BP + ICM against the LP relaxation: the script, the choice
made on inner folds only, and its errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ilcrf_pyro.data.cornell import load_cornell
from ilcrf_pyro.labeling import cornell_solvers
from ilcrf_pyro.labeling.metrics import MEASURES

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "labeling_solvers.py"


@pytest.mark.cornell
def test_quick_run_writes_every_pair_and_chooses_on_validation(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--serial", "--out",
                           str(tmp_path)], capture_output=True, text=True, cwd=tmp_path,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "solvers.json").read_text())
    names = [cornell_solvers.pair_name(train, decode) for train in ("approximate", "qpbo")
             for decode in ("approximate", "lp")]
    assert list(result["rows"]) == [*names, "chosen"]
    for row in result["rows"].values():
        assert all(0.0 <= row[m] <= 100.0 for m in MEASURES)
    (pick,) = result["selection"]
    scores = pick["validation_micro"]
    assert pick["chosen"] == max(names, key=lambda n: (scores[n], -names.index(n)))
    assert result["rows"]["chosen"]["per_fold"] == result["rows"][pick["chosen"]]["per_fold"]
    assert set(result["paired"]) == {f"{n}_vs_{names[0]}" for n in [*names[1:], "chosen"]}
    assert result["settings"] == {"C": 30.0, "edge_C": 1.0, "epochs": 1, "inner_folds": 2,
                                  "training": ["approximate", "qpbo"],
                                  "decoders": ["approximate", "lp"], "loss": "micro",
                                  "solvers": ["bcfw"], "epsilon": 0.01, "seed": 0,
                                  "folds": [0],
                                  "selected_by": "micro on the inner validation folds"}
    assert "chose" in (tmp_path / "solvers.md").read_text()


@pytest.mark.cornell
def test_every_fit_sees_training_scenes_only(monkeypatch):
    home = load_cornell("home")
    train, test = home.split(1)
    fitted, decoded = [], []
    real = cornell_solvers.fit_row

    def recording(row, room, fit_scenes, held_out, *args, **kwargs):
        fitted.append({s.scene for s in fit_scenes})
        decoded.append({s.scene for s in held_out})
        return real(row, room, fit_scenes, held_out, *args, **kwargs)

    monkeypatch.setattr(cornell_solvers, "fit_row", recording)
    result = cornell_solvers.solver_fold("approximate", train, test, home.same_object, C=30.0,
                                         edge_C=1.0, epochs=1, inner_folds=2, seed=0)
    test_scenes = {s.scene for s in test}
    assert len(fitted) == 3  # two inner fits and the final one
    assert all(not scenes & test_scenes for scenes in fitted)
    assert all(not (f & d) for f, d in zip(fitted[:2], decoded[:2], strict=True))
    assert decoded[2] == test_scenes
    assert set(result["test"]) == {"approximate", "lp"}
    assert len(result["validation"]["lp"]["truth"]) == sum(s.num_evaluated for s in train)


@pytest.mark.cornell
def test_office_has_no_context_row_to_compare_and_solvers_are_checked():
    with pytest.raises(ValueError, match="no edge graph"):
        cornell_solvers.solver_comparison(load_cornell("office"), progress=False)
    with pytest.raises(ValueError, match=r"unknown training solvers \['bp'\]"):
        cornell_solvers.solver_comparison(load_cornell("home"), training=["bp"],
                                          progress=False)


@pytest.mark.cornell
def test_the_exact_decoder_and_the_per_scene_loss_reach_the_fits(monkeypatch):
    """``decoders`` and ``loss`` reach every fit and decoding: the integer program decodes
    what BP + ICM decodes (on these scenes the two labelings agree), and the per-scene
    loss is the labeler's."""
    home = load_cornell("home")
    scenes = {s.scene: s for s in home.scenes}
    train, test = [scenes[i] for i in (21, 25, 26, 27)], [scenes[14]]  # small graphs
    losses = []
    real = cornell_solvers.fit_row

    def recording(*args, **kwargs):
        labeler, graphs = real(*args, **kwargs)
        losses.append(labeler.loss)
        return labeler, graphs

    monkeypatch.setattr(cornell_solvers, "fit_row", recording)
    result = cornell_solvers.solver_fold("qpbo", train, test, home.same_object, C=30.0,
                                         edge_C=1.0, epochs=2, inner_folds=2, seed=0,
                                         decoders=("approximate", "mip"), loss="graph")
    assert losses == ["graph"] * 3
    assert set(result["test"]) == {"approximate", "mip"}
    assert len(result["test"]["mip"]) == sum(s.num_evaluated for s in test)
    assert result["test"]["mip"] == result["test"]["approximate"]
    with pytest.raises(ValueError, match=r"unknown decoders \['icm'\]"):
        cornell_solvers.solver_comparison(home, decoders=["icm"], progress=False)
    with pytest.raises(ValueError, match="loss"):
        cornell_solvers.solver_comparison(home, loss="scene", progress=False)


@pytest.mark.cornell
def test_the_one_slack_optimiser_is_a_row_of_its_own(tmp_path):
    """``--solvers bcfw,one_slack`` fits every training solver with each optimiser: their
    rows, per-fold passes and paired tests are in the JSON, and an unknown optimiser is
    named."""
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--serial", "--out",
                           str(tmp_path), "--training", "qpbo", "--decoders", "approximate",
                           "--solvers", "bcfw,one_slack", "--epsilon", "0.05"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "solvers.json").read_text())
    names = [cornell_solvers.pair_name("qpbo", "approximate"),
             cornell_solvers.pair_name("qpbo", "approximate", "one_slack")]
    assert names[1] == "train_qpbo+one_slack/decode_approximate"
    assert list(result["rows"]) == [*names, "chosen"]
    assert set(result["paired"]) == {f"{n}_vs_{names[0]}" for n in (names[1], "chosen")}
    assert result["iterations"] == {"qpbo": [1], "qpbo+one_slack": [1]}  # --quick: 1 pass
    assert (result["settings"]["solvers"], result["settings"]["epsilon"]) == (
        ["bcfw", "one_slack"], 0.05)
    assert "qpbo+one_slack" in (tmp_path / "solvers.md").read_text()
    with pytest.raises(ValueError, match=r"unknown optimisers \['sgd'\]"):
        cornell_solvers.solver_comparison(load_cornell("home"), solvers=["sgd"],
                                          progress=False)


@pytest.mark.cornell
def test_the_one_slack_fits_stop_at_their_epsilon(monkeypatch):
    """The optimiser and its stop reach every fit of a task; on four small training scenes
    the cutting plane stops before its pass limit, its last duality gap under C epsilon."""
    home = load_cornell("home")
    scenes = {s.scene: s for s in home.scenes}
    train, test = [scenes[i] for i in (21, 25, 26, 27)], [scenes[14]]
    fits = []
    real = cornell_solvers.fit_row

    def recording(*args, **kwargs):
        labeler, graphs = real(*args, **kwargs)
        fits.append(labeler)
        return labeler, graphs

    monkeypatch.setattr(cornell_solvers, "fit_row", recording)
    result = cornell_solvers.solver_fold("approximate", train, test, home.same_object, C=30.0,
                                         edge_C=1.0, epochs=200, inner_folds=2, seed=0,
                                         decoders=("approximate",), solver="one_slack",
                                         epsilon=0.05)
    assert [(f.solver, f.epsilon) for f in fits] == [("one_slack", 0.05)] * 3
    assert all(f.duality_gap_trace_[-1] <= 30.0 * 0.05 for f in fits)
    assert result["iterations"] == len(fits[-1].objective_trace_) < 200
