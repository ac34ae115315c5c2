"""Imagined humans h = (x, y, z, yaw, pose): skeleton prototypes and the candidate set C.

Frames
------
World: the scene convention (metres, z up, floor at z = 0, yaw about +z from +x).
A skeleton is authored in a *local* frame whose origin is the point below the
pelvis (the mid-point of the two hip joints): on the floor for a standing pose,
on the seat surface for a sitting pose. +x is the facing direction, +y the
person's left, +z up. A configuration h places the local frame at world
(x, y, z) rotated by ``yaw``, so ``z`` is 0 for a standing human and the seat
height for a sitting one, and the local +x maps to (cos yaw, sin yaw).

Prototypes
----------
The paper clusters CAD-60 recordings into six 15-joint skeletons (Fig. 4); that
data is not available, so (as the model notes prescribe) the six prototypes
:data:`PROTOTYPES` ``(6, 15, 3)`` are authored from anthropometric proportions:
segment lengths as fractions of stature H from Drillis & Contini's table as
reproduced in Winter, *Biomechanics and Motor Control of Human Movement*
(4th ed., 2009, Fig. 4.1), with H = :data:`STATURE` = 1.75 m:

=================================  =========  ========
quantity                           fraction   metres
=================================  =========  ========
hip joint height (standing)        0.530 H    0.928
shoulder height (standing)         0.818 H    1.432
chin height (standing)             0.870 H    1.523
head (chin to vertex)              0.130 H    0.228
shoulder breadth (biacromial)      0.259 H    0.453
hip breadth                        0.191 H    0.334
upper arm (shoulder-elbow)         0.186 H    0.326
forearm (elbow-wrist)              0.146 H    0.256
hand (wrist-fingertip)             0.108 H    0.189
thigh (hip-knee)                   0.245 H    0.429
shank (knee-ankle)                 0.246 H    0.431
ankle height                       0.039 H    0.068
=================================  =========  ========

Joints follow Kinect/OpenNI: ``head`` is the head centre (chin + half the head,
0.935 H standing), ``neck`` the mid-point of the shoulders, ``torso`` the
mid-point of the neck and the hip centre, ``hand`` the palm centre (wrist + half
the hand), ``foot`` the ankle. The trunk (hip centre to neck) is therefore
0.288 H and the neck-to-head segment 0.065 H + 0.052 H = 0.117 H. One extra
number is not in Winter's table: seated, the hip joints lie 0.05 H (0.0875 m)
above the seat, so that the seated height (seat to vertex) is the usual
0.52 H of adults (the Cormic index).

Each prototype is a left/right symmetric posture given by sagittal angles
(:data:`_POSTURES`): trunk lean from vertical (forward > 0), upper-arm and
forearm angles from hanging straight down (forward > 0), and the shank angle.
Standing, the legs are straight (feet, i.e. ankles, at z = 0.039 H). Sitting,
the thigh pitch is solved so that the ankles stand on the floor below a seat of
:data:`NOMINAL_SEAT_HEIGHT` = 0.45 m: the sitting feet are at local
z = -0.45 + 0.039 H = -0.382 m. Prototypes are not adapted to other seat heights
(a sofa's sitter has knees slightly up, a bar stool's feet dangle), as the
paper's fixed skeletons were not either.

Candidate set C
---------------
B_h is a distribution over a finite set C of feasible configurations
(:func:`human_candidates`), so the Gibbs h-update is an exact categorical draw
over C. By default it is uniform over C; with a ``sitting_share`` s it puts mass
s on the sitting configurations and 1 - s on the standing ones, uniform within
each (:meth:`HumanCandidates.log_base`). Uniform over C, a room's few seats get a
few percent of B_h (4.6 % on the synthetic rooms at a 0.3 m grid, whose occupants
sit 83 % of the time): the prior then says that people use objects standing.
C is:

* standing: a square lattice (``grid_step``) over the floor polygon, at least
  ``clearance`` (the body radius, :data:`BODY_RADIUS`) from the walls and from
  the footprint of every furniture piece that blocks a standing body (bottom
  below the stature, top above :data:`FLOOR_CLEARANCE`: rugs do not block, a
  wall cabinet at 1.8 m does not), x ``num_yaws`` yaws x the standing poses;
  then a (yaw, pose) at a lattice point is dropped if one of its body joints
  (all but elbows and hands) lies inside a furniture box, which catches a
  leaning head inside a tall shelf. Arms may reach over furniture: reaching and
  leaning onto surfaces is what those poses are for.
* sitting: on every seat surface, the lattice points inside the seat polygon
  (the seat's vertex mean if the seat is smaller than one cell) at the seat
  height, x the yaws x the sitting poses. With ``seat_yaws="any"`` (the default)
  every seat takes all ``num_yaws`` yaws: the affordances are left to make the
  sampler prefer the sensible facing. With ``seat_yaws="facing"`` a seat that knows
  its front (``Surface.facing``: chairs, sofas, a bed's edges) takes only the yaws
  within :data:`SEAT_YAW_TOLERANCE` of it, the way people sit; seats without one
  keep all yaws; with ``seat_yaws="front"`` such a seat takes the one yaw of its front
  (off the lattice unless the front is a lattice yaw). It is an option because a common
  rotation of a room's free humans fits its objects as well, so affordances learned
  from hidden humans can come out rotated, and seats that fix their sitters' yaws fix
  that rotation (the README measures what it does to learning and arrangement).
  Sitting bodies are not tested against furniture boxes: a seat certifies itself, and
  boxes are too coarse (a desk's box fills the leg room under it).

Only furniture shapes C; small objects are what the humans explain (and what
arrangement moves). Cylinders are tested as their bounding boxes
(conservative). Everything is vectorised (numpy for the geometry, loops only
over furniture and seats); C is returned as torch tensors, and joints are
computed on demand rather than stored (15 x 3 floats per candidate would
dominate memory at C ~ 1e6).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import torch
from matplotlib.path import Path as MplPath

from ilcrf_pyro.checks import check_choice, check_share
from ilcrf_pyro.geometry import polygon_edge_distance
from ilcrf_pyro.scene import Scene, SceneObject, wrap_angle

#: Stature H (metres) that all prototype proportions scale.
STATURE = 1.75

#: Segment lengths and heights as fractions of stature (Winter 2009, Fig. 4.1,
#: after Drillis & Contini), plus the seated hip height (see the module docstring).
PROPORTIONS = {
    "hip_height": 0.530,
    "shoulder_height": 0.818,
    "chin_height": 0.870,
    "head": 0.130,
    "shoulder_breadth": 0.259,
    "hip_breadth": 0.191,
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,
    "thigh": 0.245,
    "shank": 0.246,
    "ankle_height": 0.039,
    "seated_hip_height": 0.05,
}

#: Seat height (metres) at which the sitting prototypes' feet rest on the floor.
NOMINAL_SEAT_HEIGHT = 0.45

#: Default radius (metres) of the standing body's disc: half the biacromial
#: breadth (0.1295 H = 0.227 m) rounded up for clothing and sway.
BODY_RADIUS = 0.25

#: Furniture whose top is below this height (metres) does not block standing (rugs, mats).
FLOOR_CLEARANCE = 0.05

#: The yaws of the sitting candidates (:func:`human_candidates`): every seat takes all
#: of them (``"any"``), or a seat that knows its front only the lattice yaws near it
#: (``"facing"``) or that front itself, off the lattice (``"front"``).
SEAT_YAWS = ("any", "facing", "front")

#: How far (radians) a sitter may turn from the seat's front under ``seat_yaws="facing"``:
#: 50 degrees, so that a front on one of 8 lattice yaws keeps it and both neighbours
#: (45 degrees off) and any other front keeps the two lattice yaws around it.
SEAT_YAW_TOLERANCE = math.radians(50.0)

JOINT_NAMES = (
    "head", "neck", "torso", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_hand", "right_hand", "left_hip", "right_hip", "left_knee", "right_knee",
    "left_foot", "right_foot",
)
#: The skeleton's 14 bones, a tree over the 15 joints (head-neck-torso, shoulders off the
#: neck, arms shoulder-elbow-hand, hips off the torso, legs hip-knee-foot), as pairs of
#: joint names and of :data:`JOINT_NAMES` indices ``(14, 2)``.
BONE_NAMES: tuple[tuple[str, str], ...] = (
    ("head", "neck"), ("neck", "torso"),
    ("neck", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"),
    ("neck", "right_shoulder"), ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_hand"),
    ("torso", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_foot"),
    ("torso", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_foot"),
)
BONES = np.array([[JOINT_NAMES.index(a), JOINT_NAMES.index(b)] for a, b in BONE_NAMES])
POSE_NAMES = (
    "stand_upright", "stand_reach", "stand_lean", "sit_upright", "sit_work", "sit_recline",
)
STANDING = (0, 1, 2)
SITTING = (3, 4, 5)
#: The joint that affordance features are measured from (the model notes: torso).
REFERENCE_JOINT = JOINT_NAMES.index("torso")

#: Joints tested against furniture boxes for standing candidates (arms may reach over).
BODY_JOINTS = tuple(i for i, name in enumerate(JOINT_NAMES) if "elbow" not in name
                    and "hand" not in name)

#: Sagittal angles in degrees per pose: trunk lean from vertical, upper arm and
#: forearm from hanging down, shank from vertical (all forward-positive).
_POSTURES = {
    # arms hanging at the sides
    "stand_upright": {"trunk": 0.0, "upper_arm": 0.0, "forearm": 0.0, "shank": 0.0},
    # straight arms just below horizontal: hands 0.75 m ahead at 1.3 m (a shelf)
    "stand_reach": {"trunk": 10.0, "upper_arm": 80.0, "forearm": 80.0, "shank": 0.0},
    # bent over, straight arms down-forward: hands 0.69 m ahead at 0.85 m (a counter)
    "stand_lean": {"trunk": 30.0, "upper_arm": 40.0, "forearm": 40.0, "shank": 0.0},
    # forearms forward on the lap / armrests, 0.27 m above the seat
    "sit_upright": {"trunk": 0.0, "upper_arm": 0.0, "forearm": 90.0, "shank": 0.0},
    # hands 0.60 m ahead, 0.30 m above the seat: on a 0.73 m desk
    "sit_work": {"trunk": 10.0, "upper_arm": 30.0, "forearm": 90.0, "shank": 0.0},
    # trunk back, forearms on the belly, lower legs stretched forward
    "sit_recline": {"trunk": -25.0, "upper_arm": 0.0, "forearm": 90.0, "shank": 20.0},
}


# -- prototypes --------------------------------------------------------------------------
def _sagittal(angle_deg: float, length: float, up: bool = False) -> np.ndarray:
    """Vector of ``length`` in the x-z plane at ``angle_deg`` forward of straight down (or up)."""
    a = math.radians(angle_deg)
    return length * np.array([math.sin(a), 0.0, math.cos(a) if up else -math.cos(a)])


def _skeleton(sitting: bool, trunk: float, upper_arm: float, forearm: float,
              shank: float) -> np.ndarray:
    """One prototype ``(15, 3)`` in the local frame from its sagittal angles (degrees)."""
    h = {k: v * STATURE for k, v in PROPORTIONS.items()}
    trunk_len = h["shoulder_height"] - h["hip_height"]
    head_len = h["chin_height"] + 0.5 * h["head"] - h["shoulder_height"]
    arm_len = h["forearm"] + 0.5 * h["hand"]  # elbow to palm centre
    hip_centre = np.array([0.0, 0.0, h["seated_hip_height"] if sitting else h["hip_height"]])
    if sitting:
        # pitch the thigh down so that the ankle lands on the floor below a nominal seat
        ankle_z = h["ankle_height"] - NOMINAL_SEAT_HEIGHT
        drop = hip_centre[2] - ankle_z - h["shank"] * math.cos(math.radians(shank))
        thigh = math.degrees(math.acos(drop / h["thigh"]))
    else:
        thigh = 0.0
    neck = hip_centre + _sagittal(trunk, trunk_len, up=True)
    head = neck + _sagittal(trunk, head_len, up=True)
    torso = 0.5 * (hip_centre + neck)
    joints = {"head": head, "neck": neck, "torso": torso}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        shoulder = neck + np.array([0.0, sign * 0.5 * h["shoulder_breadth"], 0.0])
        elbow = shoulder + _sagittal(upper_arm, h["upper_arm"])
        hip = hip_centre + np.array([0.0, sign * 0.5 * h["hip_breadth"], 0.0])
        knee = hip + _sagittal(thigh, h["thigh"])
        joints |= {f"{side}_shoulder": shoulder, f"{side}_elbow": elbow,
                   f"{side}_hand": elbow + _sagittal(forearm, arm_len), f"{side}_hip": hip,
                   f"{side}_knee": knee, f"{side}_foot": knee + _sagittal(shank, h["shank"])}
    return np.stack([joints[name] for name in JOINT_NAMES])


#: The six skeleton prototypes in their local frames, ``(6, 15, 3)`` float64, metres.
PROTOTYPES = torch.as_tensor(np.stack([
    _skeleton(pose in SITTING, **_POSTURES[name]) for pose, name in enumerate(POSE_NAMES)
]))

_IS_SITTING = torch.tensor([pose in SITTING for pose in range(len(POSE_NAMES))])


def _to_world(local: torch.Tensor, x, y, z, yaw) -> torch.Tensor:
    """Rotate ``local`` ``(..., K, 3)`` by ``yaw`` about +z and translate by (x, y, z).

    ``x, y, z, yaw`` have the leading shape ``(...)`` of ``local``.
    """
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    lx, ly, lz = local.unbind(-1)
    return torch.stack([c * lx - s * ly + x[..., None], s * lx + c * ly + y[..., None],
                        lz + z[..., None]], dim=-1)


def place_skeleton(pose, x, y, z, yaw) -> torch.Tensor:
    """World joints of configurations h = (x, y, z, yaw, pose).

    Args:
        pose: integer pose ids, any shape broadcastable with the others.
        x, y, z, yaw: numbers or tensors (metres, radians), broadcastable.

    Returns:
        ``(..., 15, 3)`` joints, ``...`` the broadcast shape, in the floating
        dtype of the tensor inputs (the default dtype if none is a floating
        tensor), on the tensor inputs' device.
    """
    inputs = (pose, x, y, z, yaw)
    device = next((v.device for v in inputs if isinstance(v, torch.Tensor)), None)
    # python numbers take the tensors' dtype, as in torch's own promotion
    floats = [v.dtype for v in inputs[1:] if isinstance(v, torch.Tensor) and v.is_floating_point()]
    dtype = floats[0] if floats else torch.get_default_dtype()
    for other in floats[1:]:
        dtype = torch.promote_types(dtype, other)
    pose = _pose_tensor(pose, device, "argument")
    if pose.numel() and (int(pose.min()) < 0 or int(pose.max()) >= len(POSE_NAMES)):
        raise ValueError(f"argument 'pose' must lie in [0, {len(POSE_NAMES)}), "
                         f"got values in [{int(pose.min())}, {int(pose.max())}]")
    values = [torch.as_tensor(v, device=device).to(dtype) for v in inputs[1:]]
    pose, *values = torch.broadcast_tensors(pose, *values)
    local = PROTOTYPES.to(device=pose.device, dtype=dtype)[pose]
    return _to_world(local, *values)


def _pose_tensor(pose, device, kind: str) -> torch.Tensor:
    """``pose`` as an integer tensor, or ``ValueError`` naming the ``kind`` ('argument'/'field')."""
    pose = torch.as_tensor(pose, device=device)
    # an empty list arrives as float: let the shape checks report it
    if (pose.numel() and pose.is_floating_point()) or pose.is_complex() or pose.dtype == torch.bool:
        raise ValueError(f"{kind} 'pose' must hold integer pose ids, got {pose.dtype}")
    return pose


# -- the candidate set ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class HumanCandidates:
    """The finite set C of feasible human configurations of one scene and B_h over it.

    Attributes:
        xy: ``(C, 2)`` local-frame origin on the floor or seat, metres.
        z: ``(C,)`` origin height: 0 standing, the seat height sitting.
        yaw: ``(C,)`` facing direction, radians in [-pi, pi).
        pose: ``(C,)`` long, prototype ids into :data:`POSE_NAMES`.
        sitting_share: B_h's mass on the sitting candidates, in (0, 1), the rest on
            the standing ones, uniform within each (:meth:`log_base`); None: B_h is
            uniform over C.
        weights: ``(C,)`` positive, B_h proportional to them (a B_h of one's own, e.g.
            :func:`~ilcrf_pyro.human_recovery.occupant_places`); None: uniform, or by
            ``sitting_share`` (at most one of the two is given).

    ``xy``, ``z`` and ``yaw`` share one floating dtype; all four share a device.
    Construction validates shapes, finiteness, the pose range and the share
    (``ValueError`` naming the field); :meth:`from_tensors` also converts lists and
    arrays.
    """

    xy: torch.Tensor
    z: torch.Tensor
    yaw: torch.Tensor
    pose: torch.Tensor
    sitting_share: float | None = None
    weights: torch.Tensor | None = None

    def __post_init__(self) -> None:
        _validate_fields(self.xy, self.z, self.yaw, self.pose)
        check_share("sitting_share", self.sitting_share)
        if self.weights is not None:
            _validate_weights(self.weights, self.xy, self.sitting_share)

    @classmethod
    def from_tensors(cls, xy, z, yaw, pose, *, device=None, dtype=None,
                     sitting_share: float | None = None, weights=None) -> HumanCandidates:
        """An explicit candidate set from tensors, arrays or lists (e.g. a hand-built C).

        ``dtype`` (default: ``xy``'s floating dtype, else the default dtype)
        applies to ``xy``, ``z``, ``yaw`` and ``weights``; ``pose`` must hold integers.
        Raises ``ValueError`` naming the field for a wrong shape (including
        C = 0), dtype or device, a non-finite value or a pose id outside [0, 6).
        """
        xy_t = torch.as_tensor(xy, device=device)
        if dtype is None:
            dtype = xy_t.dtype if xy_t.is_floating_point() else torch.get_default_dtype()
        floats = [torch.as_tensor(v, device=xy_t.device).to(dtype) for v in (xy_t, z, yaw)]
        if weights is not None:
            try:
                weights = torch.as_tensor(weights, device=xy_t.device).to(dtype)
            except (TypeError, ValueError, RuntimeError) as error:
                raise ValueError(f"field 'weights' must be numbers, got {weights!r}") from error
        return cls(*floats, _pose_tensor(pose, xy_t.device, "field").long(), sitting_share,
                   weights)

    def __len__(self) -> int:
        return self.xy.shape[0]

    def __repr__(self) -> str:
        sitting = int(self.is_sitting.sum())
        share = "" if self.sitting_share is None else f", sitting_share={self.sitting_share}"
        share += "" if self.weights is None else ", weighted"
        return (f"HumanCandidates(C={len(self)}, standing={len(self) - sitting}, "
                f"sitting={sitting}{share}, dtype={self.xy.dtype}, device={self.device})")

    @property
    def device(self) -> torch.device:
        return self.xy.device

    @property
    def is_sitting(self) -> torch.Tensor:
        """``(C,)`` bool: the candidate's pose is a sitting one."""
        return _IS_SITTING.to(self.device)[self.pose]

    def joints(self, index=None) -> torch.Tensor:
        """World joints ``(C, 15, 3)``, or ``(len(index), 15, 3)`` for ``index`` (computed now)."""
        c = self if index is None else self.subset(index)
        return place_skeleton(c.pose, c.xy[:, 0], c.xy[:, 1], c.z, c.yaw)

    def reference_points(self) -> torch.Tensor:
        """``(C, 3)`` world position of the reference joint (torso) of every candidate."""
        local = PROTOTYPES[:, REFERENCE_JOINT].to(self.device, self.xy.dtype)[self.pose]
        return _to_world(local[:, None], self.xy[:, 0], self.xy[:, 1], self.z, self.yaw)[:, 0]

    def subset(self, index) -> HumanCandidates:
        """The candidates selected by ``index`` (integer indices, a bool mask or a slice),
        with the same ``sitting_share`` or their ``weights`` (B_h renormalised over them)."""
        if isinstance(index, torch.Tensor):
            index = index.to(self.device)
        elif not isinstance(index, slice):
            index = torch.as_tensor(index, device=self.device)
        return HumanCandidates(self.xy[index], self.z[index], self.yaw[index], self.pose[index],
                               self.sitting_share,
                               None if self.weights is None else self.weights[index])

    def to(self, device=None, dtype=None) -> HumanCandidates:
        """A copy on ``device`` with float fields in ``dtype`` (``pose`` stays long)."""
        return HumanCandidates(*(t.to(device=device, dtype=dtype) for t in
                                 (self.xy, self.z, self.yaw)), self.pose.to(device),
                               self.sitting_share, None if self.weights is None
                               else self.weights.to(device=device, dtype=dtype))

    def with_sitting_share(self, sitting_share: float | None) -> HumanCandidates:
        """The same candidates under another B_h (``sitting_share`` as the attribute, no
        ``weights``)."""
        return replace(self, sitting_share=sitting_share, weights=None)

    @cached_property
    def is_uniform(self) -> bool:
        """B_h is uniform over C: no weights and no share, or a share over a set with
        only one posture."""
        if self.weights is not None:
            return False
        if self.sitting_share is None:
            return True
        sitting = int(self.is_sitting.sum())
        return sitting in (0, len(self))

    def log_base(self) -> torch.Tensor:
        """``(C,)`` log B_h of every candidate, in the dtype of ``xy`` (sums to 1 in
        probability): ``-log C`` each when :attr:`is_uniform`, ``log(w_c / sum w)`` with
        ``weights``, else ``log(s / C_sit)`` on the sitting candidates and ``log((1 - s) /
        C_stand)`` on the standing ones."""
        return self._log_base.clone()

    @cached_property
    def _log_base(self) -> torch.Tensor:
        count = len(self)
        if self.weights is not None:
            return (self.weights / self.weights.sum()).log()
        if self.is_uniform:
            return self.xy.new_full((count,), -math.log(count))
        sitting = self.is_sitting
        share = float(self.sitting_share)
        num_sitting = int(sitting.sum())
        standing = self.xy.new_full((count,), math.log((1.0 - share) / (count - num_sitting)))
        return standing.masked_fill(sitting, math.log(share / num_sitting))

    @cached_property
    def _base_probs(self) -> torch.Tensor:
        return self._log_base.to(torch.float64).exp()

    def draw(self, shape: tuple[int, ...], generator: torch.Generator) -> torch.Tensor:
        """Candidate indices ``shape`` drawn independently from B_h with ``generator``
        (on this set's device); uniform B_h draws with ``torch.randint``."""
        if self.is_uniform:
            return torch.randint(len(self), shape, generator=generator, device=self.device)
        total = math.prod(shape)
        if total == 0:
            return torch.zeros(shape, dtype=torch.long, device=self.device)
        return torch.multinomial(self._base_probs, total, replacement=True,
                                 generator=generator).reshape(shape)


def _validate_weights(weights, xy: torch.Tensor, sitting_share: float | None) -> None:
    """Raise ``ValueError`` naming ``weights`` unless it is a positive, finite ``(C,)``
    tensor in ``xy``'s dtype and on its device, given without a ``sitting_share``."""
    if sitting_share is not None:
        raise ValueError("field 'weights': give sitting_share or weights, not both")
    if not isinstance(weights, torch.Tensor):
        raise ValueError(f"field 'weights' must be a torch.Tensor, got {type(weights).__name__}")
    if tuple(weights.shape) != (xy.shape[0],):
        raise ValueError(f"field 'weights' must have shape ({xy.shape[0]},) to match 'xy', "
                         f"got {tuple(weights.shape)}")
    if weights.dtype != xy.dtype or weights.device != xy.device:
        raise ValueError(f"field 'weights' must have the dtype and device of 'xy' "
                         f"({xy.dtype}, {xy.device}), got {weights.dtype}, {weights.device}")
    if not bool((torch.isfinite(weights) & (weights > 0)).all()):
        raise ValueError("field 'weights' must be finite and > 0 everywhere")


def _validate_fields(xy, z, yaw, pose) -> None:
    """Raise ``ValueError`` naming the first bad field of a candidate set."""
    named = {"xy": xy, "z": z, "yaw": yaw, "pose": pose}
    for name, value in named.items():
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"field {name!r} must be a torch.Tensor, got {type(value).__name__}")
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
        raise ValueError(f"field 'xy' must have shape (C, 2) with C >= 1, got {tuple(xy.shape)}")
    count = xy.shape[0]
    for name, value in named.items():
        if name != "xy" and tuple(value.shape) != (count,):
            raise ValueError(f"field {name!r} must have shape ({count},) to match 'xy', "
                             f"got {tuple(value.shape)}")
        if value.device != xy.device:
            raise ValueError(f"field {name!r} is on {value.device}, 'xy' on {xy.device}")
    for name in ("xy", "z", "yaw"):
        value = named[name]
        if not value.is_floating_point() or value.dtype != xy.dtype:
            raise ValueError(f"field {name!r} must have the floating dtype of 'xy', "
                             f"got {value.dtype}")
        if not bool(torch.isfinite(value).all()):
            raise ValueError(f"field {name!r} has non-finite values")
    if pose.dtype != torch.long:
        raise ValueError(f"field 'pose' must be torch.long, got {pose.dtype}")
    if int(pose.min()) < 0 or int(pose.max()) >= len(POSE_NAMES):
        raise ValueError(f"field 'pose' must lie in [0, {len(POSE_NAMES)}), "
                         f"got values in [{int(pose.min())}, {int(pose.max())}]")


def human_candidates(scene: Scene, grid_step: float = 0.15, num_yaws: int = 8,
                     poses: Iterable[int | str] | None = None, clearance: float = BODY_RADIUS,
                     device=None, dtype: torch.dtype = torch.float32,
                     sitting_share: float | None = None,
                     seat_yaws: str = SEAT_YAWS[0]) -> HumanCandidates:
    """The feasible configuration set C of ``scene`` (see the module docstring).

    Args:
        scene: the room; only its ``extent`` and ``furniture`` are read.
        grid_step: lattice spacing (metres) on the floor and on seats, > 0.
        num_yaws: yaws ``2 pi k / num_yaws`` (wrapped to [-pi, pi)), >= 1.
        poses: pose ids or names to include (default: all six).
        clearance: standing body radius (metres) kept from walls and blocking furniture.
        device, dtype: where and in which floating dtype the tensors are returned.
        sitting_share: B_h's mass on the sitting candidates (:class:`HumanCandidates`);
            None: uniform over C.
        seat_yaws: the yaws of the sitting candidates (:data:`SEAT_YAWS`): ``"any"``,
            all of them on every seat; ``"facing"``, on a seat with a ``facing`` only
            those within :data:`SEAT_YAW_TOLERANCE` of it; ``"front"``, on such a seat
            only the ``facing`` itself (module docstring).

    Returns:
        :class:`HumanCandidates`, deterministic, ordered standing then sitting;
        within each, lattice point-major, then yaw, then pose; seats in
        furniture order.

    Raises:
        ValueError: a bad argument (named), or no feasible configuration (naming the scene).
    """
    step = _check_number(grid_step, "grid_step", positive=True)
    margin = _check_number(clearance, "clearance", positive=False)
    if isinstance(num_yaws, bool) or not isinstance(num_yaws, numbers.Integral) or num_yaws < 1:
        raise ValueError(f"argument 'num_yaws' must be an integer >= 1, got {num_yaws!r}")
    check_choice("seat_yaws", seat_yaws, SEAT_YAWS)
    yaws = wrap_angle(2.0 * np.pi * np.arange(num_yaws) / num_yaws)
    pose_ids = _pose_ids(poses)
    standing = np.array([p for p in pose_ids if p in STANDING], dtype=np.int64)
    sitting = np.array([p for p in pose_ids if p in SITTING], dtype=np.int64)
    parts = []
    if standing.size:
        parts.append(_standing_candidates(scene, step, yaws, standing, margin))
    if sitting.size:
        parts.append(_sitting_candidates(scene, step, yaws, sitting, seat_yaws))
    xy, z, yaw, pose = (np.concatenate(arrays) for arrays in zip(*parts, strict=True))
    if len(pose) == 0:
        raise ValueError(f"scene {scene.id!r}: no feasible human configuration (no free floor "
                         f"at clearance {margin} m and grid step {step} m for poses "
                         f"{[POSE_NAMES[p] for p in pose_ids]}, and no usable seat)")
    return HumanCandidates.from_tensors(xy, z, yaw, pose, device=device, dtype=dtype,
                                        sitting_share=sitting_share)


def _standing_candidates(scene: Scene, step: float, yaws: np.ndarray, poses: np.ndarray,
                        clearance: float) -> tuple[np.ndarray, ...]:
    """Standing configurations on free floor: ``(xy (n, 2), z (n,), yaw (n,), pose (n,))``."""
    extent = np.asarray(scene.extent, dtype=float)
    points = _lattice(extent.min(0) + clearance, extent.max(0) - clearance, step)
    # a lattice point exactly ``clearance`` from a wall or box is free, up to rounding
    limit = clearance - 1e-9
    points = points[MplPath(extent).contains_points(points)
                    & (polygon_edge_distance(extent, points) >= limit)]
    boxes = _Boxes(scene.furniture)
    distance = boxes.distance(points)
    blocking = (boxes.bottom < STATURE) & (boxes.top > FLOOR_CLEARANCE)
    free = (distance[:, blocking] >= limit).all(axis=1)
    points, distance = points[free], distance[free]
    feasible = _body_clear(points, yaws, poses, boxes, distance)
    return _expand(points, np.zeros(len(points)), yaws, poses, feasible)


def _sitting_candidates(scene: Scene, step: float, yaws: np.ndarray, poses: np.ndarray,
                        seat_yaws: str) -> tuple[np.ndarray, ...]:
    """Sitting configurations on every seat: ``(xy (n, 2), z (n,), yaw (n,), pose (n,))``;
    a seat with a ``facing`` keeps the lattice yaws near it (``seat_yaws="facing"``) or
    takes that yaw alone (``"front"``)."""
    parts = [(np.zeros((0, 2)), np.zeros(0), yaws[:0], poses[:0])]
    for seat in (s for f in scene.furniture for s in f.seats):
        polygon = np.asarray(seat.polygon, dtype=float)
        # lattice points are cell centres, so a seat edge gets half a step of margin
        cells = _lattice(polygon.min(0) + 0.5 * step, polygon.max(0) - 0.5 * step, step)
        cells = cells[MplPath(polygon).contains_points(cells)]
        if len(cells) == 0:
            cells = np.asarray([seat.centroid])
        seat_yaw, keep = yaws, np.ones(len(yaws), dtype=bool)
        if seat.facing is not None and seat_yaws == "facing":
            keep = np.abs(wrap_angle(yaws - seat.facing)) <= SEAT_YAW_TOLERANCE + 1e-9
        elif seat.facing is not None and seat_yaws == "front":
            seat_yaw, keep = np.array([wrap_angle(seat.facing)]), np.ones(1, dtype=bool)
        feasible = np.broadcast_to(keep[None, :, None], (len(cells), len(seat_yaw), len(poses)))
        parts.append(_expand(cells, np.full(len(cells), seat.height), seat_yaw, poses,
                             feasible))
    return tuple(np.concatenate(arrays) for arrays in zip(*parts, strict=True))


# -- geometry helpers ----------------------------------------------------------------------
class _Boxes:
    """Furniture as oriented boxes in arrays: centres ``(F, 2)``, half sizes ``(F, 2)``, ..."""

    def __init__(self, furniture: tuple[SceneObject, ...]) -> None:
        self.centre = np.array([f.position[:2] for f in furniture], dtype=float).reshape(-1, 2)
        self.half = 0.5 * np.array([f.size[:2] for f in furniture], dtype=float).reshape(-1, 2)
        yaw = np.array([f.yaw for f in furniture], dtype=float)
        self.cos, self.sin = np.cos(yaw), np.sin(yaw)
        self.bottom = np.array([f.bottom for f in furniture], dtype=float)
        self.top = np.array([f.top for f in furniture], dtype=float)

    def local(self, points: np.ndarray, which=slice(None)) -> np.ndarray:
        """Points ``(..., 2)`` in the frames of the boxes ``which``: ``(..., F', 2)``."""
        d = points[..., None, :] - self.centre[which]
        c, s = self.cos[which], self.sin[which]
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Horizontal distance ``(P, F)`` from each point to each footprint (0 inside)."""
        outside = np.maximum(np.abs(self.local(points)) - self.half, 0.0)
        return np.hypot(outside[..., 0], outside[..., 1])


def _body_clear(points: np.ndarray, yaws: np.ndarray, poses: np.ndarray, boxes: _Boxes,
                distance: np.ndarray) -> np.ndarray:
    """``(P, Y, Q)`` bool: no body joint of (point, yaw, pose) lies inside a furniture box.

    ``distance`` ``(P, F)`` is the points' footprint distance; a point farther
    from a box than the body's horizontal reach cannot touch it, so only the
    near points are tested (a loop over furniture, not candidates).
    """
    local = PROTOTYPES[poses][:, BODY_JOINTS].numpy()  # (Q, J, 3)
    c, s = np.cos(yaws)[:, None, None], np.sin(yaws)[:, None, None]
    offset = np.stack([c * local[..., 0] - s * local[..., 1],
                       s * local[..., 0] + c * local[..., 1]], axis=-1)  # (Y, Q, J, 2)
    height = local[..., 2]
    reach = float(np.hypot(local[..., 0], local[..., 1]).max())
    clear = np.ones((len(points), len(yaws), len(poses)), dtype=bool)
    for f in range(len(boxes.bottom)):
        near = np.flatnonzero(distance[:, f] < reach)
        at_height = (height > boxes.bottom[f]) & (height < boxes.top[f])  # (Q, J)
        if near.size == 0 or not at_height.any():
            continue
        world = points[near, None, None, None, :] + offset  # (n, Y, Q, J, 2)
        inside = (np.abs(boxes.local(world, slice(f, f + 1))[..., 0, :]) < boxes.half[f]).all(-1)
        clear[near] &= ~(inside & at_height).any(axis=-1)
    return clear


def _lattice(lo: np.ndarray, hi: np.ndarray, step: float) -> np.ndarray:
    """Square lattice ``(P, 2)`` of spacing ``step`` centred in the box [lo, hi], x-major.

    Each axis gets ``floor(width / step) + 1`` points, so a box narrower than
    one step (or inverted) gets its centre only.
    """
    count = np.floor(np.maximum(hi - lo, 0.0) / step + 1e-9).astype(int) + 1
    centre = 0.5 * (lo + hi)
    axes = [centre[k] + step * (np.arange(count[k]) - 0.5 * (count[k] - 1)) for k in range(2)]
    gx, gy = np.meshgrid(*axes, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def _expand(points: np.ndarray, heights: np.ndarray, yaws: np.ndarray, poses: np.ndarray,
            feasible: np.ndarray) -> tuple[np.ndarray, ...]:
    """Flatten the feasible (point, yaw, pose) triples of ``feasible`` ``(P, Y, Q)``."""
    p, y, q = np.nonzero(feasible)  # row-major: point, then yaw, then pose
    return points[p].reshape(-1, 2), heights[p], yaws[y], poses[q]


def _check_number(value, name: str, positive: bool) -> float:
    """``value`` as a finite float, > 0 if ``positive`` else >= 0, or ``ValueError`` naming it."""
    bad = isinstance(value, bool) or not isinstance(value, numbers.Real)
    if bad or not math.isfinite(value) or value < 0 or (positive and value == 0):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"argument {name!r} must be a finite number {bound}, got {value!r}")
    return float(value)


def _pose_ids(poses: Iterable[int | str] | None) -> list[int]:
    """Sorted distinct pose ids from ids and/or names (all six for None)."""
    if poses is None:
        return list(range(len(POSE_NAMES)))
    if isinstance(poses, (str, int)):
        poses = [poses]
    ids = set()
    for pose in poses:
        if isinstance(pose, str) and pose in POSE_NAMES:
            ids.add(POSE_NAMES.index(pose))
        elif (isinstance(pose, numbers.Integral) and not isinstance(pose, bool)
              and 0 <= pose < len(POSE_NAMES)):
            ids.add(int(pose))
        else:
            raise ValueError(f"argument 'poses' has unknown pose {pose!r}; known: ids 0-"
                             f"{len(POSE_NAMES) - 1} or names {POSE_NAMES}")
    if not ids:
        raise ValueError("argument 'poses' is empty")
    return sorted(ids)


__all__ = [
    "BODY_JOINTS",
    "BODY_RADIUS",
    "FLOOR_CLEARANCE",
    "JOINT_NAMES",
    "NOMINAL_SEAT_HEIGHT",
    "POSE_NAMES",
    "PROPORTIONS",
    "PROTOTYPES",
    "REFERENCE_JOINT",
    "SEAT_YAWS",
    "SEAT_YAW_TOLERANCE",
    "SITTING",
    "STANDING",
    "STATURE",
    "HumanCandidates",
    "human_candidates",
    "place_skeleton",
]
