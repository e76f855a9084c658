"""Music structure (audio/structure.py): bars, phrases, sections and labels."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import MUSIC, require_path
from structgen import SR, GridBeats, song

from dancegraph.audio.beats import detect_beats
from dancegraph.audio.demo import demo_song, demo_song_beats
from dancegraph.audio.structure import (
    analyze_structure,
    bar_grid,
    bar_periods,
    label_sections,
    novelty,
    phrase_grid,
    section_boundaries,
    tempo_boundaries,
)


def _same_pattern(a: list[str], b: list[str]) -> bool:
    """Labels agree up to renaming (A B A C == X Y X Z)."""
    return len(a) == len(b) and all((a[i] == a[j]) == (b[i] == b[j])
                                    for i in range(len(a)) for j in range(len(a)))


@pytest.mark.parametrize("plan", [
    [("A", 8), ("B", 8), ("A", 8), ("C", 8)],
    [("A", 8), ("B", 8), ("C", 4), ("A", 8), ("B", 8), ("D", 8)],
])
def test_sections_and_labels_of_a_constructed_song(plan):
    y, beats, bounds, labels = song(plan)
    st = analyze_structure(y, SR, GridBeats(beats))
    starts = np.array([s.start for s in st.sections])
    assert len(starts) == len(bounds)
    assert np.all(np.abs(starts - bounds) <= 2.0 + 1e-6)      # within one bar (2 s)
    assert _same_pattern([s.label for s in st.sections], labels)
    assert st.sections[0].start == pytest.approx(0.0) and st.meter == 4


def test_phrases_restart_at_every_section_and_never_cross_one():
    y, beats, bounds, _ = song([("A", 8), ("B", 6), ("A", 8)])
    st = analyze_structure(y, SR, GridBeats(beats), phrase_bars=4)
    sec_starts = {round(s.start, 6) for s in st.sections}
    phrase_starts = {round(a, 6) for a, _ in st.phrases}
    assert sec_starts <= phrase_starts
    for a, b in st.phrases:
        k = st.section_at(a)
        assert b <= st.sections[k].end + 1e-9


def test_a_short_song_is_one_section_with_a_note():
    y, beats, _, _ = song([("A", 4)])
    st = analyze_structure(y, SR, GridBeats(beats))
    assert len(st.sections) == 1 and st.sections[0].label == "A"
    assert any("one section" in n for n in st.notes)


def test_bar_grid_keeps_a_pickup_in_the_first_bar():
    b = np.arange(12) * 0.5
    idx, starts, end = bar_grid(b, b[2::4], 4)
    assert idx.tolist() == [0, 6, 10] and end == pytest.approx(6.0)
    idx, _, _ = bar_grid(b, np.zeros(0), 3)
    assert idx.tolist() == [0, 3, 6, 9]


def test_novelty_boundaries_and_labels_on_a_block_matrix():
    blocks = [0, 1, 0, 2]
    lab = np.repeat(blocks, 8)
    S = (lab[:, None] == lab[None, :]).astype(float)
    nov = novelty(S, 4)
    bounds = section_boundaries(nov)
    assert bounds.tolist() == [0, 8, 16, 24]
    assert label_sections(S, bounds) == ["A", "B", "A", "C"]
    assert phrase_grid(bounds, 32, 8) == [(0, 8), (8, 16), (16, 24), (24, 32)]


def test_structure_json_and_beats_agree_on_a_shared_song(tmp_path):
    song_path = require_path(MUSIC / "midi" / "openmsx_chemistry_lab_0s-30s.wav")
    run = [sys.executable, "-m", "dancegraph"]
    st = json.loads(subprocess.run(run + ["structure", str(song_path), "--json"],
                                   capture_output=True, text=True, check=True).stdout)
    bt = json.loads(subprocess.run(run + ["beats", str(song_path), "--json"],
                                   capture_output=True, text=True, check=True).stdout)
    assert set(st) >= {"bpm", "meter", "beats", "downbeats", "phrases", "sections"}
    assert np.allclose(st["beats"], bt["beats"], atol=1e-3)
    # the last section and phrase end with the 30 s song (they ended at 30.26 s, a beat
    # after the last beat)
    assert st["sections"][-1]["end"] == st["phrases"][-1]["end"] == 30.0
    assert np.allclose(st["downbeats"], bt["downbeats"], atol=1e-3)
    png = tmp_path / "s.png"
    subprocess.run(run + ["structure", str(song_path), "--plot", str(png)], check=True,
                   capture_output=True)
    assert png.stat().st_size > 10_000
    again = subprocess.run(run + ["structure", str(song_path), "--plot", str(png)],
                           capture_output=True, text=True)
    assert again.returncode == 2 and "--force" in again.stderr
    assert "Traceback" not in again.stderr


def test_structure_cli_says_when_there_are_no_beats(tmp_path):
    from dancegraph.audio.io import save_audio

    quiet = tmp_path / "quiet.wav"
    save_audio(quiet, np.zeros(SR * 3, np.float32), SR)
    r = subprocess.run([sys.executable, "-m", "dancegraph", "structure", str(quiet)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no beats" in r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2 and "Traceback" not in r.stderr


def test_repetition_cues_mark_where_a_repeat_starts_and_ends():
    from dancegraph.audio.structure import repetition_cues

    lab, pos = np.repeat([0, 1, 1, 2], 8), np.tile(np.arange(8), 4)      # A B B C
    key = 8 * lab + pos
    S = (key[:, None] == key[None, :]).astype(float)
    start, end = repetition_cues(S)
    assert int(np.argmax(start)) == 16 and int(np.argmax(end)) == 24
    assert start[0] == end[0] == 0.0 and np.all(start >= 0) and np.all(end >= 0)


def test_pick_boundaries_keeps_sections_long_enough_and_prefers_the_grid():
    from dancegraph.audio.structure import pick_boundaries

    s = np.full(24, -5.0)
    s[[8, 9, 16]] = 3.0                      # two strong bars one apart, and bar 16
    b = pick_boundaries(s, threshold=0.0, min_section_bars=3, grid_penalty=0.5)
    assert b.tolist() == [0, 8, 16]
    assert np.all(np.diff(np.append(b, 24)) >= 3)
    s[9] = 4.5                               # off the grid but clearly stronger
    assert pick_boundaries(s, threshold=0.0, min_section_bars=3, grid_penalty=0.5).tolist() \
        == [0, 9, 16]
    # the penalty never adds sections: a weak bar 4 inside an 8-bar section stays out
    s = np.full(24, -5.0)
    s[[8, 16]], s[12] = 3.0, -0.5
    assert pick_boundaries(s, threshold=0.0, min_section_bars=4, grid_penalty=2.0).tolist() \
        == [0, 8, 16]
    assert pick_boundaries(np.full(24, -5.0)).tolist() == [0]
    assert pick_boundaries(np.full(4, 5.0), min_section_bars=3).tolist() == [0]


def test_boundary_cues_are_scaled_per_song():
    from dancegraph.audio.structure import CUE_NAMES, boundary_cues

    rng = np.random.default_rng(0)
    lab = np.repeat([0, 1, 0, 2], 8)
    base = rng.standard_normal((3, 24))
    feats = {"chroma": base[lab] + 0.1 * rng.standard_normal((32, 24)),
             "timbre": base[lab] + 0.1 * rng.standard_normal((32, 24)),
             "loudness": np.where(lab == 1, -10.0, -20.0), "onsets": np.ones(32)}
    from dancegraph.audio.structure import self_similarity

    X = boundary_cues(feats, self_similarity(feats["chroma"], feats["timbre"]))
    assert X.shape == (32, len(CUE_NAMES))
    assert np.all(X[0] == 0) and X.max() <= 1.0 + 1e-12 and X.min() >= 0.0
    top = int(np.argmax(X[:, CUE_NAMES.index("foote4")]))
    assert min(abs(top - b) for b in (8, 16, 24)) <= 1      # the 2-bar embedding blurs
    assert int(np.argmax(X[:, CUE_NAMES.index("loudness")])) in (8, 16)


def test_neighbour_cues_and_the_fitted_score_shapes():
    from dancegraph.audio.structure import CUE_NAMES, CUE_WEIGHTS, boundary_score, neighbour_cues

    X = np.arange(12.0).reshape(4, 3)
    N = neighbour_cues(X)
    assert N.shape == (4, 9)
    assert N[0, 3:6].tolist() == [0, 0, 0] and N[1, 3:6].tolist() == X[0].tolist()
    assert N[3, 6:].tolist() == [0, 0, 0] and N[2, 6:].tolist() == X[3].tolist()
    assert CUE_WEIGHTS.shape == (3, len(CUE_NAMES))
    # a bar whose own cues all peak scores above one whose neighbour's do
    Z = np.zeros((9, len(CUE_NAMES)))
    Z[4] = 1.0
    s = boundary_score(Z)
    assert int(np.argmax(s)) == 4


def test_a_change_of_tempo_opens_a_section():
    """The demo song: the same drums, bass and chords, 6 bars at 100 bpm then 8 at 128.
    The sound alone does not tell the two apart; the tempo change does (with its exact
    beats and end to end with detected beats)."""
    y, sr = demo_song()
    beats, downs = demo_song_beats()
    exact = GridBeats(beats)
    exact.downbeats, exact.meter = downs, 4
    for b in (exact, detect_beats(y, sr)):
        st = analyze_structure(y, sr, b)
        starts = [s.start for s in st.sections]
        assert len(starts) == 2, starts
        assert starts[1] == pytest.approx(0.5 + 6 * 2.4, abs=0.1)
        assert st.sections[0].label != st.sections[1].label


def test_tempo_boundaries_need_a_real_change():
    steady = 60.0 / 120.0 * np.array([1.0, 1.03, 0.97, 1.02] * 5)     # ±3 % jitter
    assert tempo_boundaries(steady).tolist() == []
    step = np.array([0.5] * 8 + [0.5 / 1.15] * 8)                    # +15 % at bar 8
    assert tempo_boundaries(step).tolist() == [8]
    assert tempo_boundaries(step, step=1.2).tolist() == []           # the threshold holds
    # a pickup and a short last bar do not count as tempo changes
    b = np.arange(33) * 0.5
    assert tempo_boundaries(bar_periods(b, np.arange(0, 33, 4), b[-1] + 0.5)).tolist() == []
