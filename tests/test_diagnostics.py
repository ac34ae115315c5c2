"""Chain diagnostics: seeds, serial vs parallel, ArviZ shapes, R-hat / ESS, errors."""

from __future__ import annotations

import numpy as np
import pytest

from ilcrf_pyro.arrangement.fitted import FittedModel
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.diagnostics import (
    ArrangementChains,
    LabelingChains,
    arrangement_diagnostics,
    chain_seeds,
    labeling_diagnostics,
    run_chains,
    summary,
    to_inference_data,
)
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.spec import load_model

CHAIN = {"grid_step": 0.3, "human_grid_step": 0.4, "num_yaws": 4}


@pytest.fixture(scope="module")
def model() -> FittedModel:
    return load_model("ilcrf", learning={"num_iterations": 2, "grid_step": 0.3},
                      arrangement=CHAIN).fit(make_synthetic(6, seed=0))


@pytest.fixture(scope="module")
def room():
    return make_synthetic(2, seed=50)[0].without_objects({"tv"})


@pytest.fixture(scope="module")
def factory(model, room) -> ArrangementChains:
    return ArrangementChains(room, ["tv", "laptop"], model)


def _toy(num_chains=4, draws=400, shift=0.0, seed=0):
    """Traces of iid normal chains, chain c shifted by c * shift."""
    rng = np.random.default_rng(seed)
    return [{"num_humans": rng.integers(1, 5, draws), "num_types": np.full(draws, 3),
             "log_joint": rng.normal(c * shift, 1.0, draws)} for c in range(num_chains)]


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert set(x) == set(y)
        for key in x:
            assert np.array_equal(x[key], y[key]), key


def test_seeds_independent_of_num_chains():
    assert chain_seeds(0, 4)[:2] == chain_seeds(0, 2)
    assert len(set(chain_seeds(0, 8))) == 8
    assert chain_seeds(1, 2) != chain_seeds(0, 2)


def test_arrangement_traces_and_shapes(factory):
    traces = run_chains(factory, num_chains=3, num_sweeps=12, seed=0, workers=1)
    assert len(traces) == 3
    for trace in traces:
        assert trace["log_joint"].shape == (12,) and trace["num_humans"].dtype == np.int64
        assert trace["placement"].shape == (12, 2) and trace["position"].shape == (12, 2, 3)
        assert list(trace["object_names"]) == ["tv_0", "laptop_1"]
        assert (trace["num_humans"] >= 1).all()
    assert not np.array_equal(traces[0]["log_joint"], traces[1]["log_joint"])
    _same(traces, run_chains(factory, num_chains=3, num_sweeps=12, seed=0, workers=1))
    idata = to_inference_data(traces, burn_in=2)
    post = idata.posterior
    assert post["log_joint"].shape == (3, 10)
    assert post["placement"].dims == ("chain", "draw", "object")
    assert post["position"].shape == (3, 10, 2, 3)
    assert list(post["object"].values) == ["tv_0", "laptop_1"]
    assert np.array_equal(post["log_joint"].values[1], traces[1]["log_joint"][2:])
    table = summary(idata)
    assert {"num_humans", "num_types", "log_joint", "placement[tv_0]",
            "position[laptop_1,z]"} <= set(table)
    assert set(table["log_joint"]) == {"mean", "sd", "rhat", "ess_bulk", "ess_tail"}
    assert np.isnan(table["num_types"]["rhat"])  # omega is the class: constant
    assert np.isfinite(table["log_joint"]["rhat"]) and table["log_joint"]["ess_bulk"] > 0


def test_serial_equals_parallel_and_the_bar_counts_chains(factory, capsys):
    serial = run_chains(factory, num_chains=3, num_sweeps=6, seed=7, workers=1)
    assert capsys.readouterr().err == ""  # no bar unless asked
    parallel = run_chains(factory, num_chains=3, num_sweeps=6, seed=7, workers=2,
                          progress=True)
    _same(serial, parallel)
    assert "diagnostic chains" in capsys.readouterr().err
    _same(serial, run_chains(factory, num_chains=3, num_sweeps=6, seed=7, workers=1,
                             progress=True))
    assert "3/3" in capsys.readouterr().err


def test_labeling_chains(model):
    scene = make_synthetic(1, seed=3)[0]
    result = labeling_diagnostics(scene, model.affordances, num_chains=2, num_sweeps=8,
                                  burn_in=2, workers=1, grid_step=0.5, num_yaws=4)
    assert set(result.traces[0]) == {"num_humans", "num_types", "log_joint"}
    assert result.idata.posterior["num_types"].shape == (2, 6)
    assert set(result.summary) == {"num_humans", "num_types", "log_joint"}
    again = run_chains(LabelingChains(scene, model.affordances, grid_step=0.5, num_yaws=4),
                       num_chains=2, num_sweeps=8, workers=1)
    _same(result.traces, again)


def test_well_mixed_toy_has_rhat_near_one():
    table = summary(to_inference_data(_toy()))
    assert abs(table["log_joint"]["rhat"] - 1.0) < 0.02
    assert table["log_joint"]["ess_bulk"] > 800  # 1600 iid draws
    assert abs(table["num_humans"]["rhat"] - 1.0) < 0.02


def test_identical_and_separated_chains():
    one = _toy(num_chains=1)[0]
    identical = summary(to_inference_data([one] * 4))
    assert abs(identical["log_joint"]["rhat"] - 1.0) < 0.02  # between-chain variance 0
    separated = summary(to_inference_data(_toy(shift=5.0)))
    assert separated["log_joint"]["rhat"] > 2.0
    assert summary(to_inference_data(_toy()), var_names=["log_joint"]).keys() == {"log_joint"}


def test_arrangement_diagnostics_entry_point(model, room):
    result = arrangement_diagnostics(room, ["laptop"], model, num_chains=2, num_sweeps=6,
                                     burn_in=1, workers=1)
    assert result.idata.posterior["position"].shape == (2, 5, 1, 3)
    assert result.burn_in == 1 and result.seconds > 0
    assert "position[laptop_0,x]" in result.summary


def test_errors(factory, model, room):
    with pytest.raises(ValueError, match="num_chains"):
        run_chains(factory, num_chains=0)
    with pytest.raises(ValueError, match="workers"):
        run_chains(factory, workers=0)
    with pytest.raises(ValueError, match="num_sweeps"):
        run_chains(factory, num_sweeps=0)
    with pytest.raises(TypeError, match="callable"):
        run_chains("not a factory")
    with pytest.raises(TypeError, match="must return a Chains"):
        run_chains(dict, workers=1)
    with pytest.raises(ValueError, match="no traces"):
        to_inference_data([])
    with pytest.raises(ValueError, match="different lengths"):
        to_inference_data([_toy(1, draws=5)[0], _toy(1, draws=6)[0]])
    with pytest.raises(ValueError, match="burn_in"):
        to_inference_data(_toy(draws=5), burn_in=5)
    with pytest.raises(ValueError, match="lack"):
        to_inference_data([{"log_joint": np.zeros(3)}])
    with pytest.raises(ValueError, match="unknown variables"):
        summary(to_inference_data(_toy(draws=10)), var_names=["nope"])
    with pytest.raises(ValueError, match="unknown object categories"):
        ArrangementChains(room, ["spaceship"], model)
    with pytest.raises(ValueError, match="no categories"):
        ArrangementChains(room, [], model)
    with pytest.raises(ValueError, match="burn_in"):
        arrangement_diagnostics(room, ["laptop"], model, num_sweeps=5, burn_in=5)
    with pytest.raises(ValueError, match="engine='obj' runs no Gibbs chain"):
        ArrangementChains(room, ["laptop"], load_model("obj").fit(make_synthetic(4, seed=0)))


def test_chains_read_the_model_settings(model, room):
    """The diagnostics' chain is the one arrange runs: the model's candidate settings, and
    overrides go through the model as arrange takes them."""
    setup = ArrangementChains(room, ["laptop"], model)().setup
    assert setup.problem.num_candidates == len(human_candidates(room, 0.4, 4))
    coarse = arrangement_diagnostics(room, ["laptop"], model, num_chains=1, num_sweeps=3,
                                     burn_in=1, workers=1, human_grid_step=0.8)
    assert coarse.traces[0]["log_joint"].shape == (3,)
    with pytest.raises(ValueError, match="unknown setting 'grid'"):
        arrangement_diagnostics(room, ["laptop"], model, grid=0.2)


def test_unmixed_names_the_quantities_above_the_threshold():
    from ilcrf_pyro.diagnostics import RHAT_MIXED, unmixed

    table = {"log_joint": {"rhat": 1.2}, "num_humans": {"rhat": 1.0},
             "num_types": {"rhat": float("nan")}, "position[a,x]": {"rhat": RHAT_MIXED}}
    assert unmixed(table) == ["log_joint"]
    assert unmixed(table, threshold=0.5) == ["log_joint", "num_humans", "position[a,x]"]
