"""Class-aware sharing of humans: which classes' objects tend to have one user.

The ILCRF's Dirichlet process seats objects at humans blind to their classes (Eq. 8-10):
under it a utensil whose learned offset fits a cook at the counter and a diner at the
table alike joins whichever of the two already has more objects. In the rooms, classes
share users in patterns (a remote with a cushion and a tv, a utensil with a pan, hardly
ever a book with a tv). This module adds that to the prior on z, as an option
(``[learning] sharing``, off by default):

    p(z | classes) ∝ CRP_alpha(z) * exp( sum_{i < j, z_i = z_j} A[c_i, c_j] )

a pairwise factor over the objects that share a human, with a symmetric ``(M, M)``
affinity A over the learned classes (M). It changes only how objects are seated at
humans: the conditional of z_i gains, for an existing human k, the term
sum_{j != i, z_j = k} A[c_i, c_j] (:func:`slot_affinity`), and a new human gains nothing;
the Gibbs kernels, the Pyro model (:func:`~ilcrf_pyro.model.ilcrf_model`'s ``sharing``
factor, :func:`sharing_log_factor`) and the chain's log joint include it alike.

A is estimated from the training rooms' chains (:func:`sharing_affinity`): for each pair
of classes (a, b), s_ab of the t_ab ordered pairs of distinct objects of a room with
those classes share a human; with the overall rate r = sum s / sum t,

    A[a, b] = strength * ( log((s_ab + beta r) / (t_ab + beta)) - log r ),

the log lift of the pair's sharing rate over the overall one, shrunk towards 0 (no
preference) by ``beta`` = :data:`SHARING_PSEUDO_PAIRS` pseudo-pairs at the overall rate.
It is a moment estimate read off the sampled assignments, not the maximum-likelihood fit
of the pairwise prior; ``strength`` scales it (0: the plain DP). The learning loop
(:func:`~ilcrf_pyro.learning.fit_affordances`) re-estimates A from the chains after
every iteration and seats the next iteration's objects with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

#: beta, the pseudo-pairs at the overall sharing rate that shrink each A[a, b] towards 0.
SHARING_PSEUDO_PAIRS = 5.0


def sharing_log_factor(z: Tensor, omega: Tensor, affinity: Tensor) -> Tensor:
    """The pairwise factor's log, sum over pairs i < j with z_i = z_j of A[c_i, c_j].

    Args:
        z: ``(N,)`` long, the human of each object (any slot labels).
        omega: ``(N,)`` long, the class of each object, in ``[0, M)``.
        affinity: ``(M, M)`` symmetric A.

    Returns:
        Scalar in ``affinity``'s dtype.
    """
    same = (z[:, None] == z[None, :]).triu(1)
    return affinity[omega[:, None], omega[None, :]].masked_fill(~same, 0).sum()


def slot_affinity(affinity: Tensor, z: Tensor, omega: Tensor, i: int,
                  num_slots: int) -> Tensor:
    """``(num_slots,)``: for each human slot k, sum_{j != i, z_j = k} A[c_i, c_j], the term
    the pairwise factor adds to object i's weight of joining k (0 for an empty slot)."""
    others = torch.ones_like(z, dtype=torch.bool)
    others[i] = False
    row = affinity[omega[i]][omega[others]]
    return row.new_zeros(num_slots).index_add_(0, z[others], row)


def sharing_affinity(assignments: Sequence[Tensor], classes: Sequence[Tensor],
                     num_classes: int, strength: float,
                     pseudo_pairs: float = SHARING_PSEUDO_PAIRS) -> Tensor:
    """A from sampled assignments (module docstring).

    Args:
        assignments: per room, ``(N_s,)`` the human of each object.
        classes: per room, ``(N_s,)`` the class of each object, in ``[0, num_classes)``.
        num_classes: M.
        strength: the scale of A, >= 0.
        pseudo_pairs: beta, > 0.

    Returns:
        ``(M, M)`` float64 symmetric A on the CPU; all zeros where no two objects of any
        room share a human (nothing to learn from) or ``strength`` is 0.
    """
    cells = num_classes * num_classes
    shared = torch.zeros(cells, dtype=torch.float64)
    total = torch.zeros_like(shared)
    for z, omega in zip(assignments, classes, strict=True):
        z, omega = z.cpu(), omega.cpu()
        distinct = ~torch.eye(z.numel(), dtype=torch.bool)
        pair = omega[:, None] * num_classes + omega[None, :]
        same = (z[:, None] == z[None, :]) & distinct
        total += torch.bincount(pair[distinct], minlength=cells)
        shared += torch.bincount(pair[same], minlength=cells)
    shared, total = shared.view(num_classes, num_classes), total.view(num_classes, num_classes)
    if strength == 0 or float(shared.sum()) == 0:
        return torch.zeros_like(shared)
    rate = float(shared.sum() / total.sum())
    lift = torch.log((shared + pseudo_pairs * rate) / (total + pseudo_pairs)) - math.log(rate)
    return strength * lift


def check_affinity(affinity: Tensor, num_classes: int | None = None) -> Tensor:
    """``affinity`` if it is a finite, symmetric ``(M, M)`` float tensor (M =
    ``num_classes`` where given); else a ``ValueError`` naming ``sharing``."""
    if not isinstance(affinity, Tensor) or not affinity.is_floating_point():
        raise ValueError(f"sharing must be a floating torch.Tensor, got {type(affinity).__name__}")
    if num_classes is None:
        num_classes = affinity.shape[0] if affinity.ndim else 0
    if tuple(affinity.shape) != (num_classes, num_classes):
        raise ValueError(f"sharing must have shape ({num_classes}, {num_classes}) (one row and "
                         f"column per class), got {tuple(affinity.shape)}")
    if not bool(torch.isfinite(affinity).all()):
        raise ValueError("sharing must be finite (it holds NaN or inf)")
    if not torch.allclose(affinity, affinity.T):
        raise ValueError("sharing must be symmetric (A[a, b] = A[b, a])")
    return affinity


__all__ = ["SHARING_PSEUDO_PAIRS", "check_affinity", "sharing_affinity", "sharing_log_factor",
           "slot_affinity"]
