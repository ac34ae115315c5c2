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
