"""``device``: where fitting and arrangement run their chains, from ``load_model`` and
``FittedModel.load`` through ``fit`` and ``arrange`` (CUDA cases skip without a GPU)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ilcrf_pyro.arrangement.fitted import FittedModel
from ilcrf_pyro.checks import check_device
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.learning import fit_affordances
from ilcrf_pyro.spec import load_model

NO_CUDA = pytest.mark.skipif(not torch.cuda.is_available(),
                             reason="needs a CUDA device (torch.cuda.is_available() is False)")
DEVICES = ["cpu", pytest.param("cuda", marks=NO_CUDA)]
SETTINGS = {"num_sweeps": 8, "burn_in": 2}
LEARNING = {"num_iterations": 2, "grid_step": 0.4}


@pytest.fixture(scope="module")
def rooms():
    scenes = make_synthetic(10, seed=0)
    return scenes[:8], scenes[9].without_objects({"book"})  # an office


@pytest.mark.parametrize("device", DEVICES)
def test_fit_and_arrange_run_on_the_device_and_return_cpu_results(rooms, device):
    train, room = rooms
    spec = load_model("ilcrf", device=device, learning=LEARNING)
    assert spec.device == torch.device(device)
    fitted = spec.fit(train)
    assert fitted.device == torch.device(device)  # the default of its arrange
    assert fitted.affordances.theta.unconstrained.device.type == "cpu"  # what is stored
    result = fitted.arrange(room, ["laptop", "book"], seed=1, **SETTINGS)
    assert result.human_candidates.xy.device.type == "cpu"
    for placed, density in zip(result.placements, result.density, strict=True):
        assert np.isfinite(placed.position).all()
        assert isinstance(density, np.ndarray) and abs(density.sum() - 1) < 1e-6


@pytest.mark.parametrize("engine", ["gibbs", "mix", "svi", "nuts", "chance", "obj"])
@pytest.mark.parametrize("device", DEVICES)
def test_every_engine_takes_a_device(rooms, device, engine):
    train, room = rooms
    humans = "none" if engine in ("chance", "obj") else "dp"
    spec = load_model("ilcrf", engine=engine, humans=humans, learning=LEARNING)
    fitted = spec.fit(train)
    result = fitted.arrange(room, ["laptop"], seed=2, device=device, **SETTINGS)
    assert np.isfinite(result.placements[0].position).all()
    assert abs(result.density[0].sum() - 1) < 1e-6


def test_the_device_argument_on_the_cpu_changes_nothing(rooms):
    """``device="cpu"`` is the default: the same seed gives the same chain."""
    train, room = rooms
    fitted = load_model("ilcrf", learning=LEARNING).fit(train)
    again = load_model("ilcrf", learning=LEARNING).fit(train, device=torch.device("cpu"))
    torch.testing.assert_close(fitted.affordances.theta.unconstrained,
                               again.affordances.theta.unconstrained, rtol=0, atol=0)
    first = fitted.arrange(room, ["laptop"], seed=4, **SETTINGS)
    second = again.arrange(room, ["laptop"], seed=4, device="cpu", **SETTINGS)
    assert first.log_joint_trace == second.log_joint_trace
    np.testing.assert_array_equal(first.density[0], second.density[0])


def test_the_device_is_a_property_of_the_run_not_of_the_model(rooms, tmp_path):
    train, _ = rooms
    spec = load_model("ilcrf", learning=LEARNING)
    assert spec.device == torch.device("cpu")
    assert "device" not in spec.to_dict()
    moved = spec.to("cpu")
    assert moved == spec and moved.device == torch.device("cpu")
    # settings changes keep it
    assert spec.with_settings(num_sweeps=12).device == spec.device
    assert spec.with_arrangement(burn_in=3).device == spec.device
    fitted = spec.fit(train)
    path = fitted.save(tmp_path / "model.pt")
    record = torch.load(path, weights_only=True)
    assert "device" not in str(record["variant"])
    loaded = FittedModel.load(path, device="cpu")
    assert loaded.device == torch.device("cpu") and loaded.spec == fitted.spec
    assert fitted.with_settings(num_sweeps=12).device == fitted.device


@pytest.mark.parametrize("value, fragment", [
    ("gpu", "device must be a torch device such as 'cpu' or 'cuda', got 'gpu'"),
    (3.5, "device must be a torch device"),
    ("meta", "device 'meta': ilcrf-pyro runs on 'cpu', 'cuda' or 'mps'"),
    ("cuda:99", "device 'cuda:99'"),
])
def test_a_bad_device_is_one_value_error_naming_it(rooms, value, fragment):
    train, room = rooms
    with pytest.raises(ValueError, match="device") as error:
        check_device(value)
    assert fragment in str(error.value)
    with pytest.raises(ValueError, match=r"model 'ilcrf' \(.*ilcrf.toml\): .*device"):
        load_model("ilcrf", device=value)
    with pytest.raises(ValueError, match=r"fit_affordances: .*device"):
        fit_affordances(train[:2], num_iterations=1, device=value, progress=False)
    fitted = load_model("obj").fit(train[:2])
    with pytest.raises(ValueError, match="device"):
        fitted.arrange(room, ["laptop"], device=value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA device")
def test_cuda_without_a_gpu_says_so():
    with pytest.raises(ValueError, match="torch sees no CUDA device on this machine"):
        check_device("cuda")
