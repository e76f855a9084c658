"""Parameter objects: every field refuses its boundary values; unknown names are named.

The generic tests run over :data:`OBJECTS`: one line per parameter object (the class and,
per field, values just past its bounds). A new parameter object is covered by adding
its line.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dancegraph import limits
from dancegraph._params import Params
from dancegraph.errors import InputError
from dancegraph.synth.params import SearchParams, preset

#: Per field of SearchParams, values that must be refused (each just past a bound,
#: or of the wrong type).
SEARCH_BAD: dict[str, list] = {
    "sigma_min": [0, -0.1, 1.01, math.nan, "0.8"],
    "sigma_max": [0.99, math.inf, None],
    "beam": [0, -1, 2.5, True],
    "branch": [0, 1.5],
    "frontier": [0, -3],
    "rank_bias": [0, -0.5, 1.0001, math.nan],
    "repeat_window": [-1, 0.5],
    "w_sigma": [-1e-9, math.inf],
    "w_repeat": [-0.1],
    "w_intensity": [-0.1],
    "w_transition": [-0.1],
    "w_beat": [-0.1, "1"],
    "beat_width": [0, -0.01],
    "set_seconds": [0, -1.0, math.nan],
    "set_sizes": [(0, 1), (), (1, 1), (1, 2.0), (True,), 4],
    "switch_penalty": [-0.5],
    "max_chain": [0],
    "lead_min": [-0.2],
    "lead_sigma_max": [0.99, 0],
    "snap": [1, "yes", None],
    "anchor_beats": [0],
    "anchor_sigma_min": [0, 1.01],
    "anchor_sigma_max": [0.99],
    "anchor_tolerance": [-0.01],
    "smooth_warp": [1.0],
    "rerank": [0],
    "rerank_max_seconds": [-1.0],
    "distortion": ["linear", None, 2],
    "tolerance": [-0.01, 1.0],
    "retry": [1],
    "calm_ends": ["no"],
    "structure": ["no"],
    "repeats": ["again"],
    "style": [3],
}

#: One line per parameter object: (class, refused values per field).
OBJECTS: list[tuple[type[Params], dict[str, list]]] = [
    (SearchParams, SEARCH_BAD),
]

IDS = [cls.__name__ for cls, _ in OBJECTS]


@pytest.mark.parametrize(("cls", "bad"), OBJECTS, ids=IDS)
def test_every_field_refuses_a_boundary_value(cls, bad):
    assert set(bad) == set(cls.names()), "every field needs its refused values"
    for name, values in bad.items():
        assert values, name
        for v in values:
            with pytest.raises(InputError, match=rf"^{cls.kind} parameter {name}=") as exc:
                cls.from_kwargs(**{name: v})
            assert "\n" not in str(exc.value)


@pytest.mark.parametrize(("cls", "bad"), OBJECTS, ids=IDS)
def test_defaults_are_valid_frozen_and_round_trip_through_strings(cls, bad):
    p = cls()
    assert cls.from_kwargs() == p == cls.from_kwargs(p) == cls.from_kwargs(p.as_dict())
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(p, cls.names()[0], getattr(p, cls.names()[0]))
    texts = []
    for name, v in p.as_dict().items():
        if isinstance(v, tuple):
            texts.append(f"{name}={','.join(str(k) for k in v)}")
        else:
            texts.append(f"{name}={v}")
    assert cls.from_strings(texts) == p


@pytest.mark.parametrize(("cls", "bad"), OBJECTS, ids=IDS)
def test_unknown_names_are_named_with_the_nearest(cls, bad):
    name = cls.names()[-1]
    typo = name + "s"
    with pytest.raises(InputError, match=rf"unknown {cls.kind} parameter '{typo}' "
                                         rf"\(did you mean '{name}'\?\)"):
        cls.from_kwargs(**{typo: 1})
    with pytest.raises(InputError, match=rf"unknown {cls.kind} parameter 'zzz' \(valid: "):
        cls.from_strings(["zzz=1"])
    with pytest.raises(InputError, match="expected NAME=VALUE"):
        cls.from_strings([name])
    with pytest.raises(InputError, match="unknown"):
        cls().replace(**{typo: 1})


def test_search_params_messages_and_parsing():
    with pytest.raises(InputError, match=r"^unknown search parameter 'w_beats' "
                                         r"\(did you mean 'w_beat'\?\)$"):
        SearchParams.from_kwargs(w_beats=2)
    with pytest.raises(InputError, match=r"^search parameter beam=0: must be >= 1$"):
        SearchParams(beam=0)
    # a huge beam was accepted and the search grew without bound (the web app's cancel
    # could not stop it): it is refused up front
    with pytest.raises(InputError, match=r"^search parameter beam=100000: must be <= 1024$"):
        SearchParams(beam=100_000)
    assert SearchParams(beam=1024).beam == 1024
    with pytest.raises(InputError, match=r"search parameter beam='x': expected int"):
        SearchParams.from_strings(["beam=x"])
    p = SearchParams.from_strings(["set_sizes=2,4", "snap=false", "set_seconds=none",
                                   "sigma_min=0.9", "beam=4"])
    assert p.set_sizes == (2, 4) and p.snap is False and p.set_seconds is None
    assert p.sigma_min == 0.9 and p.beam == 4
    # Ints given for float fields are stored as floats; lists for tuples as tuples.
    q = SearchParams(sigma_max=2, set_sizes=[1, 2])
    assert isinstance(q.sigma_max, float) and q.set_sizes == (1, 2)
    assert SearchParams(sigma_min=1, sigma_max=1).sigma_min == 1.0     # the bounds included
    assert SearchParams(rank_bias=1).rank_bias == 1.0


def test_search_params_defaults_are_the_dance_defaults():
    # The values every golden dance was made with (changing one changes dances).
    assert SearchParams().as_dict() == {
        "sigma_min": 0.8, "sigma_max": 1.25, "beam": 16, "branch": 3, "frontier": 6,
        "rank_bias": 0.5, "repeat_window": 8, "w_sigma": 2.0, "w_repeat": 1.0,
        "w_intensity": 2.0, "w_transition": 0.4, "w_beat": 1.0, "beat_width": 0.08,
        "set_seconds": None, "set_sizes": (1, 2, 3, 4), "switch_penalty": 0.5, "max_chain": 16,
        "lead_min": 0.2, "lead_sigma_max": 6.0, "snap": False, "anchor_beats": True,
        "anchor_sigma_min": 0.85, "anchor_sigma_max": 1.18, "anchor_tolerance": 0.35,
        "smooth_warp": True, "rerank": 8, "rerank_max_seconds": 90.0, "distortion": "log",
        "tolerance": 0.02, "retry": True, "calm_ends": True,
        "structure": True, "repeats": "vary", "style": ()}


def test_the_paper_preset_is_the_papers_search_and_leaves_the_default_alone():
    p = SearchParams.paper()
    assert p.set_sizes == (1,) and p.distortion == "eq5" and (p.sigma_min, p.sigma_max) == (0.5, 2)
    for off in ("w_intensity", "w_repeat", "w_beat", "w_transition"):
        assert getattr(p, off) == 0.0
    assert p.rerank == 1 and not (p.retry or p.snap or p.anchor_beats or p.smooth_warp
                                  or p.calm_ends)
    assert SearchParams.paper(beam=4).beam == 4 and SearchParams.paper(beam=4).set_sizes == (1,)
    assert SearchParams().distortion == "log" and SearchParams().set_sizes == (1, 2, 3, 4)
    with pytest.raises(InputError, match="did you mean"):
        SearchParams.paper(tolerence=0.1)
    assert preset("paper").tracker_params == {"zero_phase": False}
    assert not preset("paper").foot_lock and preset("default").foot_lock
    with pytest.raises(InputError, match="unknown preset 'papr'"):
        preset("papr")


def test_limits_are_consistent():
    lo, hi = limits.SIGMA_WINDOW
    assert (SearchParams().sigma_min, SearchParams().sigma_max) == (lo, hi)
    assert 0 < lo <= 1 <= hi
    for bounds in (limits.BPM_RANGE, limits.RATE_RANGE):
        assert 0 < bounds[0] < bounds[1] and limits.in_range(bounds[0], bounds)
        assert not limits.in_range(bounds[1] * 1.01, bounds)
        assert not limits.in_range(np.nan, bounds)
    assert limits.describe(limits.BPM_RANGE) == "20-400"


def test_readme_lists_every_search_parameter_of_both_presets():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    found = {m[0]: (m[1].strip(), m[2].strip()) for m in re.findall(
        r"^\| `(\w+)`[^|]*\| ([^|]+) \| ([^|]+) \|", text, re.M)}
    assert set(SearchParams.names()) <= set(found)

    def text_of(v):
        if isinstance(v, tuple):
            return ",".join(map(str, v)) or "()"
        if isinstance(v, bool) or v is None:
            return str(v).lower()
        return f"{v:g}" if isinstance(v, float) else str(v)

    for name in SearchParams.names():
        paper, default = found[name]
        assert paper.split(" ")[0] == text_of(getattr(SearchParams.paper(), name)), name
        assert default == text_of(getattr(SearchParams(), name)), name
