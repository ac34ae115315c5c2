"""Hidden humans against the truth: the humans a room's objects imply, scored against the
people the synthetic rooms were arranged for.

The model never sees a human: learning and arrangement sample them. The synthetic rooms
know theirs (:class:`~ilcrf_pyro.data.synthetic.SyntheticRoom`: the occupants, and for
each small object the occupant it was arranged for, ``users``), so they can tell whether
the sampled humans are where the people are.

* :func:`sample_humans`: the humans of a room given its objects where they are, with
  learned affordances fixed and omega the class (the training phase's z and h updates
  without the Theta step, :data:`~ilcrf_pyro.learning.SCENE_UPDATES`): per kept sweep,
  each object's human (a candidate of C) and the occupied humans.
* :func:`humans_vs_occupants`: on one room,

  - per object with a user, whether its *most-sampled* human lies within ``radius``
    (horizontal, default 0.5 m) of that occupant and has the occupant's posture (sitting
    or standing): ``object_hits``;
  - per occupant who has at least one object of a learned class, the share of kept
    sweeps in which some occupied human lies within ``radius`` of them (the posterior
    probability that a human stands for them; its expectation is what a single sweep
    shows): ``occupant_found``;
  - per kept sweep, the share of the occupied humans within ``radius`` of some occupant
    of the room: ``human_precision`` (do the humans stand for someone, or float around).

  :func:`recovery_summary` pools rooms: ``object_share``, ``occupant_share`` (means over
  the objects and occupants of all rooms) and ``human_precision`` (mean over rooms).
* :func:`occupant_candidates`: the occupants themselves as a candidate set C, the
  humans of an oracle (the ceiling of the human term in the arrangement evaluation).
* :func:`occupant_places`: a room's lattice C with the occupants' candidates added,
  holding a share of B_h: a B_h that knows where the people stay, not who uses what (how
  much of the inferred test humans' gap to the occupants B_h accounts for).
* :func:`theta_agreement`: affordances learned from hidden humans against those learned
  from the occupants (``fit_affordances(..., human_sets=occupant_candidates)``): per
  class the gap in median distance exp(mu_d) (m), in bearing mu_r and in relative
  orientation mu_o (degrees, wrapped), and their means over the classes.

Positions are compared on the floor: a candidate's ``xy`` (the body's floor point,
standing, or the seat point, sitting) against the occupant's ``position`` (the same
convention).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ilcrf_pyro.checks import check_share
from ilcrf_pyro.human_priors import HumanPrior
from ilcrf_pyro.humans import SITTING, STANDING, HumanCandidates, human_candidates
from ilcrf_pyro.inference import ChainSetup, GibbsProblem
from ilcrf_pyro.learning import SCENE_UPDATES, LearnedAffordances, settings_humans
from ilcrf_pyro.scene import Scene, wrap_angle

#: Horizontal distance (m) within which a sampled human stands for an occupant.
RADIUS = 0.5


@dataclass(frozen=True, eq=False)
class HumanSamples:
    """What :func:`sample_humans` returns.

    Attributes:
        candidates: the room's candidate set C.
        object_ids: the N objects of learned classes, in scene order.
        object_humans: ``(K, N)`` int, the candidate index of each object's human in each
            of the K kept sweeps.
        occupied: per kept sweep, ``(H_k,)`` the candidate indices of the occupied humans.
    """

    candidates: HumanCandidates
    object_ids: list[str]
    object_humans: np.ndarray
    occupied: list[np.ndarray]

    def most_sampled(self) -> np.ndarray:
        """``(N,)`` each object's most frequent human candidate (ties: the lowest index)."""
        return np.array([np.bincount(column).argmax() for column in self.object_humans.T],
                        dtype=np.int64)


def sample_humans(scene: Scene, affordances: LearnedAffordances, *, num_sweeps: int = 60,
                  burn_in: int = 20, seed: int = 0, grid_step: float | None = None,
                  num_yaws: int | None = None,
                  humans: HumanPrior | None = None) -> HumanSamples:
    """The humans ``scene``'s objects imply (module docstring).

    Args:
        scene: the room; its small objects of the learned classes are the chain's nodes.
        affordances: the learned Theta (fixed) and its B_psi and psi_ho form.
        num_sweeps, burn_in: sweeps in all and the first ones discarded.
        seed: of the chain's generator.
        grid_step, num_yaws: the candidate set C (default: the learning run's; B_h is
            always the run's, and so are the seat yaws: ``affordances.candidate_options``).
        humans: the human prior (default: the learning run's). The z-updates carry the
            run's class-aware sharing factor where it learned one
            (``affordances.sharing``).

    Raises:
        ValueError: no object of a learned class in ``scene`` (naming it), bad counts.
    """
    if not (isinstance(num_sweeps, int) and isinstance(burn_in, int)
            and 0 <= burn_in < num_sweeps):
        raise ValueError(f"need integers 0 <= burn_in < num_sweeps, got burn_in={burn_in!r}, "
                         f"num_sweeps={num_sweeps!r}")
    settings = affordances.settings
    objects = [obj for obj in scene.objects if obj.category in affordances.classes]
    if not objects:
        raise ValueError(f"scene {scene.id!r}: no small object of the learned classes "
                         f"{affordances.classes}")
    theta = affordances.theta
    candidates = human_candidates(scene, grid_step or settings["grid_step"],
                                  num_yaws or settings["num_yaws"], dtype=theta.dtype,
                                  **affordances.candidate_options)
    prior = humans or settings_humans(settings)
    problem = GibbsProblem(candidates, prior=affordances.prior, humans=prior,
                           omega_mode="fixed", affordance_density=affordances.density,
                           sharing=affordances.sharing if prior.resamples_assignments else None)
    position, yaw, omega = affordances.object_tensors(objects)
    chain = ChainSetup(problem, position, yaw, theta, omega, SCENE_UPDATES).start(seed)
    object_humans, occupied = [], []
    for step, _info in enumerate(chain.run(num_sweeps)):
        if step >= burn_in:
            state = chain.state
            human = state.h[state.z]
            object_humans.append(human.cpu().numpy())
            occupied.append(torch.unique(human).cpu().numpy())
    return HumanSamples(candidates, [obj.id for obj in objects], np.stack(object_humans),
                        occupied)


@dataclass(frozen=True)
class RoomRecovery:
    """:func:`humans_vs_occupants` of one room.

    Attributes:
        object_hits: ``{object id: bool}`` for the objects with a user (module docstring).
        occupant_found: ``{occupant index: share of kept sweeps}`` for the occupants with
            an object of a learned class.
        human_precision: the mean over kept sweeps of the share of occupied humans within
            the radius of some occupant.
    """

    object_hits: dict[str, bool]
    occupant_found: dict[int, float]
    human_precision: float


def humans_vs_occupants(room, samples: HumanSamples, radius: float = RADIUS) -> RoomRecovery:
    """Score ``samples`` of ``room.scene`` against ``room``'s occupants (module docstring).

    ``room`` is a :class:`~ilcrf_pyro.data.synthetic.SyntheticRoom` (its ``scene``,
    ``occupants`` and ``users``).
    """
    user_of = {obj.id: user for obj, user in zip(room.scene.objects, room.users, strict=True)}
    occupants = room.occupants
    where = np.array([occupant.position[:2] for occupant in occupants], dtype=float)
    sits = np.array([occupant.posture == "sitting" for occupant in occupants])
    xy = samples.candidates.xy.double().cpu().numpy()
    sitting = samples.candidates.is_sitting.cpu().numpy()
    hits = {}
    for object_id, human in zip(samples.object_ids, samples.most_sampled(), strict=True):
        user = user_of[object_id]
        if user is not None:
            near = np.linalg.norm(xy[human] - where[user]) <= radius
            hits[object_id] = bool(near and sitting[human] == sits[user])
    served = sorted({user_of[i] for i in samples.object_ids if user_of[i] is not None})
    found, precision = {}, []
    for humans in samples.occupied:
        gap = np.linalg.norm(xy[humans][:, None] - where[None], axis=-1)  # (H, occupants)
        for user in served:
            found[user] = found.get(user, 0.0) + float((gap[:, user] <= radius).any())
        precision.append(float((gap <= radius).any(1).mean()) if len(where) else 0.0)
    sweeps = len(samples.occupied)
    return RoomRecovery(hits, {user: count / sweeps for user, count in found.items()},
                        float(np.mean(precision)))


def recovery_summary(rooms: Sequence[RoomRecovery]) -> dict:
    """Pooled over rooms: ``object_share``, ``occupant_share``, ``human_precision`` and the
    counts they are over (module docstring)."""
    hits = [hit for room in rooms for hit in room.object_hits.values()]
    found = [share for room in rooms for share in room.occupant_found.values()]
    return {"object_share": float(np.mean(hits)) if hits else None,
            "occupant_share": float(np.mean(found)) if found else None,
            "human_precision": float(np.mean([room.human_precision for room in rooms]))
            if rooms else None,
            "num_objects": len(hits), "num_occupants": len(found), "num_rooms": len(rooms)}


def occupant_candidates(room) -> HumanCandidates:
    """The occupants of ``room`` (a :class:`~ilcrf_pyro.data.synthetic.SyntheticRoom`) as
    a candidate set: ``(3 * occupants,)`` configurations, each occupant at its position
    and yaw in the three poses of its posture (:data:`~ilcrf_pyro.humans.STANDING` or
    :data:`~ilcrf_pyro.humans.SITTING`), occupant-major, as the lattice offers them.

    Raises:
        ValueError: the room has no occupant (naming the scene).
    """
    if not room.occupants:
        raise ValueError(f"scene {room.scene.id!r}: no occupant to stand for the humans")
    xy, z, yaw, pose = [], [], [], []
    for occupant in room.occupants:
        for p in SITTING if occupant.posture == "sitting" else STANDING:
            xy.append(occupant.position[:2])
            z.append(occupant.position[2])
            yaw.append(occupant.yaw)
            pose.append(p)
    return HumanCandidates.from_tensors(xy, z, yaw, pose, dtype=torch.float32)


def occupant_places(lattice: HumanCandidates, occupants: HumanCandidates,
                    share: float) -> HumanCandidates:
    """``lattice`` (a room's C, e.g. :func:`~ilcrf_pyro.humans.human_candidates`) followed
    by ``occupants`` (the room's :func:`occupant_candidates`), with B_h ``share`` on the
    occupants' candidates and ``1 - share`` on the lattice, uniform within each (as
    ``weights``; ``lattice``'s own B_h is replaced): a B_h that knows where the room's
    people stay but not who uses what. ``(C_lattice + C_occupants,)`` candidates, in
    ``lattice``'s dtype and on its device.

    Raises:
        ValueError: ``share`` not a number in (0, 1).
    """
    if share is None:
        raise ValueError("occupant_places: share must be a number in (0, 1), got None")
    check_share("share", share, "occupant_places")
    occupants = occupants.to(lattice.device, lattice.xy.dtype)
    weights = torch.cat([lattice.xy.new_full((len(lattice),), (1 - share) / len(lattice)),
                         lattice.xy.new_full((len(occupants),), share / len(occupants))])
    return HumanCandidates(*(torch.cat([getattr(lattice, f), getattr(occupants, f)])
                             for f in ("xy", "z", "yaw", "pose")), weights=weights)


#: The gaps of :func:`theta_agreement`: median distance (m), mu_r and mu_o (degrees).
GAPS = ("distance_m", "bearing_deg", "orientation_deg")
#: Its spread ratios: log10 of learned over reference, for the concentrations kappa_r and
#: kappa_o and the distance spread sigma_d (+1: ten times tighter / wider).
RATIOS = ("log10_kappa_r_ratio", "log10_kappa_o_ratio", "log10_sigma_d_ratio")


def theta_agreement(learned, reference, min_count: int = 5) -> dict:
    """How close ``learned``'s Theta is to ``reference``'s (both
    :class:`~ilcrf_pyro.learning.LearnedAffordances`, e.g. from hidden humans and from the
    occupants of the same rooms).

    Over the classes both learned from at least ``min_count`` objects each:
    ``{"per_class": {class: {key: value}}, key: mean over the classes, ...,
    "num_classes"}`` for the keys of :data:`GAPS` and :data:`RATIOS`. A gap is
    ``|exp(mu_d) - exp(mu_d')|`` in metres or the absolute wrapped angle between the two
    mu_r (mu_o) in degrees; a ratio is ``log10(kappa / kappa')`` (``sigma_d /
    sigma_d'``), so that hidden humans fitted to their objects' bearings show as
    concentrations above the reference's. The top-level values are the means over the
    classes (None if no class qualifies).
    """
    def rows(affordances) -> dict:
        theta = affordances.theta
        return {name: (math.exp(float(theta.mu_d[m])), float(theta.mu_r[m]),
                       float(theta.mu_o[m]), float(theta.kappa_r[m]),
                       float(theta.kappa_o[m]), float(theta.sigma_d[m]))
                for m, name in enumerate(affordances.classes)
                if int(affordances.counts[m]) >= min_count}

    def angle(a: float, b: float) -> float:
        return abs(math.degrees(wrap_angle(a - b)))

    ours, theirs = rows(learned), rows(reference)
    per_class = {}
    for name in sorted(set(ours) & set(theirs)):
        (d, r, o, *spreads), (d_ref, r_ref, o_ref, *spreads_ref) = ours[name], theirs[name]
        per_class[name] = {
            "distance_m": abs(d - d_ref), "bearing_deg": angle(r, r_ref),
            "orientation_deg": angle(o, o_ref),
            **{key: math.log10(a / b)
               for key, a, b in zip(RATIOS, spreads, spreads_ref, strict=True)}}
    means = {key: (float(np.mean([row[key] for row in per_class.values()]))
                   if per_class else None)
             for key in (*GAPS, *RATIOS)}
    return {"per_class": per_class, **means, "num_classes": len(per_class)}


__all__ = ["GAPS", "RADIUS", "RATIOS", "HumanSamples", "RoomRecovery", "humans_vs_occupants",
           "occupant_candidates", "occupant_places", "recovery_summary", "sample_humans",
           "theta_agreement"]
