"""Directing a dance: the plan (plan.json), its realisation and the edits (issue 13)."""

from __future__ import annotations

import ast
import dataclasses
import functools
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, require_path
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

import dancegraph.synth as synth
from dancegraph.audio.io import save_audio
from dancegraph.audio.sources import beats_from_times as _beats_obj
from dancegraph.cli import main
from dancegraph.errors import InputError, SearchError
from dancegraph.examples import example_beats, example_graph, example_song
from dancegraph.motion.contacts import contact_runs
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.pipeline import load_graph, run_dance
from dancegraph.synth.choreography import (
    FLOOR_WINDOW,
    LOCK_BLEND,
    chunks,
    fill_anchors,
    load_plan,
    locality_margin,
    plan_from_json,
    plan_json,
    realise_plan,
    save_plan,
)
from dancegraph.synth.edit import candidates, make_plan, pin, regenerate, replace, retime
from dancegraph.synth.footlock import find_legs, foot_contacts, foot_lock, lock_reach
from dancegraph.synth.player import chunk_maps, pchip_slopes
from dancegraph.synth.tables import graph_tables


@functools.cache
def _example():
    graph = example_graph()
    plan, dance = make_plan(example_beats(), graph, seed=0)
    return graph, plan, dance


@functools.cache
def _shared():
    graph = load_graph(require_path(CMU), fps=30.0)
    t = 0.4 + 60 / 112 * np.arange(int(39 / (60 / 112)))
    beats = _beats_obj(t, t[::4], (np.arange(len(t)) % 4 == 0).astype(float), "grid")
    plan, dance = make_plan(beats, graph, seed=0, duration=40.0, baseline=False)
    return graph, plan, dance, realise_plan(plan, graph)


def _same(a, b) -> bool:
    return (np.array_equal(a.rotations, b.rotations)
            and np.array_equal(a.root_positions, b.root_positions))


# --------------------------------------------------------------------------- the plan


def test_a_fresh_plan_plays_the_dance_byte_for_byte():
    graph, plan, dance = _example()
    real = realise_plan(plan, graph)
    assert _same(real.motion, dance.motion) and _same(real.unlocked, dance.unlocked)
    assert len(chunks(real.plan, graph)) == 1
    for e, row in zip(real.plan.entries, dance.report["segments"], strict=True):
        assert abs(e.t_start - row["t_start"]) < 1e-6 and abs(e.sigma - row["sigma"]) < 1e-6


def test_a_fresh_plan_plays_the_dance_on_the_shared_library():
    graph, plan, dance, real = _shared()
    assert _same(real.motion, dance.motion)


def test_plan_json_round_trip(tmp_path):
    graph, plan, _ = _example()
    real = realise_plan(plan, graph)
    path = save_plan(real.plan, graph, tmp_path / "plan.json")
    data = json.loads(path.read_text())
    assert data["format"] == "dancegraph-plan" and data["version"] == 1
    seg = data["segments"][0]
    for key in ("set", "t_start", "t_end", "beat_start", "beat_end", "clip", "frame_start",
                "frame_end", "kind", "transition", "sigma", "segment", "style", "pinned"):
        assert key in seg
    back = load_plan(path, graph)
    assert back.entries == real.plan.entries and back.sets == real.plan.sets
    assert back.beats == real.plan.beats and back.params == real.plan.params
    assert _same(realise_plan(back, graph).motion, real.motion)
    with pytest.raises(Exception, match="exists"):
        save_plan(real.plan, graph, path)


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(format="other"), "field 'format'"),
    (lambda d: d.update(version=99), "field 'version'"),
    (lambda d: d.pop("fps"), "missing field 'fps'"),
    (lambda d: d["search"].update(seed="x"), "field 'seed' has the wrong type"),
    (lambda d: d["search"]["params"].update(beam=0), "field 'search.params'"),
    (lambda d: d["segments"][1].update(place=[1, 2]), r"segments\[1\]: field 'place'"),
    (lambda d: d["segments"][2].update(set=999), r"segments\[2\]: field 'set'"),
    (lambda d: d["sets"].pop(), "field 'sets' must cover"),
    (lambda d: d["beats"].update(times=[1.0, 0.5]), "field 'beats.times'"),
    # a hand-made -5 (or 0) played a one-frame dance with every metric 0, exit 0
    (lambda d: d["song"].update(duration=-5), "field 'song.duration' must be positive"),
    (lambda d: d["song"].update(duration=0), "field 'song.duration' must be positive"),
    # a beat at -1 s (or past the song's end) was played: 'filled 94%', exit 0
    (lambda d: d["beats"]["times"].__setitem__(0, -1.0), "'beats.times' must lie in the song"),
    (lambda d: d["beats"]["times"].__setitem__(-1, d["song"]["duration"] + 5),
     "'beats.times' must lie in the song"),
    (lambda d: d["beats"]["times"].__setitem__(-1, float("inf")), "'beats.times' must lie"),
    # these were tracebacks (ValueError: could not convert string to float)
    (lambda d: d["beats"].update(bpm="fast"), "field 'beats.bpm'"),
    (lambda d: d["beats"].update(downbeats=["a"]), "field 'beats.downbeats'"),
    (lambda d: d["sets"][0].__setitem__(2, "x"), r"field 'sets\[0\]'"),
    (lambda d: d["segments"][1].update(drift=["a"] * 7), r"segments\[1\]: field 'drift'"),
    (lambda d: d["segments"][1].update(place=[0, float("nan"), 0]),
     r"segments\[1\]: field 'place'"),
    # 1e308 overflowed in the placement and crashed while writing the report's JSON
    (lambda d: d["segments"][1].update(place=[0, 1e308, 0]),
     r"segments\[1\]: field 'place' must be \[theta, x, z\] within ±1e\+06"),
    # kept without a look: a hand-edited ["garbage"] was written back into the next plan
    (lambda d: d.update(tempo_edits=["garbage"]), r"field 'tempo_edits\[0\]': tempo edit"),
    (lambda d: d.update(tempo_edits=[{"a": 1}]), r"field 'tempo_edits\[0\]'"),
    (lambda d: d.update(tempo_edits="2-4:1.2"), "field 'tempo_edits' must be a list"),
    # segments cut, repeated or out of order: 'filled 19%' (exit 0) or a scipy traceback
    (lambda d: d.update(segments=d["segments"][:3]), "does not fill every beat set"),
    (lambda d: d["segments"].append(next(x for x in d["segments"] if x["set"] == 0)),
     "must fill the beat sets in order"),
    (lambda d: d.update(segments=d["segments"][::-1]), "must fill the beat sets in order"),
])
def test_plan_validation_names_the_bad_field(change, message):
    graph, plan, _ = _example()
    data = plan_json(plan, graph)
    change(data)
    with pytest.raises(InputError, match=message) as err:
        plan_from_json(data)
    assert "\n" not in str(err.value)


def _realised_plan_json():
    """The example graph and its realised plan's ``plan.json`` content, to edit by hand."""
    graph, plan, _ = _example()
    return graph, plan_json(realise_plan(plan, graph).plan, graph)


def _load_json(tmp_path, data, graph):
    """``load_plan`` of ``data`` written as ``tmp_path/plan.json``."""
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(data))
    return load_plan(path, graph)


@pytest.mark.parametrize("blend", [{"k": 0}, {"a0": 10**9}, {"target": -5}])
def test_a_fresh_blend_that_does_not_fit_the_graph_is_refused(tmp_path, blend):
    # k 0 was a ZeroDivisionError traceback, a0 past the graph an IndexError
    graph, data = _realised_plan_json()
    i = next(k for k, d in enumerate(data["segments"]) if d["set"] >= 0)
    data["segments"][i].update(segment=-1, blend={"source": 0, "target": 1, "theta": 0.0,
                                                  "x0": 0.0, "z0": 0.0, "k": 5, "a0": 0,
                                                  "b0": 10, **blend})
    with pytest.raises(InputError, match=rf"segments\[{i}\]: field 'blend' does not fit"):
        _load_json(tmp_path, data, graph)


def test_anchors_whose_times_do_not_increase_are_refused(tmp_path):
    # a scipy traceback ('`x` must be strictly increasing sequence') in dance --plan
    graph, data = _realised_plan_json()
    i = max(k for k, d in enumerate(data["segments"]) if d["anchors"])
    data["segments"][i]["anchors"] = [[0.0, 0.0]]
    with pytest.raises(InputError, match=rf"segments\[{i}\]: field 'anchors': the times"):
        _load_json(tmp_path, data, graph)


def test_a_segment_naming_another_clip_is_refused(tmp_path):
    # the clip was ignored: a plan edited to name clip '99_99' played segment 65's clip
    graph, data = _realised_plan_json()
    data["segments"][2]["clip"] = "99_99"
    with pytest.raises(InputError, match=r"segments\[2\]: field 'clip' is '99_99', but segm"):
        _load_json(tmp_path, data, graph)
    del data["segments"][2]["clip"]         # a label only: without it the plan reads
    assert _load_json(tmp_path, data, graph).entries[2].segment == \
        data["segments"][2]["segment"]


def test_a_folder_given_as_the_plan_names_its_plan_json(tmp_path):
    # 'not a plan (bad JSON: [Errno 21] Is a directory: ...)' for `dancegraph plan OUT/`
    graph, plan, _ = _example()
    save_plan(plan, graph, tmp_path / "plan.json")
    with pytest.raises(InputError, match=rf"^{tmp_path}: is a folder, not a plan; give "
                                         rf"{tmp_path / 'plan.json'}$"):
        load_plan(tmp_path)


def test_a_plan_for_another_graph_is_refused(tmp_path):
    graph, plan, _ = _example()
    other = plan.replace(graph={"key": "0" * 32, "format": plan.graph["format"]})
    with pytest.raises(InputError, match="another motion graph"):
        realise_plan(other, graph)
    # from a file (edit, dance --plan) the message names it and the option to use
    path = save_plan(other, graph, tmp_path / "plan.json")
    with pytest.raises(InputError, match=rf"^{path}: the plan was made with another motion "
                                         r"graph .*dancegraph version made it; use the "
                                         r"library \(or graph file\) the plan was made with "
                                         r"\(--library\)$"):
        load_plan(path, graph)


def test_derived_fields_are_recomputed_with_a_warning(tmp_path):
    graph, plan, _ = _example()
    real = realise_plan(plan, graph)
    data = plan_json(real.plan, graph)
    data["segments"][3]["sigma"] = 2.5
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(data))
    with pytest.warns(UserWarning, match="segments \\[3\\]"):
        back = load_plan(path, graph)
    assert back.entries[3].sigma == real.plan.entries[3].sigma


# --------------------------------------------------------------------------- edits


def _changed_span(new) -> tuple[float, float]:
    """Start and end (s) of the beat sets an edit changed (entries without anchors); from
    the dance's start (to its end) when the edit redrew the calm start (the settle), as a
    run grown into the first (last) set does."""
    changed_sets = sorted({e.set for e in new.entries if e.anchors is None and e.set >= 0})
    assert changed_sets
    in_sets = [i for i, e in enumerate(new.entries) if e.set >= 0]
    redrawn = [i for i, e in enumerate(new.entries) if e.anchors is None and e.set < 0]
    a = new.beats[new.sets[changed_sets[0]][0]]
    b = new.beats[new.sets[changed_sets[-1]][1]]
    if any(i < in_sets[0] for i in redrawn):
        a = 0.0
    if any(i > in_sets[-1] for i in redrawn):
        b = new.n_frames / new.fps
    return a, b


def _beyond(t0: float, t1: float, margin: float, fps: float, n: int) -> tuple[int, int]:
    """Frames ``[:lo]`` are at or before ``t0 - margin``, frames ``[hi:]`` at or after
    ``t1 + margin``."""
    lo = int(np.floor((t0 - margin) * fps + 1e-9)) + 1
    hi = int(np.ceil((t1 + margin) * fps - 1e-9))
    return max(0, lo), min(n, hi)


def _locality_violations(old, new, t0: float, t1: float, margin: float) -> list[str]:
    """What differs between two realisations beyond ``margin`` s of ``[t0, t1]``."""
    fps = new.motion.fps
    lo, hi = _beyond(t0, t1, margin, fps, new.motion.n_frames)
    bad = []
    for name, a, b in (("rotations", old.motion.rotations, new.motion.rotations),
                       ("root path", old.motion.root_positions, new.motion.root_positions)):
        if not np.array_equal(a[:lo], b[:lo]):
            bad.append(f"{name} before {lo / fps:.3f} s")
        if not np.array_equal(a[hi:], b[hi:]):
            bad.append(f"{name} after {hi / fps:.3f} s")
    return bad


@pytest.mark.parametrize("t0, t1, seed", [(15.0, 21.0, 5), (25.0, 30.0, 11), (8.0, 12.0, 3),
                                          (20.0, 24.0, 7)])
def test_regenerate_is_local_on_the_shared_library(t0, t1, seed, tmp_path):
    """Issue 13's locality rule, checked at exactly the stated margin: with a seed other
    than the dance's, the frames inside the range change, and beyond
    ``locality_margin`` (max(blend window, foot-lock floor window + easing + 2 frames,
    one beat interval) + one source frame) of the changed sets' ends every joint's local
    rotation and the root path are byte-identical."""
    graph, plan, dance, real = _shared()
    assert plan.seed != seed
    new = regenerate(real.plan, t0, t1, seed=seed, graph=graph)
    r = realise_plan(new, graph, previous=real)
    a, b = _changed_span(new)
    fps = new.fps
    margin = locality_margin(r.plan, graph)
    blend = graph.blend_frames / graph.fps
    ibi = float(np.max(np.diff(new.beats)))
    reach = FLOOR_WINDOW + LOCK_BLEND + 2.0 / fps
    assert margin == pytest.approx(max(blend, reach, ibi) + new.search_params.sigma_max
                                   / graph.fps + 1.0 / fps)
    assert margin < 1.4                  # 1.367 s: 1 s + 0.2 s + 2 frames + 3 frames
    # Frames inside the range change (another seed, another take), in both motions.
    assert [e.segment for e in new.entries] != [e.segment for e in real.plan.entries]
    inside = slice(int(a * fps) + 1, int(b * fps) - 1)
    assert not np.array_equal(r.unlocked.rotations[inside], real.unlocked.rotations[inside])
    assert not np.array_equal(r.motion.rotations[inside], real.motion.rotations[inside])
    lo, hi = _beyond(a, b, margin, fps, new.n_frames)
    assert lo > 0 or hi < new.n_frames         # there is something beyond the margin
    assert _locality_violations(real, r, a, b, margin) == []
    # The unlocked motion (the warp, the placement, FK) keeps every byte beyond one
    # source frame of the changed sets: the kept neighbours hold the time map's slope.
    near = new.search_params.sigma_max / graph.fps + 1.0 / fps
    lo_u, hi_u = _beyond(a, b, near, fps, new.n_frames)
    assert np.array_equal(r.unlocked.rotations[:lo_u], real.unlocked.rotations[:lo_u])
    assert np.array_equal(r.unlocked.rotations[hi_u:], real.unlocked.rotations[hi_u:])
    assert np.array_equal(r.unlocked.root_positions[:lo_u], real.unlocked.root_positions[:lo_u])
    assert np.array_equal(r.unlocked.root_positions[hi_u:], real.unlocked.root_positions[hi_u:])
    assert np.array_equal(r.motion.root_positions, r.unlocked.root_positions)
    # The same from scratch (the plan holds all it needs: plan.json round trip).
    back = load_plan(save_plan(r.plan, graph, tmp_path / "plan.json"), graph)
    assert back.entries == r.plan.entries
    assert _same(realise_plan(back, graph).motion, r.motion)


def test_the_locality_check_fails_on_a_broken_edit():
    """The check above is not vacuous: one changed bit just beyond the margin, in a
    joint's rotation or in the root path, on either side, is caught."""
    graph, plan, dance, real = _shared()
    new = regenerate(real.plan, 15.0, 21.0, seed=5, graph=graph)
    r = realise_plan(new, graph, previous=real)
    a, b = _changed_span(new)
    margin = locality_margin(r.plan, graph)
    lo, hi = _beyond(a, b, margin, new.fps, new.n_frames)
    assert _locality_violations(real, r, a, b, margin) == []
    for frame, what in ((lo - 1, "rotations"), (hi, "rotations"), (lo - 1, "root path"),
                        (hi, "root path")):
        rot, rp = r.motion.rotations.copy(), r.motion.root_positions.copy()
        if what == "rotations":
            rot[frame, 3, 1] = np.nextafter(rot[frame, 3, 1], 2.0)
        else:
            rp[frame, 0] = np.nextafter(rp[frame, 0], np.inf)
        broken = dataclasses.replace(r, motion=r.motion.with_arrays(rp, rot))
        assert len(_locality_violations(real, broken, a, b, margin)) == 1


def test_held_slopes_play_as_pchip_and_keep_the_neighbours():
    """``pchip_slopes`` is scipy's PCHIP to the byte; an edited plan's kept neighbours
    hold the slope the map had at the join."""
    graph, plan, dance, real = _shared()
    cm = max(chunk_maps(real.plan, graph), key=lambda c: len(c.xb))
    t = np.linspace(cm.xb[0], cm.xb[-1], 5000)
    assert np.array_equal(PchipInterpolator(cm.xb, cm.yf)(t),
                          CubicHermiteSpline(cm.xb, cm.yf, pchip_slopes(cm.xb, cm.yf))(t))
    new = regenerate(real.plan, 15.0, 21.0, seed=5, graph=graph)
    held = [(i, e) for i, e in enumerate(new.entries)
            if e.start_slope is not None or e.end_slope is not None]
    assert len(held) == 2 and held[0][1].end_slope and held[1][1].start_slope
    assert held[0][1].anchors == real.plan.entries[held[0][0]].anchors


def test_a_long_contact_run_is_locked_locally():
    """An edit inside a long contact run moves no lock point far from it (a run's mean
    over the whole run would move the whole run)."""
    graph, plan, dance, real = _shared()
    fps = real.unlocked.fps
    legs = find_legs(graph.skeleton)
    # A dancer standing for 12 s on a planted foot, drifting 1 cm/s (the mocap's slide).
    k = int(np.flatnonzero(real.contacts[:, 0, :].all(axis=1))[0])
    n = int(12 * fps)
    rot = np.repeat(real.unlocked.rotations[k:k + 1], n, axis=0)
    rp = np.repeat(real.unlocked.root_positions[k:k + 1], n, axis=0)
    rp[:, 0] += 0.01 * np.arange(n) / fps
    m = real.unlocked.with_arrays(rp, rot)
    cts = foot_contacts(forward_kinematics(m), fps, legs)
    (s, e), = contact_runs(cts[:, 0, :].any(axis=1))
    assert (s, e) == (0, n)
    # Change a few frames in the middle of the run: the foot slides 2 cm more there.
    mid = (s + e) // 2
    rp = m.root_positions.copy()
    rp[mid:mid + 4, 0] += 0.02
    edited = m.with_arrays(root_positions=rp)
    a, _ = foot_lock(m, legs=legs)
    b, _ = foot_lock(edited, legs=legs)
    reach = int(round(lock_reach(fps) * fps))
    assert reach == int(round((FLOOR_WINDOW + LOCK_BLEND) * fps)) + 2
    assert not np.array_equal(a.rotations[mid - 10:mid + 10], b.rotations[mid - 10:mid + 10])
    assert np.array_equal(a.rotations[:mid - reach], b.rotations[:mid - reach])
    assert np.array_equal(a.rotations[mid + 4 + reach:], b.rotations[mid + 4 + reach:])
    assert e - s > 2 * reach + 4       # the run reaches beyond the margin on both sides


def test_incremental_realisation_is_the_same_bytes_as_from_scratch():
    graph, plan, dance, real = _shared()
    new = regenerate(real.plan, 25.0, 30.0, seed=11, graph=graph)
    inc = realise_plan(new, graph, previous=real)
    full = realise_plan(new, graph)
    assert inc.changed != (0, new.n_frames)
    assert _same(inc.motion, full.motion) and _same(inc.unlocked, full.unlocked)
    assert inc.plan == full.plan


def test_pins_survive_regenerates():
    graph, plan, dance, real = _shared()
    ents = real.plan.entries

    def opens_with_transition(s: int) -> bool:   # such a pinned set cannot be regenerated
        first = next(e for e in ents if e.set == s)  # up to ("unpin it", synth/edit.py)
        return first.blend is not None or graph.segments[first.segment].transition

    inside = [i for i, e in enumerate(ents)
              if e.set >= 0 and 16.0 < e.t_start < 20.0
              and not graph.segments[e.segment].transition and not opens_with_transition(e.set)]
    k = inside[0]
    pinned = pin(real.plan, k)
    kept_set = pinned.entries[k].set
    new = regenerate(pinned, 14.0, 22.0, seed=3, graph=graph)
    new = regenerate(new, 10.0, 30.0, seed=4, graph=graph)
    mine = [e for e in new.entries if e.set == kept_set]
    old = [e for e in real.plan.entries if e.set == kept_set]
    assert [e.segment for e in mine] == [e.segment for e in old]
    assert any(e.pinned for e in mine)
    assert [e.segment for e in new.entries] != [e.segment for e in real.plan.entries]


def test_retime_keeps_the_segments():
    graph, plan, dance, real = _shared()
    slower = np.asarray(real.plan.beats) * 1.02
    new = retime(real.plan, slower, graph=graph, duration=40.0 * 1.02)
    assert len(new.sets) == len(real.plan.sets)
    p = new.search_params
    kept = 0
    for n, (a, b, _z) in enumerate(new.sets):
        old = [e.segment for e in real.plan.entries if e.set == n]
        now = [e.segment for e in new.entries if e.set == n]
        frames = sum(graph.segments[s].n_frames for s in old)
        sigma = (new.beats[b] - new.beats[a]) * graph.fps / frames
        if p.sigma_min <= sigma <= p.sigma_max:
            kept += now == old
        else:                  # only a set whose sigma left the window is searched again
            assert now != old
    assert kept >= 0.7 * len(new.sets)   # the others: re-searched sets grown to join
    r = realise_plan(new, graph)
    assert r.motion.n_frames == round(40.0 * 1.02 * 30)
    # the kept sets play their segments slower (the sets searched again pick their own σ)
    before, after = [], []
    for n in range(len(new.sets)):
        was = [e for e in real.plan.entries if e.set == n]
        now = [e for e in r.plan.entries if e.set == n]
        if [e.segment for e in was] == [e.segment for e in now]:
            before += [e.sigma for e in was]
            after += [e.sigma for e in now]
    assert np.mean(after) > np.mean(before)


def test_retime_to_half_tempo_searches_the_merged_sets_again():
    graph, plan, dance, real = _shared()
    half = np.asarray(real.plan.beats)[::2]
    new = retime(real.plan, half, graph=graph)
    assert len(new.sets) < len(real.plan.sets)
    r = realise_plan(new, graph)
    assert r.motion.n_frames == new.n_frames
    merged = {n for n, (a, b, _z) in enumerate(new.sets) if b - a > 4}
    assert [e.segment for e in new.entries] != [e.segment for e in real.plan.entries]
    assert merged or len(new.sets) < len(real.plan.sets)


def test_a_candidate_needing_a_fresh_blend(tmp_path):
    """A slot of the shared dance whose candidate joins a kept neighbour through a fresh
    blend (not a graph edge, within the graph's transition threshold); replacing it
    plays that blend, realises the same incrementally as from scratch and survives a
    plan.json round trip. (The example graph has none at its threshold.)"""
    graph, plan, dance, real = _shared()
    found = None
    for i in range(1, len(real.plan.entries) - 1):
        if real.plan.entries[i].blend is not None:
            continue
        c = [x for x in candidates(real.plan, i, graph=graph) if "fresh blend" in x["join"]]
        if c:
            found = (i, c[0])
            break
    assert found is not None, "no slot of the dance takes a fresh blend"
    i, cand = found
    p = real.plan.search_params
    assert p.sigma_min <= cand["sigma"] <= p.sigma_max
    tab = graph_tables(graph)
    for b in cand["blend"]:
        assert (b.source, b.target) not in tab.edge_of               # not a graph edge
    new = replace(real.plan, i, cand["segment"], graph=graph)
    blends = [e.blend for e in new.entries if e.blend is not None]
    assert set(cand["blend"]) <= set(blends)
    assert cand["segment"] in {e.segment for e in new.entries}
    r = realise_plan(new, graph, previous=real)
    assert _same(r.motion, realise_plan(new, graph).motion)
    assert not _same(r.motion, real.motion)
    back = load_plan(save_plan(r.plan, graph, tmp_path / "plan.json"), graph)
    assert back.entries == r.plan.entries
    assert _same(realise_plan(back, graph).motion, r.motion)


def test_an_infeasible_edit_leaves_the_plan_unchanged():
    graph, plan, dance, real = _shared()
    before = dataclasses.replace(real.plan)
    k = 5
    bad = next(s for s in range(len(graph.segments))
               if s not in {c["segment"] for c in candidates(real.plan, k, graph=graph)}
               and s != real.plan.entries[k].segment)
    with pytest.raises(SearchError, match=r"the join from segment \d+ .* to segment \d+") as err:
        replace(real.plan, k, bad, graph=graph)
    assert "\n" not in str(err.value)
    assert real.plan == before


def test_same_plan_and_edits_give_the_same_bytes():
    graph, plan, _ = _example()

    def run():
        p = fill_anchors(plan, graph)
        p = pin(p, 1)
        p = regenerate(p, 3.0, 6.0, seed=9, graph=graph)
        return realise_plan(p, graph)

    a, b = run(), run()
    assert a.plan == b.plan and _same(a.motion, b.motion)


# --------------------------------------------------------------------------- CLI


def _dance_dir(tmp_path):
    graph = example_graph()
    song = tmp_path / "song.wav"
    y, sr = example_song()
    save_audio(song, y, sr)
    beats = tmp_path / "song.beats"
    beats.write_text("\n".join(f"{t:.6f}" for t in example_beats().times))
    gfile = graph.save(tmp_path / "lib.graph")
    run_dance(song, tmp_path / "d", graph=graph, beats_file=beats)
    return song, gfile


def test_cli_dance_plan_edit(tmp_path, capsys):
    song, gfile = _dance_dir(tmp_path)
    d = tmp_path / "d"
    assert (d / "plan.json").is_file()
    assert main(["dance", "--plan", str(d / "plan.json"), "--library", str(gfile),
                 "-o", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again" / "dance.bvh").read_bytes() == (d / "dance.bvh").read_bytes()
    assert main(["plan", str(d / "plan.json"), "--library", str(gfile)]) == 0
    out = capsys.readouterr().out
    assert "segment" in out and "sigma" in out and "pinned" in out
    assert main(["edit", str(d / "plan.json"), "--library", str(gfile), "-o",
                 str(tmp_path / "e"), "--regenerate", "3-6", "--pin", "1"]) == 0
    new = json.loads((tmp_path / "e" / "plan.json").read_text())
    assert new["segments"][1]["pinned"] is True
    # An edit that cannot be satisfied: exit 2, one line, nothing written.
    capsys.readouterr()
    assert main(["edit", str(d / "plan.json"), "--library", str(gfile), "-o",
                 str(tmp_path / "bad"), "--replace", "2=0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "segment" in err
    assert not (tmp_path / "bad").exists()
    # Beats past the end of the song (another song's): refused at their line. They were
    # retimed onto, failing with "beat set N (past the end) cannot be filled".
    times = example_beats().times
    other = tmp_path / "other.beats"
    other.write_text("".join(f"{t:.6f}\n" for t in times) + f"{times[-1] + 30:.6f}\n")
    assert main(["edit", str(d / "plan.json"), "--library", str(gfile), "-o",
                 str(tmp_path / "bad"), "--beats", str(other)]) == 2
    err = capsys.readouterr().err
    assert f"other.beats:{len(times) + 1}: time" in err and "after the end of the song" in err
    assert not (tmp_path / "bad").exists()
    # Edits that would change nothing are refused (they wrote the same dance, no word):
    # unpinning a segment that is not pinned, a --seed with nothing searched.
    for extra, words in ((["--unpin", "0"], "segment 0 is not pinned (pinned: none)"),
                         (["--pin", "1", "--seed", "3"], "--seed applies to --regenerate")):
        assert main(["edit", str(d / "plan.json"), "--library", str(gfile), "-o",
                     str(tmp_path / "bad"), *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err
        assert not (tmp_path / "bad").exists()
    # A plan saved with a byte-order mark (a Windows editor) reads as the plan.
    bom = tmp_path / "bom.json"
    bom.write_bytes(b"\xef\xbb\xbf" + (d / "plan.json").read_bytes())
    assert main(["plan", str(bom), "--library", str(gfile)]) == 0
    assert "segment" in capsys.readouterr().out
    # A changed song is refused.
    save_audio(song, np.zeros(22050, dtype=np.float32), 22050, force=True)
    assert main(["dance", "--plan", str(d / "plan.json"), "--library", str(gfile),
                 "-o", str(tmp_path / "x")]) == 2
    assert "song changed" in capsys.readouterr().err


# --------------------------------------------------------------------------- shape


def test_synth_modules_are_short_and_choreograph_is_one_screen():
    """Issue 10's shape for synth/: no module over 600 lines; ``choreograph`` under 60."""
    root = Path(synth.__file__).parent
    long = {p.name: n for p in root.glob("*.py")
            if (n := len(p.read_text("utf-8").splitlines())) > 600}
    assert not long
    tree = ast.parse((root / "search.py").read_text("utf-8"))
    fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "choreograph")
    assert fn.end_lineno - fn.lineno + 1 < 60


def test_a_moved_song_says_how_to_point_the_plan_at_it(tmp_path):
    # 'the plan's song is missing' and no way on: the plan names its song by path
    from dancegraph.synth.plandata import _sha256, check_song

    graph, plan, _ = _example()
    song = save_audio(tmp_path / "a.wav", *example_song())
    plan = plan.replace(song={"path": str(song), "sha256": _sha256(song),
                              "duration": plan.duration})
    moved = song.rename(tmp_path / "b.wav")
    with pytest.raises(InputError, match=r"a\.wav: the plan's song is missing \(moved\? put it "
                                         r"back, or set the plan\.json's song\.path"):
        check_song(plan)
    assert check_song(plan.replace(song={**plan.song, "path": str(moved)})) == moved
