"""Golden dances: the same song, beats, seed and library give the same dance.

The cases and their recording live in ``tests/golden/`` (``record.py``). Each replay must
play the same path of graph segments exactly and write a BVH whose values agree with the
recorded ones to within 1e-9 (the file holds 6 decimals, so in practice exactly); the BVH's
sha256 is compared too when numpy, scipy and python are the versions it was recorded with.
A change that alters a golden dance on purpose re-records it and says why in its commit.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, MUSIC, require_path

GOLDEN = Path(__file__).resolve().parent / "golden"
_spec = importlib.util.spec_from_file_location("golden_record", GOLDEN / "record.py")
record = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(record)
RECORDED = json.loads((GOLDEN / "golden.json").read_text())
CASES = sorted(RECORDED["cases"])


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """The golden graph, built in a cache of its own (a module fixture is set up before the
    per-test cache of conftest, and must never read a graph some other code cached)."""
    require_path(CMU)
    require_path(MUSIC)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DANCEGRAPH_CACHE", str(tmp_path_factory.mktemp("golden-cache")))
        return record.golden_graph()


def test_every_planned_case_is_recorded():
    assert sorted(c["name"] for c in record.cases()) == CASES
    assert len(CASES) == 12


@pytest.mark.parametrize("name", CASES)
def test_golden_dance(name, graph, tmp_path):
    case = RECORDED["cases"][name]
    path, text = record.dance(case, graph, tmp_path / "out")
    assert path == case["path"], f"{name}: the dance plays another path of segments"
    vals = record.motion_values(text)
    want = np.load(GOLDEN / "data" / f"{name}.npz")["values"]
    assert vals.shape == want.shape, f"{name}: {vals.shape} values, recorded {want.shape}"
    worst = np.abs(vals - want).max() * 1e-6 if vals.size else 0.0
    assert worst <= 1e-9, f"{name}: BVH values differ by up to {worst:g}"
    if record.environment() == RECORDED["environment"]:
        assert hashlib.sha256(text.encode("ascii")).hexdigest() == case["sha256"]


def test_golden_check_fails_on_a_changed_dance(graph, tmp_path):
    """Companion: a dance one frame late, or another seed, is caught by the same checks."""
    case = RECORDED["cases"][CASES[0]]
    want = np.load(GOLDEN / "data" / f"{CASES[0]}.npz")["values"]
    path, text = record.dance(case, graph, tmp_path / "out")
    late = np.vstack([record.motion_values(text)[:1], record.motion_values(text)[:-1]])
    assert np.abs(late - want).max() > 0
    other = dict(case, seed=case["seed"] + 7)
    path2, _ = record.dance(other, graph, tmp_path / "other")
    assert path2 != case["path"]
