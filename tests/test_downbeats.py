"""Meter and downbeats (audio/downbeats.py) on songs with known bars."""

from __future__ import annotations

import numpy as np
from structgen import SR, song

from dancegraph.audio.downbeats import beat_novelty, downbeat_evidence, estimate_downbeats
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
