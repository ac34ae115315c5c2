"""Convergence diagnostics of the Gibbs chains: several chains, ArviZ R-hat and ESS.

One chain of the testing phase cannot tell whether it has mixed; several independent
chains from random starts can. This module runs them and hands their traces to ArviZ.

* A *chain setup* (:class:`~ilcrf_pyro.inference.chain.ChainSetup`) is what one chain
  needs but its seed: the :class:`~ilcrf_pyro.inference.problem.GibbsProblem`, the
  objects, Theta, omega and the updates of a sweep. A *factory* is a picklable callable
  returning a :class:`Chains` (a setup and the names of its placed objects); it is called
  once in every worker process, so the problem, e.g. the human candidate set, is built
  there and never pickled. Two factories are provided:

  - :class:`ArrangementChains` (the main entry point, :func:`arrangement_diagnostics`):
    the chain of :func:`~ilcrf_pyro.arrangement.algorithm.arrange` under the fitted
    model's engine and settings (arrangement testing: z, h and the blocked (z, y)
    update, Theta learned and fixed), built by the same code
    (:meth:`~ilcrf_pyro.arrangement.engines.Gibbs.chain_nodes`). Its traces carry every
    placed object's candidate index and position.
  - :class:`LabelingChains` (:func:`labeling_diagnostics`): labeling testing (z, h and
    omega over the learned types, ``omega_mode="types"``, Theta fixed), the chain of
    :func:`~ilcrf_pyro.labeling.affordance_features.omega_histogram`
    (:func:`~ilcrf_pyro.labeling.affordance_features.labeling_setup`), on a scene's
    small objects, started as it is (z and omega uniform random).

* :func:`run_chains` runs ``num_chains`` chains, chain ``c`` seeded with
  :func:`chain_seeds` (``numpy.random.SeedSequence(seed).spawn``: independent streams,
  and chain c's seed does not depend on ``num_chains``), in ``workers`` processes
  (``ProcessPoolExecutor``, "spawn" context; ``workers=1`` in-process). Each chain is a
  pure function of (setup, its seed, ``num_sweeps``), so the traces are identical for
  any ``workers``. Per sweep it records ``num_humans``, ``num_types``, ``log_joint``
  and, when the chain has placements, ``placement`` (candidate index) and ``position``
  (x, y, z) of every movable object.
* :func:`to_inference_data` stacks the traces into an ArviZ ``InferenceData`` (arviz
  0.x; a ``DataTree`` under arviz 1.x) with dims ``(chain, draw[, object[, axis]])``,
  dropping ``burn_in`` sweeps; :func:`summary` gives rank-normalised split R-hat and
  bulk / tail ESS per scalar (``name`` or ``name[object,axis]``).

Reading them: ``num_types`` is constant in arrangement (omega is the class), so its
R-hat is NaN (no variance); ``placement`` is a candidate index, whose order is
arbitrary, so use ``position`` for placement mixing. R-hat < 1.01 (Vehtari et al.
2021) is the usual bar; short chains of a multimodal posterior will not reach it, which
is what the diagnostic is for.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm.auto import tqdm

from ilcrf_pyro.checks import check_int, check_positive
from ilcrf_pyro.inference import PHASES, ChainSetup
from ilcrf_pyro.labeling.affordance_features import (
    ALPHA_H,
    GRID_STEP,
    NUM_AUX,
    NUM_YAWS,
    TYPE_CONCENTRATION,
    flat_orientation,
    labeling_setup,
)
from ilcrf_pyro.scene import Scene

#: The updates of the arrangement testing chains (the notes' Table 1).
PHASES_ARRANGEMENT = PHASES[("arrangement", "testing")]
#: The per-sweep scalars every trace holds.
SCALARS = ("num_humans", "num_types", "log_joint")
#: The per-object variables of chains with placements.
PLACEMENT_VARIABLES = ("placement", "position")
AXES = ("x", "y", "z")


@dataclass(frozen=True, eq=False)
class Chains:
    """What a factory returns: the chains' :class:`~ilcrf_pyro.inference.chain.ChainSetup`
    and the names of the movable objects (the ``object`` coordinate), default
    ``object_<k>``."""

    setup: ChainSetup
    object_names: Sequence[str] | None = None


def chain_seeds(seed: int, num_chains: int) -> list[int]:
    """The torch seeds of chains 0..num_chains-1 derived from ``seed`` (SeedSequence)."""
    children = np.random.SeedSequence(seed).spawn(num_chains)
    return [int(child.generate_state(1, dtype=np.uint64)[0]) for child in children]


def run_chain(chains: Chains, seed: int, num_sweeps: int) -> dict[str, np.ndarray]:
    """One chain of ``num_sweeps`` sweeps from a fresh start seeded with ``seed``.

    Returns ``{"num_humans": (D,) int64, "num_types": (D,) int64, "log_joint": (D,)
    float64}`` plus, with placements, ``"placement": (D, M) int64``, ``"position":
    (D, M, 3) float64`` of the M movable objects, and ``"object_names"`` (M names).
    """
    check_int("num_sweeps", num_sweeps, 1)
    setup = chains.setup
    chain = setup.start(seed)
    placements = setup.problem.placements
    movable = (torch.nonzero(placements.movable).squeeze(1) if placements is not None
               else None)
    trace: dict[str, list] = {name: [] for name in SCALARS}
    if movable is not None:
        trace |= {"placement": [], "position": []}
    for info in chain.run(num_sweeps):
        for name in SCALARS:
            trace[name].append(getattr(info, name))
        if movable is not None:
            state = chain.state
            trace["placement"].append(state.y[movable].cpu().numpy())
            trace["position"].append(state.obj_position[movable].double().cpu().numpy())
    out = {"num_humans": np.asarray(trace["num_humans"], dtype=np.int64),
           "num_types": np.asarray(trace["num_types"], dtype=np.int64),
           "log_joint": np.asarray(trace["log_joint"], dtype=np.float64)}
    if movable is not None:
        m = len(movable)
        out["placement"] = np.asarray(trace["placement"], dtype=np.int64).reshape(-1, m)
        out["position"] = np.asarray(trace["position"], dtype=np.float64).reshape(-1, m, 3)
        names = (list(chains.object_names) if chains.object_names is not None
                 else [f"object_{k}" for k in range(m)])
        if len(names) != m:
            raise ValueError(f"object_names: {len(names)} names for {m} movable objects")
        out["object_names"] = np.asarray(names, dtype=object)
    return out


def _run_group(factory: Callable[[], Chains], seeds: Sequence[int], num_sweeps: int,
               on_chain: Callable[[int], object] | None = None) -> list[dict[str, np.ndarray]]:
    """Build the setup once and run the chains of ``seeds`` (one worker's share);
    ``on_chain(1)`` after each chain."""
    torch.set_num_threads(1)
    chains = factory()
    if not isinstance(chains, Chains):
        raise TypeError(f"the chain factory must return a Chains, got "
                        f"{type(chains).__name__}")
    traces = []
    for s in seeds:
        traces.append(run_chain(chains, s, num_sweeps))
        if on_chain is not None:
            on_chain(1)
    return traces


def run_chains(factory: Callable[[], Chains], *, num_chains: int = 4,
               num_sweeps: int = 50, seed: int = 0, workers: int = 2,
               progress: bool = False) -> list[dict[str, np.ndarray]]:
    """``num_chains`` independent chains of ``num_sweeps`` sweeps (module docstring).

    Args:
        factory: picklable zero-argument callable returning a :class:`Chains`
            (:class:`ArrangementChains`, :class:`LabelingChains` or your own module-level
            function / ``functools.partial``), called once per worker.
        num_chains: >= 1; num_sweeps: >= 1 (every sweep is recorded; burn-in is dropped
            by :func:`to_inference_data`).
        seed: the root seed (:func:`chain_seeds`).
        workers: processes (>= 1); 1 runs in this process. At most ``num_chains`` are
            used; chains are split into contiguous groups, one per process.
        progress: a tqdm bar counting finished chains (a process's group counts when it
            is done).

    Returns:
        one trace dict per chain, in chain order (:func:`run_chain`).
    """
    check_int("num_chains", num_chains, 1)
    check_int("num_sweeps", num_sweeps, 1)
    check_int("workers", workers, 1)
    if not callable(factory):
        raise TypeError(f"factory must be a callable returning a Chains, got "
                        f"{type(factory).__name__}")
    seeds = chain_seeds(seed, num_chains)
    workers = min(workers, num_chains)
    with tqdm(total=num_chains, unit="chain", desc="diagnostic chains",
              disable=not progress) as bar:
        if workers == 1:
            return _run_group(factory, seeds, num_sweeps, bar.update)
        groups = [list(part)
                  for part in np.array_split(np.asarray(seeds, dtype=object), workers)]
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
            futures = {pool.submit(_run_group, factory, group, num_sweeps): len(group)
                       for group in groups}  # in chain order
            for future in concurrent.futures.as_completed(futures):
                bar.update(futures[future])
            return [trace for future in futures for trace in future.result()]


# ------------------------------------------------------------------------------ ArviZ
def _arviz():
    with warnings.catch_warnings():  # arviz 0.23 warns about its 1.0 refactor on import
        warnings.simplefilter("ignore", FutureWarning)
        import arviz
    return arviz


def _arviz_major() -> int:
    return int(_arviz().__version__.split(".")[0])


def to_inference_data(traces: Sequence[dict[str, np.ndarray]], *, burn_in: int = 0):
    """Stack chain traces into ArviZ data: ``posterior`` with dims ``(chain, draw, ...)``.

    Variables: ``num_humans``, ``num_types``, ``log_joint`` ``(chain, draw)``; with
    placements ``placement`` ``(chain, draw, object)`` and ``position`` ``(chain, draw,
    object, axis)``, coordinates ``object`` (the names) and ``axis`` (x, y, z). The first
    ``burn_in`` sweeps of every chain are dropped (draw d is sweep ``burn_in + d``).

    Returns an ``arviz.InferenceData`` (arviz 0.x) or ``xarray.DataTree`` (arviz >= 1).
    Raises ``ValueError`` for no traces, chains of different lengths or variables, or
    ``burn_in`` not below the chain length.
    """
    traces = list(traces)
    if not traces:
        raise ValueError("to_inference_data: no traces (need at least one chain)")
    keys = set(traces[0])
    missing = [name for name in SCALARS if name not in keys]
    if missing:
        raise ValueError(f"to_inference_data: traces lack {missing} (use run_chains' output)")
    for c, trace in enumerate(traces):
        if set(trace) != keys:
            raise ValueError(f"to_inference_data: chain {c} has variables {sorted(trace)}, "
                             f"chain 0 has {sorted(keys)}")
    lengths = {len(trace["log_joint"]) for trace in traces}
    if len(lengths) != 1:
        raise ValueError(f"to_inference_data: chains have different lengths {sorted(lengths)}")
    length = lengths.pop()
    check_int("burn_in", burn_in, 0)
    if burn_in >= length:
        raise ValueError(f"burn_in ({burn_in}) must be below the chain length ({length})")
    names = [name for name in (*SCALARS, *PLACEMENT_VARIABLES) if name in keys]
    posterior = {name: np.stack([np.asarray(trace[name])[burn_in:] for trace in traces])
                 for name in names}
    dims, coords = {}, {}
    if "placement" in posterior:
        objects = [str(v) for v in traces[0]["object_names"]]
        if len(set(objects)) != len(objects):
            objects = [f"{name}_{k}" for k, name in enumerate(objects)]
        dims = {"placement": ["object"], "position": ["object", "axis"]}
        coords = {"object": objects, "axis": list(AXES)}
    az = _arviz()
    if _arviz_major() >= 1:
        return az.from_dict({"posterior": posterior}, coords=coords, dims=dims)
    return az.from_dict(posterior=posterior, coords=coords, dims=dims)


def _posterior(idata):
    """The posterior group as an ``xarray.Dataset`` (InferenceData or DataTree)."""
    post = idata["posterior"] if not hasattr(idata, "posterior") else idata.posterior
    return post.to_dataset() if hasattr(post, "to_dataset") else post


#: R-hat above this: the chains have not mixed (:func:`unmixed`). Vehtari et al. (2021)
#: recommend 1.01 for final results; the demo's and notebooks' short chains use 1.05.
RHAT_MIXED = 1.05


def unmixed(table: dict[str, dict[str, float]], threshold: float = RHAT_MIXED) -> list[str]:
    """The keys of a :func:`summary` table whose R-hat exceeds ``threshold`` (undefined
    R-hats, e.g. of a constant, are left out)."""
    return [key for key, row in table.items()
            if row.get("rhat") is not None and np.isfinite(row["rhat"])
            and row["rhat"] > threshold]


def summary(idata, var_names: Sequence[str] | None = None) -> dict[str, dict[str, float]]:
    """R-hat and ESS per scalar of the posterior: ``{key: {"mean", "sd", "rhat",
    "ess_bulk", "ess_tail"}}``.

    ``key`` is the variable name for scalars and ``name[object]`` / ``name[object,axis]``
    for the per-object variables. R-hat is ArviZ's rank-normalised split R-hat, the ESS
    its bulk and tail ESS; a constant variable has ``rhat`` NaN. ``var_names`` selects
    variables (default all); an unknown one raises ``ValueError``.
    """
    az = _arviz()
    post = _posterior(idata)
    available = list(post.data_vars)
    names = available if var_names is None else list(var_names)
    unknown = [name for name in names if name not in available]
    if unknown:
        raise ValueError(f"summary: unknown variables {unknown}; the posterior has "
                         f"{available}")
    post = post[names].astype(np.float64)
    with warnings.catch_warnings():  # constant variables: 0/0 inside ArviZ
        warnings.simplefilter("ignore", RuntimeWarning)
        stats = {"rhat": az.rhat(post, method="rank"),
                 "ess_bulk": az.ess(post, method="bulk"),
                 "ess_tail": az.ess(post, method="tail")}
        # arviz 1.x may hand back a DataTree; take its dataset
        stats = {k: v if hasattr(v, "data_vars") else v.to_dataset() for k, v in stats.items()}
        means = post.mean(("chain", "draw"))
        sds = post.std(("chain", "draw"), ddof=1 if _draws(post) > 1 else 0)
    out: dict[str, dict[str, float]] = {}
    for name in names:
        array = means[name]
        labels = [[str(v) for v in array[dim].values] if dim in array.coords
                  else [str(v) for v in range(array.sizes[dim])] for dim in array.dims]
        for index in np.ndindex(*array.shape):
            key = name if not index else (
                f"{name}[{','.join(labels[d][i] for d, i in enumerate(index))}]")
            out[key] = {"mean": float(array.values[index]),
                        "sd": float(sds[name].values[index]),
                        **{k: float(np.asarray(v[name].values)[index]) for k, v in stats.items()}}
    return out


def _draws(post) -> int:
    return int(post.sizes["chain"] * post.sizes["draw"])


# ------------------------------------------------------------------------------ setups
@dataclass(frozen=True, eq=False)
class ArrangementChains:
    """Factory of the arrangement testing chain of
    :func:`~ilcrf_pyro.arrangement.algorithm.arrange` with ``model`` (a
    :class:`~ilcrf_pyro.arrangement.fitted.FittedModel`): its engine's chain
    (:meth:`~ilcrf_pyro.arrangement.engines.Gibbs.chain_nodes`), its candidate settings.

    Raises ``ValueError`` for a model whose engine runs no Gibbs chain, no categories or
    a category the model cannot place.
    """

    scene: Scene
    categories: Sequence[str]
    model: object  # FittedModel (imported lazily: arrangement imports heavy modules)

    def __post_init__(self) -> None:
        object.__setattr__(self, "categories", tuple(self.categories))
        if not self.categories:
            raise ValueError("ArrangementChains: no categories to place")
        engine = self.model.spec.engine
        if not hasattr(engine, "chain_nodes"):
            raise ValueError(f"ArrangementChains: engine={engine.name!r} runs no Gibbs chain; "
                             "use 'gibbs' or 'mix'")
        unknown = sorted(set(self.categories) - set(self.model.categories))
        if unknown:
            raise ValueError(f"unknown object categories {unknown}; the model can place "
                             f"{self.model.categories}")

    def __call__(self) -> Chains:
        from ilcrf_pyro.arrangement.algorithm import ArrangementTask
        from ilcrf_pyro.arrangement.placements import placement_candidates

        model, settings = self.model, self.model.spec.arrangement
        categories = list(self.categories)
        candidates = [placement_candidates(self.scene, cat, model.support,
                                           grid_step=settings.grid_step,
                                           num_yaws=settings.num_yaws)
                      for cat in categories]
        task = ArrangementTask(self.scene, categories, candidates, model)
        nodes = model.spec.engine.chain_nodes(task)
        names = [f"{cat}_{k}" for k, cat in enumerate(categories)]
        return Chains(ChainSetup(nodes.problem, nodes.position, nodes.yaw, nodes.theta,
                                 nodes.omega, PHASES_ARRANGEMENT), names)


@dataclass(frozen=True, eq=False)
class LabelingChains:
    """Factory of the labeling testing chain (z, h, omega; learned Theta fixed) on the
    small objects of ``scene``, as :func:`~ilcrf_pyro.labeling.affordance_features.
    omega_histogram` runs it on segments
    (:func:`~ilcrf_pyro.labeling.affordance_features.labeling_setup`: random z and omega
    start, Dirichlet weights ``type_concentration`` over the learned types).

    ``affordances`` is a :class:`~ilcrf_pyro.learning.LearnedAffordances`; the objects'
    positions (and, with ``use_orientation``, yaws) are scored; the human candidates are
    ``human_candidates(scene, grid_step, num_yaws)`` under the learning run's B_h
    and seat yaws (``affordances.candidate_options``).
    """

    scene: Scene
    affordances: object  # LearnedAffordances
    grid_step: float = GRID_STEP
    num_yaws: int = NUM_YAWS
    alpha_h: float = ALPHA_H
    num_aux: int = NUM_AUX
    type_concentration: float = TYPE_CONCENTRATION
    use_orientation: bool = False
    objects: Sequence[str] | None = field(default=None)

    def __post_init__(self) -> None:
        if not self.scene.objects:
            raise ValueError(f"LabelingChains: scene {self.scene.id!r} has no small objects")
        check_positive("type_concentration", self.type_concentration)

    def __call__(self) -> Chains:
        from ilcrf_pyro.humans import human_candidates

        objs = (list(self.scene.objects) if self.objects is None
                else [self.scene.get(i) for i in self.objects])
        theta = (self.affordances.theta if self.use_orientation
                 else flat_orientation(self.affordances.theta))
        position = torch.tensor([o.position for o in objs], dtype=theta.dtype)
        yaw = (torch.tensor([o.yaw for o in objs], dtype=theta.dtype) if self.use_orientation
               else torch.zeros(len(objs), dtype=theta.dtype))
        return Chains(labeling_setup(
            position, yaw, human_candidates(self.scene, self.grid_step, self.num_yaws,
                                            dtype=theta.dtype,
                                            **self.affordances.candidate_options),
            theta, self.affordances.prior, alpha_h=self.alpha_h, num_aux=self.num_aux,
            type_concentration=self.type_concentration,
            affordance_density=self.affordances.density))


@dataclass(eq=False)
class ChainDiagnostics:
    """What :func:`chain_diagnostics` returns: the raw traces, the ArviZ data, the table."""

    traces: list[dict[str, np.ndarray]]
    idata: object
    summary: dict[str, dict[str, float]]
    burn_in: int
    seconds: float = 0.0


def chain_diagnostics(factory: Callable[[], Chains], *, num_chains: int = 4,
                      num_sweeps: int = 60, burn_in: int = 20, seed: int = 0,
                      workers: int = 2, progress: bool = False) -> ChainDiagnostics:
    """:func:`run_chains` (``progress``: its bar), :func:`to_inference_data` (dropping
    ``burn_in``), :func:`summary`."""
    import time

    check_int("burn_in", burn_in, 0)
    if burn_in >= num_sweeps:
        raise ValueError(f"burn_in ({burn_in}) must be below num_sweeps ({num_sweeps})")
    start = time.perf_counter()
    traces = run_chains(factory, num_chains=num_chains, num_sweeps=num_sweeps, seed=seed,
                        workers=workers, progress=progress)
    idata = to_inference_data(traces, burn_in=burn_in)
    return ChainDiagnostics(traces, idata, summary(idata), burn_in,
                            time.perf_counter() - start)


def arrangement_diagnostics(scene: Scene, categories: Sequence[str], model, *,
                            num_chains: int = 4, num_sweeps: int = 60, burn_in: int = 20,
                            seed: int = 0, workers: int = 2, progress: bool = False,
                            **overrides) -> ChainDiagnostics:
    """Several chains of :func:`~ilcrf_pyro.arrangement.algorithm.arrange`'s sampler for
    placing ``categories`` in ``scene`` with ``model`` (a fitted model, its candidate
    settings changed by ``overrides``, as :func:`arrange` takes them): mixing of the
    humans, the log joint and every placed object's position (module docstring)."""
    if overrides:
        model = model.with_settings(**overrides)
    return chain_diagnostics(ArrangementChains(scene, categories, model),
                             num_chains=num_chains, num_sweeps=num_sweeps, burn_in=burn_in,
                             seed=seed, workers=workers, progress=progress)


def labeling_diagnostics(scene: Scene, affordances, *, num_chains: int = 4,
                         num_sweeps: int = 30, burn_in: int = 10, seed: int = 0,
                         workers: int = 2, progress: bool = False,
                         **settings) -> ChainDiagnostics:
    """Several labeling testing chains (z, h, omega) on ``scene``'s small objects;
    ``settings`` go to :class:`LabelingChains`."""
    return chain_diagnostics(LabelingChains(scene, affordances, **settings),
                             num_chains=num_chains, num_sweeps=num_sweeps, burn_in=burn_in,
                             seed=seed, workers=workers, progress=progress)


__all__ = [
    "RHAT_MIXED",
    "ArrangementChains",
    "ChainDiagnostics",
    "Chains",
    "LabelingChains",
    "arrangement_diagnostics",
    "chain_diagnostics",
    "chain_seeds",
    "labeling_diagnostics",
    "run_chain",
    "run_chains",
    "summary",
    "to_inference_data",
    "unmixed",
]
