"""Shared fixtures: where the real data lives, and strict-mode skipping.

Tests that need ``../shared/data`` or an external tool call :func:`require_path`
or :func:`require_tool`. Outside CI they skip with the reason; under
``DANCEGRAPH_STRICT=1`` (set by .ci/run) they fail instead, so CI cannot pass by
skipping.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("DANCEGRAPH_SHARED", ROOT.parent / "shared")).resolve()
DATA = SHARED / "data"
MOCAP = DATA / "mocap"
CMU = MOCAP / "cmu"
MUSIC = DATA / "music"
STRICT = os.environ.get("DANCEGRAPH_STRICT") == "1"


def _missing(reason: str) -> None:
    if STRICT:
        pytest.fail(f"DANCEGRAPH_STRICT=1 and {reason}", pytrace=False)
    pytest.skip(reason)


def require_path(path: Path) -> Path:
    """Return ``path`` if it exists; else skip (or fail under DANCEGRAPH_STRICT=1)."""
    if not Path(path).exists():
        _missing(f"shared data not found: {path}")
    return Path(path)


def require_tool(name: str) -> str:
    """Return the path of executable ``name``; else skip (or fail when strict)."""
    found = shutil.which(name)
    if not found:
        _missing(f"tool not installed: {name}")
    return found  # type: ignore[return-value]


def require_module(name: str):
    """Import and return module ``name``; else skip (or fail when strict)."""
    try:
        return __import__(name)
    except ImportError as exc:
        _missing(f"python module not installed: {name} ({exc})")


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Every test gets its own cache folder, so tests never share or leak state."""
    from dancegraph._util import cache_dir

    monkeypatch.setenv("DANCEGRAPH_CACHE", str(tmp_path_factory.mktemp("cache")))
    monkeypatch.setenv("DANCEGRAPH_NO_PROGRESS", "1")
    cache_dir()  # tag it as a dancegraph cache, as first use does


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    return require_path(CMU)


@pytest.fixture(scope="session")
def music_dir() -> Path:
    return require_path(MUSIC)
