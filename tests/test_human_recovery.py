"""Sampled humans against the synthetic rooms' occupants (ilcrf_pyro.human_recovery) and the
experiment that reports them (experiments/humans_vs_truth.py --quick)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ilcrf_pyro.affordances import AffordanceParams, wrap_angles
from ilcrf_pyro.data.synthetic import make_synthetic_rooms
from ilcrf_pyro.human_recovery import (
    GAPS,
    RATIOS,
    HumanSamples,
    humans_vs_occupants,
    occupant_candidates,
    occupant_places,
    recovery_summary,
    sample_humans,
    theta_agreement,
)
from ilcrf_pyro.humans import SITTING, STANDING, human_candidates
from ilcrf_pyro.learning import fit_affordances

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "humans_vs_truth.py"
GRID = 0.5


@pytest.fixture(scope="module")
def rooms():
    return make_synthetic_rooms(10, seed=2)


@pytest.fixture(scope="module")
def learned(rooms):
    return fit_affordances([room.scene for room in rooms[2:]], num_iterations=2,
                           grid_step=GRID, num_yaws=4, progress=False)


def _served_room(rooms):
    """A room with objects that have users, sitting and standing occupants alike."""
    return next(room for room in rooms if any(u is not None for u in room.users))


def _samples_at(room, candidate_of_user, sweeps: int = 3) -> HumanSamples:
    """Hand-made samples: every object's human is ``candidate_of_user(user)`` (objects
    without a user: the first candidate), the same in every sweep."""
    candidates = human_candidates(room.scene, GRID, 4)
    ids = [obj.id for obj in room.scene.objects]
    chosen = np.array([candidate_of_user(candidates, user) if user is not None else 0
                       for user in room.users])
    return HumanSamples(candidates, ids, np.tile(chosen, (sweeps, 1)),
                        [np.unique(chosen)] * sweeps)


def _nearest(candidates, occupant, same_posture: bool = True) -> int:
    xy = candidates.xy.double().numpy()
    sitting = candidates.is_sitting.numpy()
    want = (occupant.posture == "sitting") == same_posture
    gap = np.linalg.norm(xy - np.asarray(occupant.position[:2]), axis=1)
    gap[sitting != want] = np.inf
    return int(gap.argmin())


def test_humans_at_the_occupants_score_one(rooms):
    room = _served_room(rooms)
    samples = _samples_at(room, lambda c, user: _nearest(c, room.occupants[user]))
    recovery = humans_vs_occupants(room, samples)
    users = [u for u in room.users if u is not None]
    assert len(recovery.object_hits) == len(users) > 0
    for (object_id, hit), user in zip(recovery.object_hits.items(), users, strict=True):
        # the lattice is 0.5 m: the nearest candidate of the right posture is within it
        xy = samples.candidates.xy.double().numpy()[_nearest(samples.candidates,
                                                              room.occupants[user])]
        assert hit == (np.linalg.norm(xy - room.occupants[user].position[:2]) <= 0.5), object_id
    assert np.mean(list(recovery.object_hits.values())) > 0.8
    assert set(recovery.occupant_found) == set(users)
    assert all(share in (0.0, 1.0) for share in recovery.occupant_found.values())


def test_humans_elsewhere_or_in_the_wrong_posture_score_zero(rooms):
    room = _served_room(rooms)

    def far(candidates, user):
        xy = candidates.xy.double().numpy()
        gap = np.linalg.norm(xy[:, None] - np.array([o.position[:2] for o in room.occupants]),
                             axis=-1).min(1)
        return int(gap.argmax())  # farthest from every occupant

    recovery = humans_vs_occupants(room, _samples_at(room, far))
    assert not any(recovery.object_hits.values())
    assert all(share == 0.0 for share in recovery.occupant_found.values())
    assert recovery.human_precision == 0.0
    wrong = humans_vs_occupants(room, _samples_at(
        room, lambda c, user: _nearest(c, room.occupants[user], same_posture=False)))
    sitting_users = [i for i, u in enumerate(room.users) if u is not None
                     and room.occupants[u].posture == "sitting"]
    for index in sitting_users:  # near the seat but standing: a miss
        assert not wrong.object_hits[room.scene.objects[index].id]


def test_summary_pools_objects_and_occupants(rooms):
    room = _served_room(rooms)
    hit = humans_vs_occupants(room, _samples_at(room, lambda c, u: _nearest(
        c, room.occupants[u])))
    summary = recovery_summary([hit, hit])
    assert summary["num_rooms"] == 2 and summary["num_objects"] == 2 * len(hit.object_hits)
    assert summary["object_share"] == pytest.approx(np.mean(list(hit.object_hits.values())))
    assert recovery_summary([]) == {"object_share": None, "occupant_share": None,
                                    "human_precision": None, "num_objects": 0,
                                    "num_occupants": 0, "num_rooms": 0}


def test_sample_humans_shapes_determinism_and_errors(rooms, learned):
    room = rooms[0]
    samples = sample_humans(room.scene, learned, num_sweeps=6, burn_in=2, seed=3)
    kept = [o.id for o in room.scene.objects if o.category in learned.classes]
    assert samples.object_ids == kept
    assert samples.object_humans.shape == (4, len(kept)) and len(samples.occupied) == 4
    assert int(samples.object_humans.max()) < len(samples.candidates)
    for row, occupied in zip(samples.object_humans, samples.occupied, strict=True):
        assert set(row.tolist()) == set(occupied.tolist())
    again = sample_humans(room.scene, learned, num_sweeps=6, burn_in=2, seed=3)
    assert np.array_equal(samples.object_humans, again.object_humans)
    assert samples.most_sampled().shape == (len(kept),)
    with pytest.raises(ValueError, match="burn_in"):
        sample_humans(room.scene, learned, num_sweeps=3, burn_in=3)
    with pytest.raises(ValueError, match="no small object of the learned classes"):
        sample_humans(room.scene.without_objects(), learned)


def test_quick_script_writes_both_densities(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path),
                           "--sitting-share", "0.8", "--seat-yaws", "facing", "--sharing", "1.5",
                           "--anneal", "0.2,2", "--learn-sitting-share"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "humans.json").read_text())
    for density in ("location", "features"):
        row = result[density]
        for key in ("object_share", "occupant_share", "human_precision"):
            assert 0.0 <= row[key] <= 1.0 and math.isfinite(row[key]), (density, key)
        assert row["num_objects"] > 10 and row["num_occupants"] > 3
        assert sum(c["num_objects"] for c in row["per_category"].values()) == row["num_objects"]
        gaps = row["theta_vs_occupants"]
        assert len(gaps["per_fold"]) == 2 and gaps["per_class"]
        shares = row["learned_sitting_share"]
        assert len(shares) == 2 and all(0.0 < share < 1.0 for share in shares)
        for key in ("distance_m", "bearing_deg", "orientation_deg"):
            assert gaps[key] == pytest.approx(np.mean([f[key] for f in gaps["per_fold"]]))
            assert 0.0 <= gaps[key] <= (180.0 if key != "distance_m" else 10.0)
    assert result["settings"]["quick"] and result["settings"]["radius_m"] == 0.5
    assert result["settings"]["sitting_share"] == 0.8
    assert result["settings"]["seat_yaws"] == "facing"
    assert result["settings"]["learning"]["sharing"] == 1.5
    assert result["settings"]["learning"]["learn_sitting_share"]
    assert (result["settings"]["learning"]["anneal_start"],
            result["settings"]["learning"]["anneal_iterations"]) == (0.2, 2)
    assert (tmp_path / "humans.png").stat().st_size > 20_000
    assert "object share" in done.stdout
    bad = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path / "x"),
                          "--sitting-share", "1.5"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--sitting-share must be None or a number in (0, 1)" \
        in bad.stderr and not (tmp_path / "x").exists()
    bad = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path / "x"),
                          "--sharing", "-1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "sharing must be a finite number >= 0" in bad.stderr
    for anneal, message in (("0.5", "--anneal: use W0,K"), ("0.5,2,3", "--anneal: use W0,K"),
                            ("0,2", "anneal_start must be a number in (0, 1]")):
        bad = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out",
                              str(tmp_path / "x"), "--anneal", anneal],
                             capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and message in bad.stderr, bad.stderr


def test_theta_agreement_measures_the_gaps_per_class(learned):
    """Theta against itself: no gap; against a copy with every mu_r turned by 170 degrees,
    mu_o by -100 degrees, the median distance doubled, kappa_r ten times and kappa_o a
    hundred times smaller and sigma_d halved: exactly those gaps (wrapped) and log10
    ratios, over the classes with enough objects."""
    same = theta_agreement(learned, learned, min_count=1)
    assert same["num_classes"] == len(learned.classes)
    assert all(same[key] == 0.0 for key in (*GAPS, *RATIOS))
    theta = learned.theta
    turned = dataclasses.replace(learned, theta=AffordanceParams.from_constrained(
        mu_d=theta.mu_d + math.log(2.0), sigma_d=theta.sigma_d / 2,
        mu_r=wrap_angles(theta.mu_r + math.radians(170.0)), kappa_r=theta.kappa_r / 10,
        mu_o=wrap_angles(theta.mu_o - math.radians(100.0)), kappa_o=theta.kappa_o / 100,
        mu_v=theta.mu_v, sigma_v=theta.sigma_v))
    gaps = theta_agreement(learned, turned, min_count=5)
    kept = [name for name, n in zip(learned.classes, learned.counts, strict=True) if n >= 5]
    assert sorted(gaps["per_class"]) == sorted(kept) and gaps["num_classes"] == len(kept) > 0
    medians = {name: math.exp(float(theta.mu_d[m])) for m, name in enumerate(learned.classes)}
    for name, row in gaps["per_class"].items():
        assert row["distance_m"] == pytest.approx(medians[name], rel=1e-5)
        assert row["bearing_deg"] == pytest.approx(170.0, abs=1e-3)
        assert row["orientation_deg"] == pytest.approx(100.0, abs=1e-3)
        assert (row["log10_kappa_r_ratio"], row["log10_kappa_o_ratio"],
                row["log10_sigma_d_ratio"]) == pytest.approx((1.0, 2.0, math.log10(2.0)),
                                                             abs=1e-4)
    assert gaps["log10_kappa_o_ratio"] == pytest.approx(2.0, abs=1e-4)
    assert theta_agreement(learned, turned, min_count=10 ** 6)["distance_m"] is None


def test_pooled_agreement_leaves_out_folds_without_a_comparable_class():
    """The script's pooling of the folds' Theta gaps: means over the folds that compared a
    class, None (never NaN) where none did."""
    spec = importlib.util.spec_from_file_location("humans_vs_truth_script", SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    ratios = dict.fromkeys(RATIOS, 1.0)
    empty = {"per_class": {}, **dict.fromkeys((*GAPS, *RATIOS)), "num_classes": 0}
    gaps_one = {"distance_m": 0.5, "bearing_deg": 10.0, "orientation_deg": 30.0, **ratios}
    one = {"per_class": {"laptop": gaps_one}, **gaps_one, "num_classes": 1}
    gaps_two = {"distance_m": 0.1, "bearing_deg": 20.0, "orientation_deg": 10.0,
                **dict.fromkeys(RATIOS, 0.0)}
    two = {"per_class": {"laptop": gaps_two}, **gaps_two, "num_classes": 1}
    pooled = script.pooled_agreement([one, empty, two])
    assert pooled["distance_m"] == pytest.approx(0.3) and pooled["bearing_deg"] == 15.0
    assert pooled["log10_kappa_r_ratio"] == 0.5
    assert pooled["per_class"]["laptop"]["orientation_deg"] == 20.0
    assert [f["num_classes"] for f in pooled["per_fold"]] == [1, 0, 1]
    nothing = script.pooled_agreement([empty])
    assert nothing["distance_m"] is None and nothing["per_class"] == {}


def test_occupant_candidates_are_the_occupants_in_their_postures(rooms):
    for room in rooms:
        candidates = occupant_candidates(room)
        assert len(candidates) == 3 * len(room.occupants)
        for k, occupant in enumerate(room.occupants):
            block = slice(3 * k, 3 * k + 3)
            np.testing.assert_allclose(candidates.xy[block].numpy(),
                                       np.tile(occupant.position[:2], (3, 1)), atol=1e-6)
            np.testing.assert_allclose(candidates.z[block].numpy(), occupant.position[2],
                                       atol=1e-6)
            np.testing.assert_allclose(candidates.yaw[block].numpy(), occupant.yaw, atol=1e-6)
            poses = SITTING if occupant.posture == "sitting" else STANDING
            assert candidates.pose[block].tolist() == list(poses)
    empty = dataclasses.replace(rooms[0], occupants=())
    with pytest.raises(ValueError, match=rooms[0].scene.id):
        occupant_candidates(empty)


@pytest.mark.parametrize("share", [0.5, 0.9])
def test_occupant_places_give_the_occupants_their_share_of_b_h(rooms, share):
    room = rooms[0]
    lattice = human_candidates(room.scene, 0.5, 4, dtype=torch.float64, sitting_share=0.8)
    occupants = occupant_candidates(room)
    places = occupant_places(lattice, occupants, share)
    assert len(places) == len(lattice) + len(occupants) and places.xy.dtype == torch.float64
    assert torch.equal(places.xy[:len(lattice)], lattice.xy)
    torch.testing.assert_close(places.xy[len(lattice):], occupants.xy.double())
    assert torch.equal(places.pose[len(lattice):], occupants.pose)
    probs = places.log_base().exp()
    assert float(probs.sum()) == pytest.approx(1.0, abs=1e-12)
    assert float(probs[len(lattice):].sum()) == pytest.approx(share, abs=1e-12)
    # uniform within each part: the lattice's sitting share gives way to the weights
    assert torch.unique(probs[:len(lattice)]).numel() == 1
    assert torch.unique(probs[len(lattice):]).numel() == 1
    for bad in (0.0, 1.0, None, "0.5"):
        with pytest.raises(ValueError, match="share"):
            occupant_places(lattice, occupants, bad)


def test_learning_with_occupants_samples_only_them(rooms):
    scenes = [room.scene for room in rooms[:4]]
    sets = {room.scene.id: occupant_candidates(room) for room in rooms[:4]}
    learned = fit_affordances(scenes, num_iterations=2, grid_step=GRID, num_yaws=4,
                              human_sets=sets, progress=False)
    assert learned.humans_trace and learned.chains
    for trace in learned.humans_trace:
        for scene_id, humans in trace.items():
            assert int(humans.max()) < len(sets[scene_id])
    for chain in learned.chains:
        candidates = sets[chain["scene_id"]]
        assert chain["sitting"].tolist() == candidates.is_sitting[chain["h"][chain["z"]]].tolist()
