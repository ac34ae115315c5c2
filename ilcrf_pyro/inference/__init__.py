"""Inference engines over the one ILCRF model: the custom Gibbs kernels and their Pyro adapter."""

from ilcrf_pyro.inference.gibbs import (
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
)

__all__ = [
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
]
