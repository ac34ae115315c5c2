"""The Gibbs sweep as a Pyro ``MCMCKernel``, so that ``pyro.infer.MCMC`` drives it.

``MCMC(ILCRFGibbs(problem, ...), num_samples=..., warmup_steps=...).run()`` runs
sweeps with Pyro's own progress bar (the postfix shows the number of humans, of
types and the log joint) and collects every sample in ``mcmc.get_samples()``.
The kernel is a thin adapter over the library's chain driver,
:class:`~ilcrf_pyro.inference.chain.Chain`: each ``sample`` is one sweep.

Shapes are fixed (capacity = number of objects N), as ``MCMC`` needs:
``z``, ``h``, ``omega`` ``(N,)``, ``theta`` ``(S, 8)`` unconstrained, and the
diagnostics ``num_humans``, ``num_types``, ``log_joint`` as 0-d tensors. ``MCMC``
concatenates the parameters into one float tensor per sample, so the integer
sites come back as floats holding whole numbers (``.long()`` them). No transforms:
every site is already in its own space (``transforms = {}``).

ArviZ: ``arviz.from_pyro(mcmc)`` gives an ``InferenceData`` with every site in its
``posterior`` group and ``sample_stats.diverging`` (all False: a Gibbs sweep has no
divergences). The kernel samples one fixed problem rather than a model callable, so its
``model`` is None and ArviZ adds no observed data or log likelihood.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import torch
from pyro.infer.mcmc.mcmc_kernel import MCMCKernel

from ilcrf_pyro.affordances import AffordanceParams
from ilcrf_pyro.inference.chain import Chain, ChainSetup, resolve_updates
from ilcrf_pyro.inference.problem import GibbsProblem, GibbsState, SweepInfo


class ILCRFGibbs(MCMCKernel):
    """Pyro MCMC kernel whose step is one Gibbs sweep of the ILCRF.

    Args:
        problem: the scene's :class:`~ilcrf_pyro.inference.problem.GibbsProblem`.
        obj_position: ``(N, 3)``; obj_yaw: ``(N,)``: the objects.
        theta: ``(S, 8)`` Theta of the type slots (learned or initial).
        omega: ``(N,)`` initial (or fixed) type slots.
        updates: a phase key of :data:`~ilcrf_pyro.inference.chain.PHASES` such as
            ``("labeling", "testing")`` or update names, default ``("z", "h", "omega")``.
        seed: seed of the kernel's ``torch.Generator`` (same seed, same chain).
        state: a :class:`GibbsState` to start from instead of a fresh one.
    """

    def __init__(self, problem: GibbsProblem, obj_position: torch.Tensor, obj_yaw: torch.Tensor,
                 theta: AffordanceParams, omega: torch.Tensor, *,
                 updates: Sequence[str] = ("z", "h", "omega"), seed: int = 0,
                 state: GibbsState | None = None):
        self.transforms: dict = {}
        self.model = None  # no model callable to trace (module docstring: ArviZ)
        self.problem = problem
        self.updates = resolve_updates(updates)
        self.seed = seed
        self._inputs = (obj_position, obj_yaw, theta, omega)
        self._start = state
        self.chain: Chain | None = None
        self.info: SweepInfo | None = None
        self.trace: list[SweepInfo] = []

    @property
    def state(self) -> GibbsState | None:
        """The chain's current state (None before :meth:`setup`)."""
        return None if self.chain is None else self.chain.state

    def setup(self, warmup_steps, *args, **kwargs) -> None:
        """Seed the generator and build the starting state (called by ``MCMC.run``)."""
        if self._start is None:
            self.chain = ChainSetup(self.problem, *self._inputs, self.updates).start(self.seed)
        else:
            generator = torch.Generator(device=self.problem.device).manual_seed(self.seed)
            self.chain = Chain(self._start, generator, self.updates)
        self.info, self.trace = None, []

    @property
    def initial_params(self) -> dict[str, torch.Tensor]:
        if self.chain is None:
            self.setup(0)
        return self._params(self.state, self.info)

    @initial_params.setter
    def initial_params(self, params) -> None:
        raise ValueError("ILCRFGibbs starts from its own state; pass `state=` to the kernel")

    def sample(self, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One sweep from the kernel's current state (``params`` is its own last output)."""
        del params
        self.info = self.chain.step()
        self.trace.append(self.info)
        return self._params(self.state, self.info)

    def logging(self) -> OrderedDict:
        """The progress bar's postfix: humans, types and log joint of the last sweep."""
        if self.info is None:
            return OrderedDict()
        return OrderedDict([("humans", self.info.num_humans),
                            ("types", self.info.num_types),
                            ("log joint", f"{self.info.log_joint:.1f}")])

    def diagnostics(self) -> dict:
        """Per-sweep traces of the number of humans, of types and the log joint, and
        ``"divergences"``: the indices of divergent samples (none; ArviZ reads it)."""
        return {"divergences": [],
                **{name: [getattr(step, name) for step in self.trace]
                   for name in ("num_humans", "num_types", "log_joint")}}

    @staticmethod
    def _params(state: GibbsState, info: SweepInfo | None) -> dict[str, torch.Tensor]:
        device = state.z.device
        log_joint = float("nan") if info is None else info.log_joint
        return {
            "z": state.z, "h": state.h, "omega": state.omega,
            "theta": state.theta.unconstrained,
            "num_humans": torch.tensor(state.num_humans, device=device),
            "num_types": torch.tensor(state.num_types, device=device),
            "log_joint": torch.tensor(log_joint, device=device),
        }
