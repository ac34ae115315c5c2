"""The log-psi tables of a Gibbs state: caches of log psi_{omega_i}(x_i, c), within a budget.

The h-update (Eq. 14) sums, per human, the rows log psi(object i, candidate c) of its
objects over all C candidates; the z-update (Eq. 13) reads a few columns. The state
caches these rows as tables, bounded by :data:`TABLE_BUDGET_BYTES`:

* with fixed learned types (``omega_mode="types"``, Theta constant), the tables under
  every type ``type_tables`` ``(S, N, C)`` when they fit, and object i's row is read at
  ``(omega_i, i)``: a change of omega_i then costs nothing;
* else the table ``log_psi`` ``(N, C)`` of each object under its own type, when twice its
  size fits (an update writes a patched copy);
* else none (both None): the h-update then recomputes the rows chunk by chunk over C,
  the z-update only the few columns it reads, so memory stays O(budget) at any N and C
  (N = 500, C = 1e6: the table alone is 2 GB in float32) at the cost of N C density
  evaluations per h-update. The h-update's per-human sums ``(K, C)`` are bounded by
  :data:`SUMS_BUDGET_BYTES` the same way (:func:`sample_summed_rows`).

Below the budgets the readers are the plain table reads; above them they compute the
same values (exact up to float rounding). Every reader here takes a
:class:`~ilcrf_pyro.inference.problem.GibbsState` and hides which form it keeps.
"""

from __future__ import annotations

import math
import warnings

import torch
from torch import Tensor

from ilcrf_pyro.affordances import AffordanceParams, affordance_log_density, log_psi_table
from ilcrf_pyro.inference.problem import GibbsProblem, GibbsState, human_features
from ilcrf_pyro.inference.sampling import SAMPLE_BLOCK

#: Bytes the cached log-psi tables of a state may take (module docstring): the type
#: tables (S, N, C) when they fit, else the one table (N, C) when it fits twice (an update
#: writes a patched copy), else no table (rows are recomputed from the geometry when needed).
TABLE_BUDGET_BYTES = 1 << 30
#: Bytes of the (K, C) per-human row sums that the h-update may materialise at once; above
#: it, the h-update works in chunks of candidates (:func:`sample_summed_rows`).
SUMS_BUDGET_BYTES = 1 << 28


def build_tables(problem: GibbsProblem, obj_position: Tensor, obj_yaw: Tensor,
                 theta: AffordanceParams, omega: Tensor) -> tuple[Tensor | None, Tensor | None]:
    """``(log_psi, type_tables)``: the cached tables of a state, within :data:`TABLE_BUDGET_BYTES`.

    With fixed learned types (``omega_mode="types"``, Theta constant) the tables under
    every type ``(S, N, C)`` when they fit, so that a change of omega_i is a row copy, not
    a row of density evaluations (S = 17, N = 30, C = 1e5: 204 MB in float32); else the
    table ``(N, C)`` of each object under its type when twice its size fits (an update
    writes a patched copy); else ``(None, None)``: no table (module docstring).
    """
    entry = torch.finfo(torch.promote_types(obj_position.dtype, theta.dtype)).bits // 8
    table_bytes = obj_position.shape[0] * problem.num_candidates * entry
    if problem.omega_mode == "types" and table_bytes * theta.num_types <= TABLE_BUDGET_BYTES:
        type_tables = log_psi_table(obj_position, obj_yaw, problem.reference,
                                    problem.human_yaw, theta,
                                    density=problem.affordance_density
                                    ).permute(2, 0, 1).contiguous()
        return None, type_tables
    if 2 * table_bytes <= TABLE_BUDGET_BYTES:
        return normalised(problem, log_psi_table(
            obj_position, obj_yaw, problem.reference, problem.human_yaw, theta, types=omega,
            density=problem.affordance_density)), None
    return None, None


def normalised(problem: GibbsProblem, rows: Tensor, objects: Tensor | None = None,
               candidates: Tensor | None = None) -> Tensor:
    """``rows`` (log psi of ``objects`` at ``candidates``, default all N and all C) minus
    the problem's ``log_normaliser`` at those entries; ``rows`` itself without one."""
    log_z = problem.log_normaliser
    if log_z is None:
        return rows
    if objects is not None:
        log_z = log_z[objects]
    if candidates is not None:
        log_z = log_z[:, candidates]
    return rows - log_z.to(rows)


def has_no_table(state: GibbsState) -> bool:
    """Whether the state keeps no table (beyond :data:`TABLE_BUDGET_BYTES`)."""
    return state.log_psi is None and state.type_tables is None


def recomputed_rows(state: GibbsState, objects: Tensor, candidates: Tensor) -> Tensor:
    """``(n, Q)``: log psi of ``objects`` ``(n,)`` under their types at ``candidates`` ``(Q,)``,
    from the geometry (:func:`~ilcrf_pyro.affordances.log_psi_table`)."""
    problem = state.problem
    return normalised(problem, log_psi_table(
        state.obj_position[objects], state.obj_yaw[objects], problem.reference[candidates],
        problem.human_yaw[candidates], state.theta, types=state.omega[objects],
        density=problem.affordance_density), objects, candidates)


def object_table(state: GibbsState) -> Tensor:
    """log psi_{omega_i}(x_i, c) of every object under its own type, ``(N, C)``.

    A view of the stored table, or (type tables, no table) a new ``(N, C)`` tensor.
    """
    if state.log_psi is not None:
        return state.log_psi
    if has_no_table(state):
        problem = state.problem
        return normalised(problem, log_psi_table(
            state.obj_position, state.obj_yaw, problem.reference, problem.human_yaw,
            state.theta, types=state.omega, density=problem.affordance_density))
    return _flat_type_tables(state).index_select(0, _type_rows(state))


def _flat_type_tables(state: GibbsState) -> Tensor:
    slots, n, width = state.type_tables.shape
    return state.type_tables.view(slots * n, width)


def _type_rows(state: GibbsState) -> Tensor:
    """Row of object i's table in the flattened ``(S N, C)`` type tables: omega_i N + i."""
    n = state.num_objects
    return state.omega * n + torch.arange(n, device=state.omega.device)


def table_columns(state: GibbsState, candidates: Tensor) -> Tensor:
    """``(N, Q)``: every object's log psi at the given candidate indices ``(Q,)``."""
    if state.log_psi is not None:
        return state.log_psi.index_select(1, candidates)
    if has_no_table(state):
        return recomputed_rows(state, torch.arange(state.num_objects,
                                                    device=candidates.device), candidates)
    return _flat_type_tables(state).index_select(1, candidates)[_type_rows(state)]


def object_entries(state: GibbsState, candidates: Tensor) -> Tensor:
    """``(N, T)``: log psi of object i under its type at ``candidates[i]`` (``(N, T)``)."""
    if state.log_psi is not None:
        return state.log_psi.gather(1, candidates)
    if not has_no_table(state):
        return _flat_type_tables(state)[_type_rows(state)[:, None], candidates]
    return torch.cat([recomputed_rows(state, candidates.new_tensor([i]), candidates[i])
                      for i in range(candidates.shape[0])])


def psi_at_humans(state: GibbsState) -> Tensor:
    """``(N,)``: log psi of each object at its own human h_{z_i}."""
    candidate = state.h[state.z]
    if state.log_psi is not None:
        return state.log_psi.gather(1, candidate[:, None]).squeeze(1)
    if has_no_table(state):
        values = affordance_log_density(human_features(state), state.theta,
                                        types=state.omega,
                                        density=state.problem.affordance_density)
        log_z = state.problem.log_normaliser
        return values if log_z is None else values - log_z.gather(
            1, candidate[:, None]).squeeze(1).to(values)
    return _flat_type_tables(state)[_type_rows(state), candidate]


def human_row_sums(state: GibbsState, human: Tensor, num_humans: int, start: int = 0,
                    stop: int | None = None, *, base: bool = True) -> Tensor:
    """``(K, W)``: sum of the table rows of each human's objects (``human`` ``(N,)`` in
    [0, K)) over the candidates ``start:stop`` (default all, W = C - start), plus log B_h
    of each candidate where B_h is not uniform (``problem.log_base``) and ``base``: the
    log of the h-update's unnormalised conditional, B_h(h) prod_{i: z_i = k} psi(x_i, h).

    One pass over the rows: ``index_add_`` over the table, or, from the type tables, a
    sparse (K, S N) selection matrix times the flattened tables, which reads only the N
    rows in use and allocates no (N, C) table; without a table, the ``(N, W)`` rows are
    recomputed first.
    """
    stop = state.problem.num_candidates if stop is None else stop
    sums = _row_sums(state, human, num_humans, start, stop)
    log_base = state.problem.log_base
    return sums if log_base is None or not base else sums + log_base[start:stop].to(sums)


def _row_sums(state: GibbsState, human: Tensor, num_humans: int, start: int,
              stop: int) -> Tensor:
    """:func:`human_row_sums` without the B_h term."""
    table = state.log_psi
    if has_no_table(state):
        table = recomputed_rows(state, torch.arange(state.num_objects, device=human.device),
                                 torch.arange(start, stop, device=human.device))
        start, stop = 0, stop - start
    if table is not None:
        return torch.zeros(num_humans, stop - start, dtype=table.dtype,
                           device=table.device).index_add_(0, human, table[:, start:stop])
    flat, rows = _flat_type_tables(state), _type_rows(state)
    if (start, stop) != (0, flat.shape[1]):
        flat = flat[:, start:stop].contiguous()
    order = torch.argsort(human * flat.shape[0] + rows)  # CSR: by row, columns ascending
    crow = torch.zeros(num_humans + 1, dtype=torch.long, device=human.device)
    crow[1:] = torch.cumsum(torch.bincount(human, minlength=num_humans), 0)
    with warnings.catch_warnings():  # "sparse CSR support is in beta": it is exact here
        warnings.simplefilter("ignore", UserWarning)
        selection = torch.sparse_csr_tensor(crow, rows[order],
                                            torch.ones_like(human, dtype=flat.dtype),
                                            size=(num_humans, flat.shape[0]))
        return selection @ flat


def human_sums_at(state: GibbsState, human: Tensor, columns: Tensor) -> Tensor:
    """``(K, T)``: the sums of :func:`human_row_sums` at a few entries only, row k at the
    candidates ``columns[k]`` (``columns`` ``(K, T)``; ``human`` ``(N,)`` in [0, K)), B_h
    included as there."""
    values = object_entries(state, columns[human])
    sums = torch.zeros(columns.shape, dtype=values.dtype,
                       device=values.device).index_add_(0, human, values)
    log_base = state.problem.log_base
    return sums if log_base is None else sums + log_base[columns].to(sums)


def sums_chunk(rows: int, width: int, entry: int) -> int | None:
    """Candidates per chunk of the h-update's sums, ``rows`` per chunk column (a multiple
    of :data:`SAMPLE_BLOCK`), or None when all ``(rows, width)`` fit
    :data:`SUMS_BUDGET_BYTES`. A chunk's temporaries (the recomputed rows, the sums and
    their float64 copy) are budgeted at eight ``(rows, chunk)`` entries."""
    if rows * width * entry <= SUMS_BUDGET_BYTES:
        return None
    columns = SUMS_BUDGET_BYTES // (8 * rows * entry)
    return max(SAMPLE_BLOCK, columns // SAMPLE_BLOCK * SAMPLE_BLOCK)


def sample_summed_rows(state: GibbsState, human: Tensor, num_humans: int,
                       generator: torch.Generator, chunk: int | None = None) -> Tensor:
    """One draw per row of the per-human sums ``(K, C)`` of :func:`human_row_sums`, exact,
    without materialising them: ``(K,)`` candidate indices.

    Two passes. The first walks the candidates in chunks of ``chunk`` columns (default
    :func:`sums_chunk`'s, or all C), sums the rows of each chunk per human and keeps
    the log mass of every block of :data:`SAMPLE_BLOCK` columns, ``(K, C / block)``
    (float64; 62.5 MB at K = 500, C = 1e6). A block is drawn per row by inverse CDF
    over the block masses, then a column in it from the row's ``block`` sums recomputed
    at those entries (:func:`human_sums_at`); P(block) P(column | block) is the softmax
    of the row. Rows without a finite entry get the last column, as
    :func:`~ilcrf_pyro.inference.sampling.sample_rows` does.
    Memory: O(K chunk + K C / block); cost: one pass over the rows plus ``K block``
    entries.

    Args:
        human: ``(N,)`` the row in [0, K) of each object; num_humans: K.
    """
    width = state.problem.num_candidates
    device = human.device
    if chunk is None:
        entry = torch.finfo(state.theta.dtype).bits // 8
        chunk = sums_chunk(max(num_humans, state.num_objects), width, entry) or width
    block = SAMPLE_BLOCK
    chunk = max(block, chunk // block * block)
    masses = []
    for start in range(0, width, chunk):
        part = human_row_sums(state, human, num_humans, start, min(start + chunk, width))
        full = part.shape[1] // block * block
        pieces = [part[:, :full].reshape(num_humans, -1, block)]
        if full < part.shape[1]:
            pieces.append(part[:, None, full:])
        for piece in pieces:
            masses.append(torch.logsumexp(piece.to(torch.float64), -1))
    log_mass = torch.cat(masses, 1)  # (K, blocks)
    top = log_mass.amax(1, keepdim=True)
    usable = torch.isfinite(top).squeeze(1)
    cdf = torch.cumsum(torch.exp(log_mass - torch.where(torch.isfinite(top), top, 0.0)), 1)
    uniforms = torch.rand(2, num_humans, 1, generator=generator, device=device,
                          dtype=torch.float64)
    chosen = torch.searchsorted(cdf, uniforms[0] * cdf[:, -1:], right=True).clamp_(
        max=cdf.shape[1] - 1)  # (K, 1)
    columns = chosen * block + torch.arange(block, device=device)  # (K, block)
    inside = columns < width
    values = human_sums_at(state, human, columns.clamp(max=width - 1)).to(torch.float64)
    values = values.masked_fill(~inside, -math.inf)
    weights = torch.exp(values - values.amax(1, keepdim=True))
    within = torch.cumsum(weights, 1)
    pick = torch.searchsorted(within, uniforms[1] * within[:, -1:], right=True).clamp_(
        max=block - 1)
    result = columns.gather(1, pick).squeeze(1)
    return torch.where(usable, result, torch.full_like(result, width - 1))


def moved_rows(state: GibbsState, movable: Tensor, position: Tensor, yaw: Tensor):
    """The tables with the rows of ``movable`` recomputed at their new placements."""
    problem = state.problem
    table, type_tables = state.log_psi, state.type_tables
    if has_no_table(state):
        return None, None
    if type_tables is None:
        return table.index_copy(0, movable, normalised(problem, log_psi_table(
            position[movable], yaw[movable], problem.reference, problem.human_yaw,
            state.theta, types=state.omega[movable], density=problem.affordance_density),
            movable)), None
    type_tables = type_tables.clone()
    type_tables[:, movable] = log_psi_table(position[movable], yaw[movable], problem.reference,
                                            problem.human_yaw, state.theta,
                                            density=problem.affordance_density
                                            ).permute(2, 0, 1)
    return table, type_tables


__all__ = ["SUMS_BUDGET_BYTES", "TABLE_BUDGET_BYTES", "build_tables", "has_no_table",
           "human_row_sums", "human_sums_at", "moved_rows", "normalised", "object_entries",
           "object_table", "psi_at_humans", "recomputed_rows", "sample_summed_rows",
           "sums_chunk", "table_columns"]
