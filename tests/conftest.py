"""Shared test settings, and the ``cornell`` marker for tests that read the real data.

A test marked ``@pytest.mark.cornell`` reads the real Cornell RGB-D features
(:func:`ilcrf_pyro.data.cornell.resolve_root`: ``$ILCRF_CORNELL_ROOT`` or
``../shared/data/cornell_rgbd`` beside the checkout). Where that folder is absent (a
user's machine, a clone on its own) the test is skipped with the reason; where ``$CI``
is set it runs anyway and fails, since CI must see the data.
"""

import os

import pytest
import torch
from _cornell_data import missing_cornell

# The tests run many tiny tensor operations; on this 2-core machine, one intra-op
# thread avoids thread start-up and contention costs that dominate such operations.
torch.set_num_threads(1)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "cornell: reads the real Cornell RGB-D data (skipped where it is absent)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reason = missing_cornell()
    if reason is None or os.environ.get("CI"):
        return
    for item in items:
        if item.get_closest_marker("cornell"):
            item.add_marker(pytest.mark.skip(reason=reason))
