"""The swappable model variants: one declarative TOML file per variant in ``models/``.

A variant file names settings of the one ILCRF (no model code lives in it)::

    name = "flcrf"                  # defaults to the file name
    description = "FLCRF: a fixed number K of humans per scene"
    engine = "gibbs"                # gibbs | chance | obj | mix | svi | nuts
    humans = "fixed"                # dp | fixed | per_object | none
    num_humans = 3                  # K, for humans = "fixed"
    object_context = true           # psi_oo edges (E_Y)
    shared_affordance = false       # one affordance for all classes
    alpha_h = 1.0                   # DP concentration of the humans
    mix_weight = 0.5                # Obj share of the "mix" engine
    support_prior = true            # psi_o: weigh placements by support-type frequency

    [learning]                      # keyword arguments of fit_affordances
    num_iterations = 10

    [arrangement]                   # keyword arguments of arrange
    num_sweeps = 40                 # Gibbs sweeps, SVI steps or NUTS iterations
    burn_in = 10                    # discarded sweeps; NUTS warm-up
    truncation = 10                 # svi, nuts: human slots of the truncated DP

:func:`load_model` reads a file by path or by name (looked up in ``$ILCRF_MODELS_DIR``,
then in the repository's ``models/``), with keyword overrides (``num_humans=7``), and
returns a :class:`ModelVariant`: ``fit(train_scenes)`` gives a :class:`FittedVariant`
whose ``arrange(scene, categories, seed=...)`` is Algorithm 2 under those settings.
Adding a variant is a new file; a new mechanism is one new engine or human prior.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ilcrf_pyro.arrangement.algorithm import (
    ENGINES,
    ArrangementModel,
    ArrangementResult,
    arrange,
)
from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.placements import SupportModel
from ilcrf_pyro.inference.gibbs import HUMAN_PRIORS
from ilcrf_pyro.io import atomic_output
from ilcrf_pyro.learning import LearnedAffordances
from ilcrf_pyro.scene import Scene

ENV_VAR = "ILCRF_MODELS_DIR"
#: Format tag and version of a saved :class:`FittedVariant`.
MODEL_FORMAT = "ilcrf_pyro.FittedVariant"
MODEL_VERSION = 1
#: The repository's ``models/`` folder (present in a checkout / editable install).
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
#: The nine variants of the paper's Table 3, in its row order.
PAPER_VARIANTS = ("chance", "obj", "crf", "ilcrf_h", "human_obj", "ilcrf_aff", "ilcrf_nsh",
                  "flcrf", "ilcrf")
#: ILCRF under Pyro's stock engines (:mod:`ilcrf_pyro.inference.stock`).
ENGINE_VARIANTS = ("ilcrf_svi", "ilcrf_nuts")
#: Defaults of the two tables.
LEARNING_DEFAULTS = {"num_iterations": 10}
ARRANGEMENT_DEFAULTS = {"num_sweeps": 40, "burn_in": 10}
_LEARNING_KEYS = frozenset({"num_iterations", "sweeps_per_iteration", "grid_step", "num_yaws",
                            "num_aux", "seed", "min_count"})
_ARRANGEMENT_KEYS = frozenset({"num_sweeps", "burn_in", "grid_step", "num_yaws",
                               "human_grid_step", "mode_radius", "num_crfs", "truncation",
                               "learning_rate"})


@dataclass(frozen=True)
class ModelVariant:
    """One variant's settings (module docstring); build with :func:`load_model`."""

    name: str
    description: str = ""
    engine: str = "gibbs"
    humans: str = "dp"
    num_humans: int | None = None
    object_context: bool = True
    shared_affordance: bool = False
    alpha_h: float = 1.0
    mix_weight: float = 0.5
    support_prior: bool = True
    learning: dict = field(default_factory=dict)
    arrangement: dict = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        where = f"model {self.name!r} ({self.source or 'no file'})"
        if self.engine not in ENGINES:
            raise ValueError(f"{where}: engine must be one of {ENGINES}, got {self.engine!r}")
        if self.humans not in HUMAN_PRIORS:
            raise ValueError(f"{where}: humans must be one of {HUMAN_PRIORS}, got "
                             f"{self.humans!r}")
        if (self.humans == "fixed") != (self.num_humans is not None):
            raise ValueError(f"{where}: num_humans is required with humans = 'fixed' and only "
                             f"then (got humans={self.humans!r}, num_humans={self.num_humans!r})")
        if self.num_humans is not None and (isinstance(self.num_humans, bool) or not isinstance(
                self.num_humans, int) or self.num_humans < 1):
            raise ValueError(f"{where}: num_humans must be an integer >= 1, got "
                             f"{self.num_humans!r}")
        for key in ("object_context", "shared_affordance", "support_prior"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"{where}: {key} must be true or false, got "
                                 f"{getattr(self, key)!r}")
        for key, low, high, text in (("alpha_h", 0.0, math.inf, "a number > 0"),
                                     ("mix_weight", 0.0, 1.0, "a number in [0, 1]")):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not low <= value <= high or (key == "alpha_h" and value == 0):
                raise ValueError(f"{where}: {key} must be {text}, got {value!r}")
        for table, allowed in (("learning", _LEARNING_KEYS), ("arrangement", _ARRANGEMENT_KEYS)):
            if not isinstance(getattr(self, table), dict):
                raise ValueError(f"{where}: [{table}] must be a table, got "
                                 f"{getattr(self, table)!r}")
            unknown = sorted(set(getattr(self, table)) - allowed)
            if unknown:
                raise ValueError(f"{where}: unknown [{table}] keys {unknown}; allowed: "
                                 f"{sorted(allowed)}")

    def with_settings(self, **overrides) -> ModelVariant:
        """A copy with settings changed: top-level keys, ``learning={...}`` /
        ``arrangement={...}`` merged into the tables, or flat keys of either table
        (keys that both tables have, such as ``grid_step``, go to ``arrangement``)."""
        for table in ("learning", "arrangement"):
            if not isinstance(overrides.get(table, {}), dict):
                raise ValueError(f"model {self.name!r}: {table} must be a dict, got "
                                 f"{overrides[table]!r}")
        learning = {**self.learning, **overrides.pop("learning", {})}
        arrangement = {**self.arrangement, **overrides.pop("arrangement", {})}
        top = {}
        for key, value in overrides.items():
            if key in _TOP_KEYS:
                top[key] = value
            elif key in _ARRANGEMENT_KEYS:
                arrangement[key] = value
            elif key in _LEARNING_KEYS:
                learning[key] = value
            else:
                raise ValueError(f"model {self.name!r}: unknown setting {key!r}")
        return dataclasses.replace(self, **top, learning=learning, arrangement=arrangement)

    def fit(self, train_scenes: Sequence[Scene], *, progress: bool = False) -> FittedVariant:
        """Fit on ``train_scenes`` (support model, psi_oo, affordances as the variant needs)."""
        learning = {**LEARNING_DEFAULTS, **self.learning}
        model = ArrangementModel.fit(
            train_scenes, engine=self.engine, humans=self.humans, num_humans=self.num_humans,
            object_context=self.object_context, shared_affordance=self.shared_affordance,
            alpha_h=self.alpha_h, mix_weight=self.mix_weight, support_prior=self.support_prior,
            progress=progress, **learning)
        return FittedVariant(self, model)


_TOP_KEYS = frozenset({"description", "engine", "humans", "num_humans", "object_context",
                       "shared_affordance", "alpha_h", "mix_weight", "support_prior"})


@dataclass(eq=False)
class FittedVariant:
    """A fitted variant: its settings and the :class:`ArrangementModel`."""

    variant: ModelVariant
    model: ArrangementModel

    @property
    def name(self) -> str:
        return self.variant.name

    @property
    def categories(self) -> list[str]:
        return self.model.categories

    def arrange(self, scene: Scene, categories: Sequence[str], *, seed: int = 0,
                **overrides) -> ArrangementResult:
        """:func:`~ilcrf_pyro.arrangement.arrange` with the variant's settings."""
        settings = {**ARRANGEMENT_DEFAULTS, **self.variant.arrangement, **overrides}
        return arrange(scene, categories, self.model, seed=seed, **settings)

    def save(self, path: str | os.PathLike, *, data: str = "") -> Path:
        """Write the variant's settings and its fitted parts (support model, psi_oo
        Gaussians, learned affordances) as plain tensors and dicts, atomically; ``data``
        records what it was fitted on."""
        model = self.model
        record = {
            "format": MODEL_FORMAT, "version": MODEL_VERSION, "data": data,
            "variant": dataclasses.asdict(self.variant),
            "support": model.support.to_dict(),
            "context": None if model.context is None else model.context.to_dict(),
            "affordances": None if model.affordances is None else model.affordances.to_dict(),
        }
        with atomic_output(path) as tmp:
            torch.save(record, tmp)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> FittedVariant:
        """Read a file written by :meth:`save` (``ilcrf fit``).

        Raises:
            FileNotFoundError: no file at ``path``.
            ValueError: not a model file, or a corrupt one (the message names the path).
        """
        record = read_model_record(path)
        if record.get("format") != MODEL_FORMAT:
            raise ValueError(f"{str(path)!r} is not an ilcrf model file (write one with "
                             "FittedVariant.save or 'ilcrf fit')")
        try:
            variant = ModelVariant(**record["variant"])
            affordances = (None if record["affordances"] is None else
                           LearnedAffordances.from_dict(record["affordances"], repr(str(path))))
            context = (None if record["context"] is None
                       else ObjectContext.from_dict(record["context"]))
            model = ArrangementModel(
                SupportModel.from_dict(record["support"]), affordances, context,
                engine=variant.engine, humans=variant.humans, num_humans=variant.num_humans,
                shared_affordance=variant.shared_affordance, alpha_h=variant.alpha_h,
                mix_weight=variant.mix_weight, support_prior=variant.support_prior)
        except (KeyError, TypeError, AttributeError) as error:
            raise ValueError(f"{str(path)!r}: corrupt model file ({type(error).__name__}: "
                             f"{error})") from error
        return cls(variant, model)


def read_model_record(path: str | os.PathLike) -> dict:
    """The dict that :meth:`FittedVariant.save` (or ``LearnedAffordances.save``) wrote."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {str(path)!r}")
    try:
        record = torch.load(path, weights_only=True)
    except Exception as error:  # torch raises many types for a file that is not its own
        raise ValueError(f"{str(path)!r} is not a readable model file "
                         f"({type(error).__name__})") from error
    if not isinstance(record, dict):
        raise ValueError(f"{str(path)!r} is not an ilcrf model file")
    return record


def available_models(directory: str | os.PathLike | None = None) -> list[str]:
    """Names of the variant files in ``directory`` (default: the search path)."""
    names = set()
    for folder in _search_path(directory):
        names.update(path.stem for path in folder.glob("*.toml"))
    return sorted(names)


def load_model(name_or_path: str | os.PathLike, **overrides) -> ModelVariant:
    """Read a variant file (a path, or a name looked up on the search path) with overrides.

    Raises:
        ValueError: no such file (listing the known names), malformed TOML, unknown keys
            or bad values (naming the file and the key).
    """
    path = _resolve(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ValueError(f"{str(path)!r}: cannot read model file ({error})") from error
    allowed = _TOP_KEYS | {"name", "learning", "arrangement"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(f"{str(path)!r}: unknown keys {unknown}; allowed: {sorted(allowed)}")
    for table in ("learning", "arrangement"):
        if not isinstance(data.get(table, {}), dict):
            raise ValueError(f"{str(path)!r}: [{table}] must be a table")
    try:
        variant = ModelVariant(**{"name": path.stem, **data}, source=str(path))
    except TypeError as error:
        raise ValueError(f"{str(path)!r}: {error}") from error
    return variant.with_settings(**overrides) if overrides else variant


def _resolve(name_or_path: str | os.PathLike) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml" or len(path.parts) > 1:
        if not path.is_file():
            raise ValueError(f"model file {str(path)!r} does not exist")
        return path
    for folder in _search_path(None):
        candidate = folder / f"{path.name}.toml"
        if candidate.is_file():
            return candidate
    raise ValueError(f"unknown model {str(name_or_path)!r}; known: {available_models()} (set "
                     f"{ENV_VAR} to add a folder)")


def _search_path(directory: str | os.PathLike | None) -> list[Path]:
    if directory is not None:
        return [Path(directory)]
    folders = [Path(p) for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p]
    return [*folders, MODELS_DIR]


__all__ = ["ENGINE_VARIANTS", "PAPER_VARIANTS", "FittedVariant", "ModelVariant",
           "available_models", "load_model"]
