"""The declarative model variants (``models/*.toml``): loading, overrides, errors, the
search path, fit + arrange for all nine paper variants, and the Obj baseline."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from ilcrf_pyro.arrangement.baselines import obj_densities, uniform_density
from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.placements import SupportModel, placement_candidates
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.variants import (
    ENGINE_VARIANTS,
    ENV_VAR,
    MODELS_DIR,
    PAPER_VARIANTS,
    FittedVariant,
    ModelVariant,
    available_models,
    load_model,
)

#: Small settings, so that all nine variants fit and arrange in seconds.
SMALL = {"num_iterations": 2, "num_sweeps": 6, "burn_in": 2, "grid_step": 0.2,
         "human_grid_step": 0.5}
KEPT = SMALL["num_sweeps"] - SMALL["burn_in"]

#: What each variant file says (the settings that tell the variants apart).
EXPECTED = {
    "chance": {"engine": "chance", "humans": "none", "object_context": False},
    "obj": {"engine": "obj", "humans": "none", "object_context": True},
    "crf": {"engine": "gibbs", "humans": "none", "object_context": True},
    "ilcrf_h": {"engine": "gibbs", "humans": "dp", "object_context": False},
    "human_obj": {"engine": "mix", "humans": "dp", "object_context": True, "mix_weight": 0.5},
    "ilcrf_aff": {"engine": "gibbs", "humans": "dp", "object_context": True,
                  "shared_affordance": True},
    "ilcrf_nsh": {"engine": "gibbs", "humans": "per_object", "object_context": True},
    "flcrf": {"engine": "gibbs", "humans": "fixed", "num_humans": 3, "object_context": True},
    "ilcrf": {"engine": "gibbs", "humans": "dp", "object_context": True},
}
CHAIN_ENGINES = ("gibbs", "mix")


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


# ------------------------------------------------------------------------ 1. loading
def test_available_models_are_the_nine_paper_variants_and_the_stock_engines():
    assert len(PAPER_VARIANTS) == 9 == len(set(PAPER_VARIANTS))
    shipped = sorted([*PAPER_VARIANTS, *ENGINE_VARIANTS])
    assert available_models() == shipped
    assert sorted(p.stem for p in MODELS_DIR.glob("*.toml")) == shipped
    assert available_models(MODELS_DIR) == shipped
    assert [load_model(name).engine for name in ENGINE_VARIANTS] == ["svi", "nuts"]


@pytest.mark.parametrize("name", PAPER_VARIANTS)
def test_each_variant_loads_with_its_file_settings(name):
    variant = load_model(name)
    assert isinstance(variant, ModelVariant)
    assert variant.name == name
    assert Path(variant.source) == MODELS_DIR / f"{name}.toml"
    assert variant.description
    expected = {"shared_affordance": False, "num_humans": None, **EXPECTED[name]}
    for key, value in expected.items():
        assert getattr(variant, key) == value, (name, key)
    # no variant file sets the tables: the defaults apply
    assert variant.learning == {} and variant.arrangement == {}
    # by path gives the same settings
    assert load_model(MODELS_DIR / f"{name}.toml") == variant
    assert load_model(str(MODELS_DIR / f"{name}.toml")) == variant


def test_variants_differ_from_the_full_model_in_the_documented_way():
    full = load_model("ilcrf")
    assert load_model("flcrf").humans == "fixed" and load_model("flcrf").num_humans == 3
    assert load_model("ilcrf_nsh").humans == "per_object"
    crf = load_model("crf")
    assert crf.humans == "none" and crf.object_context is True
    assert load_model("ilcrf_h").object_context is False
    assert load_model("ilcrf_aff").shared_affordance is True
    assert load_model("human_obj").engine == "mix"
    assert load_model("obj").engine == "obj"
    assert load_model("chance").engine == "chance"
    assert (full.engine, full.humans, full.object_context, full.shared_affordance) == (
        "gibbs", "dp", True, False)


# ---------------------------------------------------------------------- 2. overrides
def test_flat_overrides_land_in_the_right_places():
    variant = load_model("flcrf", num_humans=7, num_iterations=3, num_sweeps=5)
    assert variant.num_humans == 7
    assert variant.learning == {"num_iterations": 3}
    assert variant.arrangement == {"num_sweeps": 5}
    # keys of both tables go to arrangement
    both = load_model("ilcrf", grid_step=0.3, seed=4, burn_in=1)
    assert both.arrangement == {"grid_step": 0.3, "burn_in": 1}
    assert both.learning == {"seed": 4}
    # the file itself is not changed by overrides
    assert load_model("flcrf").num_humans == 3
    assert load_model("flcrf").learning == {} and load_model("flcrf").arrangement == {}


def test_table_overrides_merge():
    variant = load_model("ilcrf", learning={"num_iterations": 2})
    assert variant.learning == {"num_iterations": 2}
    assert variant.arrangement == {}
    merged = variant.with_settings(learning={"min_count": 1}, arrangement={"burn_in": 3},
                                   num_sweeps=9, alpha_h=2.5)
    assert merged.learning == {"num_iterations": 2, "min_count": 1}
    assert merged.arrangement == {"burn_in": 3, "num_sweeps": 9}
    assert merged.alpha_h == 2.5
    assert variant.learning == {"num_iterations": 2}  # the original is untouched


def test_unknown_override_is_named():
    with pytest.raises(ValueError, match="bogus_setting"):
        load_model("ilcrf", bogus_setting=1)
    with pytest.raises(ValueError, match="nope"):
        load_model("ilcrf", learning={"nope": 1})
    with pytest.raises(ValueError, match="nope"):
        load_model("ilcrf", arrangement={"nope": 1})


def test_overrides_are_validated():
    with pytest.raises(ValueError, match="engine"):
        load_model("ilcrf", engine="magic")
    with pytest.raises(ValueError, match="num_humans"):
        load_model("flcrf", num_humans=0)
    with pytest.raises(ValueError, match="num_humans"):
        load_model("ilcrf", humans="fixed")  # no K given
    assert load_model("ilcrf", humans="fixed", num_humans=2).num_humans == 2


def test_mix_weight_above_one_is_rejected_at_load(tmp_path):
    path = _write(tmp_path, "mixy", 'engine = "mix"\nmix_weight = 1.5\n')
    with pytest.raises(ValueError, match=r"mixy\.toml.*mix_weight must be a number in \[0, 1\]"):
        load_model(path)
    with pytest.raises(ValueError, match="learning must be a dict"):
        load_model("ilcrf", learning=5)


# ------------------------------------------------------------------------- 3. errors
def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown model 'unicorn'") as info:
        load_model("unicorn")
    for name in PAPER_VARIANTS:
        assert repr(name) in str(info.value)
    assert ENV_VAR in str(info.value)


def test_missing_path_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_model(tmp_path / "absent.toml")


@pytest.mark.parametrize(("text", "key"), [
    ('engine = "gibbs"\ncolour = "red"\n', "colour"),
    ('engine = "warp_drive"\n', "warp_drive"),
    ('humans = "fixed"\n', "num_humans"),
    ('humans = "fixed"\nnum_humans = 0\n', "num_humans"),
    ('humans = "martians"\n', "martians"),
    ('object_context = "yes"\n', "object_context"),
    ('alpha_h = 0\n', "alpha_h"),
    ('engine = "gibbs\nhumans = "dp"\n', "cannot read"),
    ('[learning]\nnum_iteratons = 3\n', "num_iteratons"),
    ('[arrangement]\nnum_sweep = 3\n', "num_sweep"),
    ('learning = 3\n', "learning"),
])
def test_bad_file_names_path_and_key(tmp_path, text, key):
    path = _write(tmp_path, "broken", text)
    with pytest.raises(ValueError) as info:
        load_model(path)
    message = str(info.value)
    assert str(path) in message
    assert key in message


def test_env_folder_adds_a_variant(tmp_path, monkeypatch):
    _write(tmp_path, "my_flcrf", 'description = "mine"\nhumans = "fixed"\nnum_humans = 5\n'
           '[arrangement]\nnum_sweeps = 12\n')
    assert "my_flcrf" not in available_models()
    with pytest.raises(ValueError, match="unknown model"):
        load_model("my_flcrf")
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert available_models() == sorted([*PAPER_VARIANTS, *ENGINE_VARIANTS, "my_flcrf"])
    variant = load_model("my_flcrf")
    assert (variant.name, variant.humans, variant.num_humans) == ("my_flcrf", "fixed", 5)
    assert variant.engine == "gibbs"  # the default
    assert variant.arrangement == {"num_sweeps": 12}
    assert Path(variant.source) == tmp_path / "my_flcrf.toml"
    assert load_model("ilcrf").source == str(MODELS_DIR / "ilcrf.toml")  # still found


def test_env_folder_comes_first(tmp_path, monkeypatch):
    _write(tmp_path, "ilcrf", 'humans = "per_object"\n')
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert available_models() == sorted([*PAPER_VARIANTS, *ENGINE_VARIANTS])  # no duplicates
    assert load_model("ilcrf").humans == "per_object"


# ---------------------------------------------------------------- 4. fit and arrange
@pytest.fixture(scope="module")
def rooms():
    scenes = make_synthetic(6, seed=0)
    return scenes[:4], scenes[4]


@pytest.fixture(scope="module")
def fitted(rooms) -> dict[str, FittedVariant]:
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


def test_fitted_variants_keep_their_settings(fitted):
    for name, fit in fitted.items():
        assert fit.name == name
        model = fit.model
        spec = EXPECTED[name]
        assert model.engine == spec["engine"]
        assert model.humans == spec["humans"]
        assert model.num_humans == spec.get("num_humans")
        assert model.shared_affordance == spec.get("shared_affordance", False)
        assert (model.affordances is not None) == model.uses_humans, name
        # psi_oo is fitted if the variant uses it, or its engine needs it (obj, mix)
        needs_context = spec["object_context"] or spec["engine"] in ("obj", "mix")
        assert (model.context is not None) == needs_context, name
        assert fit.categories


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
    engine = fit.variant.engine
    if engine in CHAIN_ENGINES:
        assert len(result.log_joint_trace) == SMALL["num_sweeps"]
        assert np.isfinite(result.log_joint_trace).all()
        assert [int(d["count"].sum()) for d in result.sample_density] == [KEPT] * 2
    else:
        assert result.log_joint_trace == [] and result.sample_density == []
    if engine == "chance":
        for cands, density in zip(result.candidates, result.density, strict=True):
            np.testing.assert_allclose(density, uniform_density(cands))
    if fit.variant.humans == "none" or engine not in CHAIN_ENGINES:
        assert result.sampled_humans == {}
    else:
        counts = result.sampled_humans["count"]
        assert counts.sum() >= KEPT  # at least one occupied human per kept sweep
        if fit.variant.humans == "fixed":
            assert counts.sum() <= fit.variant.num_humans * KEPT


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
    return SupportModel().fit(train), ObjectContext().fit(train)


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
def test_saved_fitted_variant_arranges_exactly_as_before(name, fitted, task, tmp_path):
    scene, categories = task
    path = fitted[name].save(tmp_path / f"{name}.pt", data="synthetic:4")
    loaded = FittedVariant.load(path)
    assert loaded.variant == fitted[name].variant
    before = fitted[name].arrange(scene, categories, seed=3)
    after = loaded.arrange(scene, categories, seed=3)
    for a, b in zip(before.placements, after.placements, strict=True):
        assert np.array_equal(a.position, b.position) and a.yaw == b.yaw
    assert list(tmp_path.iterdir()) == [path]


def test_loading_a_non_model_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError):
        FittedVariant.load(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"junk\.pt' is not a readable model file"):
        FittedVariant.load(tmp_path / "junk.pt")
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="is not an ilcrf model file"):
        FittedVariant.load(tmp_path / "other.pt")
