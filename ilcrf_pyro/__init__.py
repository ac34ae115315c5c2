"""ilcrf-pyro: 3D indoor scenes modelled through hidden human context (ILCRF).

The scene model is imported eagerly; the model, inference and learning names are
resolved on first use, so that ``import ilcrf_pyro`` (and the ``ilcrf`` command)
does not pay for importing Pyro until it is needed.
"""

from importlib import import_module

from ilcrf_pyro.scene import Scene, SceneError, SceneObject, Surface

__version__ = "0.1.0"

_LAZY = {
    "ilcrf_model": "ilcrf_pyro.model",
    "ILCRFState": "ilcrf_pyro.model",
    "AffordanceParams": "ilcrf_pyro.affordances",
    "AffordancePrior": "ilcrf_pyro.affordances",
    "HumanCandidates": "ilcrf_pyro.humans",
    "human_candidates": "ilcrf_pyro.humans",
    "GibbsProblem": "ilcrf_pyro.inference",
    "ILCRFGibbs": "ilcrf_pyro.inference.mcmc",
    "LearnedAffordances": "ilcrf_pyro.learning",
    "fit_affordances": "ilcrf_pyro.learning",
    "HumanPrior": "ilcrf_pyro.human_priors",
    "FittedModel": "ilcrf_pyro.arrangement.fitted",
    "arrange": "ilcrf_pyro.arrangement",
    "ModelSpec": "ilcrf_pyro.spec",
    "available_models": "ilcrf_pyro.spec",
    "load_model": "ilcrf_pyro.spec",
    "CRFLabeler": "ilcrf_pyro.labeling",
    "SegmentGraph": "ilcrf_pyro.labeling",
    "affordance_features": "ilcrf_pyro.labeling",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'ilcrf_pyro' has no attribute {name!r}")


__all__ = ["Scene", "SceneError", "SceneObject", "Surface", "__version__", *_LAZY]
