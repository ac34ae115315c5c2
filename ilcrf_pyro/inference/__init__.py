"""Inference over the one ILCRF model: the custom Gibbs kernels, their Pyro adapter, and stock
Pyro SVI / NUTS on the arrangement phase.

The kernels are split by job:

* :mod:`~ilcrf_pyro.inference.problem`: the problem, the state and the info records;
* :mod:`~ilcrf_pyro.inference.tables`: the memory-budgeted log-psi tables of a state;
* :mod:`~ilcrf_pyro.inference.sampling`: exact categorical samplers (table rows, the
  sequential Algorithm 8 and Dirichlet-categorical passes);
* :mod:`~ilcrf_pyro.inference.updates`: the updates of z, h, omega, Theta, y and (z, y)
  (Eq. 13-17);
* :mod:`~ilcrf_pyro.inference.chain`: the phases, the start, the sweep, the log joint and
  :class:`Chain`, the driver every loop uses;
* :mod:`~ilcrf_pyro.inference.mcmc`: :class:`ILCRFGibbs`, the sweep as a Pyro
  ``MCMCKernel``;
* :mod:`~ilcrf_pyro.inference.stock`: the arrangement testing phase under Pyro's SVI and
  NUTS.
"""

from ilcrf_pyro.inference.chain import (
    PHASES,
    Chain,
    ChainSetup,
    init_state,
    log_joint,
    resolve_updates,
    sweep,
)
from ilcrf_pyro.inference.problem import (
    NEW_HUMANS,
    GibbsProblem,
    GibbsState,
    Placements,
    StepInfo,
    SweepInfo,
    human_features,
)
from ilcrf_pyro.inference.updates import (
    UPDATES,
    expected_human_features,
    map_theta,
    new_human_log_marginal,
    omega_conditional,
    update_h,
    update_omega,
    update_theta,
    update_y,
    update_z,
    update_zy,
    with_theta,
    z_log_weights,
)

__all__ = [
    "NEW_HUMANS",
    "PHASES",
    "UPDATES",
    "Chain",
    "ChainSetup",
    "GibbsProblem",
    "GibbsState",
    "Placements",
    "StepInfo",
    "SweepInfo",
    "expected_human_features",
    "human_features",
    "init_state",
    "log_joint",
    "map_theta",
    "new_human_log_marginal",
    "omega_conditional",
    "resolve_updates",
    "sweep",
    "update_h",
    "update_omega",
    "update_theta",
    "update_y",
    "update_z",
    "update_zy",
    "with_theta",
    "z_log_weights",
]
