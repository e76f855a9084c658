"""What fits at an entry (``candidates``) and putting it there (``replace``), issue 13."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_direct import _beyond, _changed_span, _locality_violations, _same, _shared

from dancegraph.errors import InputError
from dancegraph.synth.alternatives import MAX_LISTED, block_span, fresh_joins
from dancegraph.synth.choreography import locality_margin, realise_plan
from dancegraph.synth.edit import candidates, replace
from dancegraph.synth.splice import fresh_blend
from dancegraph.synth.tables import graph_tables


def _listing(real, graph):
    return {i: candidates(real.plan, i, graph=graph, limit=None)
            for i, e in enumerate(real.plan.entries) if e.blend is None}


def test_most_regular_segments_of_a_shared_dance_have_alternatives():
    """A choreographer clicking a move gets something: on the 40 s shared dance at least
    half of the regular segments list a candidate (before: 1 of 105 on a 105 s dance)."""
    graph, plan, dance, real = _shared()
    tab = graph_tables(graph)
    found = _listing(real, graph)
    regular = [i for i in found if not tab.trans[real.plan.entries[i].segment]]
    with_one = [i for i in regular if found[i].total > 0]
    assert len(with_one) >= 0.5 * len(regular), (len(with_one), len(regular))
    joins = {j for c in found.values() for x in c for j in x["join"].split(" / ")}
    assert {"edge", "transition", "fresh blend"} <= joins


def test_every_listed_candidate_obeys_the_rules():
    """Each candidate is another segment, its σ in the window, its joins graph edges,
    graph transitions or fresh blends within the graph's threshold (recomputed on their
    own), ranked by cost; the cap holds and the total counts them all."""
    graph, plan, dance, real = _shared()
    tab = graph_tables(graph)
    p = real.plan.search_params
    thr = graph.stats["distance_threshold"]
    for i, found in _listing(real, graph).items():
        e = real.plan.entries[i]
        assert found.total == len(found)
        capped = candidates(real.plan, i, graph=graph)
        assert len(capped) == min(MAX_LISTED, found.total) and capped.total == found.total
        assert [c["segment"] for c in capped] == [c["segment"] for c in found[:MAX_LISTED]]
        assert [c["cost"] for c in found] == sorted(c["cost"] for c in found)
        for c in found:
            assert c["segment"] != e.segment
            lo, hi = (p.sigma_min, p.sigma_max) if e.set >= 0 else (1.0, p.lead_sigma_max)
            assert lo - 1e-4 <= c["sigma"] <= hi + 1e-4
            chain = c["chain"]
            assert c["segment"] in chain and len(chain) <= 3
            for b in c["blend"]:
                assert (b.source, b.target) not in tab.edge_of
                again = fresh_blend(graph, b.source, b.target)       # slack 1: the threshold
                assert again is not None and again[1] <= thr
                g = again[0]
                assert (g.source, g.target, g.k, g.a0, g.b0) == (b.source, b.target, b.k,
                                                                 b.a0, b.b0)
                assert np.allclose((g.theta, g.x0, g.z0), (b.theta, b.x0, b.z0), atol=1e-9)
            seq = [s for s in chain if s >= 0]
            for a, b in zip(seq, seq[1:], strict=False):
                assert (a, b) in tab.edge_of


def test_fresh_joins_follow_the_graph_build_rule():
    """No blend from or into a transition; no same-clip time skip; a natural successor
    is an edge, not a fresh blend; what passes is within the threshold."""
    graph, *_ = _shared()
    tab = graph_tables(graph)
    segs = graph.segments
    t = next(i for i in range(tab.n) if tab.trans[i])
    r = next(i for i in range(tab.n) if not tab.trans[i] and tab.succ[i])
    nat = next(d for d, _e in tab.succ[r] if not tab.trans[d])
    assert segs[nat].clip == segs[r].clip and segs[nat].start == segs[r].stop
    assert fresh_joins(graph, [(t, r), (r, t), (r, nat)]) == [None, None, None]
    regular = [d for d in range(tab.n) if not tab.trans[d]]
    pairs = [(a, d) for a in regular[:40] for d in regular]
    out = fresh_joins(graph, pairs)
    assert sum(x is not None for x in out) > 40       # the library has joins to offer
    for (a, b), x in zip(pairs, out, strict=True):
        if x is not None:
            assert x[1] <= 1.0
            assert not (segs[a].clip == segs[b].clip
                        and abs(x[0].b0 - x[0].a0) < graph.build_params.min_gap)


def test_a_fresh_blend_entry_has_no_candidates_of_its_own():
    graph, plan, dance, real = _shared()
    cands = {i: candidates(real.plan, i, graph=graph) for i in range(len(real.plan.entries))
             if real.plan.entries[i].blend is None}
    # Make a plan with a fresh blend: replace by a candidate that needs one.
    i, c = next((i, x) for i, found in cands.items() for x in found if x["blend"])
    new = replace(real.plan, i, c["segment"], graph=graph)
    k = next(j for j, e in enumerate(new.entries) if e.blend is not None)
    with pytest.raises(InputError, match="fresh blend"):
        candidates(new, k, graph=graph)


def _pick(found: dict, real, graph) -> list[tuple[int, dict]]:
    """A fresh-blend candidate, a transition pair, an edge-joined one and the calm
    start's: far enough apart to be checked one by one."""
    picks: list[tuple[int, dict]] = []
    wanted = [lambda c: "fresh blend" in c["join"],
              lambda c: "transition" in c["join"] and "fresh blend" not in c["join"],
              lambda c: c["join"] in ("edge / edge", "start / edge", "edge / end",
                                      "start / transition")]
    for want in wanted:
        for i, cs in sorted(found.items()):
            c = next((c for c in cs if want(c)), None)
            if c is not None and all(abs(i - j) > 3 for j, _ in picks):
                picks.append((i, c))
                break
    return picks


def test_replacing_listed_candidates_realises_and_stays_local():
    """Several listed candidates of a real dance (one needing a fresh blend, one a
    transition pair): ``replace`` puts each there, the dance realises (incrementally the
    same as from scratch), the block's frames change, and beyond the locality margin of
    the changed sets every rotation and the root path keep their bytes."""
    graph, plan, dance, real = _shared()
    found = _listing(real, graph)
    picks = _pick(found, real, graph)
    assert len(picks) >= 2 and any("fresh blend" in c["join"] for _i, c in picks)
    for i, c in picks:
        new = replace(real.plan, i, c["segment"], graph=graph)
        lo, hi = block_span(real.plan, graph, i)
        played = [e.segment for e in new.entries]
        assert c["segment"] in played
        assert len(new.entries) == len(real.plan.entries) - (hi - lo) + len(c["chain"])
        r = realise_plan(new, graph, previous=real)
        assert r.motion.n_frames == new.n_frames
        assert _same(r.motion, realise_plan(new, graph).motion)
        a, b = _changed_span(new)
        fps = new.fps
        margin = locality_margin(r.plan, graph)
        lo_f, hi_f = _beyond(a, b, margin, fps, new.n_frames)
        assert lo_f > 0 or hi_f < new.n_frames
        assert _locality_violations(real, r, a, b, margin) == [], (i, c)
        inside = slice(int(a * fps) + 1, int(b * fps) - 1)
        assert not np.array_equal(r.unlocked.rotations[inside],
                                  real.unlocked.rotations[inside])
        # σ of the entry's set as listed.
        e_new = next(e for e in r.plan.entries if e.segment == c["segment"]
                     and e.set == real.plan.entries[i].set)
        assert math.isclose(e_new.sigma, c["sigma"], abs_tol=2e-3) or e_new.set < 0
