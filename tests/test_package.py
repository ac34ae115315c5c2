"""The public names of the package."""

import subprocess
import sys

import pytest

import ilcrf_pyro


@pytest.mark.parametrize("name", ilcrf_pyro.__all__)
def test_public_names_resolve(name):
    assert getattr(ilcrf_pyro, name) is not None


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_thing"):
        ilcrf_pyro.no_such_thing  # noqa: B018


def test_import_does_not_load_pyro():
    code = "import sys, ilcrf_pyro; print('pyro' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


def test_the_wheel_lists_every_package_and_ships_the_models_folder():
    """pyproject.toml lists the packages (the models/ folder is mapped into the wheel as
    ``ilcrf_pyro.models``): every package folder is listed, and nothing else."""
    import tomllib
    from pathlib import Path

    from ilcrf_pyro.spec import MODELS_DIR

    repo = Path(__file__).resolve().parents[1]
    setuptools = tomllib.loads((repo / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {".".join(path.parent.relative_to(repo).parts)
               for path in (repo / "ilcrf_pyro").rglob("__init__.py")}
    assert sorted(setuptools["packages"]) == sorted(folders | {"ilcrf_pyro.models"})
    assert setuptools["package-dir"] == {"ilcrf_pyro.models": "models"}
    assert setuptools["package-data"] == {"ilcrf_pyro": ["py.typed"],
                                          "ilcrf_pyro.models": ["*.toml"],
                                          "ilcrf_pyro.data": ["*.json"]}
    assert Path(MODELS_DIR).resolve() == (repo / "models").resolve()  # editable: the folder


def test_one_version_everywhere():
    """The version is written once (ilcrf_pyro.__version__): the installed metadata and
    CITATION.cff carry the same."""
    import re
    from importlib.metadata import version
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    assert version("ilcrf-pyro") == ilcrf_pyro.__version__
    citation = (repo / "CITATION.cff").read_text()
    assert re.search(r"^version: (\S+)$", citation, re.M).group(1) == ilcrf_pyro.__version__
    assert "Modeling 3D Environments through Hidden Human Context" in citation


def test_the_metadata_names_the_papers_page():
    from importlib.metadata import metadata

    urls = metadata("ilcrf-pyro").get_all("Project-URL")
    assert "Paper project page, http://pr.cs.cornell.edu/hallucinatinghumans" in urls
