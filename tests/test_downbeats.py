"""Meter and downbeats (audio/downbeats.py) on songs with known bars."""

from __future__ import annotations

import numpy as np
from conftest import require_module
from structgen import SR, song

from dancegraph.audio.beats import detect_beats
from dancegraph.audio.downbeats import (
    CUE_NAMES,
    CUE_WEIGHTS,
    METER_BIAS,
    bar_candidates,
    bar_weights,
    beat_novelty,
    downbeat_cues,
    downbeat_evidence,
    estimate_downbeats,
    lag_similarity,
)
from dancegraph.audio.onset import onset_features


def _features(plan):
    y, beats, _, _ = song(plan)
    return onset_features(y, SR, chroma=True), beats


def test_downbeats_follow_the_chord_changes_whatever_beat_the_list_starts_on():
    f, beats = _features([("A", 8), ("B", 8), ("A", 8)])    # chords change every bar (2 s)
    for skip in (0, 1, 2, 3):
        b = beats[skip:]
        meter, down = estimate_downbeats(f.spec, f.flux, f.centres, f.fps, b, chroma=f.chroma)
        assert meter == 4
        assert np.allclose(np.mod(down + 1e-6, 2.0), 1e-6, atol=1e-3)     # on the bar lines
        assert len(down) >= len(b) // 4


def test_evidence_is_highest_on_the_bar_lines_and_the_novelty_at_the_section_change():
    f, beats = _features([("A", 8), ("C", 8)])
    ev = downbeat_evidence(f.spec, f.flux, f.centres, f.fps, beats, chroma=f.chroma)
    assert ev.shape == beats.shape and abs(ev.mean()) < 1e-6
    on = np.arange(len(beats)) % 4 == 0
    assert ev[on].mean() > ev[~on].mean() + 1.0
    rng = np.random.default_rng(1)
    ch = np.vstack([np.tile(rng.random(12), (20, 1)), np.tile(rng.random(12), (20, 1))])
    tb = np.vstack([np.zeros((20, 3)), np.ones((20, 3))]) + 0.01 * rng.random((40, 3))
    assert int(np.argmax(beat_novelty(ch, tb))) == 20


def test_too_few_beats_give_no_meter():
    f, beats = _features([("A", 4)])
    meter, down = estimate_downbeats(f.spec, f.flux, f.centres, f.fps, beats[:3])
    assert meter == 0 and len(down) == 0


def click_and_bass(meter, bars=16, bpm=110.0, sr=SR):
    """A click on every beat and a bass note held from every downbeat, whose pitch
    changes bar by bar; returns the audio, the beat times and the downbeat times."""
    beat = 60.0 / bpm
    n = int((bars * meter + 1) * beat * sr)
    y = np.zeros(n)
    t_click = np.arange(int(0.02 * sr)) / sr
    click = np.sin(2 * np.pi * 3000.0 * t_click) * np.exp(-t_click / 0.004) * 0.5
    roots = [55.0, 73.4, 61.7, 82.4]                        # A1 D2 B1 E2, one per bar
    times = np.arange(bars * meter) * beat + 0.25
    for i, t0 in enumerate(times):
        a = int(t0 * sr)
        y[a:a + len(click)] += click
        if i % meter == 0:
            f0 = roots[(i // meter) % len(roots)]
            m = int(meter * beat * sr * 0.95)
            tt = np.arange(m) / sr
            y[a:a + m] += 0.6 * np.sin(2 * np.pi * f0 * tt) * np.exp(-tt / (meter * beat))
    return y.astype(np.float32), times, times[::meter]


def test_click_and_bass_tracks_in_3_and_4_give_their_meter_and_bar_lines():
    for meter in (3, 4):
        y, times, down = click_and_bass(meter)
        f = onset_features(y, SR, chroma=True)
        for skip in (0, 1, 2):                       # whatever beat the list starts on
            m, est = estimate_downbeats(f.spec, f.flux, f.centres, f.fps, times[skip:],
                                        chroma=f.chroma)
            assert m == meter
            assert set(np.round(est, 6)) <= set(np.round(down, 6))
            assert len(est) >= len(times[skip:]) // meter
        b = detect_beats(y, SR)                      # end to end, detected beats
        assert b.meter == meter
        hit = np.min(np.abs(b.downbeats[:, None] - down[None, :]), axis=1) < 0.07
        assert hit.mean() > 0.9


def test_fitted_weights_load_and_match_the_candidate_features():
    w = bar_weights()
    assert len(CUE_WEIGHTS) == len(CUE_NAMES) == 6
    assert w.shape == (len(CUE_NAMES) + 4,) and np.all(np.isfinite(w))
    assert METER_BIAS[4] == 0.0 and METER_BIAS[2] < METER_BIAS[3] < 0
    f, beats = _features([("A", 8), ("B", 8)])
    cues, bc, tb = downbeat_cues(f.spec, f.flux, f.centres, f.fps, beats, chroma=f.chroma)
    assert cues.shape == (len(CUE_NAMES), len(beats))
    np.testing.assert_allclose(cues.mean(axis=1), 0.0, atol=1e-6)
    cands, x = bar_candidates(cues, lag_similarity(bc, tb))
    assert cands == [(m, k) for m in (2, 3, 4) for k in range(m)]
    assert x.shape == (9, w.size)
    ev = downbeat_evidence(f.spec, f.flux, f.centres, f.fps, beats, chroma=f.chroma)
    np.testing.assert_allclose(ev, np.asarray(CUE_WEIGHTS) @ cues)


def test_the_fit_script_recovers_a_weight_that_separates_a_cue():
    """benchmarks/fit_downbeats.fit on constructed examples: one cue marks the right
    candidate, so its fitted weight rises above the prior's."""
    import sys
    from pathlib import Path

    require_module("mir_eval")                      # the fit script's (bench extra) import
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import fit_downbeats as fd

    rng = np.random.default_rng(0)
    exs = []
    for _ in range(20):
        cues = rng.standard_normal((len(CUE_NAMES), 64))
        k = int(rng.integers(4))
        cues[4, k::4] += 2.0                          # the anticipation cue marks the bars
        cues = (cues - cues.mean(axis=1, keepdims=True)) / cues.std(axis=1, keepdims=True)
        cands, x = bar_candidates(cues, np.zeros((12, 2)))
        fs = np.array([1.0 if c == (4, k) else 0.0 for c in cands])
        exs.append({"name": "x", "x": x, "f": fs, "cands": cands})
    w = fd.fit(exs, lam=0.1)
    assert w[4] > fd.W0[4] + 1.0
    assert sum(fd.choose(e, w)[1] == 1.0 for e in exs) > sum(
        fd.choose(e, fd.W0)[1] == 1.0 for e in exs) + 5


def drum_groove(bars=16, bpm=112.0, sr=SR, seed=0):
    """A rock groove: kick on beats 1 and 3, a noisy snare on the backbeat (2 and 4),
    closed hi-hat on the eighths, and a bass note from every downbeat whose pitch changes
    bar by bar; velocities humanised. Returns the audio, beat times and downbeat times."""
    rng = np.random.default_rng(seed)
    beat = 60.0 / bpm
    n = int((bars * 4 + 1) * beat * sr)
    y = np.zeros(n)

    def hit(t0, sound, gain):
        a = int(t0 * sr)
        m = min(len(sound), n - a)
        y[a:a + m] += gain * rng.uniform(0.8, 1.0) * sound[:m]

    tk = np.arange(int(0.15 * sr)) / sr
    kick = np.sin(2 * np.pi * (50.0 + 60.0 * np.exp(-tk / 0.02)) * tk) * np.exp(-tk / 0.06)
    noise = rng.standard_normal(int(0.12 * sr))
    ts = np.arange(len(noise)) / sr
    snare = np.diff(noise, prepend=0.0) * np.exp(-ts / 0.04)          # bright noise burst
    hat = np.diff(np.diff(noise[: int(0.04 * sr)], prepend=0.0), prepend=0.0) \
        * np.exp(-ts[: int(0.04 * sr)] / 0.01)
    roots = [55.0, 73.4, 61.7, 82.4]
    times = np.arange(bars * 4) * beat + 0.2
    for i, t0 in enumerate(times):
        hit(t0, kick if i % 2 == 0 else snare, 0.8 if i % 2 == 0 else 0.5)
        hit(t0, hat, 0.1)
        hit(t0 + beat / 2, hat, 0.1)
        if i % 4 == 0:
            tt = np.arange(int(4 * beat * sr * 0.95)) / sr
            f0 = roots[(i // 4) % len(roots)]
            hit(t0, 0.4 * np.sin(2 * np.pi * f0 * tt) * np.exp(-tt / (2 * beat)), 1.0)
    return y.astype(np.float32), times, times[::4]


def test_a_drum_groove_with_its_backbeat_gives_4_4_and_the_bar_lines():
    """The snare's loud bright onsets on 2 and 4 do not pull the bar onto the backbeat:
    kick and bass mark beat 1, whatever beat the list starts on."""
    y, times, down = drum_groove()
    f = onset_features(y, SR, chroma=True)
    for skip in (0, 1, 2, 3):
        m, est = estimate_downbeats(f.spec, f.flux, f.centres, f.fps, times[skip:],
                                    chroma=f.chroma)
        assert m == 4
        assert set(np.round(est, 6)) <= set(np.round(down, 6))
    b = detect_beats(y, SR)                                       # end to end
    assert b.meter == 4
    hit = np.min(np.abs(b.downbeats[:, None] - down[None, :]), axis=1) < 0.07
    assert hit.mean() > 0.9


def test_the_pop_arrangement_puts_the_backbeat_and_the_anticipations_where_it_says():
    """benchmarks/structure_train.arrange: the rock groove's snare on beats 2 and 4, the
    kick on 1, a crash on the first downbeat; with anticipations, the accompaniment's
    downbeat notes (but the first) start half a beat early."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import structure_train as st

    score = np.array([[b * 4.0, b * 4.0 + 4.0, 0, 60 + (b % 2) * 5, 80] for b in range(4)]
                     + [[b * 4.0, b * 4.0 + 4.0, 0, 48 + (b % 2) * 5, 80] for b in range(4)])
    for anticipate in (False, True):
        out = st.arrange(score, 4, 4, ("rock", "rock"), anticipate, {3}, True,
                         np.random.default_rng(1))
        drums = out[out[:, 2] == st.DRUM_CH]
        snare = drums[drums[:, 3] == 38, 0]
        assert set(snare[snare < 12] % 4) == {1.0, 3.0}           # bars 1-3: backbeat
        assert set(drums[drums[:, 3] == 36, 0] % 4) >= {0.0}
        assert np.any((drums[:, 3] == 49) & (drums[:, 0] == 0.0))
        assert np.any(drums[:, 0] >= 14.0) and np.all(drums[:, 1] <= 16.2)   # the fill
        bass = out[out[:, 2] == st.BASS_CH]
        starts = set(np.round(bass[:, 0], 3))
        if anticipate:
            assert {3.5, 7.5, 11.5} <= starts and not {4.0, 8.0, 12.0} & starts
            assert 0.0 in starts                                   # the section's first
            pushed = bass[np.isclose(bass[:, 0], 3.5), 3]
            assert pushed[0] % 12 == (48 + 5) % 12                  # the next bar's root
        else:
            assert {0.0, 4.0, 8.0, 12.0} <= starts
        np.testing.assert_array_equal(out[out[:, 2] == 0], score[np.argsort(score[:, 0],
                                                                         kind="stable")])


def test_midi_train_grid_is_the_shared_renders_beats_and_downbeats():
    """benchmarks/midi_train.midi_grid: beats and bar lines from a MIDI file's tempo map and
    time signature equal the shared renders' exact annotations (a 3/4 piece and a tempo
    ramp among them), once shifted by the render's window start."""
    import sys
    from pathlib import Path

    from conftest import MUSIC, require_path

    require_module("mido")
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import midi_train as mt

    midi = require_path(MUSIC / "midi")
    for stem, start, meter in (("openmsx_boogi_marabi_redfarn", 0.0, 3),
                               ("openmsx_midnight_snow_run", 25.0, 4),
                               ("openmsx_city_blues_redfarn", 0.0, 4)):
        beats, downs, m, first = mt.midi_grid(require_path(midi / f"{stem}.mid"))
        ref = next(midi.glob(f"{stem}_*.beats"))
        assert m == meter and first >= 0.0
        for got, path in ((beats, ref), (downs, ref.with_suffix(".downbeats"))):
            want = np.loadtxt(path)
            got = np.asarray(mt._window(got, start, want[-1] + 1e-3))
            np.testing.assert_allclose(got[got >= want[0] - 1e-6], want, atol=1e-5)


def test_fit_leaves_a_songs_excerpts_out_together():
    """fit_downbeats.loo_scores: the excerpts of one song (one ``group``) are left out
    together, so a song cannot be fitted on its own other excerpts."""
    import sys
    from pathlib import Path

    require_module("mir_eval")
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import fit_downbeats as fd

    rng = np.random.default_rng(1)

    def excerpt(name, group, k):
        cues = rng.standard_normal((len(CUE_NAMES), 64))
        cues[5, k::4] += 3.0                       # only this song's cue marks its bars
        cues = (cues - cues.mean(axis=1, keepdims=True)) / cues.std(axis=1, keepdims=True)
        cands, x = bar_candidates(cues, np.zeros((12, 2)))
        fs = np.array([1.0 if c == (4, k) else 0.0 for c in cands])
        return {"name": name, "group": group, "src": "detected", "x": x, "f": fs,
                "cands": cands}

    # one song whose excerpts all follow a rule (low_rise marks beat 1) no other piece has
    exs = [excerpt(f"s~{i}", "s", int(rng.integers(4))) for i in range(6)]
    exs += [excerpt(f"o{i}", f"o{i}", int(rng.integers(4))) for i in range(4)]
    for e in exs[6:]:
        e["x"][:, 5] = 0.0                         # the other pieces do not show the cue
    alone = fd.loo_scores([{**e, "group": e["name"]} for e in exs], 0.01, fd.W0)
    grouped = fd.loo_scores(exs, 0.01, fd.W0)
    assert set(grouped) == {e["name"] for e in exs}
    # fitted on its siblings the song's cue is learnt; left out together, it is not
    assert np.mean([alone[f"s~{i}"] for i in range(6)]) > np.mean(
        [grouped[f"s~{i}"] for i in range(6)])
    means = fd.group_means(grouped, exs)
    assert set(means) == {"s", "o0", "o1", "o2", "o3"}
