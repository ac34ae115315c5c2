"""Algorithm 2 (arrangement): completeness, determinism, errors, the mode, scene output."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ilcrf_pyro.affordances import log_psi_table, posterior_draw
from ilcrf_pyro.arrangement import engines
from ilcrf_pyro.arrangement.algorithm import (
    ArrangementTask,
    arrange,
    expected_error_answer,
    neighbourhood_mode,
    placements_to_scene,
)
from ilcrf_pyro.arrangement.engines import chain_nodes, chain_seed
from ilcrf_pyro.arrangement.fitted import FittedModel
from ilcrf_pyro.arrangement.placements import placement_candidates
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.inference import init_state, update_theta
from ilcrf_pyro.learning import LearningSettings
from ilcrf_pyro.scene import Scene
from ilcrf_pyro.spec import ModelSpec, load_model

SETTINGS = {"num_sweeps": 30, "burn_in": 10}


@pytest.fixture(scope="module")
def model() -> FittedModel:
    spec = ModelSpec("ilcrf", learning=LearningSettings(num_iterations=5, grid_step=0.3))
    return spec.fit(make_synthetic(20, seed=0))


@pytest.fixture(scope="module")
def living_room() -> Scene:
    scene = make_synthetic(2, seed=50)[0]
    assert {"tv", "laptop"} <= set(scene.categories)
    return scene.without_objects({"tv"})


def test_result_complete_and_on_support(model, living_room):
    categories = ["tv", "laptop", "laptop"]
    result = arrange(living_room, categories, model, **SETTINGS)
    assert [p.category for p in result.placements] == categories
    for placed in result.placements:
        assert placed.position.shape == (3,) and np.isfinite(placed.position).all()
        assert np.isfinite(placed.yaw)
        cands = placement_candidates(living_room, placed.category, model.support)
        match = (np.abs(cands.position - placed.position).max(1) < 1e-9) & \
            (np.abs(cands.yaw - placed.yaw) < 1e-9)
        assert match.any()
        supports = {cands.support_ids[k] for k in cands.support_index[match]}
        assert placed.support in supports
    kept = SETTINGS["num_sweeps"] - SETTINGS["burn_in"]
    assert [int(d["count"].sum()) for d in result.sample_density] == [kept] * 3
    assert result.sample_density[0]["position"].shape[1] == 3
    assert result.sampled_humans["count"].sum() >= kept
    assert int(result.sampled_humans["candidate"].max()) < len(result.human_candidates)
    assert len(result.log_joint_trace) == SETTINGS["num_sweeps"]
    assert np.isfinite(result.log_joint_trace).all()


def test_deterministic_for_a_seed(model, living_room):
    first = arrange(living_room, ["tv", "laptop"], model, seed=3, **SETTINGS)
    second = arrange(living_room, ["tv", "laptop"], model, seed=3, **SETTINGS)
    for a, b in zip(first.placements, second.placements, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        assert (a.yaw, a.support) == (b.yaw, b.support)
    assert first.log_joint_trace == second.log_joint_trace


def test_several_chains_average_the_chains_run_one_by_one(model, living_room):
    """num_chains = 3 is the three chains of seeds chain_seed(seed, c), each run alone:
    the density is their mean, the samples and the trace are theirs in order."""
    categories = ["tv", "laptop"]
    three = arrange(living_room, categories, model, seed=3, num_chains=3, **SETTINGS)
    alone = [arrange(living_room, categories, model, seed=chain_seed(3, c), **SETTINGS)
             for c in range(3)]
    for i in range(len(categories)):
        np.testing.assert_allclose(three.density[i],
                                   np.mean([run.density[i] for run in alone], axis=0),
                                   rtol=1e-6, atol=1e-12)  # float32 rows
        counts = sum(int(run.sample_density[i]["count"].sum()) for run in alone)
        assert int(three.sample_density[i]["count"].sum()) == counts
    assert three.log_joint_trace == [v for run in alone for v in run.log_joint_trace]
    assert len(three.log_joint_trace) == 3 * SETTINGS["num_sweeps"]
    assert int(three.sampled_humans["count"].sum()) == sum(
        int(run.sampled_humans["count"].sum()) for run in alone)
    one = arrange(living_room, categories, model, seed=3, num_chains=1, **SETTINGS)
    assert one.log_joint_trace == alone[0].log_joint_trace  # one chain: seed itself
    for a, b in zip(one.placements, alone[0].placements, strict=True):
        np.testing.assert_array_equal(a.position, b.position)


def test_theta_draws_give_each_chain_its_own_posterior_draw(model, living_room, monkeypatch):
    """theta_draws: chain c runs under posterior_draw(MAP, counts) with the first draws of
    its own generator (seeded chain_seed(seed, c)); the answer is deterministic and no
    longer the MAP's."""
    categories = ["tv", "laptop"]
    used = []

    def recording_init_state(problem, position, yaw, theta, omega, generator):
        used.append(theta.unconstrained.clone())
        return init_state(problem, position, yaw, theta, omega, generator)

    monkeypatch.setattr(engines, "init_state", recording_init_state)
    drawn = arrange(living_room, categories, model, seed=3, num_chains=2, theta_draws=True,
                    **SETTINGS)
    assert len(used) == 2
    candidates = [placement_candidates(living_room, c, model.support) for c in categories]
    nodes = chain_nodes(ArrangementTask(living_room, categories, candidates, model),
                        model.context)
    for c, theta in enumerate(used):
        expected = posterior_draw(nodes.theta, model.affordances.counts,
                                  torch.Generator().manual_seed(chain_seed(3, c)))
        torch.testing.assert_close(theta, expected.unconstrained)
        assert not torch.equal(theta, nodes.theta.unconstrained)
    assert not torch.equal(used[0], used[1])
    again = arrange(living_room, categories, model, seed=3, num_chains=2, theta_draws=True,
                    **SETTINGS)
    assert again.log_joint_trace == drawn.log_joint_trace
    plain = arrange(living_room, categories, model, seed=3, num_chains=2, **SETTINGS)
    assert plain.log_joint_trace != drawn.log_joint_trace
    with pytest.raises(ValueError, match="theta_draws"):
        load_model("ilcrf", theta_draws="yes")
    with pytest.raises(ValueError, match="theta_draws"):
        load_model("crf", theta_draws=True)


def test_chain_seeds():
    assert chain_seed(7, 0) == 7 and chain_seed(-2, 0) == -2
    seeds = [chain_seed(s, c) for s in (0, 1, 1000, -1) for c in range(1, 5)]
    assert len(set(seeds)) == len(seeds)
    assert all(0 <= s < 2**63 for s in seeds)
    assert chain_seed(5, 2) == chain_seed(5, 2)
    with pytest.raises(ValueError, match="num_chains"):
        load_model("ilcrf", num_chains=0)


@pytest.mark.parametrize("engine", ["gibbs", "svi"])
def test_progress_bar_is_shown_on_request_and_changes_nothing(model, living_room, capsys,
                                                              engine):
    if engine != "gibbs":
        model = model.with_spec(model.spec.with_settings(engine=engine))
    quiet = arrange(living_room, ["tv", "laptop"], model, seed=3, **SETTINGS)
    assert capsys.readouterr().err == ""
    shown = arrange(living_room, ["tv", "laptop"], model, seed=3, progress=True, **SETTINGS)
    err = capsys.readouterr().err
    unit = "sweep" if engine == "gibbs" else "step"
    assert f"arrange {living_room.id}" in err and f"/{SETTINGS['num_sweeps']} " in err
    assert unit in err
    for a, b in zip(quiet.placements, shown.placements, strict=True):
        np.testing.assert_array_equal(a.position, b.position)


def test_without_context(model, living_room):
    plain = model.with_spec(model.spec.with_settings(object_context=False))
    assert plain.context is None and plain.affordances is model.affordances
    result = arrange(living_room, ["laptop", "laptop"], plain, **SETTINGS)
    assert len(result.placements) == 2


def test_the_result_names_the_human_candidates_it_indexes(model, living_room):
    """The sampled humans index the candidate set of the model's own settings, which the
    result carries (a GLB / PNG of them needs no settings of its own)."""
    coarse = model.with_settings(human_grid_step=0.6, num_yaws=4)
    result = arrange(living_room, ["laptop"], coarse, num_sweeps=6, burn_in=2)
    expected = human_candidates(living_room, 0.6, 4)
    assert len(result.human_candidates) == len(expected) < len(
        arrange(living_room, ["laptop"], model, num_sweeps=6, burn_in=2).human_candidates)
    assert int(result.sampled_humans["candidate"].max()) < len(expected)


def test_errors(model, living_room):
    with pytest.raises(ValueError, match=r"unknown object categories.*'laptop'"):
        arrange(living_room, ["unicorn"], model)
    bare = Scene("bare", "office", ((0, 0), (3, 0), (3, 3), (0, 3)))
    with pytest.raises(ValueError, match="support surface"):
        arrange(bare, ["tv"], model)
    with pytest.raises(ValueError, match="burn_in"):
        arrange(living_room, ["tv"], model, num_sweeps=5, burn_in=5)
    with pytest.raises(ValueError, match="unknown setting 'sweeps'"):
        arrange(living_room, ["tv"], model, sweeps=5)
    with pytest.raises(ValueError, match=r"\['seed'\] cannot change once the model is fitted"):
        model.with_settings(seed=1)
    with pytest.raises(ValueError, match="truncation is an option of engine svi / nuts, not of "
                                         "engine 'gibbs'"):
        arrange(living_room, ["tv"], model, truncation=4)


def test_psi_normalised_over_the_rooms_placements(model, living_room):
    """psi_normaliser = "placements": every node's log Z(c) is the logsumexp of its class's
    log psi over its category's placements in the room (a requested category's candidates;
    another category's candidates without that category's objects), the chain's
    table is log psi minus it, and arranging with it is deterministic and differs from the
    default's density."""
    small = {"grid_step": 0.3, "num_yaws": 2, "human_grid_step": 0.6}
    normed = model.with_settings(psi_normaliser="placements", **small)
    settings, categories = normed.spec.arrangement, ["tv", "laptop"]
    candidates = [placement_candidates(living_room, cat, normed.support,
                                       grid_step=settings.grid_step, num_yaws=settings.num_yaws)
                  for cat in categories]
    nodes = chain_nodes(ArrangementTask(living_room, categories, candidates, normed),
                        normed.context)
    problem = nodes.problem
    fixed = nodes.categories[:-len(categories)]
    assert fixed and len(set(fixed) - set(categories)) > 0
    log_z = problem.log_normaliser
    assert log_z.shape == (len(nodes.categories), len(problem.candidates))
    for i, category in enumerate(nodes.categories):
        if category in categories:  # its fixed objects too
            places = candidates[categories.index(category)]
        else:
            places = placement_candidates(
                living_room, category, normed.support, grid_step=settings.grid_step,
                num_yaws=settings.num_yaws,
                exclude=[o.id for o in living_room.objects if o.category == category])
        table = log_psi_table(torch.as_tensor(places.position, dtype=torch.float32),
                              torch.as_tensor(places.yaw, dtype=torch.float32),
                              problem.reference, problem.human_yaw, nodes.theta,
                              nodes.omega[i].expand(len(places)))
        torch.testing.assert_close(log_z[i], torch.logsumexp(table.double(), 0).float(),
                                   rtol=1e-5, atol=1e-4)
    generator = torch.Generator().manual_seed(0)
    state = init_state(problem, nodes.position, nodes.yaw, nodes.theta, nodes.omega, generator)
    raw = log_psi_table(state.obj_position, state.obj_yaw, problem.reference,
                        problem.human_yaw, nodes.theta, types=nodes.omega)
    torch.testing.assert_close(state.log_psi, raw - log_z)
    plain = model.with_settings(**small)
    assert chain_nodes(ArrangementTask(living_room, categories, candidates, plain),
                       plain.context).problem.log_normaliser is None
    a = arrange(living_room, categories, normed, seed=2, num_sweeps=8, burn_in=2)
    b = arrange(living_room, categories, normed, seed=2, num_sweeps=8, burn_in=2)
    default = arrange(living_room, categories, plain, seed=2, num_sweeps=8, burn_in=2)
    for i in range(len(categories)):
        np.testing.assert_array_equal(a.density[i], b.density[i])
        assert not np.allclose(a.density[i], default.density[i])
    # a fixed category that the room offers no support surface: its objects' own places
    bare = dataclasses.replace(living_room, furniture=tuple(
        f for f in living_room.furniture if f.category not in {"shelf", "side_table"}))
    books = [o for o in bare.objects if o.category == "book"]
    assert books and not set(normed.support.support_types("book")) & {
        f.category for f in bare.furniture}
    laptop = [placement_candidates(bare, "laptop", normed.support,
                                   grid_step=settings.grid_step, num_yaws=settings.num_yaws)]
    nodes = chain_nodes(ArrangementTask(bare, ["laptop"], laptop, normed), normed.context)
    row = nodes.categories.index("book")
    table = log_psi_table(torch.tensor([o.position for o in books], dtype=torch.float32),
                          torch.tensor([o.yaw for o in books], dtype=torch.float32),
                          nodes.problem.reference, nodes.problem.human_yaw, nodes.theta,
                          nodes.omega[row].expand(len(books)))
    torch.testing.assert_close(nodes.problem.log_normaliser[row],
                               torch.logsumexp(table.double(), 0).float(), rtol=1e-5, atol=1e-4)
    with pytest.raises(ValueError, match="psi_normaliser must be one of"):
        model.with_settings(psi_normaliser="floor")
    with pytest.raises(ValueError, match="psi_normaliser = 'placements' is an option of the "
                                         "chain engines"):
        model.with_spec(model.spec.with_settings(engine="svi", psi_normaliser="placements"))
    with pytest.raises(ValueError, match=r"log_normaliser must be \(N, C\)"):
        dataclasses.replace(problem, log_normaliser=log_z[:, :-1])
    with pytest.raises(ValueError, match="log_normaliser needs omega_mode='fixed'"):
        dataclasses.replace(problem, omega_mode="types")
    with pytest.raises(ValueError, match="update_theta: the problem's log_normaliser"):
        update_theta(state, generator)


def test_human_yaws_set_the_yaws_of_the_human_lattice_alone(model, living_room):
    """human_yaws gives the test-time human candidates their own yaw count (default: the
    placements' num_yaws); the placements keep theirs."""
    four = model.with_settings(num_yaws=2, human_grid_step=0.6)
    eight = four.with_settings(human_yaws=8)
    assert four.spec.arrangement.human_num_yaws == 2
    assert eight.spec.arrangement.human_num_yaws == 8
    a = arrange(living_room, ["laptop"], four, num_sweeps=6, burn_in=2)
    b = arrange(living_room, ["laptop"], eight, num_sweeps=6, burn_in=2)
    assert len(torch.unique(a.human_candidates.yaw)) == 2
    assert len(torch.unique(b.human_candidates.yaw)) == 8
    assert len(b.candidates[0]) == len(a.candidates[0])
    with pytest.raises(ValueError, match="human_yaws"):
        model.with_settings(human_yaws=0)


def test_empty_categories(model, living_room):
    result = arrange(living_room, [], model)
    assert result.placements == [] and result.log_joint_trace == []


def test_neighbourhood_mode_by_hand():
    points = np.array([[0.0, 0.0], [5.0, 5.0], [0.2, 0.0], [5.1, 5.0], [0.1, 0.1],
                       [5.0, 5.2]])
    best, counts = neighbourhood_mode(points, 0.25)
    np.testing.assert_array_equal(counts, [3, 3, 3, 3, 3, 3])
    assert best == 0
    best, counts = neighbourhood_mode(np.vstack([points, [[5.05, 5.1]]]), 0.25)
    np.testing.assert_array_equal(counts, [3, 4, 3, 4, 3, 4, 4])
    assert best == 1


def test_neighbourhood_mode_ties_go_to_the_weight_itself():
    # All the mass on point 2; points 0 and 1 lie within the radius (another shelf at the
    # same spot), so all three neighbourhoods hold it: the answer is point 2 itself.
    points = np.array([[0.0, 0.0], [0.1, 0.0], [0.05, 0.05], [3.0, 3.0]])
    best, score = neighbourhood_mode(points, 0.25, np.array([0.0, 0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(score, [1.0, 1.0, 1.0, 0.0])
    assert best == 2
    best, _ = neighbourhood_mode(points, 0.25, np.array([0.0, 0.5, 0.5, 0.0]))
    assert best == 1  # equal own weights: the lowest index


def test_expected_error_answer_by_hand():
    # 60 % of the mass on one point, 40 % on a point 4 m away: the mode's answer is the
    # heavy point, and so is the least expected distance (the median of two point masses
    # is the heavier one); a candidate between them with no mass of its own costs 2 m.
    positions = np.array([[0.0, 0.0, 0.5], [4.0, 0.0, 0.5], [2.0, 0.0, 0.5]])
    best, cost = expected_error_answer(positions, np.array([0.6, 0.4, 0.0]))
    np.testing.assert_allclose(cost, [1.6, 2.4, 2.0])
    assert best == 0
    # Three equal masses in a row: the middle one is the median; the mode (radius 0.25 m)
    # ties and goes to the lowest index.
    row = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    assert expected_error_answer(row, np.ones(3))[0] == 1
    assert neighbourhood_mode(row[:, :2], 0.25, np.ones(3))[0] == 0
    # Height counts as Table 3 counts it: a shelf 1 m above at the same spot costs its mass
    # times 1 m.
    stacked = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.3, 0.0, 0.0]])
    best, cost = expected_error_answer(stacked, np.array([0.5, 0.3, 0.2]))
    np.testing.assert_allclose(cost, [0.3 + 0.06, 0.5 + 0.3 * 0 + 0.2 * (0.3 + 1.0),
                                      0.5 * 0.3 + 0.3 * (0.3 + 1.0)])
    assert best == 0


def test_expected_error_answer_matches_the_sum_and_breaks_ties_by_density():
    rng = np.random.default_rng(4)
    positions = rng.uniform(0, 3, (300, 3))
    density = rng.dirichlet(np.ones(300)) * (rng.random(300) > 0.5)
    best, cost = expected_error_answer(positions, density)
    p = density / density.sum()
    brute = [sum(p[j] * (np.linalg.norm(positions[a, :2] - positions[j, :2])
                         + abs(positions[a, 2] - positions[j, 2])) for j in range(300))
             for a in range(300)]
    np.testing.assert_allclose(cost, brute, rtol=1e-12, atol=1e-12)
    assert best == int(np.argmin(brute))
    # Ties: two candidates at the same place cost the same; the heavier one answers.
    twin = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert expected_error_answer(twin, np.array([0.2, 0.5, 0.3]))[0] == 1


@pytest.mark.parametrize(("positions", "density", "message"), [
    (np.zeros((3, 2)), np.ones(3), "positions must be a finite"),
    (np.zeros((0, 3)), np.ones(0), "positions must be a finite"),
    (np.full((2, 3), np.nan), np.ones(2), "positions must be a finite"),
    (np.zeros((3, 3)), np.ones(2), r"density must be \(3,\)"),
    (np.zeros((3, 3)), np.zeros(3), "not all zero"),
    (np.zeros((3, 3)), np.array([1.0, -0.5, 0.5]), "non-negative"),
    (np.zeros((3, 3)), np.array([1.0, np.nan, 0.5]), "finite"),
])
def test_expected_error_answer_refuses_bad_input(positions, density, message):
    with pytest.raises(ValueError, match=message):
        expected_error_answer(positions, density)


def test_expected_error_answer_blocks_give_the_same_cost(monkeypatch):
    rng = np.random.default_rng(5)
    positions, density = rng.uniform(0, 3, (50, 3)), rng.dirichlet(np.ones(50))
    whole = expected_error_answer(positions, density)
    monkeypatch.setattr("ilcrf_pyro.arrangement.algorithm.EXPECTED_ERROR_BLOCK", 7)
    blocked = expected_error_answer(positions, density)
    assert blocked[0] == whole[0]
    np.testing.assert_allclose(blocked[1], whole[1], rtol=1e-12)


def test_the_answer_rule_is_a_setting_of_every_engine_with_a_density(model, living_room):
    """``answer = "expected_error"``: the chain's density is the mode's, and the answer is
    the density's least expected error; Obj places each object by the same rule."""
    categories = ["tv", "laptop", "laptop"]
    modal = arrange(living_room, categories, model, seed=3, **SETTINGS)
    bayes = arrange(living_room, categories, model, seed=3, answer="expected_error",
                    **SETTINGS)
    for placed, cands, density, same in zip(bayes.placements, bayes.candidates,
                                            bayes.density, modal.density, strict=True):
        np.testing.assert_array_equal(density, same)
        np.testing.assert_array_equal(
            placed.position, cands.position[expected_error_answer(cands.position, density)[0]])
    assert any(not np.array_equal(a.position, b.position)
               for a, b in zip(modal.placements, bayes.placements, strict=True))
    obj = load_model("obj").fit(make_synthetic(20, seed=0))
    result = arrange(living_room, categories, obj, answer="expected_error")
    for placed, cands, density in zip(result.placements, result.candidates, result.density,
                                      strict=True):
        np.testing.assert_array_equal(
            placed.position, cands.position[expected_error_answer(cands.position, density)[0]])
    with pytest.raises(ValueError, match="answer must be one of"):
        model.with_settings(answer="median")


def test_context_weight_tempers_every_psi_oo_factor(model, living_room):
    """``context_weight = lambda`` raises every psi_oo factor to lambda: the chain's
    closure and the stock engines' log joint hook are lambda times the default's at every
    pose; at 0 the chain is the one without psi_oo on the same fit (the same densities);
    Obj's density is its default's to the power lambda, normalised; bad values are refused."""
    categories = ["tv", "laptop", "laptop"]
    candidates = [placement_candidates(living_room, cat, model.support) for cat in categories]
    half = model.with_settings(context_weight=0.5)
    nodes = {w: chain_nodes(ArrangementTask(living_room, categories, candidates, fitted),
                            fitted.context) for w, fitted in ((1.0, model), (0.5, half))}
    generator = torch.Generator().manual_seed(0)
    movable = nodes[1.0].position.shape[0] - len(categories)
    obj_position = torch.randn(movable + len(categories), 3, generator=generator,
                               dtype=torch.float64)
    obj_yaw = torch.rand(len(obj_position), generator=generator, dtype=torch.float64)
    positions = torch.as_tensor(candidates[1].position)
    yaws = torch.as_tensor(candidates[1].yaw)
    full, tempered = (nodes[w].problem.placements.pair_log_potential(
        movable + 1, positions, yaws, obj_position, obj_yaw) for w in (1.0, 0.5))
    assert full.abs().max() > 1.0  # psi_oo says something about the laptop here
    torch.testing.assert_close(tempered, 0.5 * full)
    stock = {w: engines.SVI().problem(ArrangementTask(living_room, categories, candidates,
                                                      fitted))
             for w, fitted in ((1.0, model), (0.5, half))}
    torch.testing.assert_close(stock[0.5].object_potentials(obj_position, obj_yaw),
                               0.5 * stock[1.0].object_potentials(obj_position, obj_yaw))
    off = arrange(living_room, categories, model.with_settings(context_weight=0.0), seed=3,
                  **SETTINGS)
    plain = arrange(living_room, categories,
                    model.with_spec(model.spec.with_settings(object_context=False)), seed=3,
                    **SETTINGS)
    for a, b in zip(off.density, plain.density, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert any(not np.array_equal(a, b) for a, b in zip(
        off.density, arrange(living_room, categories, model, seed=3, **SETTINGS).density,
        strict=True))
    obj = load_model("obj").fit(make_synthetic(20, seed=0))
    default = arrange(living_room, categories, obj)
    flat = arrange(living_room, categories, obj.with_settings(context_weight=0.5))
    for a, b in zip(default.density, flat.density, strict=True):
        np.testing.assert_allclose(b, np.sqrt(a) / np.sqrt(a).sum(), rtol=1e-9, atol=1e-15)
    assert load_model("ilcrf", context_weight=0.5).to_dict()["arrangement"][
        "context_weight"] == 0.5
    for bad in (-1.0, float("nan"), float("inf"), True, "half"):
        with pytest.raises(ValueError, match="context_weight must be a finite number >= 0"):
            model.with_settings(context_weight=bad)


def test_placements_to_scene(model, living_room):
    result = arrange(living_room, ["tv", "laptop", "laptop"], model, **SETTINGS)
    scene = placements_to_scene(living_room, result)
    added = scene.objects[len(living_room.objects):]
    assert [o.id for o in added] == ["arranged_tv_0", "arranged_laptop_0", "arranged_laptop_1"]
    assert added[0].support == result.placements[0].support
    np.testing.assert_allclose(added[1].position, result.placements[1].position)


def test_sitting_share_reaches_learning_and_the_arrangement_chain(living_room, tmp_path):
    """B_h's sitting share is one model setting: the learning chains, the learned
    affordances, the model file and the test-time candidate set all carry it."""
    spec = ModelSpec("ilcrf_h", object_context=False, sitting_share=0.8,
                     learning=LearningSettings(num_iterations=2, grid_step=0.4))
    model = spec.fit(make_synthetic(20, seed=0))
    assert model.affordances.sitting_share == 0.8
    result = model.arrange(living_room, ["laptop"], num_sweeps=12, burn_in=4)
    humans = result.human_candidates
    assert humans.sitting_share == 0.8 and not humans.is_uniform
    sampled = humans.is_sitting[result.sampled_humans["candidate"]]
    assert float(sampled.double().mean()) > 0.3  # ~5 % of C is sitting; B_h puts 80 % there
    path = tmp_path / "m.pt"
    model.save(path)
    assert FittedModel.load(path).spec.sitting_share == 0.8
    with pytest.raises(ValueError, match=r"learned with sitting_share = 0\.8"):
        FittedModel(spec.with_settings(sitting_share=0.5), model.support, model.affordances)
    with pytest.raises(ValueError, match=r"\['sitting_share'\] cannot change once the model"):
        model.spec.with_arrangement(sitting_share=0.5)


def test_a_learned_sitting_share_reaches_the_arrangement_chain(living_room, tmp_path):
    """[learning] learn_sitting_share: the model keeps its specification's share (where
    learning started; the check of a model's parts compares that) and its test chains
    sample under the share that learning ended with, also after a save and load."""
    spec = ModelSpec("ilcrf_h", object_context=False,
                     learning=LearningSettings(num_iterations=2, grid_step=0.4,
                                               learn_sitting_share=True))
    model = spec.fit(make_synthetic(20, seed=0))
    learned = model.affordances.sitting_share
    assert learned == model.affordances.sitting_share_trace[-1] and 0.1 < learned < 1.0
    path = tmp_path / "m.pt"
    model.save(path)
    for fitted in (model, FittedModel.load(path)):
        result = fitted.arrange(living_room, ["laptop"], num_sweeps=6, burn_in=2)
        assert result.human_candidates.sitting_share == learned
    with pytest.raises(ValueError, match=r"learned with sitting_share = None"):
        FittedModel(spec.with_settings(sitting_share=0.5), model.support, model.affordances)


def test_seat_yaws_reach_learning_and_the_arrangement_chain(living_room, tmp_path):
    """seat_yaws is one model setting, like the sitting share: the learned affordances,
    the model file and the test-time candidate set carry it."""
    spec = ModelSpec("ilcrf_h", object_context=False, seat_yaws="facing",
                     learning=LearningSettings(num_iterations=2, grid_step=0.4))
    model = spec.fit(make_synthetic(20, seed=0))
    assert model.affordances.seat_yaws == "facing"
    result = model.arrange(living_room, ["laptop"], num_sweeps=12, burn_in=4)
    faced = result.human_candidates
    every = human_candidates(living_room, spec.arrangement.human_grid_step,
                             spec.arrangement.num_yaws)
    assert int(faced.is_sitting.sum()) < int(every.is_sitting.sum())
    assert int((~faced.is_sitting).sum()) == int((~every.is_sitting).sum())
    path = tmp_path / "m.pt"
    model.save(path)
    assert FittedModel.load(path).spec.seat_yaws == "facing"
    assert ModelSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ValueError, match=r"learned with seat_yaws = 'facing'"):
        FittedModel(spec.with_settings(seat_yaws="any"), model.support, model.affordances)
    with pytest.raises(ValueError, match=r"\['seat_yaws'\] cannot change once the model"):
        model.spec.with_arrangement(seat_yaws="any")


def test_a_model_without_humans_ignores_the_sitting_share():
    """CRF has no psi_ho: the share changes nothing, not even the chain's random stream
    (B_h's weighted draws take other random numbers than uniform ones)."""
    rooms = make_synthetic(20, seed=0)
    plain = load_model("crf").fit(rooms[1:])
    shared = load_model("crf", sitting_share=0.8).fit(rooms[1:])
    empty = rooms[0].without_objects()
    categories = [obj.category for obj in rooms[0].objects]
    first, second = (m.arrange(empty, categories, num_sweeps=6, burn_in=2, seed=1)
                     for m in (plain, shared))
    for a, b in zip(first.sample_density, second.sample_density, strict=True):
        assert np.array_equal(a["position"], b["position"])
        assert np.array_equal(a["count"], b["count"])


def test_furniture_partners_join_each_placements_prior(living_room):
    """context_furniture = true: each requested object's placement prior in the chain is
    psi_o plus phi^F from the room's furniture; the default chain's is psi_o alone; and a
    fitted model refuses a spec whose furniture setting its context was not fitted with."""
    rooms = make_synthetic(12, seed=0)
    crf = load_model("crf", context_furniture=True, grid_step=0.3, num_yaws=2).fit(rooms)
    plain = load_model("crf", grid_step=0.3, num_yaws=2).fit(rooms)
    assert crf.context.furniture and crf.context.furniture_edges_
    categories = ["tv", "laptop"]
    candidates = [placement_candidates(living_room, cat, crf.support, grid_step=0.3,
                                       num_yaws=2) for cat in categories]
    priors = {}
    for name, fitted in (("furniture", crf), ("plain", plain)):
        nodes = chain_nodes(ArrangementTask(living_room, categories, candidates, fitted),
                            fitted.context)
        priors[name] = nodes.problem.placements.log_prior[-len(categories):]
    for k, (cat, cands) in enumerate(zip(categories, candidates, strict=True)):
        p = len(cands)
        phi = crf.context.furniture_log_prior(cat, living_room, torch.as_tensor(cands.position),
                                              torch.as_tensor(cands.yaw))
        assert phi.abs().max() > 1.0  # the room's furniture says something about it
        torch.testing.assert_close(priors["furniture"][k, :p],
                                   (priors["plain"][k, :p].double() + phi).float())
    result = arrange(living_room, categories, crf, seed=0, num_sweeps=6, burn_in=2)
    assert [p.category for p in result.placements] == categories
    with pytest.raises(ValueError, match="its object context has context_furniture = True; "
                                         "the model says context_furniture = False"):
        FittedModel(plain.spec, crf.support, None, crf.context)
