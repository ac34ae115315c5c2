"""Paired bootstraps over groups: the percentile p, the grouped resampling, the refusals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from ilcrf_pyro.arrangement.evaluation import paired_comparison
from ilcrf_pyro.resampling import group_bootstrap, percentile_p


def test_percentile_p_by_hand():
    assert percentile_p(np.ones(99)) == pytest.approx(2 / 100)  # never below 2 / (B + 1)
    assert percentile_p(np.r_[-np.ones(10), np.ones(89)]) == pytest.approx(2 * 11 / 100)
    assert percentile_p(np.r_[-np.ones(50), np.ones(49)]) == 1.0  # capped
    assert percentile_p(np.zeros(9)) == 1.0  # a draw of 0 is in both tails


def test_group_bootstrap_resamples_whole_groups():
    """Each draw is the mean over the members of G groups drawn with replacement: the
    vectorised draws equal a loop that concatenates the drawn groups' members, from the
    same generator; same seed, same result; another seed, other draws."""
    generator = np.random.default_rng(1)
    groups = np.array(["a"] * 5 + ["b"] * 1 + ["c"] * 3 + ["d"] * 2)
    values = generator.normal(size=len(groups))
    out = group_bootstrap(values, list(groups), num_resamples=300, seed=7)
    names = np.unique(groups)
    drawn = np.random.default_rng(7).integers(len(names), size=(300, len(names)))
    draws = np.array([np.concatenate([values[groups == names[k]] for k in row]).mean()
                      for row in drawn])
    assert out["mean"] == pytest.approx(values.mean())
    assert out["p"] == percentile_p(draws)
    np.testing.assert_allclose(out["ci95"], np.percentile(draws, [2.5, 97.5]), rtol=1e-12)
    assert out["num_groups"] == 4
    assert group_bootstrap(values, groups, num_resamples=300, seed=7) == out
    assert group_bootstrap(values, groups, num_resamples=300, seed=8)["ci95"] != out["ci95"]


def test_one_rooms_tasks_do_not_make_a_difference_significant():
    """Twelve tasks of one room all 1 m worse, one task in each of twelve other rooms
    within +-0.1 m: Wilcoxon over the tasks says p < 0.01, the rooms' bootstrap does not;
    with the same difference in every room both agree."""
    rng = np.random.default_rng(0)
    diff = np.r_[np.ones(12), rng.uniform(-0.1, 0.1, 12)]
    rooms = ["r0"] * 12 + [f"r{k}" for k in range(1, 13)]
    assert stats.wilcoxon(diff).pvalue < 0.01
    assert group_bootstrap(diff, rooms)["p"] > 0.05
    everywhere = np.r_[np.ones(12), np.ones(12) + rng.uniform(-0.1, 0.1, 12)]
    assert group_bootstrap(everywhere, rooms)["p"] < 0.01


def test_group_bootstrap_refuses_bad_input():
    assert group_bootstrap([], []) is None
    with pytest.raises(ValueError, match="values and groups must be"):
        group_bootstrap([1.0, 2.0], ["a"])
    with pytest.raises(ValueError, match="every value must be finite"):
        group_bootstrap([1.0, float("nan")], ["a", "b"])


def test_paired_comparison_reports_the_rooms_bootstrap():
    """Table 3's paired entries carry the rooms' bootstrap p beside Wilcoxon's, over the
    same seed-averaged pairs, and the number of rooms behind them."""
    def row(room, location, seed=0):
        return {"fold": 0, "seed": seed, "room": room, "scenario": "partially_filled",
                "categories": [f"c{location}"], "location_m": location, "height_m": 0.1}

    ours = [row("r0", 1.0 + 0.01 * k) for k in range(12)] + \
        [row(f"r{k}", 1.0) for k in range(1, 13)]
    rng = np.random.default_rng(0)
    other = [dict(r, location_m=r["location_m"] + (1.0 if r["room"] == "r0" else
                                                   rng.uniform(-0.1, 0.1))) for r in ours]
    entry = paired_comparison({"ilcrf": ours, "crf": other}, "ilcrf",
                              scenarios=("partially_filled",))["partially_filled"]["crf"]
    diff = np.array([b["location_m"] - a["location_m"] for a, b in zip(ours, other,
                                                                         strict=True)])
    assert entry["n"] == 24 and entry["num_rooms"] == 13
    assert entry["p_location"] == pytest.approx(stats.wilcoxon(diff).pvalue)
    assert entry["p_location"] < 0.01
    assert entry["p_location_rooms"] == group_bootstrap(diff, [r["room"] for r in ours])["p"]
    assert entry["p_location_rooms"] > 0.05
    assert entry["p_height_rooms"] == 1.0  # every pair ties
