"""Object-object potentials psi_oo over the co-occurrence edges E_Y (arrangement).

The notes (Algorithm 2): psi_oo is a multivariate Gaussian of the relative location
and orientation between two object types, learned from training scenes; E_Y joins
types that co-occur in training scenes. Choices:

* Relative pose of an object b with respect to an object a, 5 numbers:
  ``(dx, dy)`` = b's centre minus a's in a's frame (x along a's yaw, y to its left),
  ``dz`` = the height difference, and ``(cos, sin)`` of ``yaw_b - yaw_a`` (smooth at
  +-pi, unlike the wrapped angle).
* E_Y: unordered category pairs {a, b} (a == b allowed: two or more instances) that
  co-occur in at least ``min_cooccurrence`` training scenes. A pair is stored once,
  as ``(a, b)`` with ``a <= b``: its Gaussian is of b relative to a.
* Samples: in every training scene, each instance of a is paired with its nearest
  (horizontal distance) instance of b, other than itself. For a == b the potential
  is symmetrised, the mean of the log densities of both directions, so that it does
  not depend on which instance comes first.
* Fit: sample mean and maximum-likelihood covariance plus ``ridge`` times the
  identity (default 1e-3: at least ~3 cm standard deviation on the location
  coordinates), so the covariance is positive definite even for a rigid relation.
  Pairs with fewer than ``min_samples`` samples are dropped from E_Y.
* In a scene, every pair of instances (i, j) whose categories form an edge contributes
  ``w_ij log psi_oo`` (Eq. 1) with the edge weight w_ij = (1/n_i + 1/n_j) / 2, n_i the
  number of object i's partners: each object's context counts as one averaged
  Gaussian, however many instances of its partner types the room holds. With plain
  weights (w = 1) a kitchen with twenty partners multiplies twenty Gaussians, each
  fitted to the *nearest* pair only, and the product pins an object to the centroid
  of all of them; on AI2-THOR rooms that made CRF and ILCRF worse than one Gaussian
  from one reference (the Obj baseline). The weights depend on the categories only,
  so the potential stays pairwise and the hooks below agree.

:meth:`ObjectContext.object_potentials_fn` (the Pyro model's ``object_potentials``
hook) and :meth:`ObjectContext.pair_log_potential_fn` (``update_y``'s closure) are
built from the same :meth:`ObjectContext.log_potential`, so they score the same thing.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence

import torch
from torch import Tensor
from torch.distributions import MultivariateNormal

from ilcrf_pyro.inference.problem import PairLogPotential
from ilcrf_pyro.model import ObjectPotentials
from ilcrf_pyro.scene import Scene

#: Names of the relative-pose coordinates the Gaussians are over.
FEATURES = ("dx", "dy", "dz", "cos_dyaw", "sin_dyaw")


def relative_pose(pos_a: Tensor, yaw_a: Tensor, pos_b: Tensor, yaw_b: Tensor) -> Tensor:
    """Pose of b relative to a (module docstring): ``(..., 3)``, ``(...)`` in, ``(..., 5)`` out.

    Inputs broadcast against each other.
    """
    delta = pos_b - pos_a
    c, s = torch.cos(yaw_a), torch.sin(yaw_a)
    dx = c * delta[..., 0] + s * delta[..., 1]
    dy = -s * delta[..., 0] + c * delta[..., 1]
    dyaw = yaw_b - yaw_a
    return torch.stack([dx, dy, delta[..., 2], torch.cos(dyaw), torch.sin(dyaw)], -1)


class ObjectContext:
    """psi_oo Gaussians of relative pose over the edges E_Y, learned from scenes.

    Args:
        min_cooccurrence: scenes in which both categories must appear for an edge.
        min_samples: nearest-instance samples a pair needs to be kept.
        ridge: added to the covariance diagonal (module docstring).

    Learned attributes:
        cooccurrence_: ``{(a, b): number of training scenes with both}`` (a <= b).
        pairs_: sorted edges ``(a, b)`` of E_Y.
        num_samples_: ``{(a, b): samples}``; mean_ ``{(a, b): (5,)}``;
        covariance_ ``{(a, b): (5, 5)}`` (float64 tensors, ridge included);
        distributions_: ``{(a, b): MultivariateNormal}``.
    """

    def __init__(self, min_cooccurrence: int = 2, min_samples: int = 3, ridge: float = 1e-3):
        self.min_cooccurrence = min_cooccurrence
        self.min_samples = min_samples
        self.ridge = ridge

    def fit(self, train_scenes: Iterable[Scene]) -> ObjectContext:
        """Find E_Y and fit a Gaussian per edge from ``train_scenes``; return self."""
        cooccurrence: Counter = Counter()
        samples: dict[tuple[str, str], list[Tensor]] = {}
        for scene in train_scenes:
            groups = _groups(scene)
            cats = sorted(groups)
            for k, a in enumerate(cats):
                for b in cats[k:]:
                    if a == b and len(groups[a][1]) < 2:
                        continue
                    cooccurrence[a, b] += 1
                    samples.setdefault((a, b), []).append(_nearest_pairs(groups[a], groups[b],
                                                                         same=a == b))
        self.cooccurrence_ = dict(sorted(cooccurrence.items()))
        self.num_samples_, self.mean_, self.covariance_, self.distributions_ = {}, {}, {}, {}
        for pair, count in self.cooccurrence_.items():
            data = torch.cat(samples[pair])
            if count < self.min_cooccurrence or len(data) < self.min_samples:
                continue
            mean = data.mean(0)
            centred = data - mean
            cov = centred.T @ centred / len(data) + self.ridge * torch.eye(len(FEATURES),
                                                                           dtype=data.dtype)
            self._add_edge(pair, len(data), mean, cov)
        self.pairs_ = sorted(self.distributions_)
        return self

    def _add_edge(self, pair: tuple[str, str], num_samples: int, mean: Tensor,
                  cov: Tensor) -> None:
        self.num_samples_[pair], self.mean_[pair], self.covariance_[pair] = (
            num_samples, mean, cov)
        self.distributions_[pair] = MultivariateNormal(mean, covariance_matrix=cov)

    def to_dict(self) -> dict:
        """The fitted model as plain tensors and lists (loadable with ``weights_only``)."""
        return {"min_cooccurrence": self.min_cooccurrence, "min_samples": self.min_samples,
                "ridge": self.ridge,
                "cooccurrence": [[a, b, n] for (a, b), n in self.cooccurrence_.items()],
                "edges": [[a, b, self.num_samples_[a, b], self.mean_[a, b],
                           self.covariance_[a, b]] for a, b in self.pairs_]}

    @classmethod
    def from_dict(cls, data: dict) -> ObjectContext:
        """The model that :meth:`to_dict` described."""
        model = cls(data["min_cooccurrence"], data["min_samples"], data["ridge"])
        model.cooccurrence_ = {(a, b): n for a, b, n in data["cooccurrence"]}
        model.num_samples_, model.mean_, model.covariance_, model.distributions_ = {}, {}, {}, {}
        for a, b, num_samples, mean, cov in data["edges"]:
            model._add_edge((a, b), num_samples, mean, cov)
        model.pairs_ = sorted(model.distributions_)
        return model

    def has_edge(self, cat_a: str, cat_b: str) -> bool:
        """Whether {cat_a, cat_b} is an edge of E_Y."""
        return _key(cat_a, cat_b) in self.distributions_

    def log_potential(self, cat_a: str, pos_a: Tensor, yaw_a: Tensor, cat_b: str,
                      pos_b: Tensor, yaw_b: Tensor) -> Tensor:
        """log psi_oo of objects of ``cat_a`` and ``cat_b``, batched.

        Positions ``(..., 3)`` and yaws ``(...)`` broadcast; returns ``(...)`` in the
        dtype of ``pos_a``. Symmetric: swapping (a, pos_a, yaw_a) and (b, ...) gives
        the same value. ``ValueError`` if the pair is not an edge.
        """
        key = _key(cat_a, cat_b)
        if key not in self.distributions_:
            raise ValueError(f"({cat_a!r}, {cat_b!r}) is not an edge of E_Y; edges: "
                             f"{self.pairs_}")
        dist, like = self.distributions_[key], torch.as_tensor(pos_a)
        if key != (cat_a, cat_b):
            pos_a, yaw_a, pos_b, yaw_b = pos_b, yaw_b, pos_a, yaw_a
        forward = dist.log_prob(relative_pose(*_f64(pos_a, yaw_a, pos_b, yaw_b)))
        if cat_a == cat_b:
            backward = dist.log_prob(relative_pose(*_f64(pos_b, yaw_b, pos_a, yaw_a)))
            forward = 0.5 * (forward + backward)
        return forward.to(like)

    def variance(self, cat_a: str, cat_b: str) -> float:
        """Spread of the edge's location: trace of the (dx, dy, dz) covariance block (m^2).

        The "Obj" baseline places an object from the reference with the smallest value.
        ``ValueError`` if the pair is not an edge.
        """
        key = _key(cat_a, cat_b)
        if key not in self.covariance_:
            raise ValueError(f"({cat_a!r}, {cat_b!r}) is not an edge of E_Y")
        return float(self.covariance_[key][:3, :3].trace())

    def edge_weights(self, categories: Sequence[str]) -> Tensor:
        """``(N, N)`` float64 edge weights w_ij (module docstring); 0 off E_Y and on the
        diagonal."""
        categories = list(categories)
        n = len(categories)
        edge = torch.tensor([[i != j and self.has_edge(a, b) for j, b in enumerate(categories)]
                             for i, a in enumerate(categories)], dtype=torch.bool).reshape(n, n)
        inverse = 1.0 / edge.sum(1).clamp(min=1).to(torch.float64)
        return torch.where(edge, 0.5 * (inverse[:, None] + inverse[None, :]), 0.0)

    def pair_log_potential_fn(self, categories: Sequence[str]) -> PairLogPotential:
        """``update_y``'s psi_oo closure for a scene whose objects have ``categories`` (N,).

        ``(i, positions (P, 3), yaws (P,), obj_position (N, 3), obj_yaw (N,)) -> (P,)``:
        sum over the other objects j with {c_i, c_j} in E_Y of w_ij log psi_oo(y, y_j).
        The same number as :meth:`log_potential` (the tests compare them through the
        Pyro model's hook), computed in one batch over all of i's partner terms: each
        term's Gaussian is kept as mean, whitening matrix and log normaliser, so a call
        is a few ``(P, J, 5)`` tensor operations instead of one distribution per partner
        category (the hot loop of an empty-room arrangement).
        """
        categories = list(categories)
        weight = self.edge_weights(categories)
        terms = [self._terms(categories, i, weight) for i in range(len(categories))]

        def pair_log_potential(i: int, positions: Tensor, yaws: Tensor, obj_position: Tensor,
                               obj_yaw: Tensor) -> Tensor:
            total = positions.new_zeros(positions.shape[0])
            for as_reference, (j, mean, whiten, log_norm, w) in terms[i].items():
                if j.numel() == 0:
                    continue
                p, q = (positions[None], yaws[None]), (obj_position[j][:, None],
                                                       obj_yaw[j][:, None])
                pose = relative_pose(*p, *q) if as_reference else relative_pose(*q, *p)
                # (J, P, 5), whitened by one batched matmul; the Gaussians' tensors are
                # moved to the dtype and device of the poses
                white = torch.bmm(pose - mean.to(pose)[:, None], whiten.to(pose))
                quad = (white * white).sum(-1)  # (J, P)
                total = total + (w.to(pose) @ (log_norm.to(pose)[:, None] - 0.5 * quad))
            return total

        return pair_log_potential

    def _terms(self, categories: list[str], i: int, weight: Tensor) -> dict[bool, tuple]:
        """Object i's psi_oo terms, split by whether i is the edge's reference a (the
        Gaussian is of b relative to a): partner indices ``(J,)``, means ``(J, 5)``,
        whitening matrices ``(J, 5, 5)``, log normalisers ``(J,)`` and weights ``(J,)``.
        A same-category pair gives a term in each direction at half weight (the
        symmetrised potential)."""
        out: dict[bool, list] = {True: [], False: []}
        for j, cat in enumerate(categories):
            if j == i or not self.has_edge(categories[i], cat):
                continue
            key = _key(categories[i], cat)
            w = float(weight[i, j])
            if categories[i] == cat:
                out[True].append((j, key, 0.5 * w))
                out[False].append((j, key, 0.5 * w))
            else:
                out[key[0] == categories[i]].append((j, key, w))
        return {side: self._stack(rows) for side, rows in out.items()}

    def _stack(self, rows: list) -> tuple:
        if not rows:
            return (torch.zeros(0, dtype=torch.long),) + (None,) * 4
        gaussians = [self._whitened(key) for _, key, _ in rows]
        return (torch.tensor([j for j, _, _ in rows]), *(torch.stack(parts) for parts in
                                                       zip(*gaussians, strict=True)),
                torch.tensor([w for _, _, w in rows], dtype=torch.float64))

    def _whitened(self, key: tuple[str, str]) -> tuple[Tensor, Tensor, Tensor]:
        """Edge ``key``'s mean ``(5,)``, whitening matrix inv(L)^T ``(5, 5)`` (L the
        Cholesky factor of its covariance) and log normaliser, computed once per edge."""
        cache = self.__dict__.setdefault("_whitened_cache", {})
        if key not in cache:
            dist = self.distributions_[key]
            cache[key] = (dist.loc, torch.linalg.inv(dist.scale_tril).T,
                          -dist.scale_tril.diagonal().log().sum()
                          - 0.5 * len(FEATURES) * math.log(2 * math.pi))
        return cache[key]

    def object_potentials_fn(self, categories: Sequence[str]) -> ObjectPotentials:
        """The Pyro model's ``object_potentials`` hook for objects of ``categories`` (N,).

        ``(obj_position (N, 3), obj_yaw (N,)) -> (N, N)``, symmetric, zero diagonal, entry
        (i, j) = w_ij log psi_oo(y_i, y_j) for edges of E_Y, 0 otherwise.
        """
        categories = list(categories)
        index = {c: torch.tensor([k for k, d in enumerate(categories) if d == c])
                 for c in set(categories)}
        edges = [(a, b) for a, b in self.pairs_ if a in index and b in index]
        weight = self.edge_weights(categories)

        def object_potentials(obj_position: Tensor, obj_yaw: Tensor) -> Tensor:
            n = obj_position.shape[0]
            out = obj_position.new_zeros(n, n)
            for a, b in edges:
                ia, ib = index[a], index[b]
                block = self.log_potential(a, obj_position[ia][:, None], obj_yaw[ia][:, None],
                                           b, obj_position[ib][None], obj_yaw[ib][None])
                out[ia[:, None], ib[None]] = block
                out[ib[:, None], ia[None]] = block.T
            return (out * weight.to(out)).fill_diagonal_(0.0)

        return object_potentials


# ------------------------------------------------------------------------------ helpers
def _key(cat_a: str, cat_b: str) -> tuple[str, str]:
    return (cat_a, cat_b) if cat_a <= cat_b else (cat_b, cat_a)


def _f64(*tensors) -> list[Tensor]:
    """The tensors as CPU float64, where the fitted Gaussians are (autograd flows through
    the move)."""
    return [torch.as_tensor(t).to("cpu", torch.float64) for t in tensors]


def _groups(scene: Scene) -> dict[str, tuple[Tensor, Tensor]]:
    """``{category: (positions (n, 3), yaws (n,))}`` of the scene's small objects."""
    out: dict[str, tuple[list, list]] = {}
    for obj in scene.objects:
        pos, yaw = out.setdefault(obj.category, ([], []))
        pos.append(obj.position)
        yaw.append(obj.yaw)
    return {c: (torch.tensor(p, dtype=torch.float64), torch.tensor(y, dtype=torch.float64))
            for c, (p, y) in out.items()}


def _nearest_pairs(group_a: tuple[Tensor, Tensor], group_b: tuple[Tensor, Tensor],
                   same: bool) -> Tensor:
    """Relative pose ``(n_a, 5)`` of each a instance's nearest b instance (not itself)."""
    (pos_a, yaw_a), (pos_b, yaw_b) = group_a, group_b
    gap = torch.cdist(pos_a[:, :2], pos_b[:, :2])
    if same:
        gap.fill_diagonal_(float("inf"))
    j = gap.argmin(1)
    return relative_pose(pos_a, yaw_a, pos_b[j], yaw_b[j])


__all__ = ["FEATURES", "ObjectContext", "relative_pose"]
