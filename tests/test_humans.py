"""Human prototypes and the feasible configuration set C (B_h's support)."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath

from ilcrf_pyro.geometry import box_footprint, polygon_distance
from ilcrf_pyro.humans import (
    BODY_JOINTS,
    BODY_RADIUS,
    JOINT_NAMES,
    NOMINAL_SEAT_HEIGHT,
    POSE_NAMES,
    PROPORTIONS,
    PROTOTYPES,
    REFERENCE_JOINT,
    SEAT_YAW_TOLERANCE,
    SITTING,
    STANDING,
    STATURE,
    HumanCandidates,
    human_candidates,
    place_skeleton,
)
from ilcrf_pyro.scene import Scene, SceneObject, Surface

J = {name: k for k, name in enumerate(JOINT_NAMES)}
LEFT = [k for k, n in enumerate(JOINT_NAMES) if n.startswith("left_")]
RIGHT = [J[JOINT_NAMES[k].replace("left_", "right_")] for k in LEFT]
MIDDLE = [J["head"], J["neck"], J["torso"]]
SEAT = Surface(0.45, ((1.8, 0.8), (2.2, 0.8), (2.2, 1.2), (1.8, 1.2)))


def room(furniture=(), side: float = 4.0, scene_id: str = "room_4x4") -> Scene:
    extent = ((0.0, 0.0), (side, 0.0), (side, side), (0.0, side))
    return Scene(scene_id, "office", extent, tuple(furniture)).validate()


def table() -> SceneObject:
    return SceneObject("table_1", "table", (2.0, 2.0, 0.375), 0.3, (1.2, 0.8, 0.75))


def chair() -> SceneObject:
    return SceneObject("chair_1", "chair", (2.0, 1.0, 0.45), math.pi / 2, (0.5, 0.5, 0.9),
                       seats=(SEAT,))


@pytest.fixture(scope="module")
def office() -> Scene:
    return room([table(), chair()])


@pytest.fixture(scope="module")
def candidates(office) -> HumanCandidates:
    return human_candidates(office)


# -- prototypes --------------------------------------------------------------------------
def test_prototype_tables_are_consistent():
    assert PROTOTYPES.shape == (6, 15, 3)
    assert len(POSE_NAMES) == 6 and len(JOINT_NAMES) == 15
    assert JOINT_NAMES[REFERENCE_JOINT] == "torso"
    assert sorted(STANDING + SITTING) == list(range(6))
    assert torch.isfinite(PROTOTYPES).all()


def test_standing_anthropometry():
    head = PROTOTYPES[STANDING[0], J["head"], 2]
    assert 1.6 <= head <= 1.8
    for pose in STANDING:
        joints = PROTOTYPES[pose]
        assert 1.45 <= joints[J["head"], 2] <= 1.8, POSE_NAMES[pose]
        feet = joints[[J["left_foot"], J["right_foot"]], 2]
        assert ((feet >= 0.0) & (feet <= 0.1)).all(), POSE_NAMES[pose]  # ankles above the floor
        hips = joints[[J["left_hip"], J["right_hip"]], 2]
        assert torch.allclose(hips, torch.tensor(PROPORTIONS["hip_height"] * STATURE,
                                                 dtype=hips.dtype))


def test_sitting_anthropometry():
    for pose in SITTING:
        joints = PROTOTYPES[pose]
        # origin on the seat: hips just above it, torso well above, head at seated height
        assert (joints[[J["left_hip"], J["right_hip"]], 2] > 0.0).all()
        assert joints[J["torso"], 2] > 0.25
        assert 0.6 <= joints[J["head"], 2] <= 0.9
        # feet (ankles) on the floor below a nominal 0.45 m seat
        feet = joints[[J["left_foot"], J["right_foot"]], 2] + NOMINAL_SEAT_HEIGHT
        assert torch.allclose(feet, torch.tensor(PROPORTIONS["ankle_height"] * STATURE,
                                                 dtype=feet.dtype)), POSE_NAMES[pose]
        assert (joints[[J["left_knee"], J["right_knee"]], 0] > 0.3).all()  # knees forward


@pytest.mark.parametrize(("a", "b", "fraction"), [
    ("left_shoulder", "left_elbow", "upper_arm"), ("right_hip", "right_knee", "thigh"),
    ("left_knee", "left_foot", "shank"),
])
def test_segments_are_rigid_across_poses(a, b, fraction):
    length = (PROTOTYPES[:, J[a]] - PROTOTYPES[:, J[b]]).norm(dim=-1)
    assert torch.allclose(length, torch.full_like(length, PROPORTIONS[fraction] * STATURE))


def test_poses_are_left_right_symmetric():
    mirror = torch.tensor([1.0, -1.0, 1.0], dtype=PROTOTYPES.dtype)
    for pose in range(6):
        joints = PROTOTYPES[pose]
        assert torch.allclose(joints[LEFT] * mirror, joints[RIGHT]), POSE_NAMES[pose]
        assert torch.allclose(joints[MIDDLE, 1], torch.zeros(3, dtype=joints.dtype))
        assert (joints[LEFT, 1] > 0).all()  # +y is the person's left


def test_poses_face_plus_x():
    hands = [J["left_hand"], J["right_hand"]]
    for name in ("stand_reach", "stand_lean", "sit_work"):
        assert (PROTOTYPES[POSE_NAMES.index(name), hands, 0] > 0.4).all(), name
    assert torch.allclose(PROTOTYPES[0, hands, 0], torch.zeros(2, dtype=PROTOTYPES.dtype))
    lean, work = POSE_NAMES.index("stand_lean"), POSE_NAMES.index("sit_work")
    assert PROTOTYPES[lean, J["head"], 0] > 0.2 and PROTOTYPES[work, J["head"], 0] > 0.0
    assert PROTOTYPES[POSE_NAMES.index("sit_recline"), J["head"], 0] < 0.0


# -- placement ---------------------------------------------------------------------------
def test_place_skeleton_rotates_and_translates():
    joints = place_skeleton(1, 1.0, 2.0, 0.0, math.pi / 2)
    local = PROTOTYPES[1].float()
    expected = torch.stack([1.0 - local[:, 1], 2.0 + local[:, 0], local[:, 2]], dim=-1)
    assert joints.shape == (15, 3) and joints.dtype == torch.get_default_dtype()
    torch.testing.assert_close(joints, expected)
    hand = joints[J["left_hand"]]
    assert hand[1] > 2.7 and abs(float(hand[0]) - (1.0 - 0.227)) < 0.01  # +x maps to +y


def test_place_skeleton_broadcasts_over_leading_shapes():
    pose = torch.tensor([[0], [3]])
    yaw = torch.linspace(-math.pi, math.pi, 5, dtype=torch.float64)
    joints = place_skeleton(pose, 0.5, torch.zeros(1, 1), 0.45, yaw)
    assert joints.shape == (2, 5, 15, 3) and joints.dtype == torch.float64
    torch.testing.assert_close(joints[1, 2], place_skeleton(3, 0.5, 0.0, 0.45,
                                                            yaw[2].item()).double())


@given(pose=st.integers(0, 5), x=st.floats(-5, 5), y=st.floats(-5, 5), z=st.floats(0, 1),
       yaw=st.floats(-7, 7))
@settings(max_examples=40, deadline=None)
def test_placement_is_a_rigid_motion(pose, x, y, z, yaw):
    joints = place_skeleton(pose, torch.tensor(x, dtype=torch.float64), y, z, yaw)
    local = PROTOTYPES[pose]
    torch.testing.assert_close(torch.cdist(joints, joints), torch.cdist(local, local))
    torch.testing.assert_close(joints[:, 2] - z, local[:, 2])


@pytest.mark.parametrize("pose", [6, -1, torch.tensor([0, 9]), 1.0])
def test_place_skeleton_rejects_bad_poses(pose):
    with pytest.raises(ValueError, match="'pose'"):
        place_skeleton(pose, 0.0, 0.0, 0.0, 0.0)


# -- the candidate set -------------------------------------------------------------------
def test_candidate_fields(candidates):
    c = candidates
    count = len(c)
    assert c.xy.shape == (count, 2) and c.z.shape == c.yaw.shape == c.pose.shape == (count,)
    assert c.xy.dtype == torch.float32 and c.pose.dtype == torch.long
    assert ((c.yaw >= -math.pi) & (c.yaw < math.pi)).all()
    yaws = torch.unique(c.yaw)
    assert len(yaws) == 8
    torch.testing.assert_close(torch.diff(yaws), torch.full((7,), math.pi / 4))
    assert set(c.pose.tolist()) == set(range(6))
    assert torch.equal(c.is_sitting, c.pose >= 3)
    assert (c.z[~c.is_sitting] == 0).all()
    assert "standing=" in repr(c)


def test_standing_candidates_avoid_furniture_and_walls(office, candidates):
    standing = candidates.subset(~candidates.is_sitting)
    points = standing.xy.double().numpy()
    extent = np.asarray(office.extent)
    for obj in office.furniture:
        footprint = obj.footprint()
        distance = np.array([polygon_distance(footprint, p) for p in np.unique(points, axis=0)])
        assert distance.min() >= BODY_RADIUS - 1e-6, obj.id
    assert (points.min(0) >= extent.min(0) + BODY_RADIUS - 1e-6).all()
    assert (points.max(0) <= extent.max(0) - BODY_RADIUS + 1e-6).all()
    # and some stand within reach of the table, where its objects are used
    near = [polygon_distance(office.get("table_1").footprint(), p) < 0.4 for p in points]
    assert any(near)


def test_standing_bodies_stay_out_of_tall_furniture():
    shelf = SceneObject("shelf_1", "shelf", (2.0, 3.8, 1.0), 0.0, (1.5, 0.4, 2.0))
    c = human_candidates(room([shelf]), grid_step=0.05)
    standing = c.subset(~c.is_sitting)
    body = standing.joints()[:, list(BODY_JOINTS)]
    inside = ((body[..., 0] - 2.0).abs() < 0.75) & ((body[..., 1] - 3.8).abs() < 0.2)
    assert not inside.any()
    # the test is per pose: at the point nearest the shelf, facing it, the upright pose
    # fits but leaning forward would put the head into the shelf
    facing = ((standing.yaw - math.pi / 2).abs() < 1e-4) & ((standing.xy[:, 0] - 2.0).abs() < 0.3)
    front = facing & (standing.xy[:, 1] == standing.xy[:, 1][facing].max())
    assert 3.6 - float(standing.xy[front, 1].max()) < 0.3
    assert set(standing.pose[front].tolist()) == {0, 1}


def test_low_and_high_furniture_do_not_block():
    rug = SceneObject("rug_1", "rug", (2.0, 2.0, 0.005), 0.0, (3.0, 3.0, 0.01))
    lamp = SceneObject("lamp_1", "lamp", (2.0, 2.0, 2.3), 0.0, (0.5, 0.5, 0.4))
    empty = human_candidates(room())
    assert len(human_candidates(room([rug, lamp]))) == len(empty)


def test_sitting_candidates_lie_on_the_seat(candidates):
    sitting = candidates.subset(candidates.is_sitting)
    assert len(sitting) > 0
    assert MplPath(np.asarray(SEAT.polygon)).contains_points(sitting.xy.numpy()).all()
    assert torch.allclose(sitting.z, torch.tensor(0.45))
    # every seat point gets every yaw and every sitting pose
    assert len(sitting) == len(torch.unique(sitting.xy, dim=0)) * 8 * 3


def _yaws_per_seat_point(candidates: HumanCandidates) -> dict[tuple, set]:
    sitting = candidates.subset(candidates.is_sitting)
    found: dict[tuple, set] = {}
    for xy, yaw in zip(sitting.xy.tolist(), sitting.yaw.tolist(), strict=True):
        found.setdefault(tuple(xy), set()).add(round(math.degrees(yaw)))
    return found


@pytest.mark.parametrize("facing, expected", [
    (math.pi / 2, {45, 90, 135}),   # a front on a lattice yaw: it and both neighbours
    (0.3, {0, 45}),                 # 17 degrees: the two lattice yaws around it
    (math.pi, {135, -180, -135}),   # across the wrap at +-180 degrees
])
def test_facing_seats_keep_the_yaws_near_their_front(facing, expected):
    """seat_yaws="facing": a seat that knows its front takes only the lattice yaws within
    SEAT_YAW_TOLERANCE of it, at every seat point and in every sitting pose; standing
    candidates and "any" are untouched by the facing."""
    seat = Surface(SEAT.height, SEAT.polygon, facing=facing)
    faced = room([table(), SceneObject("chair_1", "chair", (2.0, 1.0, 0.45), math.pi / 2,
                                       (0.5, 0.5, 0.9), seats=(seat,))])
    candidates = human_candidates(faced, seat_yaws="facing")
    per_point = _yaws_per_seat_point(candidates)
    assert per_point and all(yaws == expected for yaws in per_point.values())
    sitting = candidates.subset(candidates.is_sitting)
    assert len(sitting) == len(per_point) * len(expected) * len(SITTING)
    turn = torch.remainder(sitting.yaw - facing + math.pi, 2 * math.pi) - math.pi
    assert float(turn.abs().max()) <= SEAT_YAW_TOLERANCE + 1e-6
    every = human_candidates(faced)
    plain = human_candidates(room([table(), chair()]))
    for a, b in ((every, plain), (candidates.subset(~candidates.is_sitting),
                                  plain.subset(~plain.is_sitting))):
        assert torch.equal(a.xy, b.xy) and torch.equal(a.yaw, b.yaw)
        assert torch.equal(a.pose, b.pose)


@pytest.mark.parametrize("facing", [math.pi / 2, 0.3, math.pi, -2.9])
def test_front_seats_take_their_front_alone(facing):
    """seat_yaws="front": a seat that knows its front takes that yaw (wrapped) and no
    other, at every seat point and in every sitting pose, off the lattice too; the
    standing candidates are those of "any"."""
    seat = Surface(SEAT.height, SEAT.polygon, facing=facing)
    faced = room([table(), SceneObject("chair_1", "chair", (2.0, 1.0, 0.45), math.pi / 2,
                                       (0.5, 0.5, 0.9), seats=(seat,))])
    front = human_candidates(faced, seat_yaws="front")
    sitting = front.subset(front.is_sitting)
    points = torch.unique(sitting.xy, dim=0)
    assert len(points) and len(sitting) == len(points) * len(SITTING)
    expected = (facing + math.pi) % (2 * math.pi) - math.pi
    assert torch.allclose(sitting.yaw, torch.full_like(sitting.yaw, expected), atol=1e-6)
    every = human_candidates(faced)
    assert torch.equal(front.subset(~front.is_sitting).xy, every.subset(~every.is_sitting).xy)
    assert torch.equal(torch.unique(sitting.xy, dim=0),
                       torch.unique(every.subset(every.is_sitting).xy, dim=0))


@pytest.mark.parametrize("mode", ["facing", "front"])
def test_seats_without_a_front_keep_every_yaw(office, candidates, mode):
    """A seat with ``facing=None`` (a stool, a box of unknown front) keeps all yaws."""
    faced = human_candidates(office, seat_yaws=mode)
    assert torch.equal(faced.yaw, candidates.yaw) and torch.equal(faced.xy, candidates.xy)
    assert all(len(yaws) == 8 for yaws in _yaws_per_seat_point(faced).values())


def test_bad_seat_yaws_is_named(office):
    with pytest.raises(ValueError,
                       match=r"seat_yaws must be one of \('any', 'facing', 'front'\)"):
        human_candidates(office, seat_yaws="sideways")


def test_small_seat_gets_its_centre():
    stool_seat = Surface(0.6, tuple(map(tuple, box_footprint((1.0, 1.0), (0.1, 0.1), 0.4))))
    stool = SceneObject("stool_1", "stool", (1.0, 1.0, 0.3), 0.4, (0.3, 0.3, 0.6),
                        seats=(stool_seat,))
    c = human_candidates(room([stool]), poses=["sit_upright"], num_yaws=4)
    assert len(c) == 4
    torch.testing.assert_close(c.xy, torch.tensor([[1.0, 1.0]]).expand(4, 2))


def test_counts_scale_with_inverse_grid_step_squared(office):
    coarse = human_candidates(office, grid_step=0.2)
    fine = human_candidates(office, grid_step=0.1)
    for mask in (lambda c: ~c.is_sitting, lambda c: c.is_sitting):
        ratio = int(mask(fine).sum()) / int(mask(coarse).sum())
        assert 2.5 <= ratio <= 5.5


def test_candidates_are_deterministic(office, candidates):
    again = human_candidates(office)
    for name in ("xy", "z", "yaw", "pose"):
        assert torch.equal(getattr(again, name), getattr(candidates, name))


def test_reference_points_are_the_torso_joints(candidates):
    torch.testing.assert_close(candidates.reference_points(),
                               candidates.joints()[:, REFERENCE_JOINT])
    index = torch.tensor([0, len(candidates) - 1])
    assert candidates.joints(index).shape == (2, 15, 3)
    torch.testing.assert_close(candidates.joints(index), candidates.joints()[index])


def test_pose_selection_device_and_dtype(office):
    c = human_candidates(office, poses=["stand_upright", 4], num_yaws=1,
                         device="cpu", dtype=torch.float64)
    assert set(c.pose.tolist()) == {0, 4}
    assert c.device == torch.device("cpu") and c.xy.dtype == torch.float64
    assert (c.yaw == 0).all()
    moved = c.to("cpu", torch.float32)
    assert moved.z.dtype == torch.float32 and moved.pose.dtype == torch.long
    assert len(moved) == len(c)


def test_scene_without_room_for_humans_is_named():
    with pytest.raises(ValueError, match="'closet'"):
        human_candidates(room(side=0.4, scene_id="closet"))
    tiny = Scene("tiny", "closet", ((0, 0), (0.4, 0), (0.4, 0.4), (0, 0.4)),
                 (SceneObject("seat_1", "chair", (0.2, 0.2, 0.2), 0.0, (0.3, 0.3, 0.4),
                              seats=(Surface(0.4, ((0.1, 0.1), (0.3, 0.1), (0.3, 0.3),
                                                   (0.1, 0.3))),)),))
    assert human_candidates(tiny).is_sitting.all()
    with pytest.raises(ValueError, match="'room_4x4'"):
        human_candidates(room(), poses=SITTING)


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"grid_step": 0.0}, "grid_step"), ({"grid_step": -0.1}, "grid_step"),
    ({"grid_step": float("nan")}, "grid_step"), ({"num_yaws": 0}, "num_yaws"),
    ({"num_yaws": 2.0}, "num_yaws"), ({"poses": ["fly"]}, "poses"), ({"poses": [6]}, "poses"),
    ({"poses": []}, "poses"), ({"poses": [True]}, "poses"), ({"clearance": -0.1}, "clearance"),
])
def test_bad_arguments_are_named(office, kwargs, name):
    with pytest.raises(ValueError, match=f"'{name}'"):
        human_candidates(office, **kwargs)


# -- B_h over the candidates -------------------------------------------------------------
def test_base_is_uniform_by_default(candidates):
    assert candidates.sitting_share is None and candidates.is_uniform
    base = candidates.log_base()
    assert base.dtype == candidates.xy.dtype and base.shape == (len(candidates),)
    torch.testing.assert_close(base, torch.full_like(base, -math.log(len(candidates))))


@pytest.mark.parametrize("share", [0.8, 0.05, 0.5])
def test_sitting_share_puts_that_mass_on_the_seats(office, share):
    shared = human_candidates(office, sitting_share=share, dtype=torch.float64)
    sitting = shared.is_sitting
    assert 0 < int(sitting.sum()) < len(shared) and not shared.is_uniform
    probs = shared.log_base().exp()
    assert float(probs.sum()) == pytest.approx(1.0, abs=1e-12)
    assert float(probs[sitting].sum()) == pytest.approx(share, abs=1e-12)
    # uniform within each posture, and the candidates themselves unchanged
    assert torch.unique(probs[sitting]).numel() == 1 and torch.unique(probs[~sitting]).numel() == 1
    plain = human_candidates(office, dtype=torch.float64)
    assert torch.equal(shared.xy, plain.xy) and torch.equal(shared.pose, plain.pose)
    assert shared.with_sitting_share(None).is_uniform
    assert "sitting_share=" in repr(shared)


def test_share_survives_subset_and_to(office):
    shared = human_candidates(office, sitting_share=0.8)
    sitting = torch.nonzero(shared.is_sitting).squeeze(1)
    standing = torch.nonzero(~shared.is_sitting).squeeze(1)
    part = shared.subset(torch.cat([sitting[:2], standing[:6]]))
    assert part.sitting_share == 0.8
    assert float(part.log_base().exp()[:2].sum()) == pytest.approx(0.8, abs=1e-6)
    assert shared.to(dtype=torch.float64).sitting_share == 0.8
    # one posture only: the share cannot apply, B_h is uniform over the set
    only_standing = shared.subset(standing)
    assert only_standing.is_uniform
    torch.testing.assert_close(only_standing.log_base().exp().sum(), torch.tensor(1.0))


def test_draws_follow_the_base(office):
    shared = human_candidates(office, sitting_share=0.8)
    draws = shared.draw((200, 100), torch.Generator().manual_seed(0))
    assert draws.shape == (200, 100) and draws.dtype == torch.long
    share = float(shared.is_sitting[draws].double().mean())
    assert share == pytest.approx(0.8, abs=0.01)  # 20,000 draws: sd 0.003
    again = shared.draw((200, 100), torch.Generator().manual_seed(0))
    assert torch.equal(draws, again)
    plain = human_candidates(office)  # uniform: randint's stream, as before the share existed
    assert torch.equal(plain.draw((7,), torch.Generator().manual_seed(3)),
                       torch.randint(len(plain), (7,), generator=torch.Generator().manual_seed(3)))
    assert shared.draw((0,), torch.Generator()).shape == (0,)


def test_weights_give_b_h_and_survive_subset_to_and_draws(office):
    plain = human_candidates(office, dtype=torch.float64)
    weights = torch.linspace(1.0, 3.0, len(plain), dtype=torch.float64)
    weighted = dataclasses.replace(plain, weights=weights)
    assert not weighted.is_uniform and "weighted" in repr(weighted)
    torch.testing.assert_close(weighted.log_base(), (weights / weights.sum()).log())
    part = weighted.subset(torch.tensor([0, len(plain) - 1]))
    torch.testing.assert_close(part.log_base().exp(), torch.tensor([0.25, 0.75],
                                                                    dtype=torch.float64))
    moved = weighted.to(dtype=torch.float32)
    assert moved.weights.dtype == torch.float32
    torch.testing.assert_close(moved.log_base().exp().double(), weighted.log_base().exp(),
                               atol=1e-6, rtol=0)
    assert weighted.with_sitting_share(0.8).weights is None
    draws = weighted.draw((40_000,), torch.Generator().manual_seed(0))
    top = draws >= len(plain) // 2  # the heavier half holds 5/8 of B_h
    expected = float(weighted.log_base().exp()[len(plain) // 2:].sum())
    assert float(top.double().mean()) == pytest.approx(expected, abs=0.01)
    built = HumanCandidates.from_tensors(plain.xy, plain.z, plain.yaw, plain.pose,
                                         weights=weights.tolist())
    torch.testing.assert_close(built.log_base(), weighted.log_base())


@pytest.mark.parametrize(("weights", "message"), [
    ([1.0, 0.0], "> 0"), ([1.0, float("nan")], "> 0"), ([-1.0, 1.0], "> 0"),
    ([1.0, 1.0, 1.0], "shape"), ("ab", "weights")])
def test_bad_weights_are_named(weights, message):
    with pytest.raises(ValueError, match="weights") as error:
        HumanCandidates.from_tensors([[0.0, 0.0], [1.0, 0.0]], [0.0, 0.0], [0.0, 0.0], [0, 1],
                                     weights=weights)
    assert message in str(error.value)
    with pytest.raises(ValueError, match="sitting_share or weights, not both"):
        HumanCandidates.from_tensors([[0.0, 0.0], [1.0, 0.0]], [0.0, 0.45], [0.0, 0.0], [0, 3],
                                     weights=[1.0, 2.0], sitting_share=0.5)


@pytest.mark.parametrize("share", [0.0, 1.0, -0.2, 1.5, True, "0.8", float("nan")])
def test_bad_sitting_share_is_named(office, share):
    with pytest.raises(ValueError, match="sitting_share"):
        human_candidates(office, sitting_share=share)
    with pytest.raises(ValueError, match="sitting_share"):
        HumanCandidates.from_tensors([[0.0, 0.0]], [0.0], [0.0], [0], sitting_share=share)


# -- explicit candidate sets -------------------------------------------------------------
def test_from_tensors_builds_a_small_set():
    c = HumanCandidates.from_tensors([[0.0, 0.0], [1.0, 1.0]], [0.0, 0.45], [0.0, 1.0], [0, 3])
    assert len(c) == 2 and c.xy.dtype == torch.get_default_dtype()
    assert c.is_sitting.tolist() == [False, True]
    assert c.subset([1]).pose.tolist() == [3]
    assert c.subset(slice(0, 1)).z.tolist() == [0.0]
    torch.testing.assert_close(c.joints()[1], place_skeleton(3, 1.0, 1.0, 0.45, 1.0))


@pytest.mark.parametrize(("fields", "name"), [
    (([0.0, 0.0], [0.0], [0.0], [0]), "xy"),
    ((np.zeros((0, 2)), [], [], []), "xy"),
    (([[0.0, 0.0]], [0.0, 1.0], [0.0], [0]), "z"),
    (([[0.0, 0.0]], [0.0], [[0.0]], [0]), "yaw"),
    (([[0.0, float("inf")]], [0.0], [0.0], [0]), "xy"),
    (([[0.0, 0.0]], [0.0], [float("nan")], [0]), "yaw"),
    (([[0.0, 0.0]], [0.0], [0.0], [6]), "pose"),
    (([[0.0, 0.0]], [0.0], [0.0], [-1]), "pose"),
    (([[0.0, 0.0]], [0.0], [0.0], [0.5]), "pose"),
])
def test_from_tensors_validation_names_the_field(fields, name):
    with pytest.raises(ValueError, match=f"'{name}'"):
        HumanCandidates.from_tensors(*fields)


def test_constructor_validates_too():
    with pytest.raises(ValueError, match="'pose'"):
        HumanCandidates(torch.zeros(1, 2), torch.zeros(1), torch.zeros(1), torch.zeros(1))
    with pytest.raises(ValueError, match="'z'"):
        HumanCandidates(torch.zeros(1, 2), torch.zeros(1, dtype=torch.float64), torch.zeros(1),
                        torch.zeros(1, dtype=torch.long))


def test_fine_grid_scales_without_per_candidate_loops(office):
    start = time.perf_counter()
    c = human_candidates(office, grid_step=0.02)
    elapsed = time.perf_counter() - start
    assert len(c) > 300_000
    assert elapsed < 10.0  # about 0.3 s here; a Python loop over candidates takes minutes
