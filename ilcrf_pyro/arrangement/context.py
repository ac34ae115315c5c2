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
* Fit: the sample mean, and the covariance shrunk towards the pooled one,
  ``(S + n0 Sigma_pool) / (n + n0) + ridge I``: S the edge's scatter matrix about its
  mean, n its samples, Sigma_pool the covariance of every edge's samples about their own
  edge's mean, n0 = ``prior_strength`` pseudo-samples (the posterior mean under an
  inverse-Wishart prior worth n0 samples of Sigma_pool, degrees of freedom n0 + 6; 0:
  the maximum-likelihood covariance).
  Without it, an edge fitted on a handful of samples (E_Y keeps pairs from
  ``min_samples`` = 3) is a near-rigid Gaussian a few centimetres wide, which overrides
  every other term of the object's conditional. ``ridge`` (default 1e-3: ~3 cm) keeps
  the covariance positive definite even for a rigid relation. Pairs with fewer than
  ``min_samples`` samples are dropped from E_Y.
* Scoring (``form``): an object i's context is its partner categories B_i (the
  categories of the other objects of the scene joined to its own by E_Y).

  - ``"nearest"`` (the default): for each partner category b, the mixture over b's
    instances j of psi_oo(y_i, y_j), i.e. a soft "nearest instance", which is what the
    Gaussian was fitted to; the object's factor is the geometric mean over B_i,
    ``phi_i = (1/|B_i|) sum_b log((1/n_b) sum_{j in b} psi_oo(y_i, y_j))``, and log
    psi_oo of the scene is ``sum_i phi_i`` (a higher-order factor per object, no longer
    pairwise).
  - ``"pairwise"`` (Eq. 1 as written, an ablation): every pair of instances (i, j) whose
    categories form an edge contributes ``w_ij log psi_oo``, with the edge weight
    w_ij = (1/n_i + 1/n_j) / 2, n_i the number of object i's partners. The product of a
    partner type's instances pins an object to their centroid, not to one of them.

  - ``"reference"``: the ``"nearest"`` mixture of one partner category only, the one
    whose edge with i's has the smallest location variance (:meth:`ObjectContext.
    variance`; ties: the first name), ``phi_i = log((1/n_b*) sum_{j in b*} psi_oo(y_i,
    y_j))``: the Obj baseline's reference as a factor of the chain. The geometric mean
    of ``"nearest"`` gives a room's many loosely related partners (a kitchen's twenty)
    the weight of its one tight one; this form keeps the tight one alone.
  - ``"precision"``: between the two, the ``"nearest"`` mixtures weighted by the inverse
    of their edges' location variances, normalised over B_i,
    ``phi_i = sum_b (v_b^-1 / sum_c v_c^-1) log((1/n_b) sum_{j in b} psi_oo(y_i, y_j))``:
    every partner counts, each as much as its edge is tight.

  All four count each object's context as one term, however many partners the room
  holds: with plain weights (w = 1) a kitchen with twenty partners multiplies twenty
  Gaussians, and on AI2-THOR rooms that made CRF and ILCRF worse than one Gaussian from
  one reference (the Obj baseline).

* Furniture as fixed partners (``furniture=True``; off by default): the room's furniture
  joins each object's context as partners that never move. An edge (c, f) joins a small
  object category c and a furniture category f that co-occur in ``min_cooccurrence``
  training scenes; its samples are each c instance's pose relative to its nearest f
  instance, in the furniture's frame (a tv in front of the sofa it faces, a laptop at the
  front edge of its desk); its Gaussian is fitted as the object edges' are, its
  covariance shrunk towards the pooled one of the furniture edges by ``furniture_prior``
  pseudo-samples (:data:`FURNITURE_PRIOR_STRENGTH`). An object of c at pose y scores
  ``phi^F(y) = sum_f w_f log((1/n_f) sum_{j in f} psi_of(y | j))`` over the furniture
  categories F of the room that have an edge with c, the same soft nearest instance as
  ``"nearest"``, with the form's weights w_f (``"nearest"`` and ``"pairwise"``: 1/|F|;
  ``"reference"``: the tightest edge; ``"precision"``: inverse location variances).
  The furniture does not move, so phi^F is a unary factor of each object's placement:
  the chain adds it to psi_o (:meth:`ObjectContext.furniture_log_prior`), in every
  engine and in the Pyro model's placement prior alike.

:meth:`ObjectContext.object_potentials_fn` (the Pyro model's ``object_potentials``
hook) and :meth:`ObjectContext.pair_log_potential_fn` (``update_y``'s closure) are
built from the same :meth:`ObjectContext.log_potential`, so they score the same thing.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from itertools import product
from typing import NamedTuple

import torch
from torch import Tensor
from torch.distributions import MultivariateNormal

from ilcrf_pyro.checks import check_bool, check_choice
from ilcrf_pyro.inference.problem import PairLogPotential
from ilcrf_pyro.model import ObjectPotentials
from ilcrf_pyro.scene import Scene, SceneObject

#: Names of the relative-pose coordinates the Gaussians are over.
FEATURES = ("dx", "dy", "dz", "cos_dyaw", "sin_dyaw")
#: The ways psi_oo scores a scene (module docstring); the first is the default.
FORMS = ("nearest", "pairwise", "reference", "precision")
#: The default ``prior_strength`` (pseudo-samples of the pooled covariance).
PRIOR_STRENGTH = 30.0
#: The default ``furniture_prior``: the furniture edges' pseudo-samples of their pooled
#: covariance. Most (category, furniture) pairs of a room are unrelated (a book and the
#: fridge), so their pooled covariance is metres wide, and the object edges' 30
#: pseudo-samples of it leave no furniture edge tighter than about 1.6 m; 3 was the best of
#: 0, 3 and 30 for CRF on the development rooms (``--dataset synthetic --seed 1``).
FURNITURE_PRIOR_STRENGTH = 3.0
#: The form of a context saved before :data:`FORMS` existed.
LEGACY_FORM = "pairwise"


def check_form(form: str) -> str:
    """``form`` if it is one of :data:`FORMS`, else a ``ValueError`` listing them."""
    return check_choice("context_form", form, FORMS)


def check_prior_strength(value: float, name: str = "context_prior") -> float:
    """``value`` as a float if it is a finite number >= 0, else a ``ValueError`` naming
    the setting ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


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
        prior_strength: n0, pseudo-samples of the pooled covariance in each edge's
            (module docstring); 0: maximum likelihood.
        form: how a scene is scored, one of :data:`FORMS` (module docstring).
        furniture: the room's furniture as fixed partners (module docstring).
        furniture_prior: the pseudo-samples of the furniture edges' pooled covariance.

    Learned attributes:
        cooccurrence_: ``{(a, b): number of training scenes with both}`` (a <= b).
        pairs_: sorted edges ``(a, b)`` of E_Y.
        num_samples_: ``{(a, b): samples}``; mean_ ``{(a, b): (5,)}``;
        covariance_ ``{(a, b): (5, 5)}`` (float64 tensors, shrinkage and ridge included);
        distributions_: ``{(a, b): MultivariateNormal}``.
        furniture_edges_: ``{(c, f): (samples, mean (5,), covariance (5, 5))}``, the
            edges of small-object category c with furniture category f (empty unless
            ``furniture``); furniture_distributions_: ``{(c, f): MultivariateNormal}``
            of the object's pose in the furniture's frame.
    """

    def __init__(self, min_cooccurrence: int = 2, min_samples: int = 3, ridge: float = 1e-3,
                 prior_strength: float = PRIOR_STRENGTH, form: str = FORMS[0],
                 furniture: bool = False, furniture_prior: float = FURNITURE_PRIOR_STRENGTH):
        self.min_cooccurrence = min_cooccurrence
        self.min_samples = min_samples
        self.ridge = ridge
        self.prior_strength = check_prior_strength(prior_strength)
        self.form = check_form(form)
        self.furniture = check_bool("context_furniture", furniture)
        self.furniture_prior = check_prior_strength(furniture_prior, "context_furniture_prior")

    def fit(self, train_scenes: Iterable[Scene]) -> ObjectContext:
        """Find E_Y and fit a Gaussian per edge from ``train_scenes`` (and the furniture
        edges, if ``furniture``); return self."""
        train_scenes = list(train_scenes)
        cooccurrence: Counter = Counter()
        samples: dict[tuple[str, str], list[Tensor]] = {}
        for scene in train_scenes:
            groups = _groups(scene.objects)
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
        for pair, (num_samples, mean, cov) in self._gaussians(cooccurrence, samples).items():
            self._add_edge(pair, num_samples, mean, cov)
        self.pairs_ = sorted(self.distributions_)
        furniture_cooccurrence: Counter = Counter()
        furniture_samples: dict[tuple[str, str], list[Tensor]] = {}
        for scene in train_scenes if self.furniture else ():
            objects, pieces = _groups(scene.objects), _groups(scene.furniture)
            for pair in product(sorted(objects), sorted(pieces)):
                furniture_cooccurrence[pair] += 1
                furniture_samples.setdefault(pair, []).append(
                    _in_nearest_frame(objects[pair[0]], pieces[pair[1]]))
        self._set_furniture_edges(self._gaussians(furniture_cooccurrence, furniture_samples,
                                                  self.furniture_prior))
        return self

    def _gaussians(self, cooccurrence: Counter, samples: dict[tuple[str, str], list[Tensor]],
                   prior_strength: float | None = None
                   ) -> dict[tuple[str, str], tuple[int, Tensor, Tensor]]:
        """``{pair: (samples, mean (5,), covariance (5, 5))}`` of the pairs seen in
        ``min_cooccurrence`` scenes with ``min_samples`` samples, each covariance shrunk
        towards the pooled one of these pairs by ``prior_strength`` pseudo-samples (default
        :attr:`prior_strength`; module docstring)."""
        n0 = self.prior_strength if prior_strength is None else prior_strength
        kept = {pair: torch.cat(samples[pair]) for pair, count in sorted(cooccurrence.items())
                if count >= self.min_cooccurrence}
        kept = {pair: data for pair, data in kept.items() if len(data) >= self.min_samples}
        centred = {pair: data - data.mean(0) for pair, data in kept.items()}
        eye = torch.eye(len(FEATURES), dtype=torch.float64)
        pooled = torch.zeros_like(eye)
        if centred:
            everything = torch.cat(list(centred.values()))
            pooled = everything.T @ everything / len(everything)
        out = {}
        for pair, data in kept.items():
            scatter = centred[pair].T @ centred[pair]
            cov = (scatter + n0 * pooled) / (len(data) + n0) + self.ridge * eye
            out[pair] = (len(data), data.mean(0), cov)
        return out

    def _set_furniture_edges(self, edges: dict) -> None:
        self.furniture_edges_ = edges
        self.furniture_distributions_ = {
            pair: MultivariateNormal(mean, covariance_matrix=cov)
            for pair, (_, mean, cov) in edges.items()}

    def _add_edge(self, pair: tuple[str, str], num_samples: int, mean: Tensor,
                  cov: Tensor) -> None:
        self.num_samples_[pair], self.mean_[pair], self.covariance_[pair] = (
            num_samples, mean, cov)
        self.distributions_[pair] = MultivariateNormal(mean, covariance_matrix=cov)

    def to_dict(self) -> dict:
        """The fitted model as plain tensors and lists (loadable with ``weights_only``)."""
        return {"min_cooccurrence": self.min_cooccurrence, "min_samples": self.min_samples,
                "ridge": self.ridge, "prior_strength": self.prior_strength, "form": self.form,
                "cooccurrence": [[a, b, n] for (a, b), n in self.cooccurrence_.items()],
                "edges": [[a, b, self.num_samples_[a, b], self.mean_[a, b],
                           self.covariance_[a, b]] for a, b in self.pairs_],
                "furniture": self.furniture, "furniture_prior": self.furniture_prior,
                "furniture_edges": [[c, f, *edge]
                                    for (c, f), edge in self.furniture_edges_.items()]}

    @classmethod
    def from_dict(cls, data: dict) -> ObjectContext:
        """The model that :meth:`to_dict` described (a dict written before the shrinkage and
        the forms existed is the maximum-likelihood, pairwise context it was; one written
        before the furniture partners, a context without them)."""
        model = cls(data["min_cooccurrence"], data["min_samples"], data["ridge"],
                    data.get("prior_strength", 0.0), data.get("form", LEGACY_FORM),
                    data.get("furniture", False),
                    data.get("furniture_prior", FURNITURE_PRIOR_STRENGTH))
        model.cooccurrence_ = {(a, b): n for a, b, n in data["cooccurrence"]}
        model.num_samples_, model.mean_, model.covariance_, model.distributions_ = {}, {}, {}, {}
        for a, b, num_samples, mean, cov in data["edges"]:
            model._add_edge((a, b), num_samples, mean, cov)
        model.pairs_ = sorted(model.distributions_)
        model._set_furniture_edges({(c, f): (num_samples, mean, cov) for c, f, num_samples,
                                    mean, cov in data.get("furniture_edges", [])})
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
        return _location_variance(self.covariance_[key])

    def furniture_log_prior(self, category: str, scene: Scene, positions: Tensor,
                            yaws: Tensor) -> Tensor:
        """phi^F of an object of ``category`` at each of P poses in ``scene`` (module
        docstring): ``positions`` ``(P, 3)``, ``yaws`` ``(P,)`` in; ``(P,)`` float64 out,
        zeros where the room has no furniture with an edge to ``category`` (or the context
        has no furniture partners)."""
        positions, yaws = _f64(positions, yaws)
        if positions.ndim != 2 or positions.shape[1] != 3 or yaws.shape != positions.shape[:1]:
            raise ValueError(f"scene {scene.id!r}, category {category!r}: furniture_log_prior "
                             f"needs positions (P, 3) and yaws (P,), got "
                             f"{tuple(positions.shape)} and {tuple(yaws.shape)}")
        pieces = _groups(scene.furniture)
        present = [f for f in sorted(pieces) if (category, f) in self.furniture_edges_]
        if not present:
            return positions.new_zeros(len(yaws))
        terms = []
        for f in present:
            pos_f, yaw_f = pieces[f]
            pose = relative_pose(pos_f[:, None], yaw_f[:, None], positions[None], yaws[None])
            log_psi = self.furniture_distributions_[category, f].log_prob(pose)  # (n_f, P)
            terms.append(torch.logsumexp(log_psi, 0) - math.log(len(yaw_f)))
        variance = {f: _location_variance(self.furniture_edges_[category, f][2])
                    for f in present}
        weights = self._category_weights(variance)
        return torch.tensor([weights[f] for f in present], dtype=torch.float64) @ torch.stack(
            terms)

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

        ``(i, positions (P, 3), yaws (P,), obj_position (N, 3), obj_yaw (N,)) -> (P,)``: the
        psi_oo factors that involve object i, with i at each of the P poses and the others
        where they are (``form``, module docstring): ``"pairwise"``, the sum over i's
        partners j of w_ij log psi_oo(y, y_j); ``"nearest"``, i's own factor phi_i plus,
        for each partner k, the term of phi_k that holds i's category (the rest of phi_k
        does not depend on y_i). Its differences over the P poses equal those of the Pyro
        model's log joint with :meth:`object_potentials_fn` (the tests compare them). A
        call is a few ``(J, P, 5)`` tensor operations over i's J partners: each partner's
        Gaussian is kept as mean, whitening matrix and log normaliser, so nothing loops
        over candidates or partners (the hot loop of an empty-room arrangement).
        """
        categories = list(categories)
        weight = self.edge_weights(categories)
        indices = _partner_indices(weight)
        partners = [_Partners.of(self, categories, i, index) for i, index in enumerate(indices)]
        if self.form == "pairwise":
            pair_weights = [weight[i, index] for i, index in enumerate(indices)]

            def pairwise(i: int, positions: Tensor, yaws: Tensor, obj_position: Tensor,
                         obj_yaw: Tensor) -> Tensor:
                log_psi = partners[i].log_potentials(positions, yaws, obj_position, obj_yaw)
                return pair_weights[i].to(log_psi) @ log_psi

            return pairwise
        factors = self._factors(categories, indices)
        reverse = [factors.reverse_terms(i) for i in range(len(categories))]

        def nearest(i: int, positions: Tensor, yaws: Tensor, obj_position: Tensor,
                    obj_yaw: Tensor) -> Tensor:
            part, (others, mask, weight_in, log_count) = partners[i], reverse[i]
            num = positions.shape[0]
            if part.index.numel() == 0:  # no partner: no psi_oo factor involves i
                return positions.new_zeros(num)
            # i at each of its P poses, then the M other instances of its category where
            # they are: (J, P + M) in one evaluation
            both = part.log_potentials(torch.cat([positions, obj_position[others]]),
                                       torch.cat([yaws, obj_yaw[others]]), obj_position,
                                       obj_yaw)
            log_psi = both[:, :num]
            # each partner k's mixture over the instances of i's category
            fixed = both[:, num:].masked_fill(mask.to(both.device), -math.inf)
            rest = torch.logsumexp(fixed, 1, keepdim=True)  # (J, 1); -inf without others
            mixed = torch.logaddexp(rest, log_psi) - log_count.to(log_psi)[:, None]
            return factors.own(i, log_psi) + weight_in.to(log_psi) @ mixed

        return nearest

    def object_potentials_fn(self, categories: Sequence[str]) -> ObjectPotentials:
        """The Pyro model's ``object_potentials`` hook for objects of ``categories`` (N,).

        ``(obj_position (N, 3), obj_yaw (N,))`` -> ``"pairwise"``: ``(N, N)``, symmetric,
        zero diagonal, entry (i, j) = w_ij log psi_oo(y_i, y_j) for edges of E_Y, 0
        otherwise; ``"nearest"``: the scalar sum_i phi_i (module docstring).
        """
        categories = list(categories)
        index = {c: torch.tensor([k for k, d in enumerate(categories) if d == c])
                 for c in set(categories)}
        edges = [(a, b) for a, b in self.pairs_ if a in index and b in index]
        weight = self.edge_weights(categories)
        factors = (None if self.form == "pairwise" else
                   self._factors(categories, _partner_indices(weight)))

        def object_potentials(obj_position: Tensor, obj_yaw: Tensor) -> Tensor:
            n = obj_position.shape[0]
            out = obj_position.new_zeros(n, n)
            for a, b in edges:
                ia, ib = index[a], index[b]
                block = self.log_potential(a, obj_position[ia][:, None], obj_yaw[ia][:, None],
                                           b, obj_position[ib][None], obj_yaw[ib][None])
                out[ia[:, None], ib[None]] = block
                out[ib[:, None], ia[None]] = block.T
            if factors is None:
                return (out * weight.to(out)).fill_diagonal_(0.0)
            return sum((factors.own(i, out[i, factors.partners[i]][:, None])[0]
                        for i in range(n)), out.new_zeros(()))

        return object_potentials

    def _factors(self, categories: list[str], partners: list[Tensor]) -> _NearestFactors:
        """The ``"nearest"``, ``"reference"`` or ``"precision"`` factors of a scene (module
        docstring): each partner category's weight in phi_i, 1/|B_i|, 1 on the
        smallest-variance category (0 elsewhere) or proportional to 1 / variance."""
        if self.form == "nearest":
            return _NearestFactors(categories, partners)
        weights = []
        for i, index in enumerate(partners):
            present = sorted({categories[j] for j in index.tolist()})
            weights.append(self._category_weights(
                {c: self.variance(categories[i], c) for c in present}))
        return _NearestFactors(categories, partners, weights)

    def _category_weights(self, variance: dict[str, float]) -> dict[str, float]:
        """The form's weight of each partner category in an object's factor, from the
        location ``variance`` of its edge (module docstring): 1/|B| (``"nearest"``,
        ``"pairwise"``), 1 on the smallest variance (``"reference"``; ties: the first
        name) or proportional to 1 / variance (``"precision"``)."""
        if self.form == "reference":
            kept = min(variance, key=lambda c: (variance[c], c), default=None)
            return {c: float(c == kept) for c in variance}
        if self.form == "precision":
            total = sum(1.0 / v for v in variance.values())
            return {c: 1.0 / v / total for c, v in variance.items()}
        return {c: 1.0 / len(variance) for c in variance}

    def _stack(self, rows: list) -> tuple:
        """``rows`` of ``(index, edge key, scale)`` (at least one) as stacked tensors: the
        indices, means, whitening matrices, log normalisers and scales."""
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


class _Partners(NamedTuple):
    """Object i's psi_oo partners in a scene, ready for batched evaluation.

    ``index`` ``(J,)``: the other objects whose categories form an edge with i's, in
    order. ``sides``: per orientation (True: i is the edge's reference a, the Gaussian is
    of the partner relative to i), the rows ``(R,)`` into ``index``, means ``(R, 5)``,
    whitening matrices ``(R, 5, 5)``, log normalisers ``(R,)`` and scales ``(R,)`` (1, or
    1/2 for each direction of a same-category pair: the symmetrised potential).
    """

    index: Tensor
    sides: dict

    @classmethod
    def of(cls, context: ObjectContext, categories: list[str], i: int,
           index: Tensor) -> _Partners:
        """Object i's partners ``index`` (:func:`_partner_indices`) with their Gaussians."""
        rows: dict[bool, list] = {True: [], False: []}
        for row, j in enumerate(index.tolist()):
            key = _key(categories[i], categories[j])
            if categories[i] == categories[j]:
                rows[True].append((row, key, 0.5))
                rows[False].append((row, key, 0.5))
            else:
                rows[key[0] == categories[i]].append((row, key, 1.0))
        return cls(index,
                   {side: context._stack(entries) for side, entries in rows.items() if entries})

    def log_potentials(self, positions: Tensor, yaws: Tensor, obj_position: Tensor,
                       obj_yaw: Tensor) -> Tensor:
        """``(J, Q)``: log psi_oo between each partner (where ``obj_position`` puts it) and
        i at each of the Q poses ``positions (Q, 3)``, ``yaws (Q,)``."""
        out = positions.new_zeros(self.index.numel(), positions.shape[0])
        for as_reference, (rows, mean, whiten, log_norm, scale) in self.sides.items():
            j = self.index[rows]
            p, q = (positions[None], yaws[None]), (obj_position[j][:, None], obj_yaw[j][:, None])
            pose = relative_pose(*p, *q) if as_reference else relative_pose(*q, *p)
            # (R, Q, 5), whitened by one batched matmul; the Gaussians' tensors are moved
            # to the dtype and device of the poses
            white = torch.bmm(pose - mean.to(pose)[:, None], whiten.to(pose))
            log_psi = log_norm.to(pose)[:, None] - 0.5 * (white * white).sum(-1)
            out = out.index_add(0, rows.to(out.device), scale.to(pose)[:, None] * log_psi)
        return out


class _NearestFactors:
    """The static part of the ``"nearest"``, ``"reference"`` and ``"precision"`` forms for
    a scene's ``categories`` (N,): each object's partner categories B_i, their instance
    counts, its partner rows grouped by category (padded) and each group's weight in phi_i
    (``weights[i]``, ``{category: w}`` summing to 1; default 1/|B_i| each, the
    ``"nearest"`` form); ``partners[i]`` is i's :attr:`_Partners.index`."""

    def __init__(self, categories: list[str], partners: list[Tensor],
                 weights: list[dict[str, float]] | None = None):
        self.categories, self.partners, self.uniform = categories, partners, weights is None
        self.groups, self.log_sizes, self.weights, self.weight_rows = [], [], [], []
        for i, index in enumerate(partners):
            members: dict[str, list[int]] = {}
            for row, j in enumerate(index.tolist()):
                members.setdefault(categories[j], []).append(row)
            width = max((len(rows) for rows in members.values()), default=0)
            # padded with row J: the row of -inf that own() appends
            self.groups.append(torch.tensor([rows + [len(index)] * (width - len(rows))
                                             for rows in members.values()],
                                            dtype=torch.long).reshape(len(members), width))
            self.log_sizes.append(torch.tensor([math.log(len(rows))
                                                for rows in members.values()],
                                               dtype=torch.float64))
            self.weights.append({c: (1.0 / len(members) if weights is None else weights[i][c])
                                 for c in members})
            self.weight_rows.append(torch.tensor(list(self.weights[-1].values()),
                                                 dtype=torch.float64))

    def own(self, i: int, log_psi: Tensor) -> Tensor:
        """phi_i ``(Q,)`` from ``log_psi`` ``(J_i, Q)``, the log potentials of i's partners."""
        groups = self.groups[i]
        if groups.numel() == 0:
            return log_psi.new_zeros(log_psi.shape[1])
        padded = torch.cat([log_psi, log_psi.new_full((1, log_psi.shape[1]), -math.inf)])
        mixtures = torch.logsumexp(padded[groups.to(padded.device)], 1)  # (G, Q)
        terms = mixtures - self.log_sizes[i].to(mixtures)[:, None]
        if self.uniform:  # "nearest": 1/|B_i| times the sum, as before the weighted forms
            return (1.0 / len(self.weights[i])) * terms.sum(0)
        return self.weight_rows[i].to(terms) @ terms

    def reverse_terms(self, i: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """What the terms of i's partners k that hold i's category need: the other
        instances of that category ``(M,)``, the mask ``(J, M)`` of each k itself among
        them, the weight of the category in phi_k ``(J,)`` and the log of its instance
        count in k's context ``(J,)``."""
        cat, index = self.categories[i], self.partners[i]
        others = torch.tensor([j for j, c in enumerate(self.categories) if c == cat and j != i],
                              dtype=torch.long)
        mask = index[:, None] == others[None]
        weight = torch.tensor([self.weights[k][cat] for k in index.tolist()],
                              dtype=torch.float64)
        count = torch.tensor([math.log(len(others) + 1 - int(self.categories[k] == cat))
                              for k in index.tolist()], dtype=torch.float64)
        return others, mask, weight, count


# ------------------------------------------------------------------------------ helpers
def _partner_indices(weight: Tensor) -> list[Tensor]:
    """Per object, ``(J_i,)`` the other objects its category shares an edge with, in
    order: the nonzero entries of its row of :meth:`ObjectContext.edge_weights`."""
    return [torch.nonzero(row).squeeze(1) for row in weight > 0]


def _location_variance(cov: Tensor) -> float:
    """An edge's location spread: the trace of its (dx, dy, dz) covariance block (m^2)."""
    return float(cov[:3, :3].trace())


def _key(cat_a: str, cat_b: str) -> tuple[str, str]:
    return (cat_a, cat_b) if cat_a <= cat_b else (cat_b, cat_a)


def _f64(*tensors) -> list[Tensor]:
    """The tensors as CPU float64, where the fitted Gaussians are (autograd flows through
    the move)."""
    return [torch.as_tensor(t).to("cpu", torch.float64) for t in tensors]


def _groups(objects: Iterable[SceneObject]) -> dict[str, tuple[Tensor, Tensor]]:
    """``{category: (positions (n, 3), yaws (n,))}`` of ``objects`` (a scene's small
    objects or its furniture)."""
    out: dict[str, tuple[list, list]] = {}
    for obj in objects:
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


def _in_nearest_frame(objects: tuple[Tensor, Tensor], pieces: tuple[Tensor, Tensor]) -> Tensor:
    """Pose ``(n, 5)`` of each object relative to its nearest (horizontal distance) piece
    of furniture, in the piece's frame."""
    (pos_o, yaw_o), (pos_f, yaw_f) = objects, pieces
    j = torch.cdist(pos_o[:, :2], pos_f[:, :2]).argmin(1)
    return relative_pose(pos_f[j], yaw_f[j], pos_o, yaw_o)


__all__ = ["FEATURES", "FURNITURE_PRIOR_STRENGTH", "ObjectContext", "relative_pose"]
