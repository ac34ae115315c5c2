"""Paired bootstraps over groups, shared by labeling's and arrangement's paired comparisons.

The segments of one scene, or the arrangement tasks of one room, are not independent of
each other: a test that treats them as independent (McNemar over segments, Wilcoxon over
tasks) can find a difference that is one room's. These bootstraps resample the groups
(scenes, rooms) with replacement, each drawn group with all its members, so that the
group is the unit of the test. Every draw is seeded (same seed, same p).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Resamples of each paired bootstrap.
NUM_RESAMPLES = 2000


def percentile_p(draws: np.ndarray) -> float:
    """The two-sided percentile p of ``(B,)`` bootstrap draws of a difference: twice the
    smaller tail (draws <= 0 or draws >= 0), one added to its count and to B, so never
    below 2 / (B + 1) and never above 1."""
    draws = np.asarray(draws)
    tail = min(int((draws <= 0).sum()), int((draws >= 0).sum()))
    return float(min(1.0, 2.0 * (tail + 1) / (len(draws) + 1)))


def percentile_summary(draws: np.ndarray) -> dict:
    """``{"p", "ci95"}`` of ``(B,)`` bootstrap draws of a difference: its two-sided
    percentile p (:func:`percentile_p`) and the draws' 2.5 and 97.5 percentiles."""
    return {"p": percentile_p(draws),
            "ci95": [float(np.percentile(draws, 2.5)), float(np.percentile(draws, 97.5))]}


def group_bootstrap(values: Sequence[float] | np.ndarray, groups: Sequence, *,
                    num_resamples: int = NUM_RESAMPLES, seed: int = 0) -> dict | None:
    """The mean of paired differences ``values`` ``(T,)`` under a bootstrap of their
    ``groups`` ``(T,)`` (any hashable labels, e.g. room ids).

    Each of ``num_resamples`` draws takes as many groups as there are, with replacement,
    and averages the values of every member of the drawn groups (a group drawn twice
    counts twice); one ``(B, G)`` draw of group indices, no loop over resamples.

    Returns:
        ``{"mean", "p", "ci95", "num_groups"}``: the mean of ``values``, the draws'
        :func:`percentile_summary` and the number of groups; None where ``values`` is
        empty.

    Raises:
        ValueError: ``values`` and ``groups`` of different lengths, or a value that is
            not finite.
    """
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or len(values) != len(groups):
        raise ValueError(f"group_bootstrap: values and groups must be (T,) of one length, "
                         f"got {values.shape} and {len(groups)}")
    if not np.isfinite(values).all():
        raise ValueError("group_bootstrap: every value must be finite")
    if len(values) == 0:
        return None
    _, member = np.unique(np.asarray(groups), return_inverse=True)
    sums = np.bincount(member, weights=values)
    counts = np.bincount(member).astype(float)
    drawn = np.random.default_rng(seed).integers(len(sums), size=(num_resamples, len(sums)))
    draws = sums[drawn].sum(1) / counts[drawn].sum(1)
    return {"mean": float(values.mean()), **percentile_summary(draws),
            "num_groups": len(sums)}
