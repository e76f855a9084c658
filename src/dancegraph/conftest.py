"""pytest configuration for the docstring examples (``pytest`` collects them from ``src``).

Every example sees ``np`` (numpy) without importing it, runs in its own temporary
working folder (so examples can write ``dance.bvh`` and the like), and uses a private
cache folder, as the tests under ``tests/`` do. Examples get their data from
:mod:`dancegraph.examples` (a procedural dancer, its motion graph, a short song).

Examples that need an external tool are listed in :data:`NEEDS_TOOL`: without the tool
they are skipped, and under ``DANCEGRAPH_STRICT=1`` (CI) they fail instead, as
``tests/conftest.py``'s ``require_tool`` does.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

collect_ignore = ["__main__.py"]       # importing it runs the command line

#: Docstring examples (by doctest name) that need a tool, and how to look for it.
NEEDS_TOOL: dict[str, str] = {
    "dancegraph.render.video.find_ffmpeg": "ffmpeg",
    "dancegraph.render.video.render": "ffmpeg",
}


def _have(tool: str) -> bool:
    if tool == "ffmpeg":
        from dancegraph.errors import ToolMissingError
        from dancegraph.render.video import find_ffmpeg

        try:
            find_ffmpeg()
        except ToolMissingError:
            return False
        return True
    raise KeyError(tool)


@pytest.fixture(autouse=True)
def _doctest_sandbox(request, tmp_path_factory, monkeypatch):
    """A private cache and working folder for each docstring example; tools checked."""
    if not isinstance(request.node, pytest.DoctestItem):
        yield
        return
    tool = NEEDS_TOOL.get(request.node.name)
    if tool is not None and not _have(tool):
        reason = f"tool not installed: {tool}"
        if os.environ.get("DANCEGRAPH_STRICT") == "1":
            pytest.fail(f"DANCEGRAPH_STRICT=1 and {reason}", pytrace=False)
        pytest.skip(reason)
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(tmp_path_factory.mktemp("cache")))
    monkeypatch.setenv("DANCEGRAPH_NO_PROGRESS", "1")
    monkeypatch.chdir(tmp_path_factory.mktemp("doctest"))
    yield


@pytest.fixture(autouse=True)
def _doctest_names(doctest_namespace):
    """``np`` in every docstring example."""
    doctest_namespace["np"] = np
