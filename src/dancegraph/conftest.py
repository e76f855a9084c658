"""pytest configuration for the docstring examples (``pytest`` collects them from ``src``).

Every example sees ``np`` (numpy) without importing it, runs in its own temporary
working directory (so examples can write ``dance.bvh`` and the like), and uses a
private cache folder, as the tests under ``tests/`` do. Examples get their data from
:mod:`dancegraph.examples` (a procedural dancer, its motion graph, a short song).
"""

from __future__ import annotations

import numpy as np
import pytest

collect_ignore = ["__main__.py"]       # importing it runs the command line


@pytest.fixture(autouse=True)
def _doctest_sandbox(request, tmp_path_factory, monkeypatch):
    """A private cache and working folder for each docstring example."""
    if not isinstance(request.node, pytest.DoctestItem):
        yield
        return
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(tmp_path_factory.mktemp("cache")))
    monkeypatch.setenv("DANCEGRAPH_NO_PROGRESS", "1")
    monkeypatch.chdir(tmp_path_factory.mktemp("doctest"))
    yield


@pytest.fixture(autouse=True)
def _doctest_names(doctest_namespace):
    """``np`` in every docstring example."""
    doctest_namespace["np"] = np
