"""Execute every notebook in ``notebooks/`` top to bottom (issue 6, section 5).

Each runs with its own small settings in a fresh ``python3`` kernel (the venv's
ipykernel), in a temporary working directory, with ``OMP_NUM_THREADS=1``; any cell error
fails the test. Outputs are never written back: the committed notebooks stay clean.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from _cornell_data import cornell_marks

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
#: The notebooks to run, those that read the real Cornell data marked ``cornell``.
RUNS = [pytest.param(p, id=p.stem, marks=cornell_marks(p.read_text(encoding="utf-8")))
        for p in NOTEBOOKS]
TIMEOUT_S = 120  # per cell; each notebook runs in < 2 minutes in all


def test_there_are_four_notebooks():
    assert [p.stem[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_clean(path):
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, \
                f"{path.name}: outputs must not be committed"


@pytest.mark.parametrize("path", RUNS)
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # the kernel inherits the environment
    notebook = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(notebook, timeout=TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [output for cell in notebook.cells if cell.cell_type == "code"
              for output in cell.outputs if output.output_type == "error"]
    assert not errors
