"""benchmarks/fit_sections.py: the fit behind audio/structure.py's boundary constants."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
from conftest import ROOT, require_module

from dancegraph.audio import structure as S


def _fit_module():
    require_module("mir_eval")
    spec = importlib.util.spec_from_file_location("fit_sections",
                                                  ROOT / "benchmarks" / "fit_sections.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("fit_sections", mod)
    spec.loader.exec_module(mod)
    return mod


def test_logistic_fit_finds_the_informative_cue():
    F = _fit_module()
    rng = np.random.default_rng(0)
    X = rng.random((600, 3))
    y = (X[:, 1] + 0.05 * rng.standard_normal(600) > 0.8).astype(float)   # cue 1 decides
    w, b = F.fit_logistic(X, y, 1e-3)
    assert int(np.argmax(w)) == 1 and w[1] > 5 * max(abs(w[0]), abs(w[2]))
    p = 1 / (1 + np.exp(-(X @ w + b)))
    # the classes are balanced by weight, so it is the balanced accuracy that is high
    hit = (p > 0.5) == (y > 0)
    assert 0.5 * (hit[y > 0].mean() + hit[y == 0].mean()) > 0.9


def test_boundary_f_and_phrase_f_score_a_perfect_and_a_wrong_answer():
    F = _fit_module()
    ref = np.array([0.0, 10.0, 20.0, 30.0])
    assert F.boundary_f(ref, ref + 0.2, 40.0) == 1.0
    assert F.boundary_f(ref, np.array([0.0, 5.0, 15.0, 25.0]), 40.0) == 0.0
    assert F.phrase_f(ref, ref, 0.5) == 1.0 and F.phrase_f(ref, ref + 2.0, 0.5) == 0.0


def test_score_piece_uses_the_shipped_boundary_choice():
    F = _fit_module()
    n = 24
    X = np.zeros((n, len(S.CUE_NAMES)))
    X[[8, 16], :] = 1.0                              # every cue fires at bars 8 and 16
    bar_t = np.arange(n + 1) * 2.0
    piece = {"X": X, "bar_t": bar_t, "ref": np.array([0.0, 16.0, 32.0]), "dur": 48.0,
             "phrases": np.arange(0, 48, 8.0), "beat": 0.5, "meter": 4}
    w = np.zeros(3 * len(S.CUE_NAMES))
    w[:len(S.CUE_NAMES)] = 1.0
    f3, ph = F.score_piece(piece, w, -5.0, 0.0, 3, 0, 1.0)
    assert f3 == 1.0 and ph == 1.0
