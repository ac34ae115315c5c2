"""The model specification (``ModelSpec``) and the ``models/*.toml`` files: loading, every
default written once, overrides, engines and human priors as typed settings, errors that
name the file and the key, the search path, and the file form's round trip."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from ilcrf_pyro.arrangement.algorithm import ArrangementSettings
from ilcrf_pyro.arrangement.engines import (
    ENGINES,
    NUTS,
    SVI,
    Chance,
    Engine,
    Gibbs,
    Mix,
    Obj,
    engine_options,
    kept_sweeps,
)
from ilcrf_pyro.human_priors import (
    DirichletProcess,
    FixedHumans,
    NoHumans,
    PerObjectHumans,
)
from ilcrf_pyro.learning import LearningSettings
from ilcrf_pyro.spec import (
    ENGINE_VARIANTS,
    ENV_VAR,
    MODELS_DIR,
    PAPER_VARIANTS,
    ModelSpec,
    available_models,
    load_model,
)

#: What each variant file says (the settings that tell the variants apart).
EXPECTED = {
    "chance": dict(engine=Chance(), humans=NoHumans(), object_context=False),
    "obj": dict(engine=Obj(), humans=NoHumans()),
    "crf": dict(humans=NoHumans()),
    "ilcrf_h": dict(object_context=False),
    "human_obj": dict(engine=Mix(mix_weight=0.5)),
    "ilcrf_aff": dict(shared_affordance=True),
    "ilcrf_nsh": dict(humans=PerObjectHumans()),
    "flcrf": dict(humans=FixedHumans(3)),
    "ilcrf": {},
    "ilcrf_svi": dict(engine=SVI(truncation=10, learning_rate=0.02),
                      arrangement=ArrangementSettings(num_sweeps=300)),
    "ilcrf_nuts": dict(engine=NUTS(truncation=10),
                       arrangement=ArrangementSettings(num_sweeps=150, burn_in=50)),
}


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
    assert [load_model(name).engine.name for name in ENGINE_VARIANTS] == ["svi", "nuts"]


@pytest.mark.parametrize("name", [*PAPER_VARIANTS, *ENGINE_VARIANTS])
def test_each_file_is_the_full_model_but_for_what_it_says(name):
    """A file's keys change the ILCRF's defaults and nothing else: every other setting is
    the default of the type that owns it."""
    spec = load_model(name)
    assert isinstance(spec, ModelSpec)
    assert spec.name == name and spec.description
    assert Path(spec.source) == MODELS_DIR / f"{name}.toml"
    expected = dataclasses.replace(ModelSpec(name), description=spec.description,
                                   **EXPECTED[name])
    assert spec == expected
    assert load_model(MODELS_DIR / f"{name}.toml") == spec
    assert load_model(str(MODELS_DIR / f"{name}.toml")) == spec


def test_the_defaults_are_the_full_ilcrf():
    spec = ModelSpec("mine")
    assert spec.humans == DirichletProcess(alpha=1.0)
    assert spec.engine == Gibbs(num_crfs=None)
    assert (spec.object_context, spec.shared_affordance, spec.support_prior) == (True, False,
                                                                                True)
    assert spec.learning == LearningSettings() and spec.arrangement == ArrangementSettings()
    assert spec.affordance_density == "location"
    assert load_model("ilcrf", affordance_density="features").affordance_density == "features"
    assert (spec.context_form, spec.context_prior) == ("nearest", 30.0)
    assert load_model("crf", context_form="pairwise", context_prior=0).context_prior == 0.0
    assert (spec.context_furniture, spec.context_furniture_prior) == (False, 3.0)
    assert load_model("crf", context_furniture=True).to_dict()["context_furniture"] is True
    assert (spec.learning.num_iterations, spec.arrangement.num_sweeps,
            spec.arrangement.burn_in) == (10, 40, 10)
    assert spec.uses_humans and spec.uses_context
    assert not load_model("chance").uses_humans and not load_model("chance").uses_context
    assert load_model("obj").uses_context  # the Obj engine needs psi_oo whatever the flag
    assert not load_model("crf").uses_humans


def test_file_form_round_trip():
    for name in available_models():
        spec = load_model(name)
        data = spec.to_dict()
        assert ModelSpec.from_dict(data, source=spec.source) == spec
        assert set(data) >= {"name", "humans", "engine", "learning", "arrangement"}
    flcrf = load_model("flcrf").to_dict()
    assert (flcrf["humans"], flcrf["num_humans"], flcrf["alpha_h"]) == ("fixed", 3, 1.0)
    assert "alpha_h" not in load_model("ilcrf_nsh").to_dict()
    assert "num_crfs" not in load_model("ilcrf").to_dict()  # None: the default, not written
    assert load_model("ilcrf", num_crfs=3).to_dict()["num_crfs"] == 3


# ---------------------------------------------------------------------- 2. overrides
def test_flat_overrides_land_in_the_right_places():
    spec = load_model("flcrf", num_humans=7, num_iterations=3, num_sweeps=5, burn_in=1)
    assert spec.humans == FixedHumans(7)
    assert spec.learning.num_iterations == 3
    assert spec.arrangement.num_sweeps == 5
    # keys of both tables go to arrangement
    both = load_model("ilcrf", grid_step=0.3, seed=4, burn_in=1)
    assert both.arrangement.grid_step == 0.3 and both.arrangement.burn_in == 1
    assert both.learning.grid_step == LearningSettings.grid_step and both.learning.seed == 4
    # engine options go to the engine
    assert load_model("ilcrf_svi", truncation=4).engine == SVI(truncation=4)
    assert load_model("ilcrf", num_crfs=2).engine == Gibbs(num_crfs=2)
    assert load_model("human_obj", mix_weight=0.2).engine == Mix(mix_weight=0.2)
    # the file itself is not changed by overrides
    assert load_model("flcrf").humans == FixedHumans(3)


def test_table_overrides_merge():
    spec = load_model("ilcrf", learning={"num_iterations": 2})
    assert spec.learning == LearningSettings(num_iterations=2)
    merged = spec.with_settings(learning={"min_count": 2}, arrangement={"burn_in": 3},
                                num_sweeps=9, alpha_h=2.5)
    assert merged.learning == LearningSettings(num_iterations=2, min_count=2)
    assert merged.arrangement == ArrangementSettings(num_sweeps=9, burn_in=3)
    assert merged.humans == DirichletProcess(2.5)
    assert spec.learning.min_count == 1  # the original is untouched


def test_switching_engine_or_prior_drops_what_the_old_one_owned():
    nuts = load_model("ilcrf_svi", engine="nuts")
    assert nuts.engine == NUTS(truncation=10)  # learning_rate was SVI's
    assert load_model("ilcrf", engine="svi", learning_rate=0.1).engine == SVI(learning_rate=0.1)
    assert load_model("flcrf", humans="dp").humans == DirichletProcess(1.0)
    assert load_model("ilcrf", humans="fixed", num_humans=2).humans == FixedHumans(2)
    assert load_model("flcrf", humans="per_object").humans == PerObjectHumans()


def test_a_fitted_model_takes_arrangement_settings_and_engine_options_only():
    spec = load_model("ilcrf")
    assert spec.with_arrangement(num_sweeps=17, num_crfs=2) == spec.with_settings(
        num_sweeps=17, num_crfs=2)
    with pytest.raises(ValueError, match=r"\['humans', 'seed'\] cannot change once the model "
                                         "is fitted"):
        spec.with_arrangement(seed=1, humans="fixed", num_sweeps=5)
    with pytest.raises(ValueError, match="unknown setting 'colour'"):
        spec.with_arrangement(colour="red")


def test_human_weights_are_a_table_kept_hashable(tmp_path):
    path = tmp_path / "quiet.toml"
    path.write_text('humans = "dp"\n[arrangement]\nhuman_weights = { book = 0.0, "*" = 0.5 }\n')
    spec = load_model(path)
    assert spec.arrangement.human_weights == (("*", 0.5), ("book", 0.0))
    assert spec.to_dict()["arrangement"]["human_weights"] == {"*": 0.5, "book": 0.0}
    assert ModelSpec.from_dict(spec.to_dict(), source=str(path)) == spec
    assert hash(spec) == hash(load_model(path))
    assert spec.arrangement.class_weights(["book", "cup"]) == [0.0, 0.5]
    assert load_model("ilcrf").arrangement.class_weights(["book"]) is None
    with pytest.raises(ValueError, match="'bok' is not a learned class"):
        load_model("ilcrf", human_weights={"bok": 0.0}).arrangement.class_weights(["book"])
    for bad, message in (({"book": -1}, r"human_weights\['book'\] must be a finite number"),
                         ({"book": True}, "must be a finite number"),
                         ({"": 1.0}, "non-empty strings"), (3, "must be a table")):
        with pytest.raises(ValueError, match=message):
            load_model("ilcrf", human_weights=bad)


def test_unknown_override_is_named():
    with pytest.raises(ValueError, match="bogus_setting"):
        load_model("ilcrf", bogus_setting=1)
    with pytest.raises(ValueError, match="nope"):
        load_model("ilcrf", learning={"nope": 1})
    with pytest.raises(ValueError, match="nope"):
        load_model("ilcrf", arrangement={"nope": 1})
    with pytest.raises(ValueError, match="learning must be a dict"):
        load_model("ilcrf", learning=5)


@pytest.mark.parametrize(("overrides", "message"), [
    (dict(engine="magic"), r"engine must be one of \('gibbs', 'chance', 'obj', 'mix', 'svi', "
                           r"'nuts'\), got 'magic'"),
    (dict(humans="fixed", num_humans=0), "num_humans must be an integer >= 1, got 0"),
    (dict(num_humans=2), "num_humans is required with humans = .fixed. and only then"),
    (dict(humans="fixed"), "num_humans is required with humans = 'fixed'"),
    (dict(truncation=4), "truncation is an option of engine svi / nuts, not of engine 'gibbs'"),
    (dict(mix_weight=0.3), "mix_weight is an option of engine mix, not of engine 'gibbs'"),
    (dict(num_crfs=0), "num_crfs must be an integer >= 1, got 0"),
    (dict(num_sweeps="abc"), "need integers 0 <= burn_in < num_sweeps"),
    (dict(num_sweeps=0), "need integers 0 <= burn_in < num_sweeps"),
    (dict(burn_in=40), "need integers 0 <= burn_in < num_sweeps"),
    (dict(num_iterations=-1), "num_iterations must be an integer >= 0"),
    (dict(sweeps_per_iteration=0), "sweeps_per_iteration must be an integer >= 1"),
    (dict(grid_step=0.0), "grid_step must be a finite number > 0"),
    (dict(mode_radius=float("inf")), "mode_radius must be a finite number > 0"),
    (dict(alpha_h=0.0), "alpha_h must be a finite number > 0"),
    (dict(seed=1.5), "seed must be an integer"),
    (dict(object_context="yes"), "object_context must be true or false"),
    (dict(affordance_density="volume"), "affordance_density must be one of"),
    (dict(context_form="closest"), "context_form must be one of"),
    (dict(context_prior=-1.0), "context_prior must be a finite number >= 0"),
    (dict(context_furniture="yes"), "context_furniture must be true or false"),
    (dict(context_furniture_prior=-3), "context_furniture_prior must be a finite number"),
    (dict(humans="none"), None),  # the full ILCRF without humans is the CRF: valid
    (dict(humans="none", object_context=False), "a chain with no humans and no object "
                                                "context scores nothing"),
    (dict(engine="chance"), "engine 'chance' places objects without humans"),
    (dict(engine="mix", humans="none"), "engine 'mix' mixes ILCRF-H with Obj: it needs humans"),
])
def test_overrides_are_validated_where_they_are_given(overrides, message):
    if message is None:
        assert load_model("ilcrf", **overrides).humans == NoHumans()
        return
    with pytest.raises(ValueError, match=message) as info:
        load_model("ilcrf", **overrides)
    assert "model 'ilcrf'" in str(info.value) and "ilcrf.toml" in str(info.value)


def test_mix_weight_above_one_is_rejected_at_load(tmp_path):
    path = _write(tmp_path, "mixy", 'engine = "mix"\nmix_weight = 1.5\n')
    with pytest.raises(ValueError, match=r"mixy\.toml.*mix_weight must be a number in \[0, 1\]"):
        load_model(path)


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
    ('engine = 3\n', "engine must be a name"),
    ('humans = ["dp"]\n', "humans must be a name"),
    ('humans = "fixed"\n', "num_humans"),
    ('humans = "fixed"\nnum_humans = 0\n', "num_humans"),
    ('humans = "martians"\n', "martians"),
    ('humans = "per_object"\nalpha_h = 2.0\n', "alpha_h is a setting of humans = 'dp'"),
    ('object_context = "yes"\n', "object_context"),
    ('alpha_h = 0\n', "alpha_h"),
    ('engine = "gibbs\nhumans = "dp"\n', "cannot read"),
    ('[learning]\nnum_iteratons = 3\n', "num_iteratons"),
    ('[arrangement]\nnum_sweep = 3\n', "num_sweep"),
    ('[arrangement]\nnum_sweeps = "abc"\n', "num_sweeps='abc'"),
    ('[arrangement]\ntruncation = 10\n', "truncation"),
    ('learning = 3\n', "learning"),
    ('learning_rate = 0.1\n', "learning_rate is an option of engine svi"),
    ('sitting_share = 1.0\n', "sitting_share must be None or a number in (0, 1)"),
    ('sitting_share = "most"\n', "sitting_share"),
    ('seat_yaws = "sideways"\n', "seat_yaws must be one of ('any', 'facing', 'front')"),
    ('context_form = 3\n', "context_form must be one of"),
    ('context_prior = "strong"\n', "context_prior"),
    ('context_furniture = 1\n', "context_furniture must be true or false"),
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
    spec = load_model("my_flcrf")
    assert (spec.name, spec.humans) == ("my_flcrf", FixedHumans(5))
    assert spec.engine == Gibbs()  # the default
    assert spec.arrangement == ArrangementSettings(num_sweeps=12)
    assert Path(spec.source) == tmp_path / "my_flcrf.toml"
    assert load_model("ilcrf").source == str(MODELS_DIR / "ilcrf.toml")  # still found


def test_env_folder_comes_first(tmp_path, monkeypatch):
    _write(tmp_path, "ilcrf", 'humans = "per_object"\n')
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert available_models() == sorted([*PAPER_VARIANTS, *ENGINE_VARIANTS])  # no duplicates
    assert load_model("ilcrf").humans == PerObjectHumans()


# ------------------------------------------------------------------------- 4. engines
def test_the_engine_registry():
    assert tuple(ENGINES) == ("gibbs", "chance", "obj", "mix", "svi", "nuts")
    for name, kind in ENGINES.items():
        assert issubclass(kind, Engine) and kind.name == name
        assert kind().options() == {f.name: getattr(kind(), f.name)
                                    for f in dataclasses.fields(kind)}
    assert engine_options() == {"num_crfs": ["gibbs", "mix"], "num_chains": ["gibbs", "mix"],
                                "theta_draws": ["gibbs", "mix"], "mix_weight": ["mix"],
                                "truncation": ["svi", "nuts"], "learning_rate": ["svi"]}
    uses = {name: (kind.uses_humans, kind.needs_context) for name, kind in ENGINES.items()}
    assert uses == {"gibbs": (True, False), "chance": (False, False), "obj": (False, True),
                    "mix": (True, True), "svi": (True, False), "nuts": (True, False)}
    for bad, message in ((lambda: SVI(learning_rate=-1.0), "learning_rate"),
                         (lambda: NUTS(truncation=0), "truncation"),
                         (lambda: Mix(mix_weight=2.0), "mix_weight"),
                         (lambda: Gibbs(num_crfs=True), "num_crfs")):
        with pytest.raises(ValueError, match=message):
            bad()


def test_kept_sweeps_are_a_range_at_any_budget():
    assert kept_sweeps(10, 4, None) == range(4, 10)
    assert kept_sweeps(10, 4, 6) == range(4, 10)
    assert kept_sweeps(10, 4, 2) == [4, 9]
    assert kept_sweeps(100, 0, 3) == [0, 50, 99]
    huge = kept_sweeps(10**12, 10, None)  # a range costs nothing
    assert isinstance(huge, range) and len(huge) == 10**12 - 10 and 10**11 in huge
