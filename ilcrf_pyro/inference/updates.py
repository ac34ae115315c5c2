"""The Gibbs updates of the ILCRF (Section 4.3, Eq. 13-17), each a small pure step.

Every update has the form ``update(state, generator) -> (state, info)``: it reads a
:class:`~ilcrf_pyro.inference.problem.GibbsState`, draws its randomness from the given
``torch.Generator`` only, and returns a new state (the input is never modified) and a
:class:`~ilcrf_pyro.inference.problem.StepInfo`. :data:`UPDATES` names them;
:func:`~ilcrf_pyro.inference.chain.sweep` composes them by phase.

* :func:`update_z` (Eq. 13): Neal's (2000) Algorithm 8 with ``num_aux`` = m auxiliary
  humans drawn from B_h (:func:`z_log_weights`: existing human k has weight n_{-i,k} psi,
  each auxiliary (alpha_h / m) psi; when object i was alone, its human is the first
  auxiliary), or the Dirichlet-categorical over a fixed number of slots, as the human
  prior says; with ``GibbsProblem.sharing`` an existing human's weight also carries the
  pairwise sharing factor's term (:mod:`ilcrf_pyro.sharing`), here and in
  :func:`update_zy`. Sequential over objects by nature, so each step is a few scalar operations
  on short Python lists, from columns of the table gathered once per pass.
* :func:`update_h` (Eq. 14): an exact draw of every occupied human from
  B_h(h) prod_{i: z_i = k} psi(x_i, h) over all C candidates: the table's rows are summed
  per human (one ``index_add_`` over the table) and each row drawn exactly by rejection
  under a block-maximum envelope (:func:`~ilcrf_pyro.inference.sampling.sample_rows`).
  Unoccupied slots are redrawn from B_h (their exact conditional).
* :func:`update_omega` (Eq. 15): ``omega_mode="dp"``: Algorithm 8 over types with m
  auxiliary Theta drawn from B_psi; ``"types"``: the learned types are fixed (testing,
  Table 1) and omega_i has the Dirichlet-categorical weights (n_{-i,m} + a_m) psi_m with
  a_m = :func:`type_concentration`; ``"fixed"``: omega is the class and is not updated.
* :func:`update_theta` (Eq. 16): MAP of every occupied type's Theta
  (:func:`~ilcrf_pyro.affordances.map_update_batched`) from the objects' features
  relative to their humans; the table is rebuilt (:func:`with_theta`).
* :func:`update_y` (Eq. 17): a categorical draw of each movable object's placement among
  its candidate placements, weighted by psi_{omega_i}(y, h_{z_i})
  (:func:`placement_log_weights`) times psi_o (``Placements.log_prior``) times the
  object-object potential hook; the object's table row is recomputed at its new place.
* :func:`update_zy` (Eq. 13 + 17, blocked): the human and the placement of each movable
  object drawn together; the arrangement testing phase uses it in place of a y-update
  because it mixes (its docstring says why).

No ``pyro.sample`` and no trace in any update.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from ilcrf_pyro.affordances import (
    KAPPA_MAX,
    TABLE_CHUNK_ELEMENTS,
    AffordanceParams,
    AffordancePrior,
    affordance_log_density,
    log_psi_table,
    map_update_batched,
    relative_features,
)
from ilcrf_pyro.inference.problem import (
    GibbsProblem,
    GibbsState,
    Placements,
    StepInfo,
    human_features,
    theta_log_prior,
)
from ilcrf_pyro.inference.sampling import (
    Affinity,
    alg8_log_weights,
    crp_pass,
    dirichlet_pass,
    sample_rows,
)
from ilcrf_pyro.inference.tables import (
    build_tables,
    human_row_sums,
    moved_rows,
    object_entries,
    sample_summed_rows,
    sums_chunk,
    table_columns,
)
from ilcrf_pyro.sharing import slot_affinity

#: Candidates per human kept by :func:`expected_human_features` (its posterior's top mass).
EXPECTED_CANDIDATES = 64


def update_z(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, StepInfo]:
    """Resample every z_i in turn (Eq. 13).

    A prior that opens slots (the DP) takes Neal's Algorithm 8 with m auxiliary humans
    from B_h (:func:`z_log_weights`); a prior with a fixed number K of slots (FLCRF) the
    collapsed Dirichlet-categorical: weights (n_{-i,k} + alpha / K) psi(x_i, h_k), empty
    slots included (their humans are draws from B_h). A prior that does not resample z
    (one human per object, no humans) leaves the state as it is.
    """
    problem, n, m = state.problem, state.num_objects, state.problem.num_aux
    humans = problem.humans
    if not humans.resamples_assignments:
        return state, StepInfo(num_humans=state.num_humans)
    if not humans.opens_slots:
        k = humans.num_slots(n)
        uniforms = torch.rand(n, generator=generator, device=problem.device,
                              dtype=torch.float64)
        z, counts = dirichlet_pass(
            state.z.cpu().numpy(), state.human_counts.cpu().numpy(),
            table_columns(state, state.h).cpu().numpy().astype(np.float64),
            np.full(k, humans.slot_concentration), uniforms.cpu().numpy(),
            affinity=_pass_affinity(state))
        new = state.replace(z=_long(z, problem), human_counts=_long(counts, problem))
        return new, StepInfo(num_humans=new.num_humans)
    aux = problem.candidates.draw((n, m), generator)
    uniforms = torch.rand(n, generator=generator, device=problem.device, dtype=torch.float64)
    # The pass reads columns of the table: the current humans (0..N-1), then the auxiliaries
    # (N + i m + j). Only the entries it can read are gathered, O(N (K + m)), not the whole
    # (N, N + N m) block: the occupied humans' columns (one index_select, much faster than
    # advanced indexing ``table[:, values]`` on the CPU), each object's own auxiliaries, and
    # an auxiliary's column for every object when an object takes it as a new human.
    values = torch.cat([state.h, aux.reshape(-1)])
    occupied = torch.nonzero(state.human_counts > 0).squeeze(1)
    columns = np.full((n, n + n * m), np.nan)
    columns[:, occupied.cpu().numpy()] = table_columns(
        state, state.h[occupied]).cpu().numpy().astype(np.float64)
    columns[np.arange(n)[:, None], n + np.arange(n * m).reshape(n, m)] = object_entries(
        state, aux).cpu().numpy().astype(np.float64)

    def column(q: int) -> np.ndarray:
        return table_columns(state, values[q:q + 1])[:, 0].cpu().numpy().astype(np.float64)

    z, column_of_slot, counts = crp_pass(
        labels=state.z.cpu().numpy(), counts=state.human_counts.cpu().numpy(),
        columns=columns, column_of_slot=np.arange(n),
        aux_columns=n + np.arange(n * m).reshape(n, m),
        log_aux_weight=humans.new_slot_log_weight(m), uniforms=uniforms.cpu().numpy(),
        fetch=column, affinity=_pass_affinity(state))
    h = values[torch.as_tensor(column_of_slot, device=problem.device)]
    new = state.replace(z=_long(z, problem), h=h, human_counts=_long(counts, problem))
    return new, StepInfo(num_humans=new.num_humans)


def z_log_weights(state: GibbsState, i: int, aux: Tensor) -> Tensor:
    """The Algorithm 8 log weights of z_i given the rest of the state (Eq. 13), as
    :func:`update_z`'s pass computes them when it reaches object i (the same
    :func:`~ilcrf_pyro.inference.sampling.alg8_log_weights`).

    Args:
        i: the object.
        aux: ``(m,)`` candidate indices of the m auxiliary humans.

    Returns:
        ``(K + m,)`` float64: log n_{-i,k} + log psi for each occupied human of the other
        objects (ascending slot), then log(alpha / m) + log psi for each auxiliary, the
        first replaced by object i's own human when i is alone.

    Raises:
        ValueError: the human prior opens no slots (it has no Algorithm 8 step).
    """
    humans, n = state.problem.humans, state.num_objects
    if not humans.opens_slots:
        raise ValueError(f"z_log_weights: humans={humans.name!r} has no Algorithm 8 step")
    m = aux.shape[0]
    counts = state.human_counts.tolist()
    old = int(state.z[i])
    counts[old] -= 1
    occupied = [slot for slot, count in enumerate(counts) if count]
    aux_columns = list(range(n, n + m))
    if counts[old] == 0:
        aux_columns[0] = old
    row = table_columns(state, torch.cat([state.h, aux.to(state.h.device)]))[i]
    log_w = torch.tensor(alg8_log_weights(occupied, counts,
                                          row.cpu().numpy().astype(np.float64),
                                          list(range(n)), aux_columns,
                                          humans.new_slot_log_weight(m)), dtype=torch.float64)
    if state.problem.sharing is not None:
        log_w[:len(occupied)] += slot_affinity(state.problem.sharing, state.z, state.omega, i,
                                               n)[occupied].cpu().double()
    return log_w


def _pass_affinity(state: GibbsState) -> Affinity | None:
    """The sharing factor for the sequential z passes: ``(omega, A)`` as numpy, or None."""
    sharing = state.problem.sharing
    if sharing is None:
        return None
    return state.omega.cpu().numpy(), sharing.cpu().numpy().astype(np.float64)


def update_h(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, StepInfo]:
    """Draw every occupied human exactly over all C candidates; unoccupied ones from B_h.

    Without humans (:class:`~ilcrf_pyro.human_priors.NoHumans`) the state is returned
    unchanged.
    """
    problem = state.problem
    if not problem.humans.has_humans:
        return state, StepInfo(num_humans=0)
    occupied = torch.nonzero(state.human_counts > 0).squeeze(1)  # (K,)
    compact = torch.full_like(state.human_counts, -1)
    compact[occupied] = torch.arange(occupied.shape[0], device=problem.device)
    human, num_humans = compact[state.z], occupied.shape[0]
    entry = torch.finfo(state.theta.dtype).bits // 8
    chunk = sums_chunk(max(num_humans, state.num_objects), problem.num_candidates, entry)
    if chunk is None:  # one pass over the table: (K, C) sums of the rows of each human
        summed = human_row_sums(state, human, num_humans)
    h = problem.candidates.draw(tuple(state.h.shape), generator)
    if chunk is None:
        h[occupied] = sample_rows(summed, generator)
    else:
        h[occupied] = sample_summed_rows(state, human, num_humans, generator, chunk)
    return state.replace(h=h), StepInfo(num_humans=num_humans)


def update_omega(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, StepInfo]:
    """Resample every omega_i in turn (module docstring for the three modes)."""
    problem = state.problem
    if problem.omega_mode == "fixed":
        return state, StepInfo(num_types=state.num_types)
    features = human_features(state)
    n, m = state.num_objects, problem.num_aux
    uniforms = torch.rand(n, generator=generator, device=problem.device, dtype=torch.float64)
    density = problem.affordance_density
    slot_log_psi = affordance_log_density(features, state.theta, density=density)  # (N, S)
    if problem.omega_mode == "types":
        omega, counts = dirichlet_pass(
            state.omega.cpu().numpy(), state.type_counts.cpu().numpy(),
            slot_log_psi.cpu().numpy().astype(np.float64),
            type_concentration(state).cpu().numpy(), uniforms.cpu().numpy())
        theta = state.theta
    else:
        aux = problem.prior.to(problem.device, state.theta.dtype).sample(n * m, generator)
        aux_log_psi = affordance_log_density(features, aux, density=density)  # (N, N m)
        slots = state.theta.num_types
        omega, column_of_slot, counts = crp_pass(
            labels=state.omega.cpu().numpy(), counts=state.type_counts.cpu().numpy(),
            columns=torch.cat([slot_log_psi, aux_log_psi], 1).cpu().numpy().astype(np.float64),
            column_of_slot=np.arange(slots), aux_columns=slots + np.arange(n * m).reshape(n, m),
            log_aux_weight=math.log(problem.alpha_psi / m), uniforms=uniforms.cpu().numpy())
        # new types are prior draws: factor weight 1, no background share
        theta = AffordanceParams.cat([state.theta, aux])[
            torch.as_tensor(column_of_slot, device=problem.device)]
    omega = _long(omega, problem)
    changed = torch.nonzero(omega != state.omega).squeeze(1)
    table = state.log_psi
    if changed.numel() and table is not None:  # with type_tables the rows follow omega
        table = table.index_copy(0, changed, log_psi_table(
            state.obj_position[changed], state.obj_yaw[changed], problem.reference,
            problem.human_yaw, theta, types=omega[changed], density=density))
    log_prior = state.theta_log_prior if theta is state.theta else theta_log_prior(problem, theta)
    new = state.replace(omega=omega, theta=theta, theta_log_prior=log_prior,
                        type_counts=_long(counts, problem),
                        log_psi=table, new_human_table=None)
    return new, StepInfo(num_types=new.num_types, num_changed=int(changed.numel()))


def type_concentration(state: GibbsState) -> Tensor:
    """``(S,)`` float64 Dirichlet weights a_m of ``omega_mode="types"``, on the problem's
    device."""
    given = state.problem.type_concentration
    slots, device = state.theta.num_types, state.problem.device
    if given is None:
        return torch.full((slots,), state.problem.alpha_psi / slots, dtype=torch.float64,
                          device=device)
    if given.shape != (slots,) or not bool((given > 0).all()):
        raise ValueError(f"type_concentration must be ({slots},) positive weights")
    return given.to(device=device, dtype=torch.float64)


def omega_conditional(state: GibbsState) -> Tensor:
    """``(N, S)`` float64 p(omega_i = m | everything else) of every object under
    ``omega_mode="types"``: Eq. 15's Dirichlet-categorical weights
    (n_{-i,m} + a_m) psi_m(x_i, h_{z_i}), normalised per row (the conditional that
    :func:`update_omega` draws omega_i from, here all at the current state at once).

    Averaged over a chain's sweeps it is the Rao-Blackwellised estimate of each
    omega_i's posterior marginal: the same expectation as the histogram of the sampled
    omega_i, a lower variance.

    Raises:
        ValueError: the problem's ``omega_mode`` is not ``"types"``.
    """
    if state.problem.omega_mode != "types":
        raise ValueError(f"omega_conditional: omega_mode={state.problem.omega_mode!r} has no "
                         f"fixed types (it needs 'types')")
    log_psi = affordance_log_density(human_features(state), state.theta,
                                     density=state.problem.affordance_density).double()
    own = torch.nn.functional.one_hot(state.omega, state.theta.num_types).double()
    others = state.type_counts.double()[None, :] - own  # n_{-i,m}
    return torch.softmax((others + type_concentration(state)[None, :]).log() + log_psi, 1)


def update_theta(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, StepInfo]:
    """MAP of every type's Theta from its objects' features relative to their humans.

    Types with no object get the prior's mode. ``generator`` is unused (a MAP step is
    deterministic) and kept for the common signature.
    """
    del generator
    if state.problem.log_normaliser is not None:
        raise ValueError("update_theta: the problem's log_normaliser was computed under the "
                         "current Theta; a chain that updates Theta cannot keep it")
    theta = map_theta(state.problem.prior, [human_features(state)], [state.omega],
                      state.theta.num_types)
    return with_theta(state, theta), StepInfo(num_types=state.num_types)


def map_theta(prior: AffordancePrior, features: Sequence, omegas: Sequence[Tensor],
              num_types: int, weights: Sequence[Tensor] | None = None, *,
              kappa_max: float = KAPPA_MAX) -> AffordanceParams:
    """Pooled MAP Theta (Eq. 16) over several scenes' objects.

    Args:
        features: per scene, the :class:`~ilcrf_pyro.affordances.RelativeFeatures` ``(N_s,)``
            of each object relative to its human (:func:`human_features`), or ``(N_s, T)``
            relative to T candidates of its human (:func:`expected_human_features`).
        omegas: per scene, ``(N_s,)`` type of each object.
        num_types: the number of type slots S.
        weights: per scene, the ``(N_s, T)`` weights of the candidates (None: one each).
        kappa_max: the largest kappa_r and kappa_o
            (:func:`~ilcrf_pyro.affordances.map_update`).
    """
    pooled = type(features[0])(*(torch.cat([getattr(f, name).reshape(-1) for f in features])
                                 for name in features[0]._fields))
    assignment = torch.cat([  # each object's type, for each of its (1 or T) rows
        omega.reshape(-1, *[1] * (f.d.dim() - 1)).expand(f.d.shape).reshape(-1)
        for omega, f in zip(omegas, features, strict=True)])
    pooled_weights = None if weights is None else torch.cat([w.reshape(-1) for w in weights])
    return map_update_batched(pooled, assignment, num_types,
                              prior.to(assignment.device, pooled.d.dtype), pooled_weights,
                              kappa_max=kappa_max)


def expected_human_features(state: GibbsState, num_candidates: int = EXPECTED_CANDIDATES,
                            *, held_out: bool = False):
    """The E-step of EM over the humans given z: each object's features relative to the
    ``num_candidates`` likeliest candidates of its human, with their posterior weights.

    Human k's posterior over C is B_h(h) prod_{i: z_i = k} psi(x_i, h) normalised (the
    h-update's conditional, :func:`update_h`); it is truncated to its T = min(
    ``num_candidates``, C) largest entries and renormalised. A MAP Theta from these
    weighted features (:func:`map_theta`) maximises the expected complete-data log
    posterior, so the learning loop climbs the likelihood with the humans integrated out
    rather than fitting Theta to one draw of each (which lets a spread shrink onto the
    candidate grid).

    ``held_out=True`` weighs object i by its human's posterior given the *other* objects
    of that human, B_h(h) prod_{j: z_j = z_i, j != i} psi(x_j, h): the human is placed
    without the object whose offset it then measures, as a leave-one-out likelihood
    chooses a kernel's bandwidth. Object i's own psi cannot pull its human onto its
    preferred offset, so Theta cannot shrink by fitting a human to each object. An
    object alone with its human has no such posterior (it would be B_h itself): its
    weights are 0 and it does not enter the MAP.

    Returns:
        ``(features, weights, candidates)``: :class:`~ilcrf_pyro.affordances.
        RelativeFeatures` ``(N, T)``, ``(N, T)`` weights whose rows sum to 1 (0 for the
        held-out step's lone objects) and the ``(N, T)`` candidate indices they belong to.
    """
    problem = state.problem
    occupied = torch.nonzero(state.human_counts > 0).squeeze(1)  # (K,)
    compact = torch.full_like(state.human_counts, -1)
    compact[occupied] = torch.arange(occupied.shape[0], device=problem.device)
    human, num_humans = compact[state.z], occupied.shape[0]
    rows = state.num_objects if held_out else num_humans
    objects = torch.arange(state.num_objects, device=problem.device)
    width = problem.num_candidates
    keep = min(num_candidates, width)
    entry = torch.finfo(state.theta.dtype).bits // 8
    chunk = sums_chunk(max(num_humans, state.num_objects), width, entry) or width
    values = torch.empty(rows, 0, dtype=torch.float64, device=problem.device)
    index = torch.empty(rows, 0, dtype=torch.long, device=problem.device)
    for start in range(0, width, chunk):  # a running top-T over chunks of the (rows, C) sums
        stop = min(start + chunk, width)
        part = human_row_sums(state, human, num_humans, start, stop)
        if held_out:  # (N, W): each object's human without the object's own row
            own = human_row_sums(state, objects, state.num_objects, start, stop, base=False)
            part = part[human] - own
        values = torch.cat([values, part.to(torch.float64)], 1)
        index = torch.cat([index, torch.arange(start, stop,
                                               device=problem.device).expand_as(part)], 1)
        values, top = values.topk(min(keep, values.shape[1]), dim=1)
        index = index.gather(1, top)
    weights = torch.softmax(values, 1)  # (rows, T)
    if held_out:
        alone = state.human_counts[state.z] == 1
        weights, candidate = weights.masked_fill(alone[:, None], 0.0), index
    else:
        weights, candidate = weights[human], index[human]
    features = relative_features(state.obj_position[:, None], state.obj_yaw[:, None],
                                 problem.reference[candidate], problem.human_yaw[candidate])
    return features, weights.to(state.theta.dtype), candidate


def with_theta(state: GibbsState, theta: AffordanceParams) -> GibbsState:
    """The state with new Theta and the table rebuilt for it."""
    theta = theta.to(state.problem.device, state.theta.dtype)
    table, type_tables = build_tables(state.problem, state.obj_position, state.obj_yaw, theta,
                                 state.omega)
    return state.replace(theta=theta, log_psi=table, type_tables=type_tables,
                         theta_log_prior=theta_log_prior(state.problem, theta),
                         new_human_table=None)


def update_y(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, StepInfo]:
    """Resample the placement of every movable object (Eq. 17).

    Without object-object potentials the placements are independent given the
    humans, so all movable objects are drawn at once; with them, one at a time, each
    seeing the others where they are.
    """
    placements = state.problem.placements
    if placements is None:
        raise ValueError("update_y needs GibbsProblem.placements (arrangement)")
    position, yaw, y = state.obj_position.clone(), state.obj_yaw.clone(), state.y.clone()
    movable = torch.nonzero(placements.movable).squeeze(1)
    if placements.pair_log_potential is None:
        log_w = placement_log_weights(state, movable)
        if placements.log_prior is not None:
            log_w = log_w + placements.log_prior[movable]
        y[movable] = sample_rows(log_w, generator)
        position[movable] = placements.position[movable, y[movable]]
        yaw[movable] = placements.yaw[movable, y[movable]]
    else:
        for k in range(movable.numel()):
            i = int(movable[k])
            log_w = placement_log_weights(state, movable[k:k + 1])[0]
            log_w = log_w + _object_terms(placements, i, position, yaw)
            y[i] = sample_rows(log_w.masked_fill(~placements.valid[i], -math.inf)[None],
                               generator)[0]
            position[i], yaw[i] = placements.position[i, y[i]], placements.yaw[i, y[i]]
    table, type_tables = moved_rows(state, movable, position, yaw)
    return state.replace(obj_position=position, obj_yaw=yaw, y=y, log_psi=table,
                         type_tables=type_tables), StepInfo()


def update_zy(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, StepInfo]:
    """Draw (z_i, y_i) jointly for every movable object in turn: a blocked Eq. 13 + 17.

    Drawing y given its human and then the human given y mixes badly: an object far from
    every human takes a fresh auxiliary human next to it, and the pair random-walks.
    The blocked step draws the human option and the placement together from

        p(k, y) ∝ w_k psi_{omega_i}(y, h_k) prod_{j ~ i} psi_oo(y, y_j)

    over the options k of the human prior, object i removed (:func:`human_options`): a
    prior that opens slots (the DP), the occupied humans (w_k = n_{-i,k}) and m auxiliary
    humans from B_h (w = alpha / m; a singleton's own human is the first, as in Algorithm
    8); fixed slots (FLCRF), the K slots (w_k = n_{-i,k} + alpha / K); one human per object
    (ILCRF-NSH), the object's own human and m - 1 auxiliaries, equal weights (the
    auxiliary-variable form of a draw of h_i from B_h); no humans, no human term (the CRF
    baseline). Each step is one ``(options, P)`` table.

    With ``GibbsProblem.new_humans = "integrated"`` the m auxiliaries of the DP (and of
    ILCRF-NSH) give way to one new-human option summed over all of C: weight alpha (NSH:
    1) times sum_h B_h(h) psi(y, h) at each y (:func:`new_human_log_marginal`, computed
    once per chain and kept in ``state.new_human_table``, since Theta and the placements
    do not change); when it is drawn, its human is drawn exactly from
    B_h(h) psi(y_i, h). That is Neal's Algorithm 2 over the finite C: the same
    stationary distribution, and a new human goes wherever an object is best placed,
    where m random auxiliaries rarely stand at the right spot for a sharp Theta.

    Returns ``info.placement_density``: ``(n_movable, P)`` the conditional p(y_i | rest)
    of each movable object at its step (summed over the options; zero at invalid
    candidates), the Rao-Blackwellised sample of the placement density that Algorithm 2
    averages.
    """
    problem = state.problem
    placements = problem.placements
    if placements is None:
        raise ValueError("update_zy needs GibbsProblem.placements (arrangement)")
    movable = torch.nonzero(placements.movable).squeeze(1)
    position, yaw, y = state.obj_position.clone(), state.obj_yaw.clone(), state.y.clone()
    z, h, counts = state.z.clone(), state.h.clone(), state.human_counts.clone()
    integrated = problem.new_humans == "integrated" and problem.humans.has_humans and (
        problem.humans.opens_slots or not problem.humans.resamples_assignments)
    marginals = state.new_human_table
    if integrated and marginals is None:
        marginals = new_human_log_marginal(state, movable)
    densities = []
    for k in range(movable.numel()):
        i = int(movable[k])
        log_w = _object_terms(placements, i, position, yaw)
        slot_of_option = None
        if problem.humans.has_humans:
            counts[z[i]] -= 1
            if integrated:
                slot_of_option, human, log_prior = integrated_options(problem, z, h, counts, i,
                                                                      state.omega)
            else:
                slot_of_option, human, log_prior = human_options(problem, z, h, counts, i,
                                                                 state.omega, generator)
            known = human[:-1] if integrated else human  # integrated: the new one is last
            features = relative_features(placements.position[i][None], placements.yaw[i][None],
                                         problem.reference[known][:, None],
                                         problem.human_yaw[known][:, None])
            rows = affordance_log_density(features, state.theta, types=state.omega[i],
                                          density=problem.affordance_density)
            if problem.log_normaliser is not None:
                rows = rows - problem.log_normaliser[i, known][:, None].to(rows)
            if integrated:
                rows = torch.cat([rows, marginals[i][None]])
            log_w = log_prior[:, None] + rows + log_w[None]
        log_w = log_w.reshape(-1, placements.valid.shape[1]).masked_fill(
            ~placements.valid[i], -math.inf)
        choice = int(sample_rows(log_w.reshape(1, -1), generator)[0])
        option, y[i] = divmod(choice, log_w.shape[1])
        densities.append(torch.softmax(log_w.reshape(-1), 0).reshape(log_w.shape).sum(0))
        if slot_of_option is not None:
            slot = slot_of_option[option]
            if slot < 0:  # a new human: the first free slot (object i's if it was alone)
                slot = int(z[i]) if int(counts[z[i]]) == 0 else int(
                    torch.nonzero(counts == 0)[0])
            chosen = int(human[option])
            if chosen < 0:  # the integrated new human, drawn given the placement
                chosen = _new_human_given(state, i, int(y[i]), generator)
            z[i], h[slot] = slot, chosen
            counts[slot] += 1
        position[i], yaw[i] = placements.position[i, y[i]], placements.yaw[i, y[i]]
    table, type_tables = moved_rows(state, movable, position, yaw)
    new = state.replace(obj_position=position, obj_yaw=yaw, y=y, z=z, h=h, human_counts=counts,
                        log_psi=table, type_tables=type_tables, new_human_table=marginals)
    density = (torch.stack(densities) if densities
               else position.new_zeros(0, placements.valid.shape[1]))
    return new, StepInfo(num_humans=new.num_humans, placement_density=density)


def _object_terms(placements: Placements, i: int, position: Tensor, yaw: Tensor) -> Tensor:
    """``(P,)`` log psi_o + log psi_oo of object i at each candidate, the others where they
    are."""
    out = (placements.yaw.new_zeros(placements.valid.shape[1]) if placements.log_prior is None
           else placements.log_prior[i])
    if placements.pair_log_potential is None:
        return out
    return out + placements.pair_log_potential(i, placements.position[i], placements.yaw[i],
                                               position, yaw)


def human_options(problem: GibbsProblem, z: Tensor, h: Tensor, counts: Tensor, i: int,
                  omega: Tensor, generator: torch.Generator
                  ) -> tuple[list[int], Tensor, Tensor]:
    """Human options of object i (removed from ``counts``) for :func:`update_zy`, by the
    human prior (:func:`update_zy`'s docstring); m auxiliary humans are drawn first. With
    ``problem.sharing`` an existing human's weight gains the sharing factor's term of
    object i (classes ``omega``, :func:`~ilcrf_pyro.sharing.slot_affinity`).

    Returns the slot of each option (-1: an auxiliary human, which takes a free slot), the
    options' candidate indices ``(Q,)`` and their log prior weights ``(Q,)``.
    """
    m, dtype, humans = problem.num_aux, problem.reference.dtype, problem.humans
    aux = problem.candidates.draw((m,), generator)
    if not humans.resamples_assignments:
        aux[0] = h[z[i]]
        return [int(z[i])] * m, aux, torch.zeros(m, dtype=dtype, device=problem.device)
    if not humans.opens_slots:
        weight = (counts.to(dtype) + humans.slot_concentration).log()
        if problem.sharing is not None:
            weight = weight + slot_affinity(problem.sharing, z, omega, i, h.numel()).to(dtype)
        return list(range(h.numel())), h, weight
    occupied = torch.nonzero(counts > 0).squeeze(1)
    if int(counts[z[i]]) == 0:  # Neal: a singleton's own human is the first auxiliary
        aux[0] = h[z[i]]
    log_prior = torch.cat([_occupied_log_weights(problem, z, counts, occupied, i, omega),
                           torch.full((m,), humans.new_slot_log_weight(m), dtype=dtype,
                                      device=problem.device)])
    return occupied.tolist() + [-1] * m, torch.cat([h[occupied], aux]), log_prior


def integrated_options(problem: GibbsProblem, z: Tensor, h: Tensor, counts: Tensor,
                       i: int, omega: Tensor) -> tuple[list[int], Tensor, Tensor]:
    """:func:`human_options` with the new human integrated over C (``new_humans =
    "integrated"``): the occupied humans (DP; ILCRF-NSH has none) and, last, the new
    human, candidate index -1, weight alpha (ILCRF-NSH: object i's own slot, weight 1)."""
    dtype, humans = problem.reference.dtype, problem.humans
    new = torch.full((1,), -1, dtype=torch.long, device=problem.device)
    if not humans.resamples_assignments:
        return [int(z[i])], new, torch.zeros(1, dtype=dtype, device=problem.device)
    occupied = torch.nonzero(counts > 0).squeeze(1)
    log_prior = torch.cat([_occupied_log_weights(problem, z, counts, occupied, i, omega),
                           torch.full((1,), humans.new_slot_log_weight(1), dtype=dtype,
                                      device=problem.device)])
    return [*occupied.tolist(), -1], torch.cat([h[occupied], new]), log_prior


def _occupied_log_weights(problem: GibbsProblem, z: Tensor, counts: Tensor,
                          occupied: Tensor, i: int, omega: Tensor) -> Tensor:
    """``(K,)`` log n_{-i,k} of the occupied humans, plus the sharing factor's term."""
    log_w = counts[occupied].to(problem.reference.dtype).log()
    if problem.sharing is None:
        return log_w
    return log_w + slot_affinity(problem.sharing, z, omega, i, counts.numel())[occupied].to(
        log_w.dtype)


def new_human_log_marginal(state: GibbsState, objects: Tensor) -> Tensor:
    """``(N, P)``: log sum_h B_h(h) psi_{omega_i}(y, h) over all of C at each candidate
    placement y of ``objects`` (other rows and invalid candidates ``-inf``).

    Objects with the same type and the same candidate placements share one row; each row
    is computed in blocks of placements, ``O(P C)`` work and about
    :data:`~ilcrf_pyro.affordances.TABLE_CHUNK_ELEMENTS` entries of memory per block.
    """
    problem, placements = state.problem, state.problem.placements
    log_base = problem.candidates.log_base().to(problem.reference)
    out = placements.yaw.new_full(placements.valid.shape, -math.inf)
    done: list[int] = []
    block = max(1, TABLE_CHUNK_ELEMENTS // problem.num_candidates)
    for i in objects.tolist():
        same = next((j for j in done if _same_placements(state, i, j)), None)
        if same is not None:
            out[i] = out[same]
            continue
        types = state.omega[i].expand(block)
        for start in range(0, placements.valid.shape[1], block):
            stop = min(start + block, placements.valid.shape[1])
            table = log_psi_table(placements.position[i, start:stop],
                                  placements.yaw[i, start:stop], problem.reference,
                                  problem.human_yaw, state.theta, types=types[:stop - start],
                                  density=problem.affordance_density)
            if problem.log_normaliser is not None:
                table = table - problem.log_normaliser[i].to(table)
            out[i, start:stop] = torch.logsumexp(table + log_base.to(table), 1)
        out[i] = out[i].masked_fill(~placements.valid[i], -math.inf)
        done.append(i)
    return out


def _same_placements(state: GibbsState, i: int, j: int) -> bool:
    placements = state.problem.placements
    return (bool(state.omega[i] == state.omega[j])
            and torch.equal(placements.valid[i], placements.valid[j])
            and torch.equal(placements.position[i], placements.position[j])
            and torch.equal(placements.yaw[i], placements.yaw[j]))


def _new_human_given(state: GibbsState, i: int, y: int, generator: torch.Generator) -> int:
    """A candidate drawn from B_h(h) psi_{omega_i}(y, h): the integrated new human of
    object i, given its placement y."""
    problem, placements = state.problem, state.problem.placements
    log_w = log_psi_table(placements.position[i, y][None], placements.yaw[i, y][None],
                          problem.reference, problem.human_yaw, state.theta,
                          types=state.omega[i][None], density=problem.affordance_density)
    if problem.log_normaliser is not None:
        log_w = log_w - problem.log_normaliser[i].to(log_w)
    if problem.log_base is not None:
        log_w = log_w + problem.log_base.to(log_w)
    return int(sample_rows(log_w, generator)[0])


def placement_log_weights(state: GibbsState, objects: Tensor) -> Tensor:
    """log psi_{omega_i}(y, h_{z_i}) of ``objects`` ``(n,)`` at each of their candidate
    placements, ``-inf`` where a candidate is not valid. Returns ``(n, P)``."""
    placements, problem = state.problem.placements, state.problem
    objects = objects.reshape(-1)
    candidate = state.h[state.z[objects]][:, None]
    features = relative_features(placements.position[objects], placements.yaw[objects],
                                 problem.reference[candidate], problem.human_yaw[candidate])
    log_w = affordance_log_density(features, state.theta, types=state.omega[objects][:, None],
                                   density=problem.affordance_density)
    if problem.log_normaliser is not None:
        log_w = log_w - problem.log_normaliser[objects].gather(1, candidate).to(log_w)
    return log_w.masked_fill(~placements.valid[objects], -math.inf)


#: The updates by name (the names of :data:`~ilcrf_pyro.inference.chain.PHASES`).
UPDATES: dict[str, Callable[[GibbsState, torch.Generator], tuple[GibbsState, StepInfo]]] = {
    "z": update_z, "h": update_h, "omega": update_omega, "theta": update_theta, "y": update_y,
    "zy": update_zy,
}


def _long(values: np.ndarray, problem: GibbsProblem) -> Tensor:
    return torch.as_tensor(values, dtype=torch.long, device=problem.device)


__all__ = ["EXPECTED_CANDIDATES", "UPDATES", "expected_human_features", "human_options",
           "map_theta", "placement_log_weights", "type_concentration", "update_h",
           "update_omega", "update_theta", "update_y", "update_z", "update_zy", "with_theta",
           "z_log_weights"]
