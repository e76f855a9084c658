"""BuildParams: every field refuses a value just past its boundary and accepts the boundary."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dancegraph.errors import InputError
from dancegraph.graph.build import build_graph
from dancegraph.graph.params import MAX_FPS, BuildParams

# field -> (accepted boundary values, refused values just past them)
BOUNDARIES: dict[str, tuple[list, list]] = {
    "fps": ([1e-3, MAX_FPS], [0.0, -1.0, MAX_FPS + 1e-9, math.nan, math.inf, "30", True]),
    "min_seconds": ([1e-6, 2.0], [0.0, -0.1, 2.0 + 1e-9, math.nan]),
    "max_seconds": ([0.25, 1e3], [0.25 - 1e-9, 0.0, math.inf]),
    "smooth_seconds": ([0.0, 5.0], [-1e-9, math.nan]),
    "blend_seconds": ([1e-6, 1.0], [0.0, -1.0, math.inf]),
    "weights": ([None, (1.0,), (0.0, 1e-9), {"hips": 0.0, "spine": 2.0}, (("a", 1.0),)],
                [(), (-1e-9, 1.0), (0.0, 0.0), (math.nan,), "abc", {"a": -1.0},
                 np.zeros((2, 2)) + 1]),
    "threshold": ([None, 0.0, 1e9], [-1e-12, math.nan, math.inf]),
    "threshold_percentile": ([0.0, 100.0], [-1e-9, 100.0 + 1e-9, math.nan]),
    "max_out": ([1, 10_000], [0, -1, 2.5, True]),
    "big_percentile": ([0.0, 100.0], [-1e-9, 100.0 + 1e-9]),
    "block": ([1, 1 << 20], [0, -3, 1.0]),
    "refine": ([0, 30], [-1, 0.5]),
    "exact": ([True, False], [1, 0, "yes", None]),
    "neighbours": ([1, 10_000], [0, -1, 2.5, True]),
    "plant_feet": ([True, False], [1, 0, "yes", None]),
}


def test_every_field_has_boundaries():
    assert set(BOUNDARIES) == set(BuildParams.names())


@pytest.mark.parametrize("name", list(BOUNDARIES))
def test_boundary_values(name):
    good, bad = BOUNDARIES[name]
    for v in good:
        p = BuildParams.from_kwargs(**{name: v})
        assert dataclasses.replace(p) == p             # frozen, re-validates
    for v in bad:
        # a max_seconds below min_seconds is reported on min_seconds (the pair's check)
        named = "(max|min)_seconds" if name == "max_seconds" else name
        with pytest.raises(InputError, match=rf"^build parameter {named}="):
            BuildParams.from_kwargs(**{name: v})


def test_defaults_are_the_documented_ones():
    p = BuildParams()
    assert (p.fps, p.min_seconds, p.max_seconds, p.smooth_seconds) == (30.0, 0.25, 2.0, 0.1)
    assert p.blend_seconds == pytest.approx(1 / 3) and p.k == 10 and p.min_gap == 10
    assert (p.weights, p.threshold, p.threshold_percentile) == (None, None, 5.0)
    assert (p.max_out, p.big_percentile, p.block, p.refine) == (4, 50.0, 256, 0)
    assert (p.exact, p.neighbours, p.plant_feet) == (False, 64, False)
    assert BuildParams(blend_seconds=0.01).k == 2        # at least two blended frames


def test_unknown_name_suggests_the_nearest():
    with pytest.raises(InputError, match=r"unknown build parameter 'treshold' "
                                         r"\(did you mean 'threshold'\?\)"):
        BuildParams.from_kwargs(treshold=0.1)
    with pytest.raises(InputError, match="unknown build parameter 'max_outs'"):
        build_graph([], max_outs=3)                     # before looking at the library
    with pytest.raises(InputError, match="build parameter refine=-1"):
        build_graph([], refine=-1)


def test_weights_are_stored_canonically():
    a = BuildParams(weights={"spine": 2, "hips": 1})
    assert a.weights == (("hips", 1.0), ("spine", 2.0))
    assert a == BuildParams(weights=[("spine", 2.0), ("hips", 1.0)])
    assert hash(a) == hash(BuildParams(weights={"hips": 1.0, "spine": 2.0}))
    b = BuildParams(weights=np.array([1, 0, 2]))
    assert b.weights == (1.0, 0.0, 2.0) and b.as_dict()["weights"] == [1.0, 0.0, 2.0]
    assert a.as_dict()["weights"] == [["hips", 1.0], ["spine", 2.0]]
    with pytest.raises(InputError, match="one weight per joint name"):
        BuildParams(weights=[("a", 1.0), ("a", 2.0)])


def test_params_object_and_keywords_agree():
    p = BuildParams(max_out=6, threshold_percentile=7)
    assert BuildParams.from_kwargs(p) == p
    assert BuildParams.from_kwargs(p, max_out=5) == p.replace(max_out=5)
    assert BuildParams.from_graph({**p.as_dict(), "k": 10}) == p
    assert BuildParams.from_strings(["max_out=6", "threshold_percentile=7"]) == p
    assert BuildParams.from_strings(["threshold=none"]).threshold is None
