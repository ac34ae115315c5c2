"""The README's Python examples run as written (so they never rot)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("index", range(len(EXAMPLES)))
def test_readme_example_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # examples write files into the working folder
    exec(compile(EXAMPLES[index], f"README example {index}", "exec"), {})


def test_readme_has_examples():
    assert len(EXAMPLES) >= 2
