"""One model specification, from a ``models/`` file to every layer that reads it.

A model variant is a frozen, validated :class:`ModelSpec`: the human prior
(:mod:`ilcrf_pyro.human_priors`), affordance sharing, object context, the support prior,
the engine and its options (:mod:`ilcrf_pyro.arrangement.engines`), and the learning
and arrangement settings (:class:`~ilcrf_pyro.learning.LearningSettings`,
:class:`~ilcrf_pyro.arrangement.algorithm.ArrangementSettings`). Every default is
written once, in the type that owns the setting; fitting gives a
:class:`~ilcrf_pyro.arrangement.fitted.FittedModel` that holds the specification, and
arrangement, the diagnostics, the command line and the experiments read it from there.

A ``models/`` file names settings of the one ILCRF (no model code lives in it)::

    name = "flcrf"                  # defaults to the file name
    description = "FLCRF: a fixed number K of humans per scene"
    humans = "fixed"                # dp | fixed | per_object | none
    num_humans = 3                  # K, for humans = "fixed"
    alpha_h = 1.0                   # the humans' concentration (dp, fixed)
    object_context = true           # psi_oo edges (E_Y)
    shared_affordance = false       # one affordance for all classes
    support_prior = true            # psi_o: weigh placements by support-type frequency
    affordance_density = "location" # psi_ho over the relative location; "features": ablation
    sitting_share = 0.8             # B_h's mass on sitting humans (left out: uniform over C)
    seat_yaws = "facing"            # sitters face a seat's front ("front": exactly);
                                    # "any": every yaw on seats
    context_form = "nearest"        # psi_oo: "nearest" instance per partner type, "pairwise",
                                    # "reference" (the tightest partner type only) or
                                    # "precision" (partner types weighed by tightness)
    context_prior = 30.0            # psi_oo covariances' pseudo-samples of the pooled one
    context_furniture = false       # psi_oo: the furniture as fixed partners too,
    context_furniture_prior = 3.0   # their covariances' pseudo-samples of the pooled one
    engine = "gibbs"                # gibbs | mix | svi | nuts | chance | obj
    num_crfs = 5                    # the engine's options: num_crfs, num_chains,
                                    # theta_draws (gibbs, mix), mix_weight (mix),
                                    # truncation (svi, nuts), learning_rate (svi)

    [learning]                      # LearningSettings: num_iterations, sweeps_per_iteration,
    num_iterations = 10             # grid_step, num_yaws, num_aux, seed, min_count,
                                    # theta_step ("sampled" | "expected": EM over h),
                                    # anneal_start, anneal_iterations, anneal_form
                                    # ("spreads" | "psi": what the annealed sweeps temper),
                                    # learn_sitting_share (B_h's share on seats by EM)

    [arrangement]                   # ArrangementSettings: num_sweeps, burn_in, grid_step,
    num_sweeps = 40                 # num_yaws, human_grid_step, human_yaws, mode_radius,
    burn_in = 10                    # new_humans ("auxiliary" | "integrated"), human_weights,
    human_weights = { book = 0.0 }  # psi_normaliser ("space" | "placements"), answer
                                    # ("mode" | "expected_error": the answer rule),
                                    # context_weight (lambda of psi_oo^lambda at test);
                                    # human_weights: per class w of psi_ho^w at test
                                    # ("*": the others)

A key that a file leaves out takes the default of the type that owns it; a key that
belongs to another prior or another engine (``num_humans`` with ``humans = "dp"``,
``truncation`` with ``engine = "gibbs"``) is an error, as is an unknown key or a bad
value: the ``ValueError`` names the file and the key.

:func:`load_model` reads a file by path or by name (looked up in ``$ILCRF_MODELS_DIR``,
then in the shipped variants, :data:`MODELS_DIR`), with keyword overrides (``num_humans=7``), and
returns the :class:`ModelSpec`; ``spec.fit(train_scenes)`` gives the fitted model whose
``arrange(scene, categories, seed=...)`` is Algorithm 2 under those settings. Adding a
variant is a new file; a new mechanism is one new engine or human prior.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from ilcrf_pyro.affordances import DEFAULT_DENSITY, check_density
from ilcrf_pyro.arrangement.algorithm import ArrangementSettings
from ilcrf_pyro.arrangement.context import (
    FORMS,
    FURNITURE_PRIOR_STRENGTH,
    PRIOR_STRENGTH,
    check_form,
    check_prior_strength,
)
from ilcrf_pyro.arrangement.engines import ENGINES, Engine, Gibbs, engine_options
from ilcrf_pyro.checks import CPU, check_bool, check_choice, check_device, check_share
from ilcrf_pyro.human_priors import HUMAN_PRIORS, DirichletProcess, HumanPrior, human_prior
from ilcrf_pyro.humans import SEAT_YAWS
from ilcrf_pyro.learning import LearningSettings
from ilcrf_pyro.scene import Scene

if TYPE_CHECKING:
    from ilcrf_pyro.arrangement.fitted import FittedModel

ENV_VAR = "ILCRF_MODELS_DIR"
#: The shipped variant files, the package resources ``ilcrf_pyro.models``: the
#: repository's top-level ``models/`` folder, which the build maps to that package (the
#: wheel holds it as ``ilcrf_pyro/models``, an editable install reads the folder itself).
MODELS_DIR = resources.files("ilcrf_pyro.models")
#: The nine variants of the paper's Table 3, in its row order.
PAPER_VARIANTS = ("chance", "obj", "crf", "ilcrf_h", "human_obj", "ilcrf_aff", "ilcrf_nsh",
                  "flcrf", "ilcrf")
#: ILCRF under Pyro's stock engines (:mod:`ilcrf_pyro.inference.stock`).
ENGINE_VARIANTS = ("ilcrf_svi", "ilcrf_nuts")

#: The model's on / off switches (checked as booleans, read and written as they are).
_FLAGS = ("object_context", "shared_affordance", "support_prior", "context_furniture")
_HUMAN_KEYS = ("humans", "num_humans", "alpha_h")
#: Top-level settings of the model's densities (psi_ho's form, B_h's sitting share and
#: seat yaws, psi_oo's form, covariance prior and its furniture edges' prior).
_MODEL_KEYS = ("affordance_density", "sitting_share", "seat_yaws", "context_form",
               "context_prior", "context_furniture_prior")
_TABLES = {"learning": LearningSettings, "arrangement": ArrangementSettings}


def _fields(kind) -> list[str]:
    return [f.name for f in dataclasses.fields(kind)]


@dataclass(frozen=True)
class ModelSpec:
    """One model variant's settings, validated (module docstring); build it with
    :func:`load_model` or :meth:`from_dict`.

    Attributes:
        name: the variant's name; description: one line about it.
        humans: the human prior.
        object_context: psi_oo edges over E_Y in the chain.
        shared_affordance: one affordance for all classes (ILCRF-Aff).
        support_prior: the chain weighs placements by psi_o, the learned support-type
            frequencies; False: uniform.
        affordance_density: the form of psi_ho, ``"location"`` (a density over the
            object's relative location, the model) or ``"features"`` (the density over
            (d, r, o, v) without the Jacobian 1/d, an ablation); in learning and at test.
            Models without humans have no psi_ho and ignore it.
        sitting_share: B_h's mass on the sitting configurations of a room's candidate
            set, in (0, 1), the rest on the standing ones, uniform within each
            (:class:`~ilcrf_pyro.humans.HumanCandidates`); None: uniform over C. In
            learning and at test; models without humans ignore it.
        seat_yaws: the yaws of the sitting configurations
            (:data:`~ilcrf_pyro.humans.SEAT_YAWS`): ``"any"``, every yaw on every seat;
            ``"facing"``, a seat that knows its front is sat on facing it (the lattice
            yaws near it); ``"front"``, exactly along it
            (:func:`~ilcrf_pyro.humans.human_candidates`). In learning and at test;
            models without humans ignore it.
        context_form: how psi_oo scores a room (:data:`~ilcrf_pyro.arrangement.context.
            FORMS`): ``"nearest"``, per partner category the mixture over its instances
            (a soft nearest instance, what each Gaussian is fitted to), their geometric
            mean; ``"pairwise"``, the weighted product over all instance pairs (Eq. 1, an
            ablation); ``"reference"``, the mixture of the one partner category with the
            tightest edge (Obj's reference); or ``"precision"``, the mixtures weighed by
            their edges' inverse location variances. Models without object context
            ignore it.
        context_prior: pseudo-samples of the pooled covariance in each psi_oo Gaussian's
            covariance (>= 0; 0: maximum likelihood, which leaves edges fitted on a few
            samples a few centimetres wide).
        context_furniture: the room's furniture joins psi_oo as fixed partners, a
            Gaussian of each object's pose in its nearest piece's frame per (category,
            furniture category) edge (:class:`~ilcrf_pyro.arrangement.context.
            ObjectContext`); False: the small objects only. Models without object
            context ignore it.
        context_furniture_prior: pseudo-samples of the furniture edges' pooled covariance
            in each of their covariances (>= 0; :data:`~ilcrf_pyro.arrangement.context.
            FURNITURE_PRIOR_STRENGTH`).
        engine: the arrangement engine with its options.
        learning: the training phase's settings.
        arrangement: :func:`~ilcrf_pyro.arrangement.algorithm.arrange`'s settings.
        source: the file it was read from ("" if none); not part of equality.
        device: where fitting and arrangement run their chains by default (a
            ``torch.device``; any name :func:`~ilcrf_pyro.checks.check_device` accepts);
            a property of this run, not of the model: not in the file form, not part of
            equality.
    """

    name: str
    description: str = ""
    humans: HumanPrior = field(default_factory=DirichletProcess)
    object_context: bool = True
    shared_affordance: bool = False
    support_prior: bool = True
    affordance_density: str = DEFAULT_DENSITY
    sitting_share: float | None = None
    seat_yaws: str = SEAT_YAWS[0]
    context_form: str = FORMS[0]
    context_prior: float = PRIOR_STRENGTH
    context_furniture: bool = False
    context_furniture_prior: float = FURNITURE_PRIOR_STRENGTH
    engine: Engine = field(default_factory=Gibbs)
    learning: LearningSettings = field(default_factory=LearningSettings)
    arrangement: ArrangementSettings = field(default_factory=ArrangementSettings)
    source: str = field(default="", compare=False)
    device: torch.device = field(default=CPU, compare=False)

    def __post_init__(self) -> None:
        where = self.where
        object.__setattr__(self, "device", check_device(self.device, where))
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"{where}: name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.description, str):
            raise ValueError(f"{where}: description must be a string, got "
                             f"{self.description!r}")
        for key, kind in (("humans", HumanPrior), ("engine", Engine),
                          ("learning", LearningSettings),
                          ("arrangement", ArrangementSettings)):
            if not isinstance(getattr(self, key), kind):
                raise ValueError(f"{where}: {key} must be a {kind.__name__}, got "
                                 f"{getattr(self, key)!r}")
        for key in _FLAGS:
            check_bool(key, getattr(self, key), where)
        try:
            check_density(self.affordance_density)
            check_share("sitting_share", self.sitting_share)
            check_choice("seat_yaws", self.seat_yaws, SEAT_YAWS)
            check_form(self.context_form)
            object.__setattr__(self, "context_prior", check_prior_strength(self.context_prior))
            object.__setattr__(self, "context_furniture_prior", check_prior_strength(
                self.context_furniture_prior, "context_furniture_prior"))
            self.engine.check(self)
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from error

    @property
    def where(self) -> str:
        """How error messages name this model: ``model 'flcrf' (models/flcrf.toml)``."""
        return f"model {self.name!r} ({self.source or 'no file'})"

    @property
    def uses_humans(self) -> bool:
        """Fitting learns affordances: the engine uses humans and the prior has some."""
        return self.engine.uses_humans and self.humans.has_humans

    @property
    def uses_context(self) -> bool:
        """Fitting learns psi_oo: object context is on, or the engine needs it."""
        return self.object_context or self.engine.needs_context

    # ------------------------------------------------------------------ file form
    def to_dict(self) -> dict:
        """The specification as a ``models/`` file's keys and tables (plain values;
        :meth:`from_dict` reads it back)."""
        options = {key: value for key, value in self.engine.options().items()
                   if value is not None}
        return {"name": self.name, "description": self.description, **self.humans.settings(),
                **{key: getattr(self, key) for key in _FLAGS},
                "affordance_density": self.affordance_density,
                "sitting_share": self.sitting_share, "seat_yaws": self.seat_yaws,
                "context_form": self.context_form,
                "context_prior": self.context_prior,
                "context_furniture_prior": self.context_furniture_prior,
                "engine": self.engine.name,
                **options, "learning": dataclasses.asdict(self.learning),
                "arrangement": {**dataclasses.asdict(self.arrangement),
                                "human_weights": dict(self.arrangement.human_weights)}}

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "",
                  device: torch.device | str = "cpu") -> ModelSpec:
        """Parse a ``models/`` file's content (module docstring); ``device`` as the
        attribute.

        Raises:
            ValueError: unknown keys, keys of another prior or engine, bad values (the
                message names ``source`` and the key).
        """
        name = data.get("name") if isinstance(data, dict) else None
        where = f"model {name!r} ({source or 'no file'})"
        if not isinstance(data, dict):
            raise ValueError(f"{where}: a model is a table of settings, got {data!r}")
        options = engine_options()
        allowed = {"name", "description", *_HUMAN_KEYS, *_FLAGS, *_MODEL_KEYS, "engine",
                   *options, *_TABLES}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown}; allowed: {sorted(allowed)}")
        tables = {}
        for table, kind in _TABLES.items():
            values = data.get(table, {})
            if not isinstance(values, dict):
                raise ValueError(f"{where}: [{table}] must be a table, got {values!r}")
            unknown = sorted(set(values) - set(_fields(kind)))
            if unknown:
                raise ValueError(f"{where}: unknown [{table}] keys {unknown}; allowed: "
                                 f"{_fields(kind)}")
            tables[table] = values
        for key in ("humans", "engine"):
            if key in data and not isinstance(data[key], str):
                raise ValueError(f"{where}: {key} must be a name, got {data[key]!r}")
        engine_name = data.get("engine", Gibbs.name)
        if engine_name not in ENGINES:
            raise ValueError(f"{where}: engine must be one of {tuple(ENGINES)}, got "
                             f"{engine_name!r}")
        given = {key: data[key] for key in options if key in data}
        for key in given:
            if engine_name not in options[key]:
                raise ValueError(f"{where}: {key} is an option of engine "
                                 f"{' / '.join(options[key])}, not of engine {engine_name!r}")
        try:
            return cls(
                name=name, description=data.get("description", ""),
                humans=human_prior(data.get("humans", DirichletProcess.name),
                                   num_humans=data.get("num_humans"),
                                   alpha_h=data.get("alpha_h")),
                **{key: data[key] for key in _FLAGS if key in data},
                affordance_density=data.get("affordance_density", DEFAULT_DENSITY),
                sitting_share=data.get("sitting_share"),
                seat_yaws=data.get("seat_yaws", SEAT_YAWS[0]),
                context_form=data.get("context_form", FORMS[0]),
                context_prior=data.get("context_prior", PRIOR_STRENGTH),
                context_furniture_prior=data.get("context_furniture_prior",
                                                 FURNITURE_PRIOR_STRENGTH),
                engine=ENGINES[engine_name](**given),
                learning=LearningSettings(**tables["learning"]),
                arrangement=ArrangementSettings(**tables["arrangement"]), source=source,
                device=device)
        except ValueError as error:
            if str(error).startswith(where):
                raise
            raise ValueError(f"{where}: {error}") from error

    # ------------------------------------------------------------------ changes
    def with_settings(self, **overrides) -> ModelSpec:
        """A copy with settings changed: top-level keys (``humans``, ``engine``, an engine
        option, ...), ``learning={...}`` / ``arrangement={...}`` merged into the tables, or
        flat keys of either table (keys that both tables have, such as ``grid_step``, go
        to ``arrangement``). Switching ``engine`` drops the old engine's options;
        switching ``humans`` drops ``num_humans`` (and ``alpha_h`` where the new prior has
        none). The result is validated as a file would be."""
        data = self.to_dict()
        for table in _TABLES:
            extra = overrides.pop(table, {})
            if not isinstance(extra, dict):
                raise ValueError(f"{self.where}: {table} must be a dict, got {extra!r}")
            data[table].update(extra)
        if overrides.get("engine", self.engine.name) != self.engine.name:
            for key in self.engine.options():
                data.pop(key, None)
        new_humans = overrides.get("humans", self.humans.name)
        if new_humans != self.humans.name:
            data.pop("num_humans", None)
            if new_humans in HUMAN_PRIORS and not HUMAN_PRIORS[new_humans].has_concentration:
                data.pop("alpha_h", None)
        top = {"name", "description", *_HUMAN_KEYS, *_FLAGS, *_MODEL_KEYS, "engine",
               *engine_options()}
        for key, value in overrides.items():
            if key in top:
                data[key] = value
            elif key in _fields(ArrangementSettings):
                data["arrangement"][key] = value
            elif key in _fields(LearningSettings):
                data["learning"][key] = value
            else:
                raise ValueError(f"{self.where}: unknown setting {key!r}")
        return ModelSpec.from_dict(data, source=self.source, device=self.device)

    def to(self, device: torch.device | str) -> ModelSpec:
        """The same specification with chains run on ``device`` by default."""
        return dataclasses.replace(self, device=device)

    def with_arrangement(self, **overrides) -> ModelSpec:
        """A copy with arrangement settings or engine options changed, the changes a fitted
        model can take (:meth:`with_settings` for the rest)."""
        allowed = {*_fields(ArrangementSettings), *engine_options()}
        known = {"name", "description", *_HUMAN_KEYS, *_FLAGS, *_MODEL_KEYS, "engine",
                 *_fields(LearningSettings), *_TABLES}
        unknown = sorted(set(overrides) - allowed - known)
        if unknown:
            raise ValueError(f"{self.where}: unknown setting {unknown[0]!r}; a fitted model "
                             f"takes {sorted(allowed)}")
        fixed = sorted(set(overrides) - allowed)
        if fixed:
            raise ValueError(f"{self.where}: {fixed} cannot change once the model is fitted "
                             f"(arrangement settings and engine options can: "
                             f"{sorted(allowed)}); fit the model again")
        return self.with_settings(arrangement={key: value for key, value in overrides.items()
                                               if key in _fields(ArrangementSettings)},
                                  **{key: value for key, value in overrides.items()
                                     if key not in _fields(ArrangementSettings)})

    def fit(self, train_scenes: Sequence[Scene], *, progress: bool = False,
            human_sets: Mapping | None = None,
            device: torch.device | str | None = None) -> FittedModel:
        """Fit on ``train_scenes``: :meth:`FittedModel.fit
        <ilcrf_pyro.arrangement.fitted.FittedModel.fit>` (support model, psi_oo and
        affordances as the model needs; ``human_sets``: an oracle's humans; ``device``:
        where the learning chains run, default :attr:`device`)."""
        from ilcrf_pyro.arrangement.fitted import FittedModel  # it imports this module

        return FittedModel.fit(self, train_scenes, progress=progress, human_sets=human_sets,
                               device=device)


# ------------------------------------------------------------------------------ files
def available_models(directory: str | os.PathLike | None = None) -> list[str]:
    """Names of the variant files in ``directory`` (default: the search path)."""
    names = set()
    for folder in _search_path(directory):
        if folder.is_dir():
            names.update(entry.name.removesuffix(".toml") for entry in folder.iterdir()
                         if entry.name.endswith(".toml") and entry.is_file())
    return sorted(names)


def load_model(name_or_path: str | os.PathLike, *, device: torch.device | str = "cpu",
               **overrides) -> ModelSpec:
    """Read a variant file (a path, or a name looked up on the search path) with overrides
    (:meth:`ModelSpec.with_settings`); ``device``: where its fitting and arrangement run
    (:attr:`ModelSpec.device`).

    Raises:
        ValueError: no such file (listing the known names), malformed TOML, unknown keys
            or bad values (naming the file and the key), a device this machine lacks.
    """
    path = _resolve(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ValueError(f"{str(path)!r}: cannot read model file ({error})") from error
    spec = ModelSpec.from_dict({"name": path.name.removesuffix(".toml"), **data},
                               source=str(path), device=device)
    return spec.with_settings(**overrides) if overrides else spec


def _resolve(name_or_path: str | os.PathLike) -> Path | Traversable:
    path = Path(name_or_path)
    if path.suffix == ".toml" or len(path.parts) > 1:
        if not path.is_file():
            raise ValueError(f"model file {str(path)!r} does not exist")
        return path
    for folder in _search_path(None):
        candidate = folder.joinpath(f"{path.name}.toml")
        if candidate.is_file():
            return candidate
    raise ValueError(f"unknown model {str(name_or_path)!r}; known: {available_models()} (set "
                     f"{ENV_VAR} to add a folder)")


def _search_path(directory: str | os.PathLike | None) -> list[Path | Traversable]:
    if directory is not None:
        return [Path(directory)]
    folders = [Path(p) for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p]
    return [*folders, MODELS_DIR]


__all__ = ["ENGINE_VARIANTS", "PAPER_VARIANTS", "ModelSpec", "available_models", "load_model"]
