"""The foot skating of an edit's joins vs the library's 95th percentile (issue 13)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph.audio.sources import beats_from_times as _beats_obj
from dancegraph.examples import example_beats, example_graph, example_motion
from dancegraph.metrics.motion import foot_skate
from dancegraph.motion.contacts import find_legs, foot_contacts
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.pipeline import load_graph
from dancegraph.synth.choreography import plan_report, realise_plan
from dancegraph.synth.edit import make_plan, regenerate
from dancegraph.synth.joinskate import (
    _per_frame,
    absorbing_spans,
    join_skating,
    library_percentile,
    library_skate,
)


def test_the_library_windows_are_foot_skate_of_each_window():
    """Every window's value is ``foot_skate`` of those frames of a clip (contacts as
    detected on the whole clip), and the windows never cross a clip's end."""
    graph = example_graph()
    lib = library_skate(graph)
    legs = find_legs(graph.skeleton)
    offs = np.asarray(graph.clip_offsets)
    c = int(np.argmax(np.diff(offs)))
    m = graph.frames(np.arange(offs[c], offs[c + 1]))
    pos = forward_kinematics(m)
    con = foot_contacts(pos, graph.fps, legs)
    n = 20
    w = lib.windows(n)
    sizes = np.diff(offs)
    assert len(w) <= sum(max(0, int(z) - n + 1) for z in sizes)
    before = sum(int(offs[k + 1] - offs[k]) - n + 1 for k in range(c)
                 if offs[k + 1] - offs[k] >= n)
    cnt = np.diff(lib.count[c])
    for s in (0, 7, len(pos) - n):
        if cnt[s:s + n].sum() == 0:
            continue
        ok_before = sum(1 for q in range(s) if cnt[q:q + n].sum() > 0)
        # foot_skate's gradient at a window's ends uses the frames beyond it: compare with
        # the window cut out of the whole clip's speeds.
        want = _window_skate(pos, con, legs, graph.fps, s, n)
        assert w[before + ok_before] == pytest.approx(want, rel=1e-9)
    assert library_percentile(graph, 1.0) >= np.median(lib.windows(30))


def _window_skate(pos, con, legs, fps, s, n) -> float:
    """foot_skate of frames s:s+n, speeds taken on the whole clip (central differences)."""
    total = count = 0.0
    for li, leg in enumerate(legs):
        for k, j in enumerate((leg.ankle, leg.toe)):
            v = np.linalg.norm(np.gradient(pos[:, j][:, [0, 2]], axis=0), axis=-1) * fps
            mask = con[s:s + n, li, k]
            total += float(v[s:s + n][mask].sum())
            count += int(mask.sum())
    return total / count


def test_the_per_frame_sums_are_foot_skate():
    m = example_motion("warmup")
    pos, legs = forward_kinematics(m), find_legs(m.skeleton)
    con = foot_contacts(pos, m.fps, legs)
    s, c = _per_frame(pos, m.fps, legs, con)
    assert s.sum() / c.sum() == pytest.approx(foot_skate(pos, m.fps, legs, con), rel=1e-12)


def test_a_fresh_dance_has_no_join_and_an_edit_one_per_absorbed_offset():
    graph = example_graph()
    plan, _ = make_plan(example_beats(), graph, seed=0)
    real = realise_plan(plan, graph)
    assert absorbing_spans(real.plan) == []
    assert plan_report(real, graph, baseline=False)["locality"]["joins"] == []
    new = realise_plan(regenerate(real.plan, 3.6, 4.4, seed=7, graph=graph), graph,
                       previous=real)
    spans = absorbing_spans(new.plan)
    drift = [i for i, e in enumerate(new.plan.entries) if e.drift is not None]
    assert [i for lo, hi in spans for i in range(lo, hi)] == drift
    rep = plan_report(new, graph, baseline=False)
    assert len(rep["locality"]["joins"]) == len(spans)
    for j in rep["locality"]["joins"]:
        assert (not j["within"]) == any(f"{j['t_start']:.2f}-" in n for n in rep["notes"])


@functools.cache
def _shared():
    graph = load_graph(require_path(CMU), fps=30.0)
    t = 0.4 + 60 / 112 * np.arange(int(89 / (60 / 112)))
    beats = _beats_obj(t, t[::4], (np.arange(len(t)) % 4 == 0).astype(float), "grid")
    plan, _ = make_plan(beats, graph, seed=0, duration=90.0, baseline=False)
    return graph, realise_plan(plan, graph)


EDITS = [(15.0, 30.0, 5), (40.0, 55.0, 11), (60.0, 72.0, 3), (8.0, 20.0, 7)]


@functools.cache
def _edited(t0, t1, seed):
    graph, real = _shared()
    r = realise_plan(regenerate(real.plan, t0, t1, seed=seed, graph=graph), graph,
                     previous=real)
    return r, join_skating(r.plan, graph, r.motion, r.contacts)


@pytest.mark.parametrize("t0, t1, seed", EDITS)
def test_joins_skate_within_the_librarys_95th_percentile(t0, t1, seed):
    """On the shared library, 12-15 s regenerates of a 90 s dance: each join (the span
    absorbing the kept segments' placement offset) skates less on average than the
    library's 95th percentile over windows of its length (true of all 20 joins of 20
    edits of 4 dances measured: BENCHMARKS.md, *Join skating*). Its worst 1 s is not
    always within the library's 1 s 95th percentile (19/20 there; here the first edit's
    is 0.199 against 0.192, the others' 0.07-0.14), so that is not asserted: the
    report's notes must say it."""
    graph, _real = _shared()
    r, joins = _edited(t0, t1, seed)
    assert joins, "the edit absorbed no placement offset"
    for j in joins:
        assert j["offset_m"] > 0.01 or abs(j["offset_deg"]) > 0.5
        assert 0 < j["skate"] <= j["library_p95"], j
        assert j["within"] == (j["peak_1s"] <= j["library_p95_1s"])
    rep = plan_report(r, graph, baseline=False)
    assert rep["locality"]["joins"] == joins
    flagged = [n for n in rep["notes"] if "absorbs a placement offset" in n]
    assert len(flagged) == sum(not j["within"] for j in joins)


def test_a_broken_join_is_flagged():
    """The check is not vacuous: the root displaced by 4 cm a frame over 6 frames in the
    middle of the join (feet in contact sliding with it) takes its worst 1 s well over
    the library's 95th percentile, and the report's notes name it."""
    graph, _real = _shared()
    r, joins = _edited(*EDITS[2])
    j = joins[0]
    assert j["within"]                     # 0.069 m/s worst 1 s before the break
    fps = r.motion.fps
    f0 = int(round(j["t_start"] * fps))
    rp = r.motion.root_positions.copy()
    mid = f0 + (int(round(j["t_end"] * fps)) - f0) // 2
    step = np.zeros(len(rp))
    step[mid:mid + 6] = 0.04
    rp[:, 0] += np.cumsum(step)
    broken = dataclasses.replace(r, motion=r.motion.with_arrays(rp, r.motion.rotations))
    bad = join_skating(r.plan, graph, broken.motion, r.contacts)[0]
    assert bad["skate"] > j["skate"] and bad["peak_1s"] > bad["library_p95_1s"] + 0.05
    assert not bad["within"]
    rep = plan_report(broken, graph, baseline=False)
    assert any("its worst 1 s skates" in n and f"{j['t_start']:.2f}" in n
               for n in rep["notes"])
