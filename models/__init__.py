"""The shipped model variants: the ``*.toml`` files of this folder (no code).

The build maps this folder to the package ``ilcrf_pyro.models`` (``pyproject.toml``), so
a wheel ships the files inside ``ilcrf_pyro`` and :func:`ilcrf_pyro.spec.load_model`
reads them with :mod:`importlib.resources`, installed or in a checkout.
"""
