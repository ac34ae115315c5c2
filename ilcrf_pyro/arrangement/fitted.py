"""A fitted model: its specification and what was learned for it, saved and loaded as one file.

:class:`FittedModel` holds the :class:`~ilcrf_pyro.spec.ModelSpec` it was fitted under
and the parts that specification needs: the support model (always), the psi_oo
Gaussians (with object context, or for an engine that needs them) and the learned
affordances (for an engine with humans, when the human prior has humans). Every layer
reads its settings from ``model.spec``: :func:`~ilcrf_pyro.arrangement.algorithm.arrange`,
the diagnostics, the command line and the experiments.

Model files (:meth:`FittedModel.save`, ``ilcrf fit``): a ``torch.save`` dict of plain
tensors, lists and dicts (loadable with ``weights_only=True``): ``format``,
``version`` (:data:`MODEL_VERSION`), ``data`` (what it was fitted on), ``variant`` (the
specification, :meth:`ModelSpec.to_dict`), ``support``, ``context``, ``affordances``.
Version 1 files (engine options under ``[arrangement]``, every prior with an
``alpha_h``, psi_ho over the features) are read too.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from ilcrf_pyro.arrangement.algorithm import (
    SHARED_CLASS,
    ArrangementResult,
    arrange,
    shared_scene,
)
from ilcrf_pyro.arrangement.context import LEGACY_FORM, ObjectContext
from ilcrf_pyro.arrangement.engines import engine_options
from ilcrf_pyro.arrangement.placements import SupportModel
from ilcrf_pyro.human_priors import HUMAN_PRIORS, DirichletProcess
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.io import atomic_output
from ilcrf_pyro.learning import LEGACY_DENSITY, LearnedAffordances, fit_affordances
from ilcrf_pyro.scene import Scene
from ilcrf_pyro.spec import ModelSpec

#: Format tag and version of a saved :class:`FittedModel`.
MODEL_FORMAT = "ilcrf_pyro.FittedVariant"
MODEL_VERSION = 2


@dataclass(eq=False)
class FittedModel:
    """A model specification and its fitted parts (module docstring).

    Attributes:
        spec: the :class:`~ilcrf_pyro.spec.ModelSpec`.
        support: the fitted :class:`SupportModel` (support types and sizes).
        affordances: the learned Theta per class; None for a model without humans.
        context: the psi_oo Gaussians, or None where the model has no object context.
    """

    spec: ModelSpec
    support: SupportModel
    affordances: LearnedAffordances | None = None
    context: ObjectContext | None = None

    def __post_init__(self) -> None:
        spec = self.spec
        if spec.uses_humans and self.affordances is None:
            raise ValueError(f"model {spec.name!r}: engine {spec.engine.name!r} with humans "
                             f"{spec.humans.name!r} needs learned affordances")
        if self.affordances is not None and self.affordances.density != spec.affordance_density:
            raise ValueError(f"model {spec.name!r}: its affordances were learned with "
                             f"affordance_density = {self.affordances.density!r}, the model says "
                             f"{spec.affordance_density!r}")
        learned = {} if self.affordances is None else self.affordances.lattice_options
        for key, value in learned.items():
            if value != getattr(spec, key):
                raise ValueError(f"model {spec.name!r}: its affordances were learned with "
                                 f"{key} = {value!r}, the model says {getattr(spec, key)!r}")
        if spec.uses_context and self.context is None:
            raise ValueError(f"model {spec.name!r}: engine {spec.engine.name!r} with "
                             f"object_context = {spec.object_context} needs an ObjectContext")
        if spec.uses_context:
            fitted = {"context_form": self.context.form,
                      "context_prior": self.context.prior_strength,
                      "context_furniture": self.context.furniture,
                      "context_furniture_prior": self.context.furniture_prior}
            changed = {key: value for key, value in fitted.items()
                       if value != getattr(spec, key)}
            if changed:
                raise ValueError(f"model {spec.name!r}: its object context has " + ", ".join(
                    f"{key} = {value!r}" for key, value in changed.items())
                    + "; the model says " + ", ".join(
                        f"{key} = {getattr(spec, key)!r}" for key in changed))

    @classmethod
    def fit(cls, spec: ModelSpec, train_scenes: Sequence[Scene], *, progress: bool = False,
            human_sets: Mapping[str, HumanCandidates] | None = None,
            device: torch.device | str | None = None) -> FittedModel:
        """Fit the support model, the object context (if used) and the affordances (if the
        model has humans) on ``train_scenes``; ``human_sets`` as in
        :func:`~ilcrf_pyro.learning.fit_affordances` (an oracle's humans). The learning
        chains run on ``device`` (default ``spec.device``), which the fitted model keeps
        as its default for :meth:`arrange`; what it learns is stored on the CPU."""
        if device is not None:
            spec = spec.to(device)
        train_scenes = list(train_scenes)
        if not train_scenes:
            raise ValueError(f"model {spec.name!r}: no training scenes")
        affordances = None
        if spec.uses_humans:
            scenes = ([shared_scene(scene) for scene in train_scenes]
                      if spec.shared_affordance else train_scenes)
            affordances = fit_affordances(scenes, **dataclasses.asdict(spec.learning),
                                          humans=spec.humans,
                                          affordance_density=spec.affordance_density,
                                          sitting_share=spec.sitting_share,
                                          seat_yaws=spec.seat_yaws,
                                          human_sets=human_sets, progress=progress,
                                          device=spec.device)
        return cls(spec, SupportModel().fit(train_scenes), affordances,
                   ObjectContext(prior_strength=spec.context_prior, form=spec.context_form,
                                 furniture=spec.context_furniture,
                                 furniture_prior=spec.context_furniture_prior)
                   .fit(train_scenes) if spec.uses_context else None)

    @property
    def name(self) -> str:
        return self.spec.name

    def affordance_class(self, category: str) -> str:
        """The learned class whose Theta scores ``category``."""
        return SHARED_CLASS if self.spec.shared_affordance else category

    @property
    def categories(self) -> list[str]:
        """Sorted categories that can be placed: a known support (and a learned Theta)."""
        known = set(self.support.categories_)
        if self.spec.uses_humans and not self.spec.shared_affordance:
            known &= set(self.affordances.classes)
        return sorted(known)

    @property
    def device(self) -> torch.device:
        """Where :meth:`arrange` runs its chains by default (``spec.device``)."""
        return self.spec.device

    def to(self, device: torch.device | str) -> FittedModel:
        """The same model with its chains run on ``device`` by default."""
        return dataclasses.replace(self, spec=self.spec.to(device))

    def with_settings(self, **overrides) -> FittedModel:
        """The same fitted parts under other arrangement settings or engine options
        (:meth:`ModelSpec.with_arrangement`)."""
        return dataclasses.replace(self, spec=self.spec.with_arrangement(**overrides))

    def with_spec(self, spec: ModelSpec) -> FittedModel:
        """The fitted parts under another specification that fitting would have given the
        same parts (e.g. another engine on the same affordances).

        Raises:
            ValueError: ``spec`` fits differently (learning settings, human prior,
                affordance sharing) or needs a part this model lacks.
        """
        fitted = ("learning", "humans", "shared_affordance", "affordance_density",
                  "sitting_share", "seat_yaws")
        if self.spec.uses_humans and spec.uses_humans:
            changed = [key for key in fitted if getattr(spec, key) != getattr(self.spec, key)]
            if changed:
                raise ValueError(f"model {spec.name!r} fits {changed} differently from "
                                 f"{self.spec.name!r}: fit it instead")
        return FittedModel(spec, self.support, self.affordances if spec.uses_humans else None,
                           self.context if spec.uses_context else None)

    def arrange(self, scene: Scene, categories: Sequence[str], *, seed: int = 0,
                humans: HumanCandidates | None = None, progress: bool = False,
                device: torch.device | str | None = None,
                **overrides) -> ArrangementResult:
        """:func:`~ilcrf_pyro.arrangement.algorithm.arrange` with this model."""
        return arrange(scene, categories, self, seed=seed, humans=humans, progress=progress,
                       device=device, **overrides)

    def save(self, path: str | os.PathLike, *, data: str = "") -> Path:
        """Write the specification and the fitted parts as plain tensors and dicts,
        atomically; ``data`` records what the model was fitted on."""
        record = {
            "format": MODEL_FORMAT, "version": MODEL_VERSION, "data": data,
            "variant": self.spec.to_dict(),
            "support": self.support.to_dict(),
            "context": None if self.context is None else self.context.to_dict(),
            "affordances": None if self.affordances is None else self.affordances.to_dict(),
        }
        with atomic_output(path) as tmp:
            torch.save(record, tmp)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike, *,
             device: torch.device | str = "cpu") -> FittedModel:
        """Read a file written by :meth:`save` (``ilcrf fit``); ``device``: where its
        chains run (:attr:`device`; the file does not record one).

        Raises:
            FileNotFoundError: no file at ``path``.
            ValueError: not a model file, a newer format version, or a corrupt file (the
                message names the path).
        """
        record = read_model_record(path)
        where = repr(str(path))
        if record.get("format") != MODEL_FORMAT:
            raise ValueError(f"{where} is not an ilcrf model file (write one with "
                             "FittedModel.save or 'ilcrf fit')")
        version = record.get("version")
        if version not in (1, MODEL_VERSION):
            raise ValueError(f"{where}: model file version {version!r}; this ilcrf-pyro reads "
                             f"versions 1 to {MODEL_VERSION}")
        def part(name: str, build):
            try:
                return build()
            except (KeyError, TypeError, AttributeError, IndexError, ValueError,
                    RuntimeError) as error:
                raise ValueError(f"{where}: corrupt model file: field {name!r} "
                                 f"({type(error).__name__}: {error})") from error

        # a file written before psi_oo had a form and a covariance prior holds the
        # pairwise, maximum-likelihood context
        variant = part("variant", lambda: {
            "context_form": LEGACY_FORM, "context_prior": 0.0,
            **(record["variant"] if version == MODEL_VERSION
               else _from_version_1(record["variant"]))})
        spec = ModelSpec.from_dict(variant, source=str(path),  # names the file and key
                                   device=device)
        affordances = part("affordances", lambda: None if record["affordances"] is None else
                           LearnedAffordances.from_dict(record["affordances"], where))
        context = part("context", lambda: None if record["context"] is None
                       else ObjectContext.from_dict(record["context"]))
        support = part("support", lambda: SupportModel.from_dict(record["support"]))
        return cls(spec, support, affordances, context)


def _from_version_1(variant: dict) -> dict:
    """A version 1 ``variant`` dict in the current form: engine options move from
    ``arrangement`` to the top level (those the engine has; the others were ignored),
    ``alpha_h`` / ``num_humans`` stay only where the human prior has them; psi_ho was the
    density over the features."""
    variant = {"affordance_density": LEGACY_DENSITY, **variant}
    variant.pop("source", None)
    arrangement = dict(variant.pop("arrangement", {}))
    options = engine_options()
    engine = variant.get("engine", "gibbs")
    for key in options:
        value = variant.pop(key) if key in variant else arrangement.pop(key, None)
        if value is not None and engine in options[key]:
            variant[key] = value
    kind = HUMAN_PRIORS.get(variant.get("humans", DirichletProcess.name))
    if kind is not None and not kind.has_concentration:
        variant.pop("alpha_h", None)
    if variant.get("num_humans") is None:
        variant.pop("num_humans", None)
    return {**variant, "arrangement": arrangement}


def read_model_record(path: str | os.PathLike) -> dict:
    """The dict that :meth:`FittedModel.save` (or ``LearnedAffordances.save``) wrote."""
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


__all__ = ["MODEL_FORMAT", "MODEL_VERSION", "FittedModel", "read_model_record"]
