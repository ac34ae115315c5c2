"""The stock Pyro engines (SVI, NUTS) on the arrangement testing phase.

The model that both engines run (:func:`stock_model`, z enumerated out by Pyro) is
checked against its log joint written out by hand with explicit loops over the humans
and candidates; the engines are checked end to end through ``arrange`` and the
``models/`` files, and ``experiments/engines.py --quick`` is run.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from pyro.distributions import Beta, Dirichlet, Normal, VonMises
from pyro.infer.autoguide.initialization import init_to_value
from pyro.infer.mcmc.util import initialize_model

from ilcrf_pyro.affordances import AffordanceParams, affordance_log_density, relative_features
from ilcrf_pyro.arrangement.algorithm import arrange
from ilcrf_pyro.arrangement.evaluation import tasks
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.human_priors import HumanPrior, NoHumans, human_prior
from ilcrf_pyro.inference.stock import (
    YAW_KAPPA,
    StockProblem,
    initial_values,
    run_nuts,
    run_svi,
    smoothed_log_prior,
    snap,
    stick_breaking,
    stock_model,
)
from ilcrf_pyro.spec import load_model

ROOT = Path(__file__).resolve().parents[1]
GRID = {"grid_step": 0.3, "num_yaws": 4, "human_grid_step": 0.5}
DTYPE = torch.float64


def _theta() -> AffordanceParams:
    return AffordanceParams.from_constrained(
        mu_d=[math.log(0.6), math.log(1.0)], sigma_d=[0.3, 0.4], mu_r=[0.0, 1.0],
        kappa_r=[2.0, 1.0], mu_o=[math.pi, 0.0], kappa_o=[1.0, 0.5], mu_v=[0.3, -0.2],
        sigma_v=[0.3, 0.4], dtype=DTYPE)


def _humans(name: str) -> HumanPrior:
    """The prior ``name`` with alpha_h = 1.5 (FLCRF: K = 3)."""
    return human_prior(name, num_humans=3 if name == "fixed" else None,
                       alpha_h=1.5 if name in ("dp", "fixed") else None)


def _problem(name: str, *, context: bool = True, slots: int = 3,
             human_log_base: torch.Tensor | None = None) -> StockProblem:
    """3 nodes (2 fixed, 1 movable with 3 candidates), 5 human candidates (B_h uniform
    unless ``human_log_base``)."""
    gen = torch.Generator().manual_seed(4)
    humans = torch.cat([torch.rand(5, 2, generator=gen, dtype=DTYPE) * 3,
                        torch.full((5, 1), 1.1, dtype=DTYPE),
                        torch.rand(5, 1, generator=gen, dtype=DTYPE) * 6 - 3], 1)
    candidates = torch.zeros(3, 4, 4, dtype=DTYPE)
    candidates[2, :3] = torch.tensor([[1.0, 1.0, 0.75, 0.0], [2.0, 0.5, 0.75, 1.5],
                                      [0.5, 2.5, 0.45, -2.0]], dtype=DTYPE)
    log_prior = torch.full((3, 4), -math.inf, dtype=DTYPE)
    log_prior[2, :3] = torch.tensor([0.5, 0.3, 0.2], dtype=DTYPE).log()
    potentials = None
    if context:
        def potentials(position, yaw):
            gap = position[:, None, :2] - position[None, :, :2]
            return -(gap * gap).sum(-1) - 0.1 * torch.cos(yaw[:, None] - yaw[None])
    return StockProblem(
        humans, torch.tensor([[0.5, 0.5, 0.75], [2.5, 2.0, 0.9], [0.0, 0.0, 0.0]],
                             dtype=DTYPE),
        torch.tensor([0.3, -1.0, 0.0], dtype=DTYPE), torch.tensor([0, 1, 0]), _theta(),
        candidates, log_prior, torch.tensor([False, False, True]), _humans(name),
        3 if name == "per_object" else slots, potentials, (0.25, 0.15),
        human_log_base=human_log_base)


def _kernel_mixture(point: torch.Tensor, centres: torch.Tensor, weights: torch.Tensor,
                    bandwidth: float) -> torch.Tensor:
    """The smoothed prior with torch.distributions, one component at a time."""
    terms = []
    for centre, weight in zip(centres, weights, strict=True):
        if weight > 0:
            terms.append(weight.log()
                         + Normal(centre[:3], bandwidth).log_prob(point[:3]).sum()
                         + VonMises(centre[3], torch.tensor(YAW_KAPPA, dtype=DTYPE))
                         .log_prob(point[3]))
    return torch.logsumexp(torch.stack(terms), 0)


def _log_joint_by_hand(problem: StockProblem, values: dict) -> torch.Tensor:
    """log p of the continuous sites with z summed out, by explicit loops."""
    total = torch.zeros((), dtype=DTYPE)
    place = values["y"][0]
    total = total + _kernel_mixture(place, problem.candidates[2, :3],
                                    problem.log_prior[2, :3].exp(), problem.bandwidth[1])
    position, yaw = problem.position.clone(), problem.yaw.clone()
    position[2], yaw[2] = place[:3], place[3]
    name = problem.humans.name
    if name != "none":
        humans = values["human"]
        count = len(problem.human_points)
        base = (torch.full((count,), 1.0 / count, dtype=DTYPE)
                if problem.human_log_base is None else problem.human_log_base.exp())
        for human in humans:
            total = total + _kernel_mixture(human, problem.human_points, base,
                                            problem.bandwidth[0])
        if name == "dp":
            beta = values["beta"]
            total = total + Beta(1.0, problem.humans.alpha).log_prob(beta).sum()
            weights, rest = [], 1.0
            for b in [*beta, torch.tensor(1.0, dtype=DTYPE)]:
                weights.append(b * rest)
                rest = rest * (1 - b)
        elif name == "fixed":
            total = total + Dirichlet(torch.full((problem.num_slots,), problem.humans.alpha
                                                 / problem.num_slots, dtype=DTYPE)
                                      ).log_prob(values["pi"])
            weights = list(values["pi"])
        for i in range(3):
            def log_psi(k, i=i):
                features = relative_features(position[i], yaw[i], humans[k, :3], humans[k, 3])
                return affordance_log_density(features, problem.theta,
                                              types=problem.omega[i])
            if name == "per_object":
                total = total + log_psi(i)
            else:
                total = total + torch.logsumexp(torch.stack(
                    [weights[k].log() + log_psi(k) for k in range(problem.num_slots)]), 0)
    if problem.object_potentials is not None:
        matrix = problem.object_potentials(position, yaw)
        total = total + sum(matrix[i, j] for i in range(3) for j in range(i + 1, 3))
    return total


@pytest.mark.parametrize("base", ["uniform", "weighted"])
@pytest.mark.parametrize("human_prior", ["dp", "fixed", "per_object", "none"])
def test_stock_model_with_z_enumerated_is_the_log_joint_written_out(human_prior, base):
    """The stock model's density, z enumerated out, is the log joint written out by hand,
    with B_h uniform and with B_h weighted (as a sitting share weights it)."""
    weights = torch.tensor([0.4, 0.1, 0.1, 0.3, 0.1], dtype=DTYPE)
    problem = _problem(human_prior, human_log_base=None if base == "uniform" else weights.log())
    values = initial_values(problem, torch.Generator().manual_seed(0))
    values["y"] = values["y"] + 0.05  # off the candidates
    if "human" in values:
        values["human"] = values["human"] + torch.linspace(-0.1, 0.2, 4, dtype=DTYPE)
    if "beta" in values:
        values["beta"] = torch.tensor([0.3, 0.6], dtype=DTYPE)
    if "pi" in values:
        values["pi"] = torch.tensor([0.2, 0.5, 0.3], dtype=DTYPE)
    _, potential_fn, transforms, _ = initialize_model(
        stock_model, model_args=(problem,), max_plate_nesting=1,
        init_strategy=init_to_value(values=values))
    unconstrained = {name: transforms[name](value) if name in transforms else value
                     for name, value in values.items()}
    jacobian = sum(transforms[name].inv.log_abs_det_jacobian(unconstrained[name],
                                                             values[name]).sum()
                   for name in transforms)
    expected = _log_joint_by_hand(problem, values) + jacobian
    got = -potential_fn(unconstrained)
    assert torch.allclose(got, expected, rtol=1e-7, atol=1e-8), float(got - expected)


def test_smoothed_prior_and_sticks():
    centres = torch.tensor([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 0.5, 2.0]], dtype=DTYPE)
    weights = torch.tensor([0.25, 0.75], dtype=DTYPE)
    point = torch.tensor([0.4, 1.1, 0.2, -2.5], dtype=DTYPE)
    got = smoothed_log_prior(point[None], centres[None], weights.log()[None], 0.3)
    assert torch.allclose(got, _kernel_mixture(point, centres, weights, 0.3)[None])
    beta = torch.tensor([0.3, 0.5, 0.9], dtype=DTYPE)
    pi = stick_breaking(beta)
    assert torch.allclose(pi, torch.tensor([0.3, 0.35, 0.315, 0.035], dtype=DTYPE))
    assert math.isclose(float(pi.sum()), 1.0)


def test_snap_picks_the_nearest_valid_candidate():
    problem = _problem("dp")
    draws = torch.tensor([[[1.9, 0.6, 0.7, 1.4]], [[0.9, 1.1, 0.75, 0.1]],
                          [[3.0, 3.0, 0.0, 0.0]]], dtype=DTYPE)
    assert snap(problem, draws).tolist() == [[1], [0], [2]]  # padding never chosen


@pytest.fixture(scope="module")
def fitted():
    rooms = make_synthetic(6, seed=0)
    model = load_model("ilcrf", num_iterations=2, **GRID).fit(rooms[1:])
    task = tasks(rooms[0], "partially_filled", model.categories, model.support,
                 grid_step=GRID["grid_step"], num_yaws=GRID["num_yaws"])[0]
    return model, task


@pytest.mark.parametrize(("name", "budget"), [("ilcrf_svi", {"num_sweeps": 15}),
                                              ("ilcrf_nuts", {"num_sweeps": 6, "burn_in": 3})])
def test_stock_engines_arrange_valid_placements_deterministically(fitted, name, budget):
    model, (scene, categories, _truth) = fitted
    swapped = model.with_spec(load_model(name, num_iterations=2, **GRID))
    assert swapped.affordances is model.affordances
    first = swapped.arrange(scene, categories, seed=3, **budget)
    again = swapped.arrange(scene, categories, seed=3, **budget)
    for placed, cands, density, repeat in zip(first.placements, first.candidates,
                                              first.density, again.placements, strict=True):
        assert np.isclose(density.sum(), 1.0) and density.shape == (len(cands),)
        assert np.abs(cands.position - placed.position).sum(1).min() < 1e-12  # a candidate
        np.testing.assert_array_equal(placed.position, repeat.position)
    if swapped.spec.engine.name == "svi":
        assert len(first.log_joint_trace) == budget["num_sweeps"]
        assert all(math.isfinite(v) for v in first.log_joint_trace)


def test_stock_engine_settings_are_checked():
    with pytest.raises(ValueError, match="engine must be one of"):
        load_model("ilcrf", engine="hmc")
    assert load_model("ilcrf_svi", truncation=4).engine.truncation == 4


def test_engines_script_quick(tmp_path):
    out = tmp_path / "engines"
    subprocess.run([sys.executable, str(ROOT / "experiments" / "engines.py"), "--quick",
                    "--out", str(out)], check=True, cwd=ROOT, timeout=600)
    result = json.loads((out / "engines.json").read_text())
    assert set(result["curves"]) == {"gibbs", "svi", "nuts"}
    for engine, points in result["curves"].items():
        assert [p["budget"] for p in points] == result["settings"]["budgets"][engine]
        assert all(p["seconds"] > 0 and math.isfinite(p["location_m"]) for p in points)
    summary = result["summary"]
    assert summary["best_stock_engine"] in ("svi", "nuts")
    best = min(p["location_m"] for e in ("svi", "nuts") for p in result["curves"][e])
    assert summary["best_stock_location_m"] == best
    assert summary["gibbs_final_location_m"] == result["curves"]["gibbs"][-1]["location_m"]
    assert (out / "engines.png").stat().st_size > 10_000


def _gaussian_problem() -> tuple[StockProblem, torch.Tensor, torch.Tensor]:
    """No humans, one movable object with one candidate, psi_oo = -a |dxy|^2 to a fixed
    object at the origin: the posterior of y is Gaussian in x, y, z (exact mean and sd)."""
    a, bandwidth = 2.0, 0.3
    candidates = torch.zeros(2, 1, 4, dtype=DTYPE)
    candidates[1, 0] = torch.tensor([1.0, -0.5, 0.75, 0.0], dtype=DTYPE)
    log_prior = torch.tensor([[-math.inf], [0.0]], dtype=DTYPE)

    def potentials(position, yaw):
        gap = position[:, None, :2] - position[None, :, :2]
        return -a * (gap * gap).sum(-1)

    problem = StockProblem(
        torch.zeros(1, 4, dtype=DTYPE), torch.zeros(2, 3, dtype=DTYPE),
        torch.zeros(2, dtype=DTYPE), torch.zeros(2, dtype=torch.long), _theta(), candidates,
        log_prior, torch.tensor([False, True]), NoHumans(), 0, potentials, (0.5, bandwidth))
    precision = torch.tensor([1 / bandwidth ** 2 + 2 * a] * 2 + [1 / bandwidth ** 2],
                             dtype=DTYPE)
    mean = candidates[1, 0, :3] / bandwidth ** 2 / precision
    return problem, mean, precision.rsqrt()


def test_nuts_and_svi_recover_an_exact_gaussian_posterior():
    problem, mean, sd = _gaussian_problem()
    nuts = run_nuts(problem, num_samples=300, warmup_steps=100, seed=0)["draws"][:, 0, :3]
    assert nuts.shape == (300, 3)
    assert torch.all((nuts.mean(0) - mean).abs() < 4 * sd / math.sqrt(300))
    assert torch.allclose(nuts.std(0), sd, rtol=0.15)
    svi = run_svi(problem, num_steps=500, seed=0, learning_rate=0.05,
                  num_draws=4000)["draws"][:, 0, :3]
    assert torch.allclose(svi.mean(0), mean, atol=0.04)
    assert torch.allclose(svi.std(0), sd, rtol=0.15)


def test_stock_engines_leave_the_callers_parameters_and_random_state_alone():
    """A notebook's Pyro parameters and RNG streams are as they were after a run, and a
    run's result does not depend on what the caller did before."""
    import random

    import numpy as np
    import pyro

    problem, _, _ = _gaussian_problem()
    pyro.clear_param_store()
    mine = pyro.param("my_weight", torch.tensor([1.5, -2.0]))
    pyro.set_rng_seed(7)  # torch, numpy's global and random's streams
    expected = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    pyro.set_rng_seed(7)
    first = run_svi(problem, num_steps=20, seed=1, num_draws=8)
    nuts = run_nuts(problem, num_samples=5, warmup_steps=5, seed=1)
    assert list(pyro.get_param_store().keys()) == ["my_weight"]
    assert torch.equal(pyro.param("my_weight"), mine.detach())
    after = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    assert torch.equal(after[0], expected[0]) and np.array_equal(after[1], expected[1])
    assert after[2] == expected[2]
    torch.manual_seed(123)  # another caller state, the same results
    assert torch.equal(run_svi(problem, num_steps=20, seed=1, num_draws=8)["draws"],
                       first["draws"])
    assert torch.equal(run_nuts(problem, num_samples=5, warmup_steps=5, seed=1)["draws"],
                       nuts["draws"])
    pyro.clear_param_store()


@pytest.mark.parametrize(("setting", "value"), [("truncation", 0), ("truncation", 2.5),
                                                ("learning_rate", -0.1)])
def test_bad_stock_settings_name_the_setting(fitted, setting, value):
    model, (scene, categories, _truth) = fitted
    svi = model.with_spec(load_model("ilcrf_svi", num_iterations=2, **GRID))
    with pytest.raises(ValueError, match=setting):
        arrange(scene, categories, svi, num_sweeps=2, burn_in=0, **GRID, **{setting: value})
