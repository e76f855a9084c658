"""WSOLA stretch and segment tempo edits: length, pitch, channels, silence, limits, errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MUSIC, require_path

from dancegraph.audio.tsm import TempoEdit, edit_tempo, parse_edit, stretch
from dancegraph.errors import InputError


def tone(sr: int, seconds: float, f0: float, amp: float = 0.3) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    return (amp * sum(np.sin(2 * np.pi * f0 * h * t) / h for h in (1, 2, 3))).astype(np.float32)


def f0_of(y: np.ndarray, sr: int, lo: float, hi: float) -> float:
    """Interpolated spectral peak (Hz) of the middle half of ``y`` between lo and hi."""
    n = y.size
    seg = y[n // 4:3 * n // 4].astype(np.float64)
    nfft = 1 << int(np.ceil(np.log2(seg.size * 8)))
    spec = np.abs(np.fft.rfft(seg * np.hanning(seg.size), nfft))
    freqs = np.fft.rfftfreq(nfft, 1 / sr)
    band = np.where((freqs >= lo) & (freqs <= hi))[0]
    i = band[np.argmax(spec[band])]
    a, b, c = np.log(spec[i - 1:i + 2] + 1e-12)
    return float(freqs[i] + 0.5 * (a - c) / (a - 2 * b + c) * (freqs[1] - freqs[0]))


@pytest.mark.parametrize("sr", [100, 8000, 22050, 44100, 48000])
@pytest.mark.parametrize("rate", [0.25, 0.8, 1.0, 1.25, 1 / 3, 4.0])
def test_length_is_exact(sr, rate):
    rng = np.random.default_rng(1)
    for n in (0, 1, 100, sr // 3 + 7):
        y = (0.1 * rng.standard_normal(n)).astype(np.float32)
        out = stretch(y, sr, rate)
        assert out.shape == (round(n / rate),)
        assert np.all(np.isfinite(out))


@pytest.mark.parametrize("sr", [8000, 22050, 44100])  # 8 kHz: full-rate search
@pytest.mark.parametrize("rate", [0.5, 0.8, 0.9, 1.1, 1.25, 2.0])
def test_pitch_of_a_tone_is_kept(sr, rate):
    y = tone(sr, 2.0, 440.0)
    out = stretch(y, sr, rate)
    f = f0_of(out, sr, 300.0, 600.0)
    assert abs(f / 440.0 - 1) < 0.005
    # and the level is kept (no cancellation from mismatched phases)
    rms_in = np.sqrt(np.mean(y.astype(np.float64) ** 2))
    mid = out[out.size // 4:3 * out.size // 4].astype(np.float64)
    assert np.sqrt(np.mean(mid ** 2)) == pytest.approx(rms_in, rel=0.05)


def test_rate_one_reproduces_the_input():
    rng = np.random.default_rng(2)
    y = (0.2 * rng.standard_normal(22050)).astype(np.float32)
    np.testing.assert_allclose(stretch(y, 22050, 1.0), y, atol=1e-5)


def test_stereo_keeps_channels_apart_and_in_step():
    sr = 22050
    left, right = tone(sr, 2.0, 440.0), tone(sr, 2.0, 660.0)
    y = np.stack([left, right], axis=1)
    out = stretch(y, sr, 1.25)
    assert out.shape == (round(y.shape[0] / 1.25), 2)
    assert abs(f0_of(out[:, 0], sr, 300, 500) / 440 - 1) < 0.005
    assert abs(f0_of(out[:, 1], sr, 600, 700) / 660 - 1) < 0.005
    # no bleed: the right channel holds (almost) no 440 Hz
    spec = np.abs(np.fft.rfft(out[:, 1] * np.hanning(out.shape[0])))
    freqs = np.fft.rfftfreq(out.shape[0], 1 / sr)
    at = lambda f: spec[np.argmin(np.abs(freqs - f))]  # noqa: E731
    assert at(440.0) < 0.01 * at(660.0)
    # one offset per frame for all channels: an inverted copy stays an inverted copy
    inv = np.stack([left, -left], axis=1)
    out2 = stretch(inv, sr, 0.8)
    np.testing.assert_allclose(out2[:, 1], -out2[:, 0], atol=1e-6)
    # and a stereo pair of identical channels equals the mono result
    mono = stretch(left, sr, 0.8)
    np.testing.assert_allclose(out2[:, 0], mono, atol=1e-5)


def test_multichannel_more_than_two():
    sr = 16000
    rng = np.random.default_rng(3)
    y = (0.1 * rng.standard_normal((sr, 4))).astype(np.float32)
    assert stretch(y, sr, 1.5).shape == (round(sr / 1.5), 4)


@pytest.mark.parametrize("rate", [0.25, 0.9, 4.0])
def test_silence_stretches_to_silence(rate):
    y = np.zeros((44100, 2), dtype=np.float32)
    out = stretch(y, 44100, rate)
    assert out.shape == (round(44100 / rate), 2)
    assert not np.any(out)


def test_silence_inside_music_stays_silent():
    sr = 22050
    y = np.concatenate([tone(sr, 1.0, 300.0), np.zeros(sr, np.float32), tone(sr, 1.0, 300.0)])
    out = stretch(y, sr, 0.8)
    gap = out[int(1.3 / 0.8 * sr):int(1.7 / 0.8 * sr)]
    assert np.max(np.abs(gap)) < 1e-6


@pytest.mark.parametrize("rate", [0.25, 4.0])
def test_rates_at_the_limits(rate):
    sr = 22050
    y = tone(sr, 2.0, 330.0)
    out = stretch(y, sr, rate)
    assert out.size == round(y.size / rate)
    assert abs(f0_of(out, sr, 250, 400) / 330.0 - 1) < 0.005


def test_dtypes():
    sr = 8000
    y64 = np.sin(np.arange(sr) * 0.1)
    assert stretch(y64, sr, 1.1).dtype == np.float64
    assert stretch(y64.astype(np.float32), sr, 1.1).dtype == np.float32
    y16 = (y64 * 1000).astype(np.int16)
    assert stretch(y16, sr, 1.1).dtype == np.float32


@pytest.mark.parametrize("rate", [0, -1.0, 0.2499, 4.01, float("nan"), float("inf"), "fast",
                                  None])
def test_bad_rate(rate):
    with pytest.raises(InputError):
        stretch(np.zeros(1000, np.float32), 8000, rate)


def test_bad_audio_and_rate():
    with pytest.raises(InputError, match="NaN"):
        stretch(np.array([0.0, np.nan, 0.0]), 8000, 1.1)
    with pytest.raises(InputError, match="shape"):
        stretch(np.zeros((10, 2, 2)), 8000, 1.1)
    with pytest.raises(InputError, match="sample rate"):
        stretch(np.zeros(100), 0, 1.1)
    with pytest.raises(InputError, match="sample rate"):
        stretch(np.zeros(100), 22050.5, 1.1)
    with pytest.raises(InputError, match="real"):
        stretch(np.zeros(100, dtype=complex), 8000, 1.1)


def test_parameters_are_checked_and_used():
    sr = 22050
    y = tone(sr, 1.0, 440.0)
    a = stretch(y, sr, 1.25, frame_length=2048, tolerance=256, overlap=0.75)
    assert a.size == round(y.size / 1.25)
    assert abs(f0_of(a, sr, 300, 600) / 440 - 1) < 0.005
    assert stretch(y, sr, 1.25, tolerance=0).size == a.size
    with pytest.raises(InputError):
        stretch(y, sr, 1.25, frame_length=8)
    with pytest.raises(InputError):
        stretch(y, sr, 1.25, overlap=1.0)
    with pytest.raises(InputError):
        stretch(y, sr, 1.25, tolerance=-1)


def test_real_song_tempo_changes_and_spectrum_stays():
    """A real recording at 1.25x: the beat tracker sees 1.25x the tempo, same spectrum."""
    from dancegraph.audio.beats import detect_beats
    from dancegraph.audio.io import load_audio

    path = require_path(MUSIC / "midi" / "openmsx_city_blues_redfarn_0s-30s.wav")
    y, sr = load_audio(path)
    y = y[:15 * sr]
    out = stretch(y, sr, 1.25)
    assert out.size == round(y.size / 1.25)
    bpm_in = detect_beats(y, sr).bpm
    bpm_out = detect_beats(out, sr).bpm
    assert bpm_out / bpm_in == pytest.approx(1.25, rel=0.03)

    def avg_spectrum(x: np.ndarray) -> np.ndarray:
        from scipy.signal import welch

        return welch(x, sr, nperseg=4096)[1]

    a, b = avg_spectrum(y), avg_spectrum(out)
    lsd = np.sqrt(np.mean((10 * np.log10(a + 1e-12) - 10 * np.log10(b + 1e-12)) ** 2))
    assert lsd < 2.0  # dB; a 25 % resampling would move every partial and fail this


# ---------------------------------------------------------------------------------------
# parse_edit / edit_tempo
# ---------------------------------------------------------------------------------------
def test_parse_edit_forms():
    assert parse_edit("10-20:1.25") == TempoEdit(10.0, 20.0, rate=1.25, text="10-20:1.25")
    e = parse_edit(" 30.5 - 45 @ 128 ")
    assert (e.start, e.end, e.rate, e.bpm) == (30.5, 45.0, None, 128.0)
    assert str(parse_edit("0-1.5:0.8")) == "0-1.5:0.8"


@pytest.mark.parametrize("text", ["", "10:1.2", "10-20", "a-b:1", "10-20:x", "20-10:1.1",
                                  "5-5:1.1", "0-10:5", "0-10:0.1", "0-10@0", "0-10@-120",
                                  "-1-3:1.1"])
def test_parse_edit_rejects(text):
    with pytest.raises(InputError, match="tempo edit"):
        parse_edit(text)


def test_edit_keeps_the_unedited_parts():
    sr = 22050
    rng = np.random.default_rng(4)
    y = (0.2 * rng.standard_normal(8 * sr)).astype(np.float32)
    out, tmap = edit_tempo(y, sr, ["3-5:1.25"])
    assert out.size == round(tmap.duration_edited * sr) == round((6 + 2 / 1.25) * sr)
    # before the edit (minus one frame) the audio is untouched
    a = int(2.9 * sr)
    np.testing.assert_allclose(out[:a], y[:a], atol=1e-5)
    # after the edit the audio is the original, shifted by the map (and at most the
    # WSOLA tolerance, 11.6 ms)
    tail = out[int(6.0 * sr):int(6.5 * sr)]
    src = y[int(6.4 * sr - 0.02 * sr):int(6.9 * sr + 0.02 * sr)]
    corr = np.correlate(src, tail) / (np.linalg.norm(tail) * np.sqrt(
        np.convolve(src ** 2, np.ones(tail.size), "valid")))
    lag = int(np.argmax(corr)) - int(0.02 * sr)
    assert corr.max() > 0.999
    assert abs(lag) <= int(0.0117 * sr)


def _max_jump(x: np.ndarray) -> float:
    return float(np.max(np.abs(np.diff(x.astype(np.float64)))))


def test_edit_boundaries_do_not_click():
    sr = 22050
    y = tone(sr, 6.0, 440.0, amp=0.5)
    out, tmap = edit_tempo(y, sr, ["1-2:1.6", "2-3:0.6", "4-5:4"])
    smooth = _max_jump(y)
    for b in tmap.edited[1:-1]:
        i = int(round(b * sr))
        assert _max_jump(out[i - 2205:i + 2205]) <= 1.05 * smooth
    # The measure does catch a click: a splice half a period out of phase makes one.
    cut = 2 * sr + int(np.argmax(np.abs(y[2 * sr:2 * sr + 60])))
    spliced = np.concatenate([y[:cut], y[cut + 25:]])
    assert _max_jump(spliced[cut - 2205:cut + 2205]) > 1.5 * smooth


def test_edit_stereo_and_sorting():
    sr = 16000
    y = np.stack([tone(sr, 4.0, 300.0), tone(sr, 4.0, 500.0)], axis=1)
    out, tmap = edit_tempo(y, sr, ["2.5-3.5:0.5", "0.5-1.5:2"])
    assert out.shape == (round(tmap.duration_edited * sr), 2)
    np.testing.assert_allclose(tmap.original, [0, 0.5, 1.5, 2.5, 3.5, 4.0])
    assert abs(f0_of(out[:, 1], sr, 400, 600) / 500 - 1) < 0.005


def test_edit_errors_name_the_edit():
    sr = 8000
    y = np.zeros(10 * sr, np.float32)
    with pytest.raises(InputError, match=r"4-6:1\.1.*overlaps.*1-5:0\.9"):
        edit_tempo(y, sr, ["1-5:0.9", "4-6:1.1"])
    with pytest.raises(InputError, match=r"8-12:1\.1.*outside the song"):
        edit_tempo(y, sr, ["8-12:1.1"])
    with pytest.raises(InputError, match=r"10-11:1\.1.*outside"):
        edit_tempo(y, sr, ["10-11:1.1"])
    with pytest.raises(InputError, match="tempo edit"):
        edit_tempo(y, sr, ["nonsense"])
    # an edit to the song's end as the messages write it (to the ms, rounded up) is the
    # end: 'tempo edit 16.096-17.096:2: outside the song (0-17.096 s)' was refused
    z = np.zeros(2 * sr + 5, np.float32)            # 2.000625 s, written 2.001
    out, tmap = edit_tempo(z, sr, [f"1-{z.size / sr:.3f}:2"])
    assert abs(tmap.duration_edited - (1 + 1.000625 / 2)) < 1e-9
    with pytest.raises(InputError, match="outside the song"):
        edit_tempo(z, sr, ["1-2.002:2"])
    # touching edits and an empty list are fine
    out, tmap = edit_tempo(y, sr, ["1-5:0.9", "5-10:1.1"])
    assert out.size == round(tmap.duration_edited * sr)
    out, tmap = edit_tempo(y, sr, [])
    assert out.size == y.size and not np.any(out)


def test_bpm_edit_uses_the_detected_tempo():
    sr = 22050
    y = np.zeros(12 * sr, dtype=np.float32)
    beats = np.arange(0.25, 12.0, 0.5)                     # clicks at 120 bpm
    for t in beats:
        i = int(t * sr)
        y[i:i + 200] += np.hanning(200).astype(np.float32) * np.sin(np.arange(200) * 0.6)
    out, tmap = edit_tempo(y, sr, ["2-10@96"])
    assert tmap.rate_at(5.0) == pytest.approx(0.8, rel=0.02)
    assert tmap.rate_at(1.0) == 1.0 and tmap.rate_at(11.0) == 1.0
    with pytest.raises(InputError, match=r"2-10@600.*outside"):
        edit_tempo(y, sr, ["2-10@600"])
