"""Retiming a plan whose re-searched run joins the kept entries by a fresh blend.

A retimed plan has no anchors to keep: its entries are renumbered as one chunk of source
frames, and the re-searched runs are spliced in. A run whose length changed used to leave
the kept entries after it with their old frame numbers, overlapping the run's: the
realised plan then stretched the run's last entry (a fresh blend played at σ 3.1) over the
next set and gave that set's segments no time at all (σ 0). Checked on what is played:
the realised entries' times.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from test_direct import _shared

from dancegraph.synth.edit import retime
from dancegraph.synth.plandata import entry_frames
from dancegraph.synth.player import realise_plan


def _retimed():
    graph, _plan, _dance, real = _shared()
    new = retime(real.plan, np.asarray(real.plan.beats) * 1.02, graph=graph,
                 duration=40.0 * 1.02)
    return graph, new


def _odd(real_plan, lo: float = 0.5, hi: float = 2.0) -> list[tuple[int, int, float]]:
    """Entries inside beat sets that play for no time or far off their natural speed."""
    return [(e.set, e.segment, e.sigma) for e in real_plan.entries
            if e.set >= 0 and (e.t_end <= e.t_start or not lo <= e.sigma <= hi)]


def test_a_retimed_plan_with_a_fresh_blend_plays_every_entry():
    graph, new = _retimed()
    assert any(e.blend is not None for e in new.entries)    # the case this is about
    for a, b in zip(new.entries, new.entries[1:], strict=False):
        assert b.origin == a.origin + entry_frames(graph, a)  # one chunk, no overlap
    assert _odd(realise_plan(new, graph).plan) == []


def test_the_check_sees_entries_whose_frames_overlap():
    """The companion: the same plan with the kept entries after the blend numbered as
    before the fix (overlapping the blend's frames) fails the check."""
    graph, new = _retimed()
    entries = list(new.entries)
    k = next(i for i, e in enumerate(entries) if e.blend is not None) + 1
    back = entry_frames(graph, entries[k - 1])
    entries[k:] = [dataclasses.replace(e, origin=e.origin - back) for e in entries[k:]]
    broken = realise_plan(new.replace(entries=tuple(entries)), graph).plan
    assert _odd(broken)


def test_a_retime_whose_runs_cannot_join_searches_on_to_the_end():
    """8 % slower: no chain joined beat set 14's run to the kept segment after it (a
    SearchError before); the run is searched on to the end of the dance, with a note, and
    every entry is played."""
    graph, _plan, _dance, real = _shared()
    new = retime(real.plan, np.asarray(real.plan.beats) * 1.08, graph=graph,
                 duration=40.0 * 1.08)
    assert any("searched again up to the end" in n for n in new.notes)
    r = realise_plan(new, graph)
    assert r.motion.n_frames == round(40.0 * 1.08 * 30)
    assert _odd(r.plan) == []
    p = new.search_params
    for a, b, _z in new.sets:          # every set's chain fits the sigma window as planned
        segs = [e for e in new.entries if e.set >= 0 and e.beat_start == a]
        frames = sum(entry_frames(graph, e) for e in segs)
        assert p.sigma_min - 1e-6 <= (new.beats[b] - new.beats[a]) * graph.fps / frames \
            <= p.sigma_max + 1e-6
