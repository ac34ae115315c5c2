"""Checks of settings values, shared by the settings types (one wording for every message).

Each raises ``ValueError`` naming the setting (and, with ``where``, where it was given:
a model file, a scene) and the bad value.
"""

from __future__ import annotations

import math

import torch

#: The default device of every chain.
CPU = torch.device("cpu")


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


def check_nonnegative(name: str, value, where: str = "") -> float:
    """``value`` as a float if it is a finite number (not a bool) >= 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0:
        raise ValueError(f"{_prefix(where)}{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def check_fraction(name: str, value, where: str = "") -> float:
    """``value`` if it is a number (not a bool) in [0, 1]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise ValueError(f"{_prefix(where)}{name} must be a number in [0, 1], got {value!r}")
    return value


def check_in_interval(name: str, value, low: float, high: float, where: str = "") -> float:
    """``value`` as a float if it is a number (not a bool) in the interval (low, high]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not low < value <= high:
        raise ValueError(f"{_prefix(where)}{name} must be a number in ({low}, {high}], got "
                         f"{value!r}")
    return float(value)


def check_share(name: str, value, where: str = ""):
    """``value`` if it is None or a number (not a bool) strictly between 0 and 1 (a
    probability that leaves mass to the alternative)."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                              or not 0 < value < 1):
        raise ValueError(f"{_prefix(where)}{name} must be None or a number in (0, 1), got "
                         f"{value!r}")
    return value


def check_choice(name: str, value, choices, where: str = ""):
    """``value`` if it is one of ``choices`` (a sequence of names)."""
    if value not in choices:
        raise ValueError(f"{_prefix(where)}{name} must be one of {tuple(choices)}, got "
                         f"{value!r}")
    return value


def check_bool(name: str, value, where: str = "") -> bool:
    """``value`` if it is ``True`` or ``False``."""
    if not isinstance(value, bool):
        raise ValueError(f"{_prefix(where)}{name} must be true or false, got {value!r}")
    return value


__all__ = ["check_bool", "check_choice", "check_fraction", "check_int", "check_positive",
           "check_share"]


def check_device(value, where: str = "") -> torch.device:
    """``value`` (a ``torch.device`` or a name such as ``"cpu"``, ``"cuda"``, ``"cuda:1"``)
    as a ``torch.device`` that this machine has; ``"cuda"`` means the current CUDA device.

    Raises:
        ValueError: not a device name, or a device that torch does not see here (CUDA
            without a CUDA device, an index past ``torch.cuda.device_count()``, MPS
            without MPS).
    """
    try:
        device = torch.device(value)
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"{_prefix(where)}device must be a torch device such as 'cpu' or "
                         f"'cuda', got {value!r}") from error
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(f"{_prefix(where)}device {str(device)!r}: torch sees no CUDA "
                             f"device on this machine (torch {torch.__version__})")
        if device.index is not None and device.index >= count:
            raise ValueError(f"{_prefix(where)}device {str(device)!r}: this machine has "
                             f"{count} CUDA device(s), 0 to {count - 1}")
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"{_prefix(where)}device 'mps': torch sees no MPS device here")
    elif device.type not in ("cpu", "cuda", "mps"):
        raise ValueError(f"{_prefix(where)}device {str(device)!r}: ilcrf-pyro runs on 'cpu', "
                         "'cuda' or 'mps'")
    return device
