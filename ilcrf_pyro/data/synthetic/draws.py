"""Random draws as plain Python numbers.

Every random choice of a room comes from its one ``numpy.random.Generator``, in program
order: a room depends only on (seed, index, room type), and moving a draw changes rooms.
"""

from __future__ import annotations

import numpy as np


def uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """A float in [low, high)."""
    return float(rng.uniform(low, high))


def draw_count(rng: np.random.Generator, span: tuple[int, int]) -> int:
    """An int in ``span``, both ends included (a persona's count range)."""
    return int(rng.integers(span[0], span[1] + 1))
