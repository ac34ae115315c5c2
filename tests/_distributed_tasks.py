"""Task functions for tests/test_distributed.py, in a module that Dask workers can import
(the tests folder is on their ``sys.path``, inherited from pytest's)."""

from __future__ import annotations

import os
from pathlib import Path


def square(x: int, *, fail: bool = False) -> int:
    """``x * x``; raises ``ValueError`` with ``fail``."""
    if fail:
        raise ValueError(f"cannot square {x}")
    return x * x


def logged_square(x: int, log: str) -> dict:
    """``{"x": x, "square": x * x}``; appends ``x`` to the file ``log`` (counts the calls,
    from any process)."""
    with Path(log).open("a") as handle:
        handle.write(f"{x}\n")
    return {"x": x, "square": x * x}


def process_id() -> int:
    return os.getpid()


def environment(name: str) -> str | None:
    """The worker process's value of the environment variable ``name``."""
    return os.environ.get(name)


def shifted_length(data: bytes, shift: int) -> int:
    """``len(data) + shift``."""
    return len(data) + shift
