"""The demo song and the beat sources (beats files, --bpm grids, detection)."""

from __future__ import annotations

import mir_eval
import numpy as np
import pytest
from conftest import MUSIC, require_path

from dancegraph.audio.beats import detect_beats, write_beats_file
from dancegraph.audio.demo import DEMO_SECTIONS, demo_song, demo_song_beats
from dancegraph.audio.io import load_audio
from dancegraph.audio.onset import onset_envelope, onset_features
from dancegraph.audio.sources import (
    beats_from_file,
    beats_from_times,
    grid_beats,
    song_beats,
    strength_at,
)
from dancegraph.errors import InputError


@pytest.fixture(scope="module")
def demo():
    return demo_song()


def test_demo_song_is_deterministic_with_a_tempo_change(demo):
    y, sr = demo
    y2, _ = demo_song()
    assert sr == 22050 and y.dtype == np.float32
    assert len(y) / sr == pytest.approx(30.5, abs=0.01)
    assert np.array_equal(y, y2) and np.abs(y).max() == pytest.approx(0.8, rel=1e-5)
    beats, down = demo_song_beats()
    ibi = np.diff(beats)
    assert ibi[0] == pytest.approx(60 / DEMO_SECTIONS[0][1])
    assert ibi[-1] == pytest.approx(60 / DEMO_SECTIONS[-1][1])
    assert np.all(np.isin(down, beats)) and len(down) * 4 == len(beats)
    with pytest.raises(InputError, match="sample rate"):
        demo_song(2000)


def test_demo_song_beats_are_trackable(demo):
    y, sr = demo
    det = detect_beats(y, sr)
    ref, _ = demo_song_beats()
    f = mir_eval.beat.f_measure(mir_eval.beat.trim_beats(ref, 0), mir_eval.beat.trim_beats(
        det.times, 0))
    assert f > 0.9


def test_bpm_grid_starts_at_the_first_strong_onset():
    sr = 22050
    y = np.zeros(6 * sr, np.float32)
    for t in 0.7 + 0.5 * np.arange(10):
        y[int(t * sr):int(t * sr) + 200] = 0.8
    b = song_beats(y, sr, bpm=120)
    assert b.times[0] == pytest.approx(0.7, abs=0.03) and b.method == "grid"
    np.testing.assert_allclose(np.diff(b.times), 0.5)
    assert b.bpm == pytest.approx(120) and len(b.downbeats) == (len(b.times) + 3) // 4
    assert b.times[-1] <= 6.0 and np.all((b.strength >= 0) & (b.strength <= 1))
    for bad in (5, 401, float("nan")):
        with pytest.raises(InputError, match="--bpm must be"):
            song_beats(y, sr, bpm=bad)
    with pytest.raises(InputError, match="no onsets"):
        grid_beats(120, 6.0, (np.zeros(300), 50.0))


def test_beats_file_with_downbeats_sibling(tmp_path, demo):
    y, sr = demo
    ref, down = demo_song_beats()
    path = tmp_path / "song.beats"
    write_beats_file(path, ref)
    env = onset_envelope(y, sr)
    b = song_beats(y, sr, beats_file=path, envelope=env)
    assert b.method == "file" and len(b.downbeats) == 0
    np.testing.assert_allclose(b.times, ref, atol=1e-6)
    assert b.bpm == pytest.approx(60 / np.median(np.diff(ref)), rel=1e-6)
    # the kick is on every beat, only a hi-hat between: beats are the strong points
    assert b.strength.max() == pytest.approx(1.0) and b.strength.min() > 0.1
    mids = (ref[:-1] + ref[1:]) / 2
    both = strength_at(np.concatenate([ref[:-1], mids]), env)
    assert both[:len(mids)].mean() > 2 * both[len(mids):].mean()
    write_beats_file(tmp_path / "song.downbeats", down)
    b2 = beats_from_file(path, env)
    np.testing.assert_allclose(b2.downbeats, down, atol=1e-6)
    np.testing.assert_array_equal(b2.strength, b.strength)
    with pytest.raises(InputError, match="no such beats file"):
        song_beats(y, sr, beats_file=tmp_path / "missing.beats")


def test_beats_file_past_the_end_of_the_song_is_refused(tmp_path):
    # dance --beats FILE with times past the song's end used to drop them without a
    # word (the report kept 3 of 5 beats) while its bpm still counted them (2.4 bpm).
    song = require_path(MUSIC / "annotated" / "gtzan_disco.00000.wav")
    y, sr = load_audio(song)
    ref = np.loadtxt(song.with_suffix(".beats"))
    path = tmp_path / "other.beats"
    path.write_text("".join(f"{t}\n" for t in ref) + "# a longer song's\n50.0\n")
    with pytest.raises(InputError, match=rf"other\.beats:{len(ref) + 2}: time 50\.0 s is "
                       r"after the end of the song \(17\.096 s\)"):
        song_beats(y, sr, beats_file=path)
    path.write_text("".join(f"{t}\n" for t in ref) + f"{len(y) / sr:.6f}\n")  # at the end
    assert len(song_beats(y, sr, beats_file=path).times) == len(ref) + 1


def test_beats_from_times_edge_cases():
    b = beats_from_times([2.0], [], [1.0], "file")
    assert b.bpm == 0.0 and b.tempo_curve.tolist() == [0.0]
    b = beats_from_times([], [], [], "grid")
    assert len(b) == 0 and b.bpm == 0.0
    b = beats_from_times([0.0, 0.5, 1.5], [0.0], [1, 1, 1], "file")
    assert b.tempo_curve.tolist() == [120.0, 60.0, 60.0] and b.bpm == pytest.approx(80.0)
    assert b.strength.dtype == np.float64


def test_strength_at_scales_to_the_strongest_time():
    env = np.zeros(100)
    env[[10, 50]] = [2.0, 1.0]
    s = strength_at(np.array([0.2, 1.0, 1.6]), (env, 50.0))
    np.testing.assert_allclose(s, [1.0, 0.5, 0.0])
    assert strength_at(np.zeros(0), (env, 50.0)).size == 0


def test_detection_with_shared_features_is_identical(demo):
    y, sr = demo
    own = song_beats(y, sr)
    shared = song_beats(y, sr, features=onset_features(y, sr))
    for k in ("times", "tempo_curve", "downbeats", "strength"):
        np.testing.assert_array_equal(getattr(own, k), getattr(shared, k))
    assert (own.bpm, own.meter, own.method) == (shared.bpm, shared.meter, shared.method)


def test_silence_suggests_bpm():
    with pytest.raises(InputError, match="--bpm B"):
        song_beats(np.zeros(22050 * 4, np.float32), 22050, audio_name="quiet.wav")


def test_shared_song_detection_matches_the_tracker():
    song = require_path(MUSIC / "annotated" / "gtzan_disco.00000.wav")
    y, sr = load_audio(song)
    a = song_beats(y, sr)
    b = detect_beats(y, sr)
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.downbeats, b.downbeats)


def test_bpm_grid_keeps_its_phase_and_length_past_one_loud_transient():
    """A song ending on a hit far louder than its beats (QA: ``dance --bpm 120`` on such a
    click track got one beat and failed): the grid still starts at the first click, on
    the clicks' phase, and runs to the end; an off-beat pickup before the first click does
    not move the phase either."""
    sr = 22050
    y = np.zeros(8 * sr, np.float32)
    clicks = 0.7 + 0.5 * np.arange(14)
    for t in clicks:
        y[int(t * sr):int(t * sr) + 200] = 0.1
    rng = np.random.default_rng(0)
    y[int(7.85 * sr):int(7.95 * sr)] = rng.uniform(-1, 1, int(0.1 * sr))   # the final hit
    y[int(0.45 * sr):int(0.45 * sr) + 200] = 0.08                         # a pickup
    b = song_beats(y, sr, bpm=120)
    on = b.times[(b.times > 0.6) & (b.times < 7.5)]
    assert len(on) == 14
    assert np.max(np.abs(on - clicks)) < 0.03
    assert b.times[0] == pytest.approx(0.7, abs=0.03)   # the pickup is not a grid beat


def test_no_beats_in_a_silent_song_carries_the_bpm_remedy():
    # the error had no remedy key, so the web page's dance error could not point at its
    # bpm field (the analysis of the same song did)
    with pytest.raises(InputError, match="no beats detected") as err:
        song_beats(np.zeros(22050 * 5, np.float32), 22050, audio_name="quiet.wav")
    assert err.value.remedy == "bpm"
