"""Exact categorical samplers of the kernels: rows of a table, and the sequential passes.

* :func:`sample_rows`: one exact draw per row of a ``(K, C)`` table of log weights, by
  rejection under a block-maximum envelope (no ``exp`` over the table); small tables by
  inverse CDF.
* :func:`crp_pass`: one pass of Neal's (2000) Algorithm 8 over items (objects) for a CRP
  over slots (humans, or types); :func:`alg8_log_weights` the weights of one item.
* :func:`dirichlet_pass`: one sequential pass of the collapsed Dirichlet-categorical over
  fixed slots.
* :func:`categorical`: a draw from a few log weights with a given uniform, the step of
  both passes.

The passes are sequential by nature (item i sees items 1..i-1 where they went), so each
step is plain Python on short lists: numpy's per-call overhead would dominate. Every
draw takes its randomness from a given uniform or ``torch.Generator``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

#: Columns per block of the samplers' envelopes and block masses (:func:`sample_rows`).
SAMPLE_BLOCK = 64

#: ``(classes (N,), A (M, M))``: each item's class and the symmetric affinity of the
#: pairwise sharing factor (:mod:`ilcrf_pyro.sharing`), for the sequential passes.
Affinity = tuple[np.ndarray, np.ndarray]


def sample_rows(logits: Tensor, generator: torch.Generator) -> Tensor:
    """One categorical draw per row of ``logits`` ``(K, C)``, exact. Returns ``(K,)``.

    Rejection sampling under a block-maximum envelope, so that no ``exp`` (nor any
    write) over the (K, C) entries is needed: the C columns are cut into blocks of
    64 columns and each row reads its block maxima M_b once. A proposal
    picks a block with probability proportional to ``exp(M_b)`` (a float64 inverse CDF
    over the blocks) and a uniform column c in it; it is accepted with probability
    ``exp(logit_c - M_b)`` <= 1. The accepted column is an exact draw from
    softmax(logits) (the envelope dominates every weight), and since the block sum of the
    weights is at least ``exp(M_b)``, a proposal is accepted with probability at least
    1 / block: proposals are drawn in batches of ``4 * block`` per row, so a row needs
    another batch with probability below e^-4. Rows without a finite maximum get the last
    column (as the inverse-CDF code does). ``logits`` is not modified.

    Small inputs (at most 2^16 entries), where a pass over the entries costs less than the
    rejection loop's fixed overhead, use a plain inverse CDF: ``exp`` of the shifted
    logits, a float64 cumulative sum and one uniform per row.
    """
    rows, width = logits.shape
    device = logits.device
    if rows * width <= 1 << 16:
        weights = torch.exp(logits - logits.amax(1, keepdim=True))
        cdf = torch.cumsum(weights, 1, dtype=torch.float64)
        target = torch.rand(rows, 1, generator=generator, device=device,
                            dtype=torch.float64) * cdf[:, -1:]
        return torch.searchsorted(cdf, target, right=True).squeeze(1).clamp_(max=width - 1)
    block = min(SAMPLE_BLOCK, width)
    full, tail = divmod(width, block)
    maxima = logits[:, :full * block].reshape(rows, full, block).amax(-1)
    if tail:
        maxima = torch.cat([maxima, logits[:, full * block:].amax(-1, keepdim=True)], 1)
    maxima = maxima.to(torch.float64)
    top = maxima.amax(1, keepdim=True)
    result = torch.full((rows,), width - 1, dtype=torch.long, device=device)
    usable = torch.isfinite(top).squeeze(1)
    cdf = torch.cumsum(torch.exp(maxima - top), 1)
    pending = torch.nonzero(usable).squeeze(1)
    trials = 4 * block
    while pending.numel():
        uniforms = torch.rand(3, pending.shape[0], trials, generator=generator, device=device,
                              dtype=torch.float64)
        row_cdf = cdf[pending]
        chosen = torch.searchsorted(row_cdf, uniforms[0] * row_cdf[:, -1:], right=True)
        chosen = chosen.clamp_(max=row_cdf.shape[1] - 1)
        column = chosen * block + (uniforms[1] * block).long().clamp_(max=block - 1)
        inside = column < width
        value = logits[pending[:, None], column.clamp(max=width - 1)].to(torch.float64)
        bound = maxima[pending].gather(1, chosen)
        accept = inside & (uniforms[2] < torch.exp(value - bound))
        done = accept.any(1)
        first = accept.to(torch.uint8).argmax(1)
        result[pending[done]] = column[done, first[done]]
        pending = pending[~done]
    return result


def categorical(log_w, uniform: float) -> int:
    """Index drawn from softmax(log_w) by inverse CDF with the given uniform.

    ``log_w`` is a sequence (list or 1-d array) of a few log weights; the cumulative sum
    is sequential in float64, as ``np.cumsum``.
    """
    if isinstance(log_w, np.ndarray):
        log_w = log_w.tolist()
    top = max(log_w)
    weights = [math.exp(value - top) for value in log_w]
    cumulative = 0.0
    cdf = []
    for weight in weights:
        cumulative += weight
        cdf.append(cumulative)
    target = uniform * cumulative
    for index, bound in enumerate(cdf):
        if bound > target:
            return index
    return len(log_w) - 1


def crp_pass(labels: np.ndarray, counts: np.ndarray, columns: np.ndarray,
              column_of_slot: np.ndarray, aux_columns: np.ndarray, log_aux_weight: float,
              uniforms: np.ndarray, fetch: Callable[[int], np.ndarray] | None = None,
              affinity: Affinity | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Algorithm 8 pass over items (objects) for a CRP over slots.

    Args:
        labels: ``(N,)`` slot of each item (modified copy returned).
        counts: ``(S,)`` items per slot.
        columns: ``(N, Q)`` log psi of item i under the value held in column q.
        column_of_slot: ``(S,)`` the column holding each slot's current value.
        aux_columns: ``(N, m)`` the columns of item i's fresh auxiliary values.
        log_aux_weight: ``log(alpha / m)``.
        uniforms: ``(N,)`` one uniform per item for its categorical draw.
        fetch: optional ``q -> (N,)`` column q of ``columns``: then ``columns`` need only
            hold the columns of the occupied slots and each item's own auxiliaries, and
            an auxiliary's column is fetched (written into ``columns``) when an item takes
            it as a new slot's value.
        affinity: optional ``(classes, A)``: the pairwise sharing factor
            (:mod:`ilcrf_pyro.sharing`): an occupied slot's log weight gains
            sum over its other items j of A[classes[i], classes[j]].

    Returns:
        ``(labels, column_of_slot, counts)`` after the pass.

    The per-item step is plain Python on short lists (the options are the K occupied
    slots and m auxiliaries, a few dozen at most): numpy's per-call overhead would
    dominate. The occupied slots are kept as an ascending list, so the options come in
    the same order as ``np.flatnonzero(counts)``.
    """
    labels, counts = labels.tolist(), counts.tolist()
    column_of_slot, aux_columns = column_of_slot.tolist(), aux_columns.tolist()
    uniforms = uniforms.tolist()
    occupied = [slot for slot, count in enumerate(counts) if count]
    fetched = {column_of_slot[slot] for slot in occupied}
    shared = _SlotClasses(labels, len(counts), affinity)
    for i, row in enumerate(columns):
        old = labels[i]
        counts[old] -= 1
        shared.remove(i, old)
        aux = aux_columns[i]
        if counts[old] == 0:  # Neal: a singleton's own value is the first auxiliary
            aux = [column_of_slot[old], *aux[1:]]
            occupied.remove(old)
        k = len(occupied)
        log_w = shared.add(i, occupied, alg8_log_weights(occupied, counts, row,
                                                         column_of_slot, aux, log_aux_weight))
        choice = categorical(log_w, uniforms[i])
        if choice < k:
            new = occupied[choice]
        else:
            new = old if counts[old] == 0 else counts.index(0)
            column_of_slot[new] = aux[choice - k]
            if fetch is not None and aux[choice - k] not in fetched:
                fetched.add(aux[choice - k])
                columns[:, aux[choice - k]] = fetch(aux[choice - k])
            position = 0  # the new slot is unoccupied: insert it in order
            while position < k and occupied[position] < new:
                position += 1
            occupied.insert(position, new)
        labels[i] = new
        counts[new] += 1
        shared.insert(i, new)
    return (np.asarray(labels, dtype=np.int64), np.asarray(column_of_slot, dtype=np.int64),
            np.asarray(counts, dtype=np.int64))


def alg8_log_weights(occupied: list[int], counts: list[int], row: np.ndarray,
                     column_of_slot: list[int], aux: list[int],
                     log_aux_weight: float) -> list[float]:
    """Algorithm 8 log weights of one item (Eq. 13 / 15), the item already removed.

    Args:
        occupied: the occupied slots, ascending; counts: n_{-i,k} per slot;
        row: ``(Q,)`` log psi of the item under the value in each column;
        column_of_slot: the column of each slot's value; aux: the m auxiliary columns.

    Returns:
        ``K + m`` log weights: ``log n_{-i,k} + log psi`` for the occupied slots in order,
        then ``log(alpha / m) + log psi`` for each auxiliary.
    """
    options = row[[column_of_slot[slot] for slot in occupied] + aux].tolist()
    k = len(occupied)
    return ([math.log(counts[slot]) + value for slot, value in zip(occupied, options[:k],
                                                                    strict=True)]
            + [log_aux_weight + value for value in options[k:]])


def dirichlet_pass(labels: np.ndarray, counts: np.ndarray, log_psi: np.ndarray,
                    concentration: np.ndarray, uniforms: np.ndarray,
                    affinity: Affinity | None = None) -> tuple[np.ndarray, ...]:
    """Sequential Dirichlet-categorical Gibbs over fixed types: weights (n_{-i,m} + a_m) psi_m,
    times the sharing factor's term where ``affinity`` is given (as in :func:`crp_pass`).

    Like :func:`crp_pass`, each step is scalar Python on short lists (M types).
    """
    labels, counts, uniforms = labels.tolist(), counts.tolist(), uniforms.tolist()
    concentration, rows = concentration.tolist(), log_psi.tolist()
    shared = _SlotClasses(labels, len(counts), affinity)
    every = list(range(len(counts)))
    for i, row in enumerate(rows):
        counts[labels[i]] -= 1
        shared.remove(i, labels[i])
        log_w = shared.add(i, every, [math.log(n + a) + value for n, a, value in
                                      zip(counts, concentration, row, strict=True)])
        labels[i] = categorical(log_w, uniforms[i])
        counts[labels[i]] += 1
        shared.insert(i, labels[i])
    return np.asarray(labels, dtype=np.int64), np.asarray(counts, dtype=np.int64)


class _SlotClasses:
    """The sharing factor's running sums for a sequential pass: row k holds
    sum_{j in slot k} A[classes[j]], so item i's term for slot k is one read, and moving an
    item changes one row. With no affinity every method is a no-op."""

    def __init__(self, labels: list[int], num_slots: int, affinity: Affinity | None) -> None:
        self.affinity = affinity
        if affinity is None:
            return
        classes, matrix = affinity
        self.classes = classes.tolist()
        self.rows = matrix[self.classes]  # (N, M): A[classes[i]]
        self.sums = np.zeros((num_slots, matrix.shape[0]))
        np.add.at(self.sums, labels, self.rows)

    def remove(self, i: int, slot: int) -> None:
        if self.affinity is not None:
            self.sums[slot] -= self.rows[i]

    def insert(self, i: int, slot: int) -> None:
        if self.affinity is not None:
            self.sums[slot] += self.rows[i]

    def add(self, i: int, slots: list[int], log_w: list[float]) -> list[float]:
        """``log_w`` with item i's term added to its first ``len(slots)`` entries."""
        if self.affinity is None or not slots:
            return log_w
        terms = self.sums[slots, self.classes[i]].tolist()
        return [w + t for w, t in zip(log_w, terms, strict=False)] + log_w[len(slots):]


def random_valid(valid: Tensor, generator: torch.Generator) -> Tensor:
    """A uniform random valid column per row of ``valid`` ``(N, P)`` (0 for empty rows)."""
    logits = torch.where(valid, 0.0, -math.inf)
    logits[~valid.any(1)] = 0.0
    return sample_rows(logits, generator)


__all__ = ["SAMPLE_BLOCK", "alg8_log_weights", "categorical", "crp_pass", "dirichlet_pass",
           "random_valid", "sample_rows"]
