"""The README's Python examples run as written (so they never rot); those that read the
real Cornell data are marked ``cornell`` (skipped where it is absent)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from _cornell_data import cornell_marks

README = Path(__file__).resolve().parents[1] / "README.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("index", [
    pytest.param(i, marks=cornell_marks(text)) for i, text in enumerate(EXAMPLES)])
def test_readme_example_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # examples write files into the working folder
    exec(compile(EXAMPLES[index], f"README example {index}", "exec"), {})


def test_readme_has_examples():
    assert len(EXAMPLES) >= 2
