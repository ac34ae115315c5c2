"""Figures: every figure is drawn and non-blank, heatmaps are normalised, bad input is named."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from ilcrf_pyro import load_model, plots
from ilcrf_pyro.affordances import affordance_log_density, relative_features
from ilcrf_pyro.arrangement import ArrangementResult
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.humans import REFERENCE_JOINT, human_candidates
from ilcrf_pyro.learning import LearnedAffordances, fit_affordances
from ilcrf_pyro.plots.affordances import human_skeleton
from ilcrf_pyro.plots.common import category_colour


@pytest.fixture(scope="module")
def rooms():
    return make_synthetic(4)


@pytest.fixture(scope="module")
def learned(rooms):
    return fit_affordances(rooms, num_iterations=2, grid_step=0.5, progress=False)


@pytest.fixture(scope="module")
def arranged(rooms):
    model = load_model("ilcrf", num_iterations=2, num_sweeps=4, burn_in=1).fit(rooms)
    room = rooms[0].without_objects({"book", "cushion"})
    result = model.arrange(room, ["book", "cushion"], seed=0)
    return room, result, human_candidates(room, 0.25, 8)  # arrange's human_grid_step, num_yaws


def assert_png(path: Path) -> None:
    """A PNG of reasonable size with a good share of non-white pixels."""
    assert path.is_file() and path.stat().st_size > 5000
    image = mpimg.imread(path)[..., :3]
    assert (image < 0.95).any(-1).mean() > 0.05


def summary(command="flcrf"):
    """A summary in the layout experiments/arrangement_analyses.py writes."""
    def row(location):
        return {"location_m": location, "location_std": 0.1, "height_m": 0.3,
                "height_std": 0.05, "per_fold": [[location, 0.3]]}
    values = [1, 3] if command == "flcrf" else [0.1, 10.0]
    base = "flcrf" if command == "flcrf" else "ilcrf"
    rows = {f"{base}@{v}": row(1.0 + 0.1 * k) for k, v in enumerate(values)}
    if command != "alpha":
        rows["ilcrf"] = row(0.9)
    return {"command": command, "values": values,
            "table": {"partially_filled": rows, "empty": dict(rows)}}


def test_category_colours_are_the_same_in_every_process():
    """Figures made by different runs colour a category alike: the colour is a function of
    the name, not of Python's per-process string hashing."""
    names = ["tv", "laptop", "cushion", "dishware"]
    code = ("import json; from ilcrf_pyro.plots import category_colour; "
            f"print(json.dumps([category_colour(n) for n in {names!r}]))")
    seed = "2" if os.environ.get("PYTHONHASHSEED") == "1" else "1"  # another string hashing
    other = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                      text=True, check=True,
                                      env={**os.environ, "PYTHONHASHSEED": seed}).stdout)
    here = [list(category_colour(n)) for n in names]
    assert other == here
    assert all(len(c) == 4 and all(0.0 <= v <= 1.0 for v in c) for c in here)
    assert len({tuple(c) for c in here}) > 1


def test_theta_and_humans_traces(learned, tmp_path):
    assert len(learned.theta_trace) == len(learned.humans_trace) == learned.num_iterations == 2
    assert torch.equal(learned.theta_trace[-1], learned.theta.unconstrained)
    assert all(t.shape == (len(learned.classes), 8) for t in learned.theta_trace)
    assert set(learned.humans_trace[-1]) == {chain["scene_id"] for chain in learned.chains}
    loaded = LearnedAffordances.load(learned.save(tmp_path / "aff.pt"))
    assert all(torch.equal(a, b) for a, b in zip(loaded.theta_trace, learned.theta_trace,
                                                 strict=True))
    assert all(torch.equal(loaded.humans_trace[1][k], v)
               for k, v in learned.humans_trace[1].items())
    old = learned.to_dict()
    del old["theta_trace"], old["humans_trace"]
    torch.save(old, tmp_path / "old.pt")
    legacy = LearnedAffordances.load(tmp_path / "old.pt")
    assert legacy.theta_trace == [] and legacy.humans_trace == []
    with pytest.raises(ValueError, match="iteration"):
        plots.theta_at(legacy, 1)


@pytest.mark.parametrize("view", ["top", "side"])
@pytest.mark.parametrize("pose", ["standing", "sitting"])
def test_affordance_heatmap_normalised(learned, view, pose):
    density, extent = plots.affordance_heatmap(learned, "laptop", view, 0.1, pose)
    n = 51
    assert density.shape == ((n, n) if view == "top" else (30, n))
    assert extent == ((-2.5, 2.5, -2.5, 2.5) if view == "top" else (-2.5, 2.5, 0.0, 3.0))
    assert (density >= 0).all() and abs(density.sum() - 1.0) < 1e-6
    initial, _ = plots.affordance_heatmap(learned, "laptop", view, 0.1, pose, iteration=0)
    assert abs(initial.sum() - 1.0) < 1e-6 and not np.allclose(initial, density)


def test_box_grid_refuses_a_resolution_over_the_memory_budget():
    xy, z = plots.box_grid(0.05)
    assert len(xy) ** 2 * len(z) <= plots.affordances.MAX_BOX_CELLS
    for tiny in (0.02, 0.001, 1e-6):
        with pytest.raises(ValueError, match=r"over the budget of 2,000,000; use a "
                                             r"resolution of at least 0\.034 m"):
            plots.box_grid(tiny)


def test_affordance_heatmap_follows_the_density(learned):
    """Top view = the density summed over heights at the cell centres, from the torso."""
    density, _ = plots.affordance_heatmap(learned, "book", "top", 0.5, "sitting")
    xy, z = plots.box_grid(0.5)
    theta = learned.theta[learned.classes.index("book")].to(dtype=torch.float64)
    cells = torch.stack(torch.meshgrid(xy, xy, z, indexing="ij"), -1)
    torso = human_skeleton("sitting")[REFERENCE_JOINT]
    features = relative_features(cells, theta.mu_o[0], torso, torch.zeros((), dtype=torch.float64))
    log_psi = affordance_log_density(features, theta)[..., 0]
    mass = (log_psi - log_psi.max()).exp().sum(-1).T.numpy()
    np.testing.assert_allclose(density, mass / mass.sum(), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("view", ["top", "side"])
def test_relation_heatmap_matches_direct_sum(learned, view):
    """The FFT convolution equals the direct sum over humans on a coarse grid."""
    a, b, yaws = "mouse", "laptop", 4
    fast, _ = plots.relation_heatmap(learned, a, b, view, 0.5, num_yaws=yaws)
    assert abs(fast.sum() - 1.0) < 1e-6
    theta = learned.theta.to(dtype=torch.float64)
    i, j = learned.classes.index(a), learned.classes.index(b)
    xy, z = plots.box_grid(0.5)
    angles = 2 * math.pi * torch.arange(yaws, dtype=torch.float64) / yaws
    torso = human_skeleton("standing", angles)[:, REFERENCE_JOINT]
    height = float(torso[0, 2] + theta[j].mu_v[0])
    px, py = torch.meshgrid(xy, xy, indexing="ij")
    reference = torso[:, None, None] + torch.stack([px, py, torch.zeros_like(px)], -1)
    human_yaw = angles[:, None, None].expand(yaws, len(xy), len(xy))
    cells = torch.stack(torch.meshgrid(xy, xy, z, indexing="ij"), -1)
    log_i = affordance_log_density(relative_features(
        cells[:, :, :, None, None, None], human_yaw + theta[i].mu_o[0], reference, human_yaw),
        theta[i])[..., 0]
    given = torch.tensor([0.0, 0.0, height], dtype=torch.float64)
    log_j = affordance_log_density(relative_features(
        given, torch.zeros((), dtype=torch.float64), reference, human_yaw), theta[j])[..., 0]
    joint = log_i + log_j
    mass = (joint - joint.max()).exp().sum((3, 4, 5))
    image = (mass.sum(2) if view == "top" else mass.sum(1)).T.numpy()
    np.testing.assert_allclose(fast, image / image.sum(), rtol=1e-6, atol=1e-12)


def test_placement_and_human_heatmaps(arranged):
    _room, result, humans = arranged
    for index in range(len(result.placements)):
        density, extent = plots.placement_heatmap(result, index, resolution=0.2)
        assert abs(density.sum() - 1.0) < 1e-6 and extent[0] < extent[1]
    bounds = (-0.3, -0.3, 5.0, 5.0)
    sampled = result.sampled_humans
    density, _ = plots.human_heatmap(humans, sampled["candidate"], sampled["count"],
                                     bounds=bounds)
    assert abs(density.sum() - 1.0) < 1e-6


def test_figures_are_written(learned, arranged, rooms, tmp_path):
    room, result, humans = arranged
    assert_png(plots.save_affordances(learned, tmp_path / "fig9.png", ["laptop", "tv"],
                                      resolution=0.1))
    assert_png(plots.save_relations(learned, [("mouse", "laptop")], tmp_path / "fig10.png",
                                    resolution=0.2, num_yaws=4))
    assert_png(plots.save_arrangement(room, result, tmp_path / "fig12.png", humans=humans))
    assert_png(plots.save_learning_progress(learned, "laptop", tmp_path / "fig7.png",
                                            scene=rooms[1], resolution=0.2))
    assert_png(plots.save_learning_traces(learned, tmp_path / "traces.png"))
    ax = plots.plot_learned_humans(rooms[1], learned)
    assert_png(plots.save_figure(ax.figure, tmp_path / "fig8.png"))
    assert_png(plots.save_analyses([summary("flcrf"), summary("alpha"), summary("num_crfs")],
                                   tmp_path / "fig14_16.png"))
    assert_png(plots.save_confusion(np.eye(3) * 5 + 1, ["a", "b", "c"], tmp_path / "cm.png"))


def test_plot_functions_use_the_given_axes(learned, arranged, tmp_path):
    room, result, humans = arranged
    fig, axes = plt.subplots(1, 4)
    assert plots.plot_affordance(learned, "book", "side", axes[0], resolution=0.2) is axes[0]
    assert plots.plot_relation(learned, "book", "laptop", "top", axes[1], resolution=0.25,
                               num_yaws=2) is axes[1]
    assert plots.plot_arrangement(room, result, axes[2], humans=humans) is axes[2]
    path = tmp_path / "s.json"
    path.write_text(__import__("json").dumps(summary()))
    assert plots.plot_analysis(path, axes[3], metric="height") is axes[3]
    assert_png(plots.save_figure(fig, tmp_path / "axes.png"))


def test_bad_inputs_are_named(learned, arranged, rooms):
    room, result, humans = arranged
    with pytest.raises(ValueError, match="class_name"):
        plots.affordance_heatmap(learned, "unicorn")
    with pytest.raises(ValueError, match="given"):
        plots.relation_heatmap(learned, "book", "unicorn")
    with pytest.raises(ValueError, match="view"):
        plots.affordance_heatmap(learned, "book", "front")
    with pytest.raises(ValueError, match="pose"):
        plots.affordance_heatmap(learned, "book", pose="lying")
    with pytest.raises(ValueError, match="resolution"):
        plots.affordance_heatmap(learned, "book", resolution=0)
    with pytest.raises(ValueError, match="iteration"):
        plots.affordance_heatmap(learned, "book", iteration=5)
    with pytest.raises(ValueError, match="classes"):
        plots.save_affordances(learned, "/nonexistent/x.png", ["unicorn"])
    with pytest.raises(ValueError, match="pairs"):
        plots.save_relations(learned, [], "/nonexistent/x.png")
    with pytest.raises(ValueError, match="result"):
        plots.plot_arrangement(room, ArrangementResult([]))
    with pytest.raises(ValueError, match="result"):
        plots.placement_heatmap(ArrangementResult([]), 0)
    with pytest.raises(ValueError, match="index"):
        plots.placement_heatmap(result, 7)
    with pytest.raises(ValueError, match="humans"):
        plots.plot_arrangement(room, result, humans=humans.subset(slice(0, 3)))
    with pytest.raises(ValueError, match="scene_id"):
        plots.learned_humans(learned, "nowhere")
    with pytest.raises(ValueError, match="summary"):
        plots.load_analysis({"command": "flcrf"})
    with pytest.raises(ValueError, match="metric"):
        plots.plot_analysis(summary(), metric="speed")
    with pytest.raises(ValueError, match="scenes"):
        plots.save_rooms_top([], "/nonexistent/x.png")
    plt.close("all")


def test_an_analysis_names_its_dataset_where_the_summary_records_it():
    ax = plots.plot_analysis({**summary(), "settings": {"dataset": "thor"}})
    assert ax.get_title() == "FLCRF-K vs ILCRF (Fig. 14), thor"
    assert plots.plot_analysis(summary()).get_title() == "FLCRF-K vs ILCRF (Fig. 14)"
    assert plots.plot_analysis(summary(), title="mine").get_title() == "mine"
    plt.close("all")
