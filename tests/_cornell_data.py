"""Where the tests find the real Cornell RGB-D data, and what they do without it."""

import os
from pathlib import Path

import pytest

from ilcrf_pyro.data.cornell import resolve_root


def missing_cornell() -> str | None:
    """Why the real Cornell data cannot be read here (``None``: it can)."""
    try:
        resolve_root()
    except FileNotFoundError as error:
        return f"needs the real Cornell RGB-D data: {error}"
    return None


def require_cornell() -> None:
    """Skip the calling test where the real data is absent (fail instead under ``$CI``)."""
    reason = missing_cornell()
    if reason is not None:
        if os.environ.get("CI"):
            pytest.fail(reason + " (CI must see ../shared)")
        pytest.skip(reason)


def real_root() -> Path:
    """The real data folder (:func:`~ilcrf_pyro.data.cornell.resolve_root`); skips the
    calling test where it is absent (:func:`require_cornell`)."""
    require_cornell()
    return resolve_root()


def cornell_marks(source: str) -> tuple:
    """``(pytest.mark.cornell,)`` for example code or a notebook whose ``source`` calls
    ``load_cornell``, else ``()``: the marks of its ``pytest.param``."""
    return (pytest.mark.cornell,) if "load_cornell" in source else ()
