"""Tests, experiments and notebooks use the library through its public names only.

A test that imports or patches a private name (``module._helper``) pins an implementation
detail instead of a behaviour, and breaks when the code is reorganised without any user
seeing a change. The library offers documented seams for what tests and benchmarks
inspect (e.g. :func:`ilcrf_pyro.inference.z_log_weights`,
:func:`ilcrf_pyro.inference.tables.human_row_sums`); this test holds every caller to them.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted([*ROOT.glob("tests/*.py"), *ROOT.glob("experiments/*.py")])
NOTEBOOKS = sorted(ROOT.glob("notebooks/*.ipynb"))


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses(source: str) -> list[str]:
    """``module.name`` for each private name of ``ilcrf_pyro`` that ``source`` imports,
    reads from an imported module, or patches with ``setattr(module, "_name", ...)``."""
    tree = ast.parse(source)
    modules: dict[str, str] = {}  # local name -> ilcrf_pyro module
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ilcrf_pyro"):
            for alias in node.names:
                if _private(alias.name):
                    found.append(f"{node.module}.{alias.name}")
                modules[alias.asname or alias.name] = f"{node.module}.{alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("ilcrf_pyro"):
                    modules[alias.asname or alias.name.split(".")[0]] = alias.name
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in modules:
                found.append(f"{modules[base.id]}.{node.attr}")
        if isinstance(node, ast.Call) and len(node.args) >= 2 and isinstance(
                node.args[1], ast.Constant) and isinstance(node.args[1].value, str) \
                and _private(node.args[1].value) and isinstance(node.args[0], ast.Name) \
                and node.args[0].id in modules:
            found.append(f"{modules[node.args[0].id]}.{node.args[1].value}")
    return sorted(set(found))


def test_the_checker_finds_each_kind_of_private_use():
    assert private_uses("from ilcrf_pyro.inference.updates import _long") == [
        "ilcrf_pyro.inference.updates._long"]
    assert private_uses("from ilcrf_pyro.inference import tables\n"
                        "tables._flat_type_tables(s)") == [
        "ilcrf_pyro.inference.tables._flat_type_tables"]
    assert private_uses("import ilcrf_pyro.spec as spec\nspec._resolve('x')") == [
        "ilcrf_pyro.spec._resolve"]
    assert private_uses("from ilcrf_pyro.inference import sampling\n"
                        "monkeypatch.setattr(sampling, '_x', 1)") == [
        "ilcrf_pyro.inference.sampling._x"]
    assert private_uses("from ilcrf_pyro import spec\nspec.load_model('x')._secret") == []
    assert private_uses("import numpy as np\nnp._private") == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_private_names(path):
    assert private_uses(path.read_text()) == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebooks_use_no_private_names(path):
    cells = json.loads(path.read_text())["cells"]
    code = "\n".join("".join(cell["source"]) for cell in cells if cell["cell_type"] == "code")
    code = "\n".join(line for line in code.splitlines() if not line.lstrip().startswith(("%",
                                                                                        "!")))
    assert private_uses(code) == []
