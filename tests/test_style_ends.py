"""``--style`` holds before the first beat and after the last: the calm start and the
settle keep to the style (issue 12: every non-transition segment from the style's clips);
and a re-roll keeps the style of the section it re-rolls.

Before the fix the settle of every ``--style calm`` dance below played ``party`` or
``groove`` (party clips) after the last beat: the settle and the calm start were searched
on the whole graph.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_choreo_structure import _song, _tagged_graph

from dancegraph.audio.sources import beats_from_times
from dancegraph.audio.structure import Section
from dancegraph.examples import example_graph
from dancegraph.synth.beam import Uniforms, lead_in
from dancegraph.synth.edit import make_plan, regenerate
from dancegraph.synth.research import segment_styles
from dancegraph.synth.search import choreograph
from dancegraph.synth.tables import graph_tables

TAGS = {"warmup": ["calm"], "chill": ["calm"], "groove": ["party"], "party": ["party"],
        "finale": ["party", "calm"]}
SHIFT = 3.0                     # seconds of intro before the first beat
TAIL = 3.0                      # seconds after the last beat


def _late_song():
    """The A B A song of test_choreo_structure with a 3.5 s intro and a 3 s tail."""
    beats, st = _song()
    times = np.asarray(beats.times) + SHIFT
    down = np.asarray(st.downbeats) + SHIFT
    b = dataclasses.replace(beats_from_times(times, down, np.ones(len(times)), "file"),
                            meter=4)
    s = dataclasses.replace(
        st, beats=times, downbeats=down, bars=st.bars + SHIFT, end=st.end + SHIFT,
        phrases=[(a + SHIFT, e + SHIFT) for a, e in st.phrases],
        sections=[Section(x.start + SHIFT, x.end + SHIFT, x.label) for x in st.sections])
    return b, s


def _outside(report, style: str) -> list[tuple[str, float]]:
    return [(r["clip"], r["t_start"]) for r in report["segments"]
            if not r["transition"] and style not in TAGS[r["clip"]]]


@pytest.mark.parametrize("style", ["calm", "party"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_calm_start_and_settle_keep_to_the_style(tmp_path, style, seed):
    g = _tagged_graph(tmp_path, TAGS)
    beats, st = _late_song()
    rep = choreograph(beats, g, rng=np.random.default_rng(seed), duration=float(st.end) + TAIL,
                      structure=st, baseline=False, style=(style,)).report
    danced_after = rep["segments"][-1]["t_end"] > float(st.end) + 1.0
    held = any("the last pose is held" in n for n in rep["notes"])
    assert danced_after != held          # a settle in the style, or a note that none fits
    assert _outside(rep, style) == []
    assert rep["metrics"]["style_compliance"] == 1.0


def test_the_check_sees_a_segment_of_another_style(tmp_path):
    """The companion: the same check on a dance given another style fails."""
    g = _tagged_graph(tmp_path, TAGS)
    beats, st = _late_song()
    rep = choreograph(beats, g, rng=np.random.default_rng(0), duration=float(st.end) + TAIL,
                      structure=st, baseline=False, style=("party",)).report
    assert _outside(rep, "calm")


def test_lead_in_keeps_to_the_allowed_segments():
    """The calm start before segment ``first`` uses only ``allowed`` segments (None when
    none of them leads into it)."""
    tab = graph_tables(example_graph())
    seen = 0
    for first in range(tab.n):
        free = lead_in(tab, first, 1.0, 1.6, 0.5, Uniforms(np.random.default_rng(0)))
        if not free:
            continue
        used = {d for d, _e in free}
        others = frozenset(range(tab.n)) - used
        kept = lead_in(tab, first, 1.0, 1.6, 0.5, Uniforms(np.random.default_rng(0)), others)
        assert kept is None or not ({d for d, _e in kept} & used)
        assert lead_in(tab, first, 1.0, 1.6, 0.5, Uniforms(np.random.default_rng(0)),
                       frozenset()) is None
        seen += 1
    assert seen >= 3


def _section_styles(plan, graph, tags, a: float, b: float) -> set:
    return {tags[e.segment] for e in plan.entries
            if e.segment >= 0 and not graph.segments[e.segment].transition
            and a <= plan.beats[e.beat_start] < b - 1e-6}


@pytest.mark.parametrize("seed", [0, 3])
def test_a_re_roll_inside_a_section_keeps_its_style(tmp_path, seed):
    """Without a style asked for, re-rolling part of a section of a default dance (one
    style per section) plays the section's style; before, 5 of these 16 re-rolls put
    calm clips into a party section."""
    g = _tagged_graph(tmp_path, {"warmup": "calm", "chill": "calm", "groove": "party",
                                 "party": "party", "finale": ["party", "calm"]})
    tags = segment_styles(g)
    beats, st = _song()
    plan, _ = make_plan(beats, g, seed=seed, duration=float(st.end) + 0.5, structure=st,
                        baseline=False)
    for sec in st.sections:
        before = _section_styles(plan, g, tags, sec.start, sec.end)
        assert len(before) == 1
        for r in range(4):
            new = regenerate(plan, sec.start + 3, sec.start + 6, seed=r, graph=g)
            assert _section_styles(new, g, tags, sec.start, sec.end) == before
