"""The nine paper variants fitted and arranged (each a ``models/`` file under one engine),
the Obj baseline against its definition, and model files that arrange exactly as the
fitted model did (loading and validating the files themselves: ``test_spec.py``)."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
import torch

from ilcrf_pyro.arrangement.algorithm import ArrangementSettings
from ilcrf_pyro.arrangement.baselines import obj_densities, uniform_density
from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.engines import SVI, Gibbs
from ilcrf_pyro.arrangement.fitted import FittedModel
from ilcrf_pyro.arrangement.placements import SupportModel, placement_candidates
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.human_priors import FixedHumans, PerObjectHumans
from ilcrf_pyro.spec import PAPER_VARIANTS, load_model

#: Small settings, so that all nine variants fit and arrange in seconds.
SMALL = {"num_iterations": 2, "num_sweeps": 6, "burn_in": 2, "grid_step": 0.2,
         "human_grid_step": 0.5}
KEPT = SMALL["num_sweeps"] - SMALL["burn_in"]

CHAIN_ENGINES = ("gibbs", "mix")


# ---------------------------------------------------------------- 4. fit and arrange
@pytest.fixture(scope="module")
def rooms():
    scenes = make_synthetic(6, seed=0)
    return scenes[:4], scenes[4]


@pytest.fixture(scope="module")
def fitted(rooms) -> dict[str, FittedModel]:
    train, _ = rooms
    return {name: load_model(name, **SMALL).fit(train) for name in PAPER_VARIANTS}


@pytest.fixture(scope="module")
def task(rooms, fitted):
    """A held-out room with two categories that every variant can place removed."""
    _, full = rooms
    placeable = set.intersection(*(set(f.categories) for f in fitted.values()))
    categories = sorted(placeable & set(full.categories))[:2]
    assert len(categories) == 2
    return full.without_objects(set(categories)), categories


def test_fitted_variants_hold_their_spec_and_the_parts_it_needs(fitted):
    for name, fit in fitted.items():
        assert fit.name == name
        assert fit.spec == load_model(name, **SMALL)
        spec = fit.spec
        assert (fit.affordances is not None) == spec.uses_humans, name
        # affordances are learned by the spec's learning settings and human prior
        if spec.uses_humans:
            assert fit.affordances.num_iterations == SMALL["num_iterations"]
            assert fit.affordances.settings["human_prior"] == spec.humans.name
        # psi_oo is fitted if the variant uses it, or its engine needs it (obj, mix)
        needs_context = spec.object_context or spec.engine.name in ("obj", "mix")
        assert (fit.context is not None) == needs_context, name
        assert fit.categories
    assert fitted["ilcrf_aff"].affordances.classes == ["object"]
    assert fitted["flcrf"].affordances.settings["num_humans"] == 3


@pytest.mark.parametrize("name", PAPER_VARIANTS)
def test_arrange_every_variant(name, fitted, task):
    fit = fitted[name]
    room, categories = task
    result = fit.arrange(room, categories, seed=1)
    assert [p.category for p in result.placements] == categories
    assert len(result.candidates) == len(result.density) == len(categories)
    for placed, cands, density in zip(result.placements, result.candidates, result.density,
                                      strict=True):
        assert density.shape == (len(cands),)
        assert np.isfinite(density).all() and (density >= 0).all()
        assert math.isclose(float(density.sum()), 1.0, abs_tol=1e-9)
        # the answer is one of the candidates
        assert np.isfinite(placed.position).all()
        match = (np.abs(cands.position - placed.position).max(1) < 1e-9) & \
            (np.abs(cands.yaw - placed.yaw) < 1e-9)
        assert match.any()
    engine = fit.spec.engine.name
    if engine in CHAIN_ENGINES:
        assert len(result.log_joint_trace) == SMALL["num_sweeps"]
        assert np.isfinite(result.log_joint_trace).all()
        assert [int(d["count"].sum()) for d in result.sample_density] == [KEPT] * 2
    else:
        assert result.log_joint_trace == [] and result.sample_density == []
    if engine == "chance":
        for cands, density in zip(result.candidates, result.density, strict=True):
            np.testing.assert_allclose(density, uniform_density(cands))
    if not fit.spec.humans.has_humans or engine not in CHAIN_ENGINES:
        assert result.sampled_humans == {}
    else:
        counts = result.sampled_humans["count"]
        assert counts.sum() >= KEPT  # at least one occupied human per kept sweep
        assert int(result.sampled_humans["candidate"].max()) < len(result.human_candidates)
        if isinstance(fit.spec.humans, FixedHumans):
            assert counts.sum() <= fit.spec.humans.num_humans * KEPT


def test_crf_has_no_humans_but_a_chain(fitted, task):
    room, categories = task
    result = fitted["crf"].arrange(room, categories, seed=0)
    assert result.sampled_humans == {}
    assert len(result.log_joint_trace) == SMALL["num_sweeps"]


def test_arrange_overrides_reach_arrange(fitted, task):
    room, categories = task
    result = fitted["ilcrf"].arrange(room, categories[:1], seed=0, num_sweeps=4, burn_in=1)
    assert len(result.log_joint_trace) == 4
    assert int(result.sample_density[0]["count"].sum()) == 3
    with pytest.raises(ValueError, match="burn_in"):
        fitted["ilcrf"].arrange(room, categories[:1], num_sweeps=3, burn_in=3)


@pytest.mark.parametrize("name", PAPER_VARIANTS)
def test_same_seed_same_answer(name, fitted, task):
    room, categories = task
    first = fitted[name].arrange(room, categories, seed=7)
    second = fitted[name].arrange(room, categories, seed=7)
    for a, b in zip(first.placements, second.placements, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        assert (a.yaw, a.support) == (b.yaw, b.support)
    for a, b in zip(first.density, second.density, strict=True):
        np.testing.assert_array_equal(a, b)
    assert first.log_joint_trace == second.log_joint_trace


def test_chance_depends_on_the_seed(fitted, task):
    room, categories = task

    def answer(seed):
        return [(*p.position.tolist(), p.yaw)
                for p in fitted["chance"].arrange(room, categories, seed=seed).placements]

    first = answer(0)
    assert any(answer(seed) != first for seed in range(1, 6))


# ------------------------------------------------------------------ 5. Obj baseline
def _argmax(_cands, density) -> int:
    return int(np.argmax(density))


@pytest.fixture(scope="module")
def obj_setup():
    train = make_synthetic(12, seed=0)
    # maximum-likelihood covariances: tight Gaussians that make the peak test sharp
    return SupportModel().fit(train), ObjectContext(prior_strength=0).fit(train)


def _obj_cases(support, context, max_variance=0.5):
    """Held-out rooms with a removed category, its references (>= 2 distinct variances)
    and the lowest-variance one: a tight Gaussian (location variance below
    ``max_variance`` m^2) of the removed category relative to it (b relative to a)."""
    cases = []
    for room in make_synthetic(8, seed=50):
        for category in room.categories:
            if category not in support.categories_:
                continue
            scene = room.without_objects({category})
            refs = [o for o in scene.objects if context.has_edge(o.category, category)]
            variances = [context.variance(o.category, category) for o in refs]
            if len(set(variances)) < 2 or min(variances) >= max_variance:
                continue
            best = refs[int(np.argmin(variances))]
            if best.category < category:
                cases.append((scene, category, refs, variances, best))
    return cases


def _log_psi(context, ref, category, cands):
    return context.log_potential(
        ref.category, torch.as_tensor(ref.position, dtype=torch.float64),
        torch.tensor(ref.yaw, dtype=torch.float64), category,
        torch.as_tensor(cands.position, dtype=torch.float64),
        torch.as_tensor(cands.yaw, dtype=torch.float64))


def test_obj_density_peaks_where_the_lowest_variance_reference_says(obj_setup):
    support, context = obj_setup
    cases = _obj_cases(support, context)
    assert len(cases) >= 3
    for scene, category, refs, variances, best in cases:
        cands = placement_candidates(scene, category, support, grid_step=0.1, num_yaws=4)
        (density,), (index,) = obj_densities(scene, [category], [cands], context, _argmax)
        assert index == int(np.argmax(density))
        assert np.isfinite(density).all() and math.isclose(float(density.sum()), 1.0)
        # the density is that reference's Gaussian, normalised ...
        np.testing.assert_allclose(
            density, torch.softmax(_log_psi(context, best, category, cands), 0).numpy(),
            atol=1e-12)
        # ... and not a higher-variance reference's
        worst = refs[int(np.argmax(variances))]
        assert not np.allclose(
            density, torch.softmax(_log_psi(context, worst, category, cands), 0).numpy(),
            atol=1e-6)
        # the peak is near the reference's expected offset (in the reference's frame)
        dx, dy = context.mean_[best.category, category][:2].numpy()
        c, s = math.cos(best.yaw), math.sin(best.yaw)
        expected = np.asarray(best.position[:2]) + np.array([c * dx - s * dy,
                                                             s * dx + c * dy])
        distance = np.linalg.norm(cands.position[:, :2] - expected, axis=1)
        where = (scene.id, category, best.category)
        assert distance[index] < np.median(distance), where
        assert (distance < distance[index]).mean() < 0.1, where


def test_obj_without_reference_is_uniform(obj_setup):
    support, context = obj_setup
    for room in make_synthetic(8, seed=50):
        for category in room.categories:
            if category not in support.categories_:
                continue
            partners = {o.category for o in room.objects if context.has_edge(o.category,
                                                                               category)}
            scene = room.without_objects(partners | {category})
            if not scene.objects:
                continue
            assert not any(context.has_edge(o.category, category) for o in scene.objects)
            cands = placement_candidates(scene, category, support, grid_step=0.2, num_yaws=2)
            (density,), _ = obj_densities(scene, [category], [cands], context, _argmax)
            np.testing.assert_allclose(density, uniform_density(cands))
            return
    raise AssertionError("no room with objects that are all unrelated to a category")


def test_obj_placed_objects_become_references(obj_setup):
    support, context = obj_setup
    category = next(c for c in support.categories_ if context.has_edge(c, c))
    room = next(r for r in make_synthetic(8, seed=50) if category in r.categories)
    empty = room.without_objects()
    assert empty.objects == ()
    cands = placement_candidates(empty, category, support, grid_step=0.2, num_yaws=2)
    (first, second), (i, _) = obj_densities(empty, [category, category], [cands, cands],
                                            context, _argmax)
    np.testing.assert_allclose(first, uniform_density(cands))  # nothing to refer to
    assert i == 0  # argmax of a uniform density: the first candidate
    assert not np.allclose(second, uniform_density(cands))  # the first one is its reference
    assert math.isclose(float(second.sum()), 1.0)


@pytest.mark.parametrize("name", ["ilcrf", "obj", "chance"])
def test_saved_fitted_model_arranges_exactly_as_before(name, fitted, task, tmp_path):
    scene, categories = task
    path = fitted[name].save(tmp_path / f"{name}.pt", data="synthetic:4")
    loaded = FittedModel.load(path)
    assert loaded.spec == fitted[name].spec
    before = fitted[name].arrange(scene, categories, seed=3)
    after = loaded.arrange(scene, categories, seed=3)
    for a, b in zip(before.placements, after.placements, strict=True):
        assert np.array_equal(a.position, b.position) and a.yaw == b.yaw
    assert list(tmp_path.iterdir()) == [path]


def test_loading_a_non_model_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError):
        FittedModel.load(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"junk\.pt' is not a readable model file"):
        FittedModel.load(tmp_path / "junk.pt")
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="is not an ilcrf model file"):
        FittedModel.load(tmp_path / "other.pt")


@pytest.mark.parametrize("part, corrupt", [
    ("context", lambda r: r["context"]["edges"].__setitem__(0, r["context"]["edges"][0][:3])),
    ("support", lambda r: r.__setitem__("support", {"nonsense": 1})),
    ("affordances", lambda r: r["affordances"].pop("theta")),
])
def test_a_corrupt_part_of_a_model_file_is_named(fitted, tmp_path, part, corrupt):
    """'not enough values to unpack' and the like come with the file and the field."""
    path = fitted["ilcrf"].save(tmp_path / "m.pt")
    record = torch.load(path, weights_only=True)
    corrupt(record)
    torch.save(record, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=rf"bad\.pt': corrupt model file: field '{part}' \("):
        FittedModel.load(tmp_path / "bad.pt")


def test_model_files_check_their_version_and_read_version_1(fitted, task, tmp_path):
    """A newer format is a clear error; a version 1 file (engine options under
    [arrangement], alpha_h and mix_weight for every model, affordances learned under the
    density over the features and saved without that setting) reads into the equivalent
    specification, with the features density its Theta was learned with."""
    path = fitted["ilcrf"].save(tmp_path / "m.pt")
    record = torch.load(path, weights_only=True)
    torch.save({**record, "version": 99}, tmp_path / "newer.pt")
    with pytest.raises(ValueError, match="model file version 99; this ilcrf-pyro reads "
                                         "versions 1 to 2"):
        FittedModel.load(tmp_path / "newer.pt")
    spec = fitted["ilcrf"].spec
    v1 = {"name": "ilcrf", "description": spec.description, "engine": "gibbs",
          "humans": "dp", "num_humans": None, "object_context": True,
          "shared_affordance": False, "alpha_h": 1.0, "mix_weight": 0.5,
          "support_prior": True, "learning": dataclasses.asdict(spec.learning),
          "arrangement": {**dataclasses.asdict(spec.arrangement), "truncation": 10},
          "source": "models/ilcrf.toml"}
    old_settings = {k: v for k, v in record["affordances"]["settings"].items()
                    if k != "affordance_density"}
    old_affordances = {**record["affordances"], "settings": old_settings}
    # psi_oo then had neither a form nor a covariance prior: pairwise, maximum likelihood
    old_context = {k: v for k, v in record["context"].items()
                   if k not in ("form", "prior_strength")}

    def load_v1(variant: dict) -> FittedModel:
        torch.save({**record, "version": 1, "variant": variant,
                    "affordances": old_affordances, "context": old_context}, tmp_path / "v1.pt")
        return FittedModel.load(tmp_path / "v1.pt")

    loaded = load_v1(v1)
    assert loaded.spec == dataclasses.replace(spec, affordance_density="features",
                                              context_form="pairwise", context_prior=0.0)
    assert (loaded.context.form, loaded.context.prior_strength) == ("pairwise", 0.0)
    assert loaded.affordances.density == "features"
    scene, categories = task
    assert len(loaded.arrange(scene, categories, seed=2).placements) == len(categories)
    svi = load_v1({**v1, "engine": "svi", "arrangement": {"num_sweeps": 300, "truncation": 7,
                                                            "learning_rate": 0.05}}).spec
    assert svi.engine == SVI(truncation=7, learning_rate=0.05)
    assert svi.arrangement == ArrangementSettings(num_sweeps=300)
    nsh = load_v1({**v1, "humans": "per_object", "arrangement": {}}).spec
    assert nsh.humans == PerObjectHumans() and nsh.engine == Gibbs()


def test_affordances_and_spec_agree_on_the_density(fitted):
    ilcrf = fitted["ilcrf"]
    assert ilcrf.spec.affordance_density == ilcrf.affordances.density == "location"
    with pytest.raises(ValueError, match="learned with affordance_density = 'location', the "
                                         "model says 'features'"):
        FittedModel(dataclasses.replace(ilcrf.spec, affordance_density="features"),
                    ilcrf.support, ilcrf.affordances, ilcrf.context)
    with pytest.raises(ValueError, match=r"fits \['affordance_density'\] differently"):
        ilcrf.with_spec(ilcrf.spec.with_settings(affordance_density="features"))


def test_context_and_spec_agree_on_the_form_and_prior(fitted):
    ilcrf = fitted["ilcrf"]
    assert (ilcrf.context.form, ilcrf.context.prior_strength) == ("nearest", 30.0)
    with pytest.raises(ValueError, match=re.escape(
            "its object context has context_form = 'nearest'; the model says "
            "context_form = 'pairwise'")):
        FittedModel(dataclasses.replace(ilcrf.spec, context_form="pairwise"), ilcrf.support,
                    ilcrf.affordances, ilcrf.context)
