"""The dancing tempo octave (audio/octave.py): the rule, the moves, the overrides."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import soundfile as sf
from conftest import MUSIC, require_path

from dancegraph.audio.beats import detect_beats, make_beats, read_beats_file, write_beats_file
from dancegraph.audio.io import load_audio
from dancegraph.audio.octave import (
    choose_octave,
    double_times,
    halve_times,
    parse_octave,
    shift_octave,
)
from dancegraph.audio.onset import onset_features
from dancegraph.audio.sources import song_beats
from dancegraph.cli import main
from dancegraph.errors import InputError

SR = 22050


def _kick(sr: int = SR) -> np.ndarray:
    t = np.arange(int(0.1 * sr)) / sr
    return (np.sin(2 * np.pi * np.cumsum(50 + 80 * np.exp(-t / 0.03)) / sr)
            * np.exp(-t / 0.04)).astype(np.float32)


def _hat(sr: int = SR, seed: int = 0) -> np.ndarray:
    n = int(0.03 * sr)
    rng = np.random.default_rng(seed)
    return (rng.standard_normal(n) * np.exp(-np.arange(n) / (0.006 * sr))).astype(np.float32)


def accent_track(bpm: float, seconds: float = 16.0, *, weak: float = 0.2, start: float = 0.3,
                 sr: int = SR) -> tuple[np.ndarray, np.ndarray]:
    """A kick on every other beat at ``bpm`` and a soft hi-hat between: felt at bpm / 2.

    Returns the audio and the times of the kicks.
    """
    y = np.zeros(int(seconds * sr), dtype=np.float32)
    k, h = _kick(sr), _hat(sr)
    times = np.arange(start, seconds - 0.3, 60.0 / bpm)
    for i, t in enumerate(times):
        a = int(t * sr)
        if i % 2 == 0:
            y[a:a + len(k)] += k[: len(y) - a]
        else:
            y[a:a + len(h)] += weak * h[: len(y) - a]
    return 0.7 * y, times[0::2]


def even_track(bpm: float, seconds: float = 16.0, start: float = 0.3,
               sr: int = SR) -> tuple[np.ndarray, np.ndarray]:
    """Equal kicks on every beat."""
    y = np.zeros(int(seconds * sr), dtype=np.float32)
    k = _kick(sr)
    times = np.arange(start, seconds - 0.3, 60.0 / bpm)
    for t in times:
        a = int(t * sr)
        y[a:a + len(k)] += k[: len(y) - a]
    return 0.7 * y, times


def _quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **kw)


# ------------------------------------------------------------------ the moves


def test_halve_keeps_the_accented_phase_and_double_inserts_midpoints():
    acc = np.zeros(1000)
    t = np.arange(1.0, 17.0) * 0.5
    acc[np.round(t[1::2] * 50).astype(int)] = 1.0          # odd beats accented
    acc[np.round(t[0::2] * 50).astype(int)] = 0.4
    kept, phase, contrast = halve_times(t, acc, 50.0)
    assert phase == 1 and np.allclose(kept, t[1::2])
    assert contrast == pytest.approx(0.6)
    # downbeats to keep override the accent
    kept2, phase2, _ = halve_times(t, acc, 50.0, keep=t[0::4])
    assert phase2 == 0 and np.allclose(kept2, t[0::2])
    d = double_times(np.array([0.0, 1.0, 3.0]))
    assert d.tolist() == [0.0, 0.5, 1.0, 2.0, 3.0]
    assert np.allclose(double_times(kept)[0::2], kept)


def test_shift_octave_round_trip_keeps_downbeats_and_meter():
    t = np.arange(16) * 0.5
    b = make_beats(t, [120.0] * 16, np.linspace(0.2, 1.0, 16), method="file",
                   downbeats=t[1::4], meter=4)
    env = (np.ones(600), 50.0)
    h = shift_octave(b, -1, env)
    assert h.octave == -1 and h.bpm == pytest.approx(60.0) and h.meter == 4
    assert np.allclose(h.times, t[1::2]) and np.allclose(h.downbeats, t[1::4])
    assert np.allclose(h.tempo_curve, 60.0)
    d = shift_octave(h, +1, env)
    assert d.octave == 0 and np.allclose(d.times, t[1:]) and d.bpm == pytest.approx(120.0)
    assert np.allclose(d.downbeats, t[1::4]) and len(d.strength) == len(d.times)
    assert shift_octave(b, 0, env) is b


def test_parse_octave():
    assert parse_octave(None) == "auto" and parse_octave("double") == "double"
    assert parse_octave(1) == 1
    for bad in ("twice", 7, True, 1.5):
        with pytest.raises(InputError, match="tempo octave"):
            parse_octave(bad)


# ------------------------------------------------------------------ the rule


def test_accented_fast_track_is_halved_to_the_felt_tempo():
    y, kicks = accent_track(176.0)
    f = onset_features(y, SR)
    tracked = _quiet(detect_beats, y, SR, features=f, tempo_octave="tracked")
    auto = _quiet(detect_beats, y, SR, features=f)
    assert tracked.bpm == pytest.approx(176.0, rel=0.03)
    assert tracked.octave == 0
    assert auto.bpm == pytest.approx(88.0, rel=0.03) and auto.octave == -1
    # the kept phase is the kicks
    d = np.abs(auto.times[:, None] - kicks[None, :]).min(axis=1)
    assert np.median(d) < 0.03
    # the user's override wins over the choice
    assert _quiet(detect_beats, y, SR, features=f, tempo_octave="double").bpm == \
        pytest.approx(176.0, rel=0.03)


def test_even_tracks_keep_their_level():
    for bpm in (70.0, 120.0, 150.0):
        y, _ = even_track(bpm)
        b = _quiet(detect_beats, y, SR)
        assert b.bpm == pytest.approx(bpm, rel=0.03), bpm
        assert b.octave == 0


def test_doubling_needs_onsets_between_the_beats():
    y, times = even_track(120.0)
    f = onset_features(y, SR)
    slow = times[0::2]                         # a tracker locked at 60 bpm
    ch = choose_octave(slow, f)
    assert ch.shift == 1 and ch.evidence[1] == pytest.approx(1.0)
    y2, kicks = accent_track(120.0, weak=0.0)   # nothing between the kicks at 60 bpm
    ch2 = choose_octave(kicks, onset_features(y2, SR))
    assert ch2.shift == 0 and ch2.evidence[1] < 0.2


def test_half_and_double_overrides_on_detected_beats():
    y, times = even_track(120.0)
    f = onset_features(y, SR)
    half = _quiet(detect_beats, y, SR, features=f, tempo_octave="half")
    dbl = _quiet(detect_beats, y, SR, features=f, tempo_octave=1)
    assert half.bpm == pytest.approx(60.0, rel=0.03) and half.octave == -1
    assert dbl.bpm == pytest.approx(240.0, rel=0.03) and dbl.octave == 1
    assert len(dbl.times) == len(dbl.tempo_curve) == len(dbl.strength)
    assert set(np.round(half.downbeats, 4)) <= set(np.round(half.times, 4))
    paper = _quiet(detect_beats, y, SR, method="paper", tempo_octave="half")
    assert paper.octave == -1


def test_song_beats_file_is_not_rechosen_unless_asked(tmp_path):
    y, kicks = accent_track(176.0)
    full = np.arange(0.3, 15.7, 60 / 176.0)
    p = write_beats_file(tmp_path / "s.beats", full)
    kept = song_beats(y, SR, beats_file=p)
    assert len(kept.times) == len(full) and kept.octave == 0
    half = song_beats(y, SR, beats_file=p, tempo_octave="half")
    assert half.octave == -1 and half.bpm == pytest.approx(88.0, rel=0.02)
    assert np.median(np.abs(half.times[:, None] - kicks[None, :]).min(axis=1)) < 0.01
    grid = song_beats(y, SR, bpm=100.0, tempo_octave="double")
    assert grid.bpm == pytest.approx(200.0, rel=0.01)
    assert song_beats(y, SR).bpm == pytest.approx(88.0, rel=0.03)


# ------------------------------------------------------------------ the CLI


def test_beats_and_structure_json_agree_and_honour_the_override(tmp_path, capsys):
    y, _ = accent_track(176.0, seconds=40.0)
    song = tmp_path / "fast.wav"
    sf.write(song, y, SR, subtype="PCM_16")
    out = {}
    for cmd in ("beats", "structure"):
        for extra in ([], ["--tempo-octave", "double"]):
            assert main([cmd, str(song), "--json", *extra]) == 0
            out[cmd, len(extra)] = json.loads(capsys.readouterr().out)
    for k in (0, 2):
        b, s = out["beats", k], out["structure", k]
        assert b["beats"] == s["beats"] and b["downbeats"] == s["downbeats"]
        assert b["meter"] == s["meter"] and b["bpm"] == pytest.approx(s["bpm"], rel=1e-3)
    assert out["beats", 0]["bpm"] == pytest.approx(88.0, rel=0.03)
    assert out["beats", 0]["tempo_octave"] == -1
    assert out["beats", 2]["bpm"] == pytest.approx(176.0, rel=0.03)
    assert main(["beats", str(song), "--tempo-octave", "triple"]) == 2
    assert "--tempo-octave: invalid choice" in capsys.readouterr().err


# ------------------------------------------------------------------ shared songs


def test_lets_go_fishin_is_danced_at_88():
    song = require_path(MUSIC / "unannotated" / "Karissa_Hobbs_-_Lets_Go_Fishin.hq.ogg")
    y, sr = load_audio(song)
    b = _quiet(detect_beats, y, sr)
    assert b.bpm == pytest.approx(88.0, rel=0.04) and b.octave == -1


def test_annotated_songs_keep_the_annotated_octave():
    folder = require_path(MUSIC / "annotated")
    n = 0
    for ref in sorted(folder.glob("*.beats")):
        r = read_beats_file(ref)
        if r[-1] - r[0] < 8.0:
            continue                              # the 2.8 s snippet: too short to judge
        audio = [p for p in folder.glob(ref.stem + ".*") if p.suffix in (".wav", ".flac")]
        y, sr = load_audio(audio[0])
        b = _quiet(detect_beats, y, sr)
        ratio = b.bpm / (60.0 / np.median(np.diff(r)))
        assert 0.95 < ratio < 1.05, (ref.name, b.bpm, ratio)
        n += 1
    assert n >= 10
