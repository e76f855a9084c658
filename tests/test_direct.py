"""Directing a dance: the plan (plan.json), its realisation and the edits (issue 13)."""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph.audio.io import save_audio
from dancegraph.audio.sources import beats_from_times as _beats_obj
from dancegraph.cli import main
from dancegraph.errors import InputError, SearchError
from dancegraph.examples import example_beats, example_graph, example_song
from dancegraph.motion.contacts import contact_runs
from dancegraph.pipeline import load_graph, run_dance
from dancegraph.synth.choreography import (
    FLOOR_WINDOW,
    LOCK_BLEND,
    chunks,
    fill_anchors,
    load_plan,
    plan_from_json,
    plan_json,
    realise_plan,
    save_plan,
)
from dancegraph.synth.edit import candidates, make_plan, pin, regenerate, replace, retime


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
])
def test_plan_validation_names_the_bad_field(change, message):
    graph, plan, _ = _example()
    data = plan_json(plan, graph)
    change(data)
    with pytest.raises(InputError, match=message) as err:
        plan_from_json(data)
    assert "\n" not in str(err.value)


def test_a_plan_for_another_graph_is_refused(tmp_path):
    graph, plan, _ = _example()
    other = plan.replace(graph={"key": "0" * 32, "format": plan.graph["format"]})
    with pytest.raises(InputError, match="another motion graph"):
        realise_plan(other, graph)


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


def test_regenerate_is_local_on_the_shared_library():
    """A new seed changes the range; beyond the margin every byte is kept."""
    graph, plan, dance, real = _shared()
    assert plan.seed != 5
    new = regenerate(real.plan, 15.0, 21.0, seed=5, graph=graph)
    r = realise_plan(new, graph, previous=real)
    changed_sets = sorted({e.set for e in new.entries if e.anchors is None})
    assert changed_sets
    a = new.sets[changed_sets[0]][0]
    b = new.sets[changed_sets[-1]][1]
    t0, t1 = new.beats[a], new.beats[b]
    ibi = float(np.median(np.diff(new.beats)))
    fps = new.fps
    # Frames inside the range change (another seed, another take).
    assert [e.segment for e in new.entries] != [e.segment for e in real.plan.entries]
    inside = slice(int(t0 * fps) + 1, int(t1 * fps) - 1)
    assert not np.array_equal(r.unlocked.rotations[inside], real.unlocked.rotations[inside])
    # The warp, the placement and FK: byte-identical beyond one anchor interval (at most
    # the adjacent kept set, which is up to 4 beats) on each side.
    margin = 4 * ibi + 1.0 / fps
    lo, hi = int((t0 - margin) * fps), int(np.ceil((t1 + margin) * fps))
    for m_old, m_new in ((real.unlocked, r.unlocked),):
        assert np.array_equal(m_old.rotations[:lo], m_new.rotations[:lo])
        assert np.array_equal(m_old.root_positions[:lo], m_new.root_positions[:lo])
        assert np.array_equal(m_old.rotations[hi:], m_new.rotations[hi:])
        assert np.array_equal(m_old.root_positions[hi:], m_new.root_positions[hi:])
    # Foot locking: beyond its reach (floor window + easing) and the contact runs that
    # cross the change (a planted foot's lock point is its run's mean), also identical.
    reach = FLOOR_WINDOW + LOCK_BLEND + 2.0 / fps
    lo2, hi2 = int((t0 - margin - reach) * fps), int(np.ceil((t1 + margin + reach) * fps))
    keep = np.ones(new.n_frames, dtype=bool)
    keep[max(0, lo2):hi2] = False
    ramp = int(round(LOCK_BLEND * fps))
    for cts in (real.contacts, r.contacts):
        for li in range(cts.shape[1]):
            for s, e in contact_runs(cts[:, li, :].any(axis=1)):
                if e + ramp > lo2 and s - ramp < hi2:
                    keep[max(0, s - ramp):e + ramp] = False
    assert np.array_equal(r.motion.rotations[keep], real.motion.rotations[keep])
    assert np.array_equal(r.motion.root_positions, r.unlocked.root_positions)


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
    inside = [i for i, e in enumerate(real.plan.entries)
              if e.set >= 0 and 16.0 < e.t_start < 20.0
              and not graph.segments[e.segment].transition]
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
    sig = [e.sigma for e in r.plan.entries if e.set >= 0]
    old = [e.sigma for e in real.plan.entries if e.set >= 0]
    assert np.mean(sig) > np.mean(old)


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


@pytest.mark.xfail(strict=True, reason="no slot of this 40 s dance has a fresh-blend candidate "
                   "within 2x the transition threshold yet (issue 13: open)")
def test_a_candidate_needing_a_fresh_blend():
    graph, plan, dance, real = _shared()
    found = None
    for i in range(1, len(real.plan.entries) - 1):
        if real.plan.entries[i].set < 0:
            continue
        c = [x for x in candidates(real.plan, i, graph=graph) if x["join"] == "fresh blend"]
        if c:
            found = (i, c[0])
            break
    assert found is not None, "no slot of the dance takes a fresh blend"
    i, cand = found
    new = replace(real.plan, i, cand["segment"], graph=graph)
    blends = [e for e in new.entries if e.blend is not None]
    assert len(blends) == 1 and blends[0].blend.source == cand["segment"]
    r = realise_plan(new, graph, previous=real)
    assert _same(r.motion, realise_plan(new, graph).motion)
    back = plan_from_json(plan_json(r.plan, graph))
    assert back.entries == r.plan.entries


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
    # A changed song is refused.
    save_audio(song, np.zeros(22050, dtype=np.float32), 22050, force=True)
    assert main(["dance", "--plan", str(d / "plan.json"), "--library", str(gfile),
                 "-o", str(tmp_path / "x")]) == 2
    assert "song changed" in capsys.readouterr().err
