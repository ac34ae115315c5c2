"""Inference engines over the one ILCRF model: the custom Gibbs kernels, their Pyro adapter, and
stock Pyro SVI / NUTS on the arrangement phase (:mod:`ilcrf_pyro.inference.stock`)."""

from ilcrf_pyro.inference.gibbs import (
    HUMAN_PRIORS,
    PHASES,
    GibbsProblem,
    GibbsState,
    Placements,
    init_state,
    log_joint,
    sweep,
    update_h,
    update_omega,
    update_theta,
    update_y,
    update_z,
    update_zy,
)

__all__ = [
    "HUMAN_PRIORS",
    "PHASES",
    "GibbsProblem",
    "GibbsState",
    "Placements",
    "init_state",
    "log_joint",
    "sweep",
    "update_h",
    "update_omega",
    "update_theta",
    "update_y",
    "update_z",
    "update_zy",
]
