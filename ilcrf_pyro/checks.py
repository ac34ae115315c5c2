"""Checks of settings values, shared by the settings types (one wording for every message).

Each raises ``ValueError`` naming the setting (and, with ``where``, where it was given:
a model file, a scene) and the bad value.
"""

from __future__ import annotations

import math


def _prefix(where: str) -> str:
    return f"{where}: " if where else ""


def check_int(name: str, value, low: int, where: str = "") -> int:
    """``value`` if it is an integer (not a bool) >= ``low``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{_prefix(where)}{name} must be an integer >= {low}, got {value!r}")
    return value


def check_positive(name: str, value, where: str = "") -> float:
    """``value`` if it is a finite number (not a bool) > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{_prefix(where)}{name} must be a finite number > 0, got {value!r}")
    return value


def check_fraction(name: str, value, where: str = "") -> float:
    """``value`` if it is a number (not a bool) in [0, 1]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise ValueError(f"{_prefix(where)}{name} must be a number in [0, 1], got {value!r}")
    return value


def check_bool(name: str, value, where: str = "") -> bool:
    """``value`` if it is ``True`` or ``False``."""
    if not isinstance(value, bool):
        raise ValueError(f"{_prefix(where)}{name} must be true or false, got {value!r}")
    return value


__all__ = ["check_bool", "check_fraction", "check_int", "check_positive"]
