"""Object affordances psi_ho (Eq. 2-6), their prior B_psi, and the MAP update of Theta (Eq. 16).

Everything is vectorised torch: functions broadcast over leading dimensions and
create new tensors on the device of their inputs. Where the model notes
(``shared/docs/model-notes.md``) and the paper disagree, the notes win.

Relative features
-----------------
An object (box centre ``position``, metres, z up; ``yaw`` about +z from +x) is
described relative to a human configuration through the world position of the
human's reference joint (the torso), ``reference``, and the human's facing
direction ``human_yaw``. With (dx, dy, dz) = position - reference,

* ``d = |(dx, dy, dz)|``: the 3D distance, clamped to at least
  :data:`DISTANCE_EPS` (1e-6 m, below the float32 resolution of room coordinates)
  so that ``log d`` stays finite when an object centre meets the joint;
* ``r = atan2(left, forward)`` with ``forward = cos(yaw_h) dx + sin(yaw_h) dy`` and
  ``left = -sin(yaw_h) dx + cos(yaw_h) dy``: the horizontal bearing of the object
  in the human's frame, 0 straight ahead, positive to the human's left
  (counter-clockwise seen from above); an object exactly above or below the joint
  gets ``r = 0`` (``atan2(0, 0)``);
* ``o = yaw - yaw_h``: the object's orientation relative to the human's;
* ``v = dz``: the signed height of the object above the reference joint.

Angles are wrapped to [-pi, pi).

Affordance (Eq. 2-6)
--------------------
psi_ho is a density over the object's relative location and yaw (the notes, "Affordance
psi_ho"; Section 3.2: "the probability distribution of the object's relative 3D location
x with respect to a human pose h")::

    log psi_ho = log LogNormal(d; mu_d, sigma_d) + log VonMises(r; mu_r, kappa_r)
                 + log VonMises(o; mu_o, kappa_o) + log Normal(v; mu_v, sigma_v) - log d

(d, r, v) are coordinates of the space around the reference joint: with rho the
horizontal distance, dx dy dz = rho drho dr dv = d dd dr dv (rho drho = d dd at fixed v),
so the product of the four densities, a density over (d, r, o, v), becomes one over
(x, y, z, yaw) by the Jacobian 1/d. Without it the posterior of the human given an object
picks up the floor's area element (the humans at horizontal distance rho grow like rho)
and every MAP step moves mu_d outward by about sigma_d^2. The normaliser of the truncated
support d >= |v| is ignored, as the paper ignores it. :data:`DENSITIES` names the two
forms, ``density="location"`` (the default, the model) and ``density="features"`` (the
density over (d, r, o, v), kept as an ablation). Each term is fully normalised::

    log LogNormal(d; mu, sigma) = -log d - log sigma - log(2 pi)/2 - (log d - mu)^2 / (2 sigma^2)
    log VonMises(x; mu, kappa)  = kappa cos(x - mu) - log(2 pi) - log I0(kappa)
                                = -kappa/2 |u(x) - u(mu)|^2 - log(2 pi) - log i0e(kappa)
    log Normal(v; mu, sigma)    = -log sigma - log(2 pi)/2 - (v - mu)^2 / (2 sigma^2)

with u(x) = (cos x, sin x) and log I0(kappa) = log i0e(kappa) + kappa. The chord
form |u(x) - u(mu)|^2 = 2 - 2 cos(x - mu) cancels the two ``kappa`` terms
analytically instead of in floating point, which keeps the von Mises term accurate
for kappa up to 1e4 in float32, and lets :func:`log_psi_table` use unit vectors
straight from the geometry. ``mu_d`` is the mean of
``log d`` (the ``loc`` of :class:`torch.distributions.LogNormal`), not the mean of
d: the median distance is ``exp(mu_d)`` and the mean ``exp(mu_d + sigma_d^2/2)``.
Eq. 6 prints a 1/v factor; the notes call it a typo (v is signed), so psi_vert is a
Normal.

Parametrisation
---------------
Theta for M affordance types is one ``(M, 8)`` tensor of unconstrained
coordinates, columns :data:`UNCONSTRAINED_FIELDS`::

    0 mu_d  1 log sigma_d  2 mu_r  3 log kappa_r  4 mu_o  5 log kappa_o  6 mu_v  7 log sigma_v

The angles ``mu_r`` and ``mu_o`` are stored as plain reals (any representative;
the accessors wrap them); positive parameters as logarithms, so any finite
tensor is a valid Theta and the density uses ``log sigma`` and ``log kappa``
without an exp/log round trip.

Prior B_psi
-----------
The notes' "independent wide zero-mean Gaussians on the parameters (on log sigma /
log kappa for the positive ones)", per column j with ``loc`` a_j (default 0) and
``scale`` tau_j (default :data:`PRIOR_SCALE` = 10):

* real columns (mu_d, log sigma_d, log kappa_r, log kappa_o, mu_v, log sigma_v):
  ``Normal(a_j, tau_j^2)``;
* angle columns (mu_r, mu_o): ``VonMises(a_j, 1 / tau_j^2)``, the circular
  counterpart of ``Normal(a_j, tau_j^2)`` (the same curvature at the mode). A
  Gaussian on the real line would make the prior depend on which representative
  of an angle is stored; the von Mises is a proper density on the circle. For
  tau = 10 (kappa = 0.01) it is uniform to within 2%.

MAP update of Theta_k (Eq. 16, Section 4.4)
-------------------------------------------
For one type, with the objects i assigned to it (each relative to its own human)
and weights w_i (default 1), W = sum_i w_i, the log posterior
``sum_i w_i log psi(i) + log B_psi`` separates into the four terms; each is
maximised jointly in its two unconstrained coordinates. Computed in float64 from
per-type sufficient statistics (``index_add``; the scatter in a second, centred
pass), cast back to the features' dtype.

Log-normal on d and Normal on v (data y_i = log d_i, resp. v_i; coordinates m and
s = log sigma; ybar the weighted mean, S = sum_i w_i (y_i - ybar)^2)::

    f(m, s) = -W s - Q(m) e^{-2s} / 2 - (m - a_m)^2 / (2 tau_m^2) - (s - a_s)^2 / (2 tau_s^2)
    Q(m)    = S + W (ybar - m)^2
    m(s)    = (W ybar e^{-2s} + a_m / tau_m^2) / (W e^{-2s} + 1 / tau_m^2)      (closed form)
    f_s     = -W + Q e^{-2s} - (s - a_s) / tau_s^2,   f_ss = -2 Q e^{-2s} - 1 / tau_s^2 < 0

The Gaussian prior on log sigma has no closed-form MAP, so s is found by Newton
steps from the maximum-likelihood start s0 = log(S / W) / 2, alternating with the
closed form m(s). The prior enters only through (s - a_s) / tau_s^2: a relative
shift of about 1 / (W tau_s^2). s is kept >= log ``sigma_min`` (default
:data:`SIGMA_MIN`): with one object, or identical values, S = 0 and the joint MAP
is s = a_s - W tau_s^2 (e^{-100} for the default prior), a point mass; the update
then returns ``sigma_min``, finite. A narrower prior scale on log sigma gives a
broad affordance from few objects instead (scale 1: sigma = e^{-1} from one
object).

Von Mises on r and o (coordinates mu and t = log kappa; C = sum_i w_i cos x_i,
S = sum_i w_i sin x_i, prior concentration kappa_p = 1 / tau_mu^2)::

    f(mu, t) = kappa (C cos mu + S sin mu) - W log I0(kappa) + kappa_p cos(mu - a_mu)
               - (t - a_t)^2 / (2 tau_t^2)
    mu(kappa) = atan2(kappa S + kappa_p sin a_mu, kappa C + kappa_p cos a_mu)
    f_t  = kappa W (R - A(kappa)) - (t - a_t) / tau_t^2,   R = (C cos mu + S sin mu) / W
    f_tt = kappa W (R - A(kappa)) - kappa^2 W A'(kappa) - 1 / tau_t^2
    A = I1 / I0 = i1e / i0e,   A' = 1 - A / kappa - A^2

mu(kappa) is the circular mean, pulled towards the prior mean with weight
kappa_p / kappa; kappa solves A(kappa) = R (plus the prior term) by Newton steps
in log kappa, started at Banerjee et al. (2005), kappa0 = Rbar (2 - Rbar^2) /
(1 - Rbar^2) with Rbar = |(C, S)| / W, alternating with mu(kappa). f is not
concave in t for kappa < R, so a step with f_tt >= 0 goes uphill by the step
limit :data:`MAX_LOG_STEP` instead; every step is clipped to that limit and
projected onto [log :data:`KAPPA_MIN`, log ``kappa_max``] (default :data:`KAPPA_MAX`):
identical angles (Rbar = 1) give kappa = 1e4, uniform ones (Rbar ~ 0) a small positive
kappa. f is concave in t wherever kappa >= R, so with a smaller ``kappa_max`` the
projection gives the MAP under the constraint kappa <= ``kappa_max``.

A type with no objects (W = 0) gets the prior mode a (to rounding) from the same
formulas: m(s) = a_m, f_s = -(s - a_s) / tau_s^2, mu = atan2(sin a_mu, cos a_mu).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from ilcrf_pyro.checks import check_choice, check_in_interval

#: Names of the constrained parameters, in column order.
FIELDS = ("mu_d", "sigma_d", "mu_r", "kappa_r", "mu_o", "kappa_o", "mu_v", "sigma_v")
#: Names of the stored (unconstrained) columns.
UNCONSTRAINED_FIELDS = (
    "mu_d", "log_sigma_d", "mu_r", "log_kappa_r", "mu_o", "log_kappa_o", "mu_v", "log_sigma_v",
)
MU_D, LOG_SIGMA_D, MU_R, LOG_KAPPA_R, MU_O, LOG_KAPPA_O, MU_V, LOG_SIGMA_V = range(8)
ANGLE_COLUMNS = (MU_R, MU_O)
REAL_COLUMNS = (MU_D, LOG_SIGMA_D, LOG_KAPPA_R, LOG_KAPPA_O, MU_V, LOG_SIGMA_V)
POSITIVE_FIELDS = ("sigma_d", "kappa_r", "kappa_o", "sigma_v")

#: Smallest distance (m) fed to the log-normal.
DISTANCE_EPS = 1e-6
#: Range of concentrations the MAP update returns (and the density is tested on).
KAPPA_MIN = 1e-6
KAPPA_MAX = 1e4
#: Default lower bound of the MAP update's sigmas (and the smallest sigma tested).
SIGMA_MIN = 1e-4
#: Default prior scale of every unconstrained coordinate.
PRIOR_SCALE = 10.0
#: Default number of alternating Newton iterations of the MAP update.
NEWTON_STEPS = 20
#: Largest Newton step (in log sigma or log kappa) of the MAP update.
MAX_LOG_STEP = 2.0
#: Default number of (object, candidate, type) entries per chunk of :func:`log_psi_table`.
TABLE_CHUNK_ELEMENTS = 1 << 17
#: The forms of psi_ho (module docstring): over the relative location (the model), or over
#: the features (d, r, o, v) without the Jacobian 1/d (an ablation).
DENSITIES = ("location", "features")
DEFAULT_DENSITY = "location"
#: The room volume (m^3) of the background density u of :meth:`AffordanceParams.
#: with_background`: an object anywhere in 20 m^2 of floor times 2.5 m, at any yaw.
BACKGROUND_VOLUME = 50.0
#: log u = -log(2 pi V), the background density over location and yaw.
LOG_BACKGROUND = -math.log(2.0 * math.pi * BACKGROUND_VOLUME)

_LOG_2PI = math.log(2.0 * math.pi)


# --------------------------------------------------------------------------- features


class RelativeFeatures(NamedTuple):
    """Object-to-human features of Eq. 3-6, tensors of one common shape.

    ``d`` distance (m, >= :data:`DISTANCE_EPS`), ``r`` bearing in the human's frame,
    ``o`` relative orientation, ``v`` signed height above the reference joint (m).
    """

    d: Tensor
    r: Tensor
    o: Tensor
    v: Tensor

    @property
    def shape(self) -> torch.Size:
        """The common shape of the four tensors."""
        return self.d.shape


def wrap_angles(angle: Tensor) -> Tensor:
    """Wrap angles (radians) to [-pi, pi); angles already in range are returned exactly."""
    wrapped = torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi
    # remainder can round up to exactly 2 pi for inputs just below a multiple of it.
    wrapped = torch.where(wrapped >= math.pi, wrapped - 2.0 * math.pi, wrapped)
    # The shift by pi and back costs up to an ulp of pi; skip it where it is not needed.
    return torch.where((angle >= -math.pi) & (angle < math.pi), angle, wrapped)


def relative_features(obj_position: Tensor, obj_yaw: Tensor, reference: Tensor,
                      human_yaw: Tensor) -> RelativeFeatures:
    """Features of objects relative to humans, broadcast over leading dimensions.

    Args:
        obj_position: ``(..., 3)`` object box centres (world, m).
        obj_yaw: ``(...)`` object yaws (rad).
        reference: ``(..., 3)`` world positions of the humans' reference (torso) joints.
        human_yaw: ``(...)`` human facing directions (rad).

    Returns:
        :class:`RelativeFeatures` whose tensors have the broadcast shape of the four
        leading shapes, e.g. ``(N, 1, 3), (N, 1), (1, C, 3), (1, C)`` -> ``(N, C)``.
    """
    if obj_position.shape[-1:] != (3,) or reference.shape[-1:] != (3,):
        raise ValueError(f"obj_position and reference must end in 3 coordinates, got "
                         f"{tuple(obj_position.shape)} and {tuple(reference.shape)}")
    shape = torch.broadcast_shapes(obj_position.shape[:-1], obj_yaw.shape,
                                   reference.shape[:-1], human_yaw.shape)
    delta = obj_position - reference
    dx, dy, dz = delta.unbind(-1)
    cos_h, sin_h = torch.cos(human_yaw), torch.sin(human_yaw)
    forward = cos_h * dx + sin_h * dy
    left = cos_h * dy - sin_h * dx
    d = torch.linalg.vector_norm(delta, dim=-1).clamp_min(DISTANCE_EPS)
    r = wrap_angles(torch.atan2(left, forward))
    o = wrap_angles(obj_yaw - human_yaw)
    return RelativeFeatures(*(t.expand(shape) for t in (d, r, o, dz)))


def pairwise_features(obj_position: Tensor, obj_yaw: Tensor, reference: Tensor,
                      human_yaw: Tensor) -> RelativeFeatures:
    """Features of every object relative to every candidate human.

    Args:
        obj_position: ``(N, 3)``; obj_yaw: ``(N,)``; reference: ``(C, 3)``; human_yaw: ``(C,)``.

    Returns:
        :class:`RelativeFeatures` of shape ``(N, C)``.
    """
    return relative_features(obj_position[:, None, :], obj_yaw[:, None],
                             reference[None, :, :], human_yaw[None, :])


# --------------------------------------------------------------------------- parameters


class AffordanceParams:
    """Theta of M affordance types: one ``(M, 8)`` tensor of unconstrained coordinates.

    Columns are :data:`UNCONSTRAINED_FIELDS`; see the module docstring. The
    constructor checks only the shape and dtype (it runs in inner loops and under
    autograd); :meth:`from_constrained` and :meth:`from_state_dict`, which read user
    data, also check the values.

    ``weight``: optional ``(M,)`` factor weights w_m >= 0 (:meth:`with_weights`): the
    human-object factor of a type-m object is psi_m^{w_m}, a log-linear weight as a CRF
    gives each of its factors; w_m = 0 removes the human-object edges of type m. None
    (the default, what learning produces and saves) is w = 1. It is a setting of the
    testing phase: the MAP update and :meth:`state_dict` ignore it.

    ``background``: optional ``(M,)`` shares eps_m in [0, 1] (:meth:`with_background`):
    psi_m becomes the mixture (1 - eps_m) psi_m + eps_m u, u = exp(:data:`LOG_BACKGROUND`)
    the density of an object placed anywhere in a room, regardless of the human. It is
    the share of type-m objects that no human uses (books on a shelf, decoration): such
    an object need not pull a human towards it. Learning estimates it
    (``LearningSettings.background``); :meth:`state_dict` saves it. None: eps = 0.
    """

    __slots__ = ("background", "unconstrained", "weight")

    def __init__(self, unconstrained: Tensor, weight: Tensor | None = None,
                 background: Tensor | None = None):
        if unconstrained.dim() != 2 or unconstrained.shape[1] != 8:
            raise ValueError(f"AffordanceParams needs an (M, 8) tensor, got "
                             f"{tuple(unconstrained.shape)}")
        if not unconstrained.is_floating_point():
            raise ValueError(f"AffordanceParams needs a floating tensor, got {unconstrained.dtype}")
        if weight is not None and weight.shape != unconstrained.shape[:1]:
            raise ValueError(f"AffordanceParams: weight must be ({unconstrained.shape[0]},), "
                             f"got {tuple(weight.shape)}")
        if background is not None and background.shape != unconstrained.shape[:1]:
            raise ValueError(f"AffordanceParams: background must be "
                             f"({unconstrained.shape[0]},), got {tuple(background.shape)}")
        self.unconstrained = unconstrained
        self.weight = weight
        self.background = background

    def with_weights(self, weight) -> AffordanceParams:
        """The same Theta with factor weights ``weight`` ``(M,)`` (finite, >= 0; None: 1)."""
        if weight is not None:
            weight = self._per_type(weight, "weight", lambda w: torch.isfinite(w) & (w >= 0),
                                    "finite and >= 0")
        return AffordanceParams(self.unconstrained, weight, self.background)

    def tempered(self, weight: float) -> AffordanceParams:
        """Theta whose psi_ho is, per type, proportional to psi_ho^``weight`` in the
        features' own coordinates (log d, r, o, v), with the Jacobian to the object's
        location whole: sigma_d and sigma_v divided by sqrt(w), kappa_r and kappa_o times
        w, for w in (0, 1]. Per type it differs from that power by a constant factor only,
        so it gives the humans the same conditionals (z and h); unlike
        ``with_weights(w)``, psi_ho^w over location, it does not temper the 1/d^2 that
        balances the floor's area element. Weights and background shares are kept.
        """
        weight = check_in_interval("weight", weight, 0, 1)
        shift = self.unconstrained.new_zeros(8)
        shift[[LOG_SIGMA_D, LOG_SIGMA_V]] = -0.5 * math.log(weight)
        shift[[LOG_KAPPA_R, LOG_KAPPA_O]] = math.log(weight)
        return AffordanceParams(self.unconstrained + shift, self.weight, self.background)

    def with_background(self, background) -> AffordanceParams:
        """The same Theta with background shares ``background`` ``(M,)`` (in [0, 1]; None:
        no background)."""
        if background is not None:
            background = self._per_type(background, "background",
                                        lambda b: (b >= 0) & (b <= 1), "in [0, 1]")
        return AffordanceParams(self.unconstrained, self.weight, background)

    def _per_type(self, values, name: str, valid, requirement: str) -> Tensor:
        """``values`` as an ``(M,)`` tensor of Theta's dtype, checked."""
        try:
            tensor = torch.as_tensor(values, dtype=self.dtype, device=self.device).reshape(-1)
        except (TypeError, ValueError, RuntimeError) as error:
            raise ValueError(f"AffordanceParams: {name} must be numbers, got {values!r}") from error
        _raise_first_bad(~valid(tensor), tensor, name, requirement)
        if tensor.shape != (self.num_types,):
            raise ValueError(f"AffordanceParams: {name} must have shape ({self.num_types},), "
                             f"one value per type, got {tuple(tensor.shape)}")
        return tensor

    @classmethod
    def from_constrained(cls, *, mu_d, sigma_d, mu_r, kappa_r, mu_o, kappa_o, mu_v, sigma_v,
                         dtype: torch.dtype | None = None,
                         device: torch.device | str | None = None) -> AffordanceParams:
        """Build Theta from constrained values (numbers, sequences or tensors of shape () or (M,)).

        The eight values broadcast to ``(M,)``. Raises ``ValueError`` naming the field
        and the type index for a non-finite value or a non-positive sigma or kappa.
        ``mu_d`` is the mean of log d (see the module docstring).
        """
        given = dict(mu_d=mu_d, sigma_d=sigma_d, mu_r=mu_r, kappa_r=kappa_r, mu_o=mu_o,
                     kappa_o=kappa_o, mu_v=mu_v, sigma_v=sigma_v)
        values = {name: _as_float_tensor(value, dtype, device) for name, value in given.items()}
        for name, value in values.items():
            if value.dim() > 1:
                raise ValueError(f"AffordanceParams: {name} must be a scalar or (M,), got shape "
                                 f"{tuple(value.shape)}")
        tensors = torch.broadcast_tensors(*values.values())
        columns = dict(zip(FIELDS, (t.reshape(-1) for t in tensors), strict=True))
        for name, value in columns.items():
            positive = name in POSITIVE_FIELDS
            bad = ~torch.isfinite(value) | (value <= 0) if positive else ~torch.isfinite(value)
            _raise_first_bad(bad, value, name, "positive and finite" if positive else "finite")
        return cls(torch.stack([
            columns["mu_d"], columns["sigma_d"].log(),
            wrap_angles(columns["mu_r"]), columns["kappa_r"].log(),
            wrap_angles(columns["mu_o"]), columns["kappa_o"].log(),
            columns["mu_v"], columns["sigma_v"].log(),
        ], dim=-1))

    @classmethod
    def from_state_dict(cls, state: dict[str, Tensor]) -> AffordanceParams:
        """Inverse of :meth:`state_dict`; checks that every value is finite (and the
        background shares, where saved, in [0, 1])."""
        params = cls(state["unconstrained"])
        for column, name in enumerate(UNCONSTRAINED_FIELDS):
            value = params.unconstrained[:, column]
            _raise_first_bad(~torch.isfinite(value), value, name, "finite")
        return params.with_background(state.get("background"))

    @classmethod
    def cat(cls, params: Sequence[AffordanceParams]) -> AffordanceParams:
        """Concatenate the types of several :class:`AffordanceParams` (weights and
        background shares too, where any has them: 1 and 0 for the others)."""
        def joined(name: str, fill: float) -> Tensor | None:
            if all(getattr(p, name) is None for p in params):
                return None
            return torch.cat([p.unconstrained.new_full((p.num_types,), fill)
                              if getattr(p, name) is None else getattr(p, name)
                              for p in params])

        return cls(torch.cat([p.unconstrained for p in params], dim=0), joined("weight", 1.0),
                   joined("background", 0.0))

    def state_dict(self) -> dict[str, Tensor]:
        """Plain tensors, loadable with ``torch.load(..., weights_only=True)`` (the
        background shares where there are any; never the factor weights)."""
        state = {"unconstrained": self.unconstrained.detach().clone()}
        if self.background is not None:
            state["background"] = self.background.detach().clone()
        return state

    def to(self, device: torch.device | str | None = None,
           dtype: torch.dtype | None = None) -> AffordanceParams:
        """A copy on another device and/or dtype."""
        def moved(value: Tensor | None) -> Tensor | None:
            return None if value is None else value.to(device=device, dtype=dtype)

        return AffordanceParams(moved(self.unconstrained), moved(self.weight),
                                moved(self.background))

    def __getitem__(self, index) -> AffordanceParams:
        """Select types (an int keeps the type axis: ``params[2].num_types == 1``)."""
        selected = self.unconstrained[index]

        def picked(value: Tensor | None) -> Tensor | None:
            return None if value is None else value[index].reshape(-1)

        return AffordanceParams(selected.unsqueeze(0) if selected.dim() == 1 else selected,
                                picked(self.weight), picked(self.background))

    def __len__(self) -> int:
        return self.num_types

    def __repr__(self) -> str:
        rows = ", ".join(f"{name}={getattr(self, name).tolist()}" for name in FIELDS)
        return f"AffordanceParams({rows})"

    @property
    def num_types(self) -> int:
        return self.unconstrained.shape[0]

    @property
    def device(self) -> torch.device:
        return self.unconstrained.device

    @property
    def dtype(self) -> torch.dtype:
        return self.unconstrained.dtype

    @property
    def constrained(self) -> Tensor:
        """``(M, 8)`` constrained values in :data:`FIELDS` order (angles wrapped)."""
        return torch.stack([getattr(self, name) for name in FIELDS], dim=-1)

    @property
    def mu_d(self) -> Tensor:
        """``(M,)`` mean of log d."""
        return self.unconstrained[:, MU_D]

    @property
    def sigma_d(self) -> Tensor:
        """``(M,)`` standard deviation of log d."""
        return self.unconstrained[:, LOG_SIGMA_D].exp()

    @property
    def mu_r(self) -> Tensor:
        """``(M,)`` preferred bearing, in [-pi, pi)."""
        return wrap_angles(self.unconstrained[:, MU_R])

    @property
    def kappa_r(self) -> Tensor:
        """``(M,)`` concentration of the bearing."""
        return self.unconstrained[:, LOG_KAPPA_R].exp()

    @property
    def mu_o(self) -> Tensor:
        """``(M,)`` preferred relative orientation, in [-pi, pi)."""
        return wrap_angles(self.unconstrained[:, MU_O])

    @property
    def kappa_o(self) -> Tensor:
        """``(M,)`` concentration of the relative orientation."""
        return self.unconstrained[:, LOG_KAPPA_O].exp()

    @property
    def mu_v(self) -> Tensor:
        """``(M,)`` mean height above the reference joint (m)."""
        return self.unconstrained[:, MU_V]

    @property
    def sigma_v(self) -> Tensor:
        """``(M,)`` standard deviation of the height (m)."""
        return self.unconstrained[:, LOG_SIGMA_V].exp()


def _as_float_tensor(value, dtype: torch.dtype | None, device) -> Tensor:
    tensor = torch.as_tensor(value, dtype=dtype, device=device)
    return tensor if tensor.is_floating_point() else tensor.to(torch.get_default_dtype())


def _raise_first_bad(bad: Tensor, value: Tensor, name: str, requirement: str) -> None:
    if bool(bad.any()):
        index = int(bad.nonzero()[0, 0])
        raise ValueError(f"AffordanceParams: {name} of type {index} must be {requirement}, "
                         f"got {float(value[index])}")


# --------------------------------------------------------------------------- density


def check_density(density: str) -> str:
    """``density`` if it is one of :data:`DENSITIES`, else a ``ValueError``."""
    return check_choice("affordance_density", density, DENSITIES)


def check_kappa_max(kappa_max) -> float:
    """``kappa_max`` if it is a number in (:data:`KAPPA_MIN`, :data:`KAPPA_MAX`], else a
    ``ValueError`` naming it."""
    return check_in_interval("kappa_max", kappa_max, KAPPA_MIN, KAPPA_MAX)


def affordance_log_density(features: RelativeFeatures, params: AffordanceParams,
                           types: Tensor | None = None, *,
                           density: str = DEFAULT_DENSITY) -> Tensor:
    """log psi_ho (Eq. 2-6), fully normalised (mixed with the background density where
    ``params`` has background shares, :meth:`AffordanceParams.with_background`, then
    times the type's factor weight where it has weights,
    :meth:`AffordanceParams.with_weights`).

    Args:
        features: :class:`RelativeFeatures` of shape ``F``.
        params: Theta of M types.
        types: ``None`` to score every type, or an integer tensor of type indices
            broadcasting against ``F`` (e.g. ``(N, 1)`` for per-object types against
            ``(N, C)`` features).
        density: ``"location"`` (over the object's relative location and yaw, with the
            Jacobian 1/d) or ``"features"`` (over (d, r, o, v)); module docstring.

    Returns:
        ``F + (M,)`` if ``types`` is None, else the broadcast shape of ``F`` and ``types``.
        Finite for finite features, kappa in [1e-6, 1e4] and sigma >= 1e-4;
        differentiable in ``params``.
    """
    d, r, o, v = features
    geometry = (d.log(), torch.cos(r), torch.sin(r), torch.cos(o), torch.sin(o), v)
    return _log_psi(geometry, params, types, check_density(density))


def _log_psi(geometry: tuple[Tensor, ...], params: AffordanceParams,
             types: Tensor | None, density: str) -> Tensor:
    """The density from ``(log d, cos r, sin r, cos o, sin o, v)``, each of shape ``F``.

    The von Mises exponent is written -kappa/2 |u(x) - u(mu)|^2: the difference of
    nearby unit vectors keeps the float32 error near the mode at about
    kappa |x - mu| 1e-7, where kappa (cos(x - mu) - 1) would lose kappa 1e-7 to
    cancellation.
    """
    theta, weight, background = params.unconstrained, params.weight, params.background
    if types is None:
        geometry = tuple(t.unsqueeze(-1) for t in geometry)
    else:
        theta = theta[types]
        weight = None if weight is None else weight[types]
        background = None if background is None else background[types]
    log_d, cos_r, sin_r, cos_o, sin_o, v = geometry
    mu_d, log_sigma_d, mu_r, log_kappa_r, mu_o, log_kappa_o, mu_v, log_sigma_v = theta.unbind(-1)
    kappa_r, kappa_o = log_kappa_r.exp(), log_kappa_o.exp()
    normaliser = (log_sigma_d + log_sigma_v + 3.0 * _LOG_2PI
                  + _log_i0e(kappa_r) + _log_i0e(kappa_o))
    z_d = (log_d - mu_d) * torch.exp(-log_sigma_d)
    z_v = (v - mu_v) * torch.exp(-log_sigma_v)
    # LogNormal's own 1/d, and for a density over location the Jacobian's 1/d as well
    jacobian = log_d + log_d if density == "location" else log_d
    out = -(normaliser + jacobian + 0.5 * (z_d * z_d + z_v * z_v
                                           + kappa_r * _chord2(cos_r, sin_r, mu_r)
                                           + kappa_o * _chord2(cos_o, sin_o, mu_o)))
    if background is not None:  # log((1 - eps) psi + eps u)
        out = torch.logaddexp(torch.log1p(-background) + out,
                              torch.log(background) + LOG_BACKGROUND)
    return out if weight is None else out * weight


def _chord2(cos_x: Tensor, sin_x: Tensor, mu: Tensor) -> Tensor:
    """Squared chord |(cos x, sin x) - (cos mu, sin mu)|^2 = 4 sin^2((x - mu)/2)."""
    dc, ds = cos_x - torch.cos(mu), sin_x - torch.sin(mu)
    return dc * dc + ds * ds


def _log_i0e(kappa: Tensor) -> Tensor:
    """log(I0(kappa) e^{-kappa}), stable for all kappa >= 0."""
    return torch.special.i0e(kappa).log()


def log_psi_table(obj_position: Tensor, obj_yaw: Tensor, reference: Tensor, human_yaw: Tensor,
                  params: AffordanceParams, types: Tensor | None = None, *,
                  density: str = DEFAULT_DENSITY, chunk_size: int | None = None) -> Tensor:
    """log psi of every object against every candidate human, for the h-update (Eq. 14).

    Equal (to float rounding) to ``affordance_log_density(pairwise_features(...), params)``
    but computed from the geometry directly: the bearing and orientation enter as
    unit vectors, so no atan2 and no angle wrapping per pair (2-4x faster).

    Args:
        obj_position: ``(N, 3)``; obj_yaw: ``(N,)``; reference: ``(C, 3)``; human_yaw: ``(C,)``.
        params: Theta of M types.
        types: ``None`` for all types, or ``(N,)`` type indices, one per object.
        density: the form of psi (:func:`affordance_log_density`).
        chunk_size: candidates per chunk; default about :data:`TABLE_CHUNK_ELEMENTS`
            table entries per chunk, small enough for the temporaries to stay in cache.

    Returns:
        ``(N, C, M)``, or ``(N, C)`` given ``types``. Memory: the result,
        ``N * C * M`` (or ``N * C``) elements, plus about twenty temporaries of one
        chunk, ``N * chunk_size * M`` elements each (512 KiB in float32 at the default
        size), whatever C is.
    """
    check_density(density)
    num_objects, num_candidates = obj_position.shape[0], reference.shape[0]
    width = params.num_types if types is None else 1
    if chunk_size is None:
        chunk_size = max(1, TABLE_CHUNK_ELEMENTS // max(1, num_objects * width))
    dtype = torch.promote_types(torch.promote_types(obj_position.dtype, reference.dtype),
                                params.dtype)
    shape = (num_objects, num_candidates) + ((params.num_types,) if types is None else ())
    table = torch.empty(shape, dtype=dtype, device=obj_position.device)
    object_types = None if types is None else types[:, None]
    obj_heading = (torch.cos(obj_yaw)[:, None], torch.sin(obj_yaw)[:, None])
    for start in range(0, num_candidates, chunk_size):
        stop = min(start + chunk_size, num_candidates)
        geometry = _pairwise_geometry(obj_position, obj_heading, reference[start:stop],
                                      human_yaw[start:stop])
        table[:, start:stop] = _log_psi(geometry, params, object_types, density)
    return table


def log_psi_mass(position: Tensor, yaw: Tensor, reference: Tensor, human_yaw: Tensor,
                 params: AffordanceParams, type_index: int, *,
                 density: str = DEFAULT_DENSITY) -> Tensor:
    """log sum_p psi_m(y_p | c) over the P places ``y_p`` of an object of type
    ``type_index`` = m, for every candidate human c: the log of psi's mass on those
    places (the normaliser of ``psi_normaliser = "placements"``).

    Args:
        position: ``(P, 3)``; yaw: ``(P,)``, the places (P >= 1).
        reference: ``(C, 3)``; human_yaw: ``(C,)``, the candidate humans.

    Returns:
        ``(C,)`` in float64, accumulated over blocks of places, each one
        :func:`log_psi_table` of about :data:`TABLE_CHUNK_ELEMENTS` entries.
    """
    if position.shape[0] == 0:
        raise ValueError("log_psi_mass needs at least one place")
    block = max(1, TABLE_CHUNK_ELEMENTS // max(1, reference.shape[0]))
    types = torch.full((block,), type_index, dtype=torch.long, device=position.device)
    total = torch.full((reference.shape[0],), -math.inf, dtype=torch.float64,
                       device=position.device)
    for start in range(0, position.shape[0], block):
        stop = min(start + block, position.shape[0])
        table = log_psi_table(position[start:stop], yaw[start:stop], reference, human_yaw,
                              params, types[:stop - start], density=density)
        total = torch.logaddexp(total, torch.logsumexp(table.to(torch.float64), 0))
    return total


def _pairwise_geometry(obj_position: Tensor, obj_heading: tuple[Tensor, Tensor],
                       reference: Tensor, human_yaw: Tensor) -> tuple[Tensor, ...]:
    """``(log d, cos r, sin r, cos o, sin o, v)``, ``(N, C)``, as in :func:`relative_features`.

    ``obj_heading`` is ``(cos yaw, sin yaw)`` of the objects, ``(N, 1)`` each.
    """
    cos_h, sin_h = torch.cos(human_yaw), torch.sin(human_yaw)
    dx, dy, dz = (obj_position[:, None, k] - reference[None, :, k] for k in range(3))
    forward = cos_h * dx + sin_h * dy
    left = cos_h * dy - sin_h * dx
    horizontal2 = forward * forward + left * left
    log_d = 0.5 * torch.log((horizontal2 + dz * dz).clamp_min(DISTANCE_EPS**2))
    # Straight above or below the joint the bearing is 0, as atan2(0, 0) in relative_features.
    overhead = horizontal2 == 0
    inverse = torch.rsqrt(horizontal2)
    cos_r = torch.where(overhead, 1.0, forward * inverse)
    sin_r = torch.where(overhead, 0.0, left * inverse)
    cos_y, sin_y = obj_heading
    cos_o = cos_y * cos_h + sin_y * sin_h
    sin_o = sin_y * cos_h - cos_y * sin_h
    return log_d, cos_r, sin_r, cos_o, sin_o, dz


# --------------------------------------------------------------------------- prior B_psi


class AffordancePrior:
    """B_psi: independent wide priors on the unconstrained coordinates (module docstring).

    Args:
        loc: prior means a, a number or ``(8,)`` in :data:`UNCONSTRAINED_FIELDS` order.
        scale: prior scales tau > 0, a number or ``(8,)``; angle columns get a von Mises
            of concentration ``1 / tau^2``.
    """

    def __init__(self, loc=0.0, scale=PRIOR_SCALE, *, dtype: torch.dtype | None = None,
                 device: torch.device | str | None = None):
        self.loc = _as_float_tensor(loc, dtype, device).expand(8).clone()
        self.scale = _as_float_tensor(scale, self.loc.dtype, self.loc.device).expand(8).clone()
        for column, name in enumerate(UNCONSTRAINED_FIELDS):
            if not math.isfinite(float(self.loc[column])):
                raise ValueError(f"AffordancePrior: loc of {name} must be finite, "
                                 f"got {float(self.loc[column])}")
            if not 0.0 < float(self.scale[column]) < math.inf:
                raise ValueError(f"AffordancePrior: scale of {name} must be positive and finite, "
                                 f"got {float(self.scale[column])}")

    def to(self, device: torch.device | str | None = None,
           dtype: torch.dtype | None = None) -> AffordancePrior:
        """A copy on another device and/or dtype."""
        return AffordancePrior(self.loc.to(device=device, dtype=dtype),
                               self.scale.to(device=device, dtype=dtype))

    def mode(self) -> AffordanceParams:
        """The prior mode as one type (angles wrapped)."""
        mode = self.loc.clone()
        mode[list(ANGLE_COLUMNS)] = wrap_angles(mode[list(ANGLE_COLUMNS)])
        return AffordanceParams(mode[None, :])

    def log_prob(self, params: AffordanceParams) -> Tensor:
        """``(M,)`` log B_psi(Theta_m), normalised, in the unconstrained coordinates."""
        theta = params.unconstrained
        loc = self.loc.to(theta.device, theta.dtype)
        scale = self.scale.to(theta.device, theta.dtype)
        real, angle = list(REAL_COLUMNS), list(ANGLE_COLUMNS)
        z = (theta[:, real] - loc[real]) / scale[real]
        log_normal = -0.5 * z * z - scale[real].log() - 0.5 * _LOG_2PI
        kappa = scale[angle].pow(-2)
        half = torch.sin(0.5 * (theta[:, angle] - loc[angle]))
        log_von_mises = -2.0 * kappa * half * half - _LOG_2PI - _log_i0e(kappa)
        return log_normal.sum(-1) + log_von_mises.sum(-1)

    def sample(self, num: int, generator: torch.Generator | None = None) -> AffordanceParams:
        """Draw ``num`` types from B_psi; the same generator state gives the same draw.

        ``generator`` must live on the prior's device.
        """
        real, angle = list(REAL_COLUMNS), list(ANGLE_COLUMNS)
        theta = self.loc.new_empty(num, 8)
        noise = torch.randn(num, len(real), generator=generator, dtype=self.loc.dtype,
                            device=self.loc.device)
        theta[:, real] = self.loc[real] + self.scale[real] * noise
        theta[:, angle] = _sample_von_mises(self.loc[angle], self.scale[angle].pow(-2), num,
                                            generator).to(self.loc.dtype)
        return AffordanceParams(theta)


def _sample_von_mises(loc: Tensor, concentration: Tensor, num: int,
                      generator: torch.Generator | None) -> Tensor:
    """``(num, K)`` von Mises draws by Best & Fisher's (1979) rejection sampler, in float64.

    torch.distributions.VonMises cannot take a generator, hence this copy.
    """
    kappa = concentration.to(torch.float64)
    root = torch.sqrt(1.0 + 4.0 * kappa * kappa)
    tau = 1.0 + root
    # rho = (tau - sqrt(2 tau)) / (2 kappa), rearranged to avoid cancellation at small kappa.
    rho = 2.0 * kappa * tau / ((root + 1.0) * (tau + torch.sqrt(2.0 * tau)))
    ratio = (1.0 + rho * rho) / (2.0 * rho)
    angles = kappa.new_zeros(num, kappa.shape[0])
    done = torch.zeros(angles.shape, dtype=torch.bool, device=kappa.device)
    while not bool(done.all()):
        u1, u2, u3 = torch.rand((3, *angles.shape), generator=generator, dtype=torch.float64,
                                device=kappa.device)
        z = torch.cos(math.pi * u1)
        f = (1.0 + ratio * z) / (ratio + z)
        c = kappa * (ratio - f)
        accept = (c * (2.0 - c) > u2) | (torch.log(c / u2) + 1.0 - c >= 0.0)
        theta = torch.where(u3 < 0.5, -1.0, 1.0) * torch.acos(f.clamp(-1.0, 1.0))
        angles = torch.where(accept & ~done, theta, angles)
        done |= accept
    return wrap_angles(loc.to(torch.float64) + angles)


# --------------------------------------------------------------------------- MAP (Eq. 16)


def map_update(features: RelativeFeatures, prior: AffordancePrior, weights: Tensor | None = None,
               *, newton_steps: int = NEWTON_STEPS, sigma_min: float = SIGMA_MIN,
               kappa_max: float = KAPPA_MAX) -> AffordanceParams:
    """MAP Theta of ONE type from the features of the objects assigned to it (Eq. 16).

    Args:
        features: :class:`RelativeFeatures` of the assigned objects, each relative
            to its own human (any shape; flattened).
        prior: B_psi.
        weights: optional non-negative per-object weights (same shape), default 1.
        newton_steps: alternating Newton iterations (module docstring).
        sigma_min: lower bound of sigma_d and sigma_v.
        kappa_max: upper bound of kappa_r and kappa_o, in (KAPPA_MIN, KAPPA_MAX].

    Returns:
        Theta of one type, in the features' dtype and on their device.
    """
    assignment = torch.zeros(features.shape.numel(), dtype=torch.long, device=features.d.device)
    return map_update_batched(features, assignment, 1, prior, weights,
                              newton_steps=newton_steps, sigma_min=sigma_min,
                              kappa_max=kappa_max)


def map_update_batched(features: RelativeFeatures, assignment: Tensor, num_types: int,
                       prior: AffordancePrior, weights: Tensor | None = None, *,
                       newton_steps: int = NEWTON_STEPS, sigma_min: float = SIGMA_MIN,
                       kappa_max: float = KAPPA_MAX) -> AffordanceParams:
    """MAP Theta of every type at once; types without objects get the prior mode.

    Args:
        features: :class:`RelativeFeatures` of shape ``(N,)`` (or any shape, flattened).
        assignment: type index of each object, same number of elements, in
            ``[0, num_types)``.
        num_types: M.
        prior, weights, newton_steps, sigma_min, kappa_max: as in :func:`map_update`.

    Returns:
        Theta of M types, in the features' dtype and on their device.
    """
    d, r, o, v = (t.reshape(-1).to(torch.float64) for t in features)
    assignment = assignment.reshape(-1)
    if assignment.numel() != d.numel():
        raise ValueError(f"assignment has {assignment.numel()} entries for {d.numel()} objects")
    if assignment.numel() and (int(assignment.min()) < 0 or int(assignment.max()) >= num_types):
        raise ValueError(f"assignment must lie in [0, {num_types})")
    if weights is None:
        w = torch.ones_like(d)
    else:
        w = weights.reshape(-1).to(torch.float64)
        if w.numel() != d.numel() or not bool((w >= 0).all() & torch.isfinite(w).all()):
            raise ValueError("weights must be finite, non-negative, one per object")
    if not sigma_min > 0.0:
        raise ValueError(f"sigma_min must be positive, got {sigma_min}")
    check_kappa_max(kappa_max)
    loc = prior.loc.to(d.device, torch.float64)
    scale = prior.scale.to(d.device, torch.float64)

    log_d = d.log()
    sums = _type_sums(torch.stack([w, w * log_d, w * v, w * r.cos(), w * r.sin(),
                                   w * o.cos(), w * o.sin()], dim=-1), assignment, num_types)
    total, sum_log_d, sum_v, cos_r, sin_r, cos_o, sin_o = sums.unbind(-1)
    safe_total = total.clamp_min(torch.finfo(torch.float64).tiny)
    mean_log_d, mean_v = sum_log_d / safe_total, sum_v / safe_total
    scatter_log_d, scatter_v = _type_sums(torch.stack([
        w * (log_d - mean_log_d[assignment]).square(),
        w * (v - mean_v[assignment]).square()], dim=-1), assignment, num_types).unbind(-1)

    def normal(mean, scatter, loc_column, scale_column):
        return _map_normal(total, mean, scatter, loc[loc_column], scale[loc_column],
                           loc[scale_column], scale[scale_column], math.log(sigma_min),
                           newton_steps)

    def von_mises(cos_sum, sin_sum, loc_column, kappa_column):
        return _map_von_mises(total, cos_sum, sin_sum, loc[loc_column], scale[loc_column],
                              loc[kappa_column], scale[kappa_column], newton_steps,
                              math.log(kappa_max))

    mu_d, log_sigma_d = normal(mean_log_d, scatter_log_d, MU_D, LOG_SIGMA_D)
    mu_r, log_kappa_r = von_mises(cos_r, sin_r, MU_R, LOG_KAPPA_R)
    mu_o, log_kappa_o = von_mises(cos_o, sin_o, MU_O, LOG_KAPPA_O)
    mu_v, log_sigma_v = normal(mean_v, scatter_v, MU_V, LOG_SIGMA_V)
    theta = torch.stack([mu_d, log_sigma_d, mu_r, log_kappa_r, mu_o, log_kappa_o, mu_v,
                         log_sigma_v], dim=-1)
    return AffordanceParams(theta.to(features.d.dtype))


def _type_sums(values: Tensor, assignment: Tensor, num_types: int) -> Tensor:
    """``(M, K)`` per-type sums of the rows of ``values`` ``(N, K)``."""
    return values.new_zeros(num_types, values.shape[1]).index_add_(0, assignment, values)


def _map_normal(total: Tensor, mean: Tensor, scatter: Tensor, loc_m: Tensor, scale_m: Tensor,
                loc_s: Tensor, scale_s: Tensor, log_sigma_min: float,
                steps: int) -> tuple[Tensor, Tensor]:
    """Joint MAP (m, s = log sigma) of a Normal from per-type weighted statistics (``(M,)``)."""
    precision_m, precision_s = scale_m.pow(-2), scale_s.pow(-2)

    def location(s):
        data_precision = total * torch.exp(-2.0 * s)
        return (data_precision * mean + precision_m * loc_m) / (data_precision + precision_m)

    maximum_likelihood = 0.5 * torch.log(scatter / total.clamp_min(1.0e-300))
    s = torch.where(total > 0, maximum_likelihood.clamp_min(log_sigma_min), loc_s)
    for _ in range(steps):
        m = location(s)
        spread = (scatter + total * (mean - m).square()) * torch.exp(-2.0 * s)
        grad = spread - total - (s - loc_s) * precision_s
        hess = -2.0 * spread - precision_s
        s = (s - (grad / hess).clamp(-MAX_LOG_STEP, MAX_LOG_STEP)).clamp_min(log_sigma_min)
    return location(s), s


def _map_von_mises(total: Tensor, cos_sum: Tensor, sin_sum: Tensor, loc_mu: Tensor,
                   scale_mu: Tensor, loc_t: Tensor, scale_t: Tensor, steps: int,
                   log_kappa_max: float) -> tuple[Tensor, Tensor]:
    """Joint MAP (mu, t = log kappa <= ``log_kappa_max``) of a von Mises from per-type
    weighted sums (``(M,)``)."""
    prior_kappa, precision_t = scale_mu.pow(-2), scale_t.pow(-2)
    log_kappa_min = math.log(KAPPA_MIN)
    safe_total = total.clamp_min(torch.finfo(torch.float64).tiny)

    def direction(kappa):
        return torch.atan2(kappa * sin_sum + prior_kappa * torch.sin(loc_mu),
                           kappa * cos_sum + prior_kappa * torch.cos(loc_mu))

    r_bar = (torch.hypot(cos_sum, sin_sum) / safe_total).clamp(0.0, 1.0 - 1e-12)
    banerjee = r_bar * (2.0 - r_bar * r_bar) / (1.0 - r_bar * r_bar)
    t = torch.where(total > 0, banerjee.log().clamp(log_kappa_min, log_kappa_max), loc_t)
    for _ in range(steps):
        kappa = t.exp()
        mu = direction(kappa)
        resultant = (cos_sum * torch.cos(mu) + sin_sum * torch.sin(mu)) / safe_total
        a = torch.special.i1e(kappa) / torch.special.i0e(kappa)
        slope = kappa * total * (resultant - a)
        grad = slope - (t - loc_t) * precision_t
        hess = slope - kappa * kappa * total * (1.0 - a / kappa - a * a) - precision_t
        newton = torch.where(hess < 0, -grad / hess.clamp_max(-1e-300), grad.sign() * MAX_LOG_STEP)
        t = (t + newton.clamp(-MAX_LOG_STEP, MAX_LOG_STEP)).clamp(log_kappa_min, log_kappa_max)
    return wrap_angles(direction(t.exp())), t


# --------------------------------------------------------------------------- posterior draws

#: Points of the log-kappa grid on which :func:`posterior_draw` draws kappa.
KAPPA_GRID_POINTS = 4096


def posterior_draw(params: AffordanceParams, counts,
                   generator: torch.Generator) -> AffordanceParams:
    """One draw of Theta from its posterior given the learned humans, instead of the MAP.

    Given the objects' features relative to their humans, the four terms of psi_ho have
    independent posteriors. They are recovered from Theta, the MAP under the wide B_psi
    (so, to within about 1 / (W tau^2), the maximum-likelihood estimate), and the
    number n_m of objects each type was learned from, under flat priors:

    * log d and v, Normal (mu, sigma) with p(mu, sigma) proportional to 1 / sigma: the
      scatter is S = n sigma_hat^2, so sigma^2 = S / chi^2_{n - 1} and mu ~ Normal(
      mu_hat, sigma^2 / n) (the conjugate posterior);
    * r and o, von Mises (mu, kappa) with p(mu, kappa) flat: the resultant length is R =
      n A(kappa_hat) (A = I1 / I0, the MLE's equation), so kappa has the marginal
      I0(kappa R) / I0(kappa)^n, drawn on a :data:`KAPPA_GRID_POINTS`-point grid of log
      kappa over [:data:`KAPPA_MIN`, :data:`KAPPA_MAX`] (uniform within a cell), and mu ~
      VonMises(mu_hat, kappa R).

    A type learned from fewer than 2 objects keeps its MAP (its posterior is improper).
    Weights and background shares are kept; sigmas stay >= :data:`SIGMA_MIN`.

    Args:
        params: the MAP Theta of M types (``LearnedAffordances.theta``).
        counts: ``(M,)`` the number of training objects of each type (``LearnedAffordances.
            counts``), integers >= 0.
        generator: drives every draw (on Theta's device); the same state gives the same
            Theta.

    Returns:
        Theta of M types, in ``params``' dtype and on its device.

    Raises:
        ValueError: ``counts`` of the wrong shape, or not integers >= 0 (named).
    """
    theta = params.unconstrained.to(torch.float64)
    n = params._per_type(counts, "counts",
                         lambda c: torch.isfinite(c) & (c >= 0) & (c == c.round()),
                         "an integer >= 0").to(torch.float64)
    learned = n >= 2
    out = theta.clone()
    for loc, log_scale in ((MU_D, LOG_SIGMA_D), (MU_V, LOG_SIGMA_V)):
        mu, log_sigma = _normal_draw(theta[:, loc], theta[:, log_scale], n, generator)
        out[:, loc] = torch.where(learned, mu, theta[:, loc])
        out[:, log_scale] = torch.where(learned, log_sigma, theta[:, log_scale])
    for loc, log_kappa in ((MU_R, LOG_KAPPA_R), (MU_O, LOG_KAPPA_O)):
        mu, log_k = _von_mises_draw(theta[:, loc], theta[:, log_kappa], n, generator)
        out[:, loc] = torch.where(learned, mu, theta[:, loc])
        out[:, log_kappa] = torch.where(learned, log_k, theta[:, log_kappa])
    return AffordanceParams(out.to(params.dtype), params.weight, params.background)


def _normal_draw(mu_hat: Tensor, log_sigma_hat: Tensor, n: Tensor,
                 generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """``(mu, log sigma)`` ``(M,)`` from the Normal's conjugate posterior (``n`` >= 2)."""
    largest = max(int(n.max()) - 1, 1)
    noise = torch.randn(n.shape[0], largest + 1, generator=generator, dtype=torch.float64,
                        device=n.device)
    used = torch.arange(largest, device=n.device) < (n - 1)[:, None]
    chi2 = (noise[:, :largest].square() * used).sum(-1).clamp_min(torch.finfo(torch.float64).tiny)
    log_sigma = (0.5 * (torch.log(n.clamp_min(1.0)) + 2.0 * log_sigma_hat - chi2.log())
                 ).clamp_min(math.log(SIGMA_MIN))
    mu = mu_hat + log_sigma.exp() * noise[:, largest] / n.clamp_min(1.0).sqrt()
    return mu, log_sigma


def _von_mises_draw(mu_hat: Tensor, log_kappa_hat: Tensor, n: Tensor,
                    generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """``(mu, log kappa)`` ``(M,)`` from the von Mises posterior under flat priors."""
    kappa_hat = log_kappa_hat.exp()
    resultant = n * torch.special.i1e(kappa_hat) / torch.special.i0e(kappa_hat)  # (M,)
    lo, hi = math.log(KAPPA_MIN), math.log(KAPPA_MAX)
    step = (hi - lo) / KAPPA_GRID_POINTS
    t = lo + step * (torch.arange(KAPPA_GRID_POINTS, dtype=torch.float64, device=n.device) + 0.5)
    kappa = t.exp()  # (G,)
    x = kappa * resultant[:, None]  # (M, G)
    # log [I0(kappa R) / I0(kappa)^n] + log kappa (flat in kappa on a grid of log kappa)
    log_mass = (torch.special.i0e(x).log() + x
                - n[:, None] * (torch.special.i0e(kappa).log() + kappa) + t)
    cell = torch.multinomial(torch.softmax(log_mass, -1), 1, generator=generator).squeeze(1)
    jitter = torch.rand(n.shape[0], generator=generator, dtype=torch.float64, device=n.device)
    log_k = (t[cell] + (jitter - 0.5) * step).clamp(lo, hi)
    concentration = (log_k.exp() * resultant).clamp_min(1e-12)
    mu = _sample_von_mises(mu_hat, concentration, 1, generator)[0]
    return mu, log_k
