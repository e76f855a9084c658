"""Beat tracking on constructed signals, bad input, beats files, and the shared set."""

from __future__ import annotations

import warnings

import mir_eval
import numpy as np
import pytest
from conftest import MUSIC, require_path

from dancegraph.audio.beats import (
    Beats,
    detect_beats,
    onset_envelope,
    read_beats_file,
    write_beats_file,
)
from dancegraph.audio.io import load_audio, resample_audio
from dancegraph.audio.paper import paper_volume
from dancegraph.errors import InputError, OutputExistsError

SR = 22050


def kick(sr: int = SR, gain: float = 1.0) -> np.ndarray:
    """A synthetic kick drum: a 150 ms sine sweeping 120 -> 45 Hz, decaying."""
    t = np.arange(int(0.15 * sr)) / sr
    f = 45 + 75 * np.exp(-t / 0.03)
    phase = 2 * np.pi * np.cumsum(f) / sr
    return (gain * np.sin(phase) * np.exp(-t / 0.05)).astype(np.float32)


def hihat(rng: np.random.Generator, sr: int = SR, gain: float = 0.5) -> np.ndarray:
    """A synthetic hi-hat: 40 ms of high-passed noise, decaying."""
    n = int(0.04 * sr)
    x = rng.standard_normal(n)
    x = np.diff(x, prepend=0.0)  # crude high-pass
    return (gain * x / 3 * np.exp(-np.arange(n) / (0.008 * sr))).astype(np.float32)


def place(y: np.ndarray, sound: np.ndarray, times: np.ndarray, sr: int = SR) -> None:
    for t in times:
        i = int(round(t * sr))
        m = min(len(sound), len(y) - i)
        if 0 <= i and m > 0:
            y[i:i + m] += sound[:m]


def click_track(bpm: float, seconds: float, sr: int = SR, start: float = 0.3):
    times = np.arange(start, seconds - 0.2, 60.0 / bpm)
    y = np.zeros(int(seconds * sr), dtype=np.float32)
    place(y, kick(sr), times, sr)
    return y, times


def scores(ref: np.ndarray, est: np.ndarray) -> tuple[float, float]:
    r = mir_eval.beat.trim_beats(ref)
    e = mir_eval.beat.trim_beats(est)
    f = mir_eval.beat.f_measure(r, e)
    return f, mir_eval.beat.continuity(r, e)[1]


@pytest.mark.parametrize("bpm", [60, 75, 90, 110, 128, 150, 175, 200])
def test_click_tracks_any_tempo(bpm):
    y, ref = click_track(bpm, 20.0)
    b = detect_beats(y, SR)
    f, cmlt = scores(ref, b.times)
    assert f > 0.95, (bpm, b.bpm)
    assert cmlt > 0.9
    assert b.bpm == pytest.approx(bpm, rel=0.03)
    assert isinstance(b, Beats) and b.method == "default"
    assert len(b.tempo_curve) == len(b.times) == len(b.strength)
    assert np.all(np.diff(b.times) > 0)
    assert np.all((b.strength >= 0) & (b.strength <= 1))


def test_tempo_ramp_is_followed():
    # 100 -> 130 bpm over 30 s (linear in tempo)
    sr, dur = SR, 30.0
    t, times = 0.3, []
    while t < dur - 0.3:
        times.append(t)
        bpm = 100 + 30 * t / dur
        t += 60.0 / bpm
    ref = np.asarray(times)
    y = np.zeros(int(dur * sr), dtype=np.float32)
    place(y, kick(sr), ref, sr)
    b = detect_beats(y, sr)
    f, _ = scores(ref, b.times)
    assert f > 0.95
    # the local tempo curve rises with the music
    early = np.median(b.tempo_curve[b.times < 8])
    late = np.median(b.tempo_curve[b.times > 22])
    assert early < 110 < 120 < late


def test_three_four_with_accented_downbeats():
    rng = np.random.default_rng(3)
    bpm, dur = 120.0, 24.0
    ref = np.arange(0.25, dur - 0.3, 60 / bpm)
    y = np.zeros(int(dur * SR), dtype=np.float32)
    down = ref[::3]
    others = np.setdiff1d(ref, down)
    place(y, kick(gain=1.0), down)
    place(y, 0.35 * kick(), others)
    place(y, hihat(rng, gain=0.3), others)
    # a bass/chord change on every downbeat (a low tone held for the bar)
    bar = 3 * 60 / bpm
    for k, t in enumerate(down):
        n = int(bar * SR * 0.95)
        i = int(t * SR)
        m = min(n, len(y) - i)
        f0 = (55.0, 73.4, 65.4, 82.4)[k % 4]
        y[i:i + m] += 0.15 * np.sin(2 * np.pi * f0 * np.arange(m) / SR).astype(np.float32)
    b = detect_beats(y, SR)
    f, _ = scores(ref, b.times)
    assert f > 0.95
    assert b.meter == 3
    fd = mir_eval.beat.f_measure(mir_eval.beat.trim_beats(down),
                                 mir_eval.beat.trim_beats(b.downbeats))
    assert fd > 0.9


def test_four_four_downbeats():
    bpm, dur = 110.0, 24.0
    ref = np.arange(0.4, dur - 0.3, 60 / bpm)
    y = np.zeros(int(dur * SR), dtype=np.float32)
    down = ref[1::4]                       # the bar starts on the second click
    place(y, kick(gain=1.0), down)
    place(y, 0.4 * kick(), np.setdiff1d(ref, down))
    b = detect_beats(y, SR)
    assert b.meter == 4
    assert set(np.round(b.downbeats, 1)) <= set(np.round(b.times, 1))
    fd = mir_eval.beat.f_measure(mir_eval.beat.trim_beats(down),
                                 mir_eval.beat.trim_beats(b.downbeats))
    assert fd > 0.9


def test_offbeat_hihats_do_not_pull_the_beat_off_the_kick():
    rng = np.random.default_rng(7)
    bpm, dur = 100.0, 20.0
    ref = np.arange(0.3, dur - 0.3, 60 / bpm)
    y = np.zeros(int(dur * SR), dtype=np.float32)
    place(y, kick(gain=0.8), ref)
    # loud syncopated hi-hats on every off-beat and some sixteenth pushes
    off = ref + 30 / bpm
    place(y, hihat(rng, gain=1.5), off[off < dur - 0.1])
    push = ref[::2] + 45 / bpm
    place(y, hihat(rng, gain=1.0), push[push < dur - 0.1])
    b = detect_beats(y, SR)
    f, cmlt = scores(ref, b.times)
    assert f > 0.95 and cmlt > 0.9


@pytest.mark.parametrize("bpm", [75, 90, 130])
def test_shuffle_beats_sit_on_the_long_note(bpm):
    """Swing / shuffle: equal kicks on the beat and 2/3 into it (long-short). Both
    phases have the same period and strength; the beat is the one followed by the long
    gap, not the swung note (without the swing check the tracker locks onto the latter
    at several of these tempi)."""
    rng = np.random.default_rng(1)
    p = 60.0 / bpm
    beats = np.arange(0.4, 19.7, p)
    y = np.zeros(20 * SR, dtype=np.float32)
    for t0, g in ((0.0, 1.0), (2 * p / 3, 1.2)):        # the swung note even louder
        place(y, kick(gain=g), beats + t0)
        place(y, hihat(rng), beats + t0)
    b = detect_beats(y, SR)
    f, _ = scores(beats, b.times)
    assert f > 0.9
    assert b.bpm == pytest.approx(bpm, rel=0.05)


@pytest.mark.parametrize(("bpm", "slides"), [(100, True), (150, False)])
def test_shuffle_whose_later_part_accents_the_swung_note(bpm, slides):
    """A shuffle that changes its accents halfway: first the beat is the louder note,
    then the swung note is three times louder. The whole-song swing check averages the
    two parts and does not fire; without the local check the tracker slides onto the
    swung note in the second half at 100 bpm (as on openmsx_boogi_marabi; at 150 bpm it
    does not slide, and the local check must not move it). With it every part stays on
    the beat (the note followed by the long gap)."""
    rng = np.random.default_rng(3)
    p = 60.0 / bpm
    beats = np.arange(0.4, 29.7, p)
    half = beats < 12.0
    y = np.zeros(30 * SR, dtype=np.float32)
    for sel, g_beat, g_swung in ((half, 1.0, 0.5), (~half, 0.35, 1.0)):
        place(y, kick(gain=g_beat), beats[sel])
        place(y, hihat(rng, gain=g_beat), beats[sel])
        sw = beats[sel] + 2 * p / 3
        place(y, hihat(rng, gain=g_swung), sw[sw < 29.9])
        place(y, kick(gain=g_swung), sw[sw < 29.9])
    late = beats[~half]
    b = detect_beats(y, SR)
    f_late, _ = scores(late, b.times[b.times >= 12.0])
    assert f_late > 0.8
    assert scores(beats, b.times)[0] > 0.8
    assert np.all(np.diff(b.times) > 0.5 * p)
    off = detect_beats(y, SR, swing_local=False)
    f_off = scores(late, off.times[off.times >= 12.0])[0]
    assert (f_off < 0.5) if slides else (f_off == f_late)


def test_straight_eighths_are_not_moved_by_the_swing_check():
    """Kick on the beats, hi-hats on straight eighths: the beat stays on the kick."""
    rng = np.random.default_rng(2)
    y, ref = click_track(110, 20.0)
    place(y, hihat(rng, gain=0.8), np.concatenate([ref, ref + 30.0 / 110]))
    f, _ = scores(ref, detect_beats(y, SR).times)
    assert f > 0.95


def test_no_beats_in_leading_and_trailing_silence():
    y, ref = click_track(120, 15.0)
    pad = np.zeros(SR * 6, dtype=np.float32)
    b = detect_beats(np.concatenate([pad, y, pad]), SR)
    assert b.times[0] > 6.0 and b.times[-1] < 6.0 + 15.0
    f, _ = scores(ref + 6.0, b.times)
    assert f > 0.95


def test_stereo_and_other_rates_give_the_same_beats():
    y, ref = click_track(120, 12.0, sr=44100)
    b44 = detect_beats(np.stack([y, y], axis=1), 44100)
    y8, _ = click_track(120, 12.0, sr=8000)
    b8 = detect_beats(y8, 8000)
    for b in (b44, b8):
        assert b.bpm == pytest.approx(120, rel=0.02)
        assert scores(ref, b.times)[0] > 0.95


def test_silence_gives_zero_beats_and_a_warning():
    with pytest.warns(UserWarning, match="silent"):
        b = detect_beats(np.zeros(SR * 5, dtype=np.float32), SR)
    assert len(b.times) == 0 and b.bpm == 0.0 and len(b.downbeats) == 0
    with pytest.warns(UserWarning, match="silent"):
        b = detect_beats(np.full(SR * 5, 1e-6, dtype=np.float32), SR, method="paper")
    assert len(b.times) == 0


@pytest.mark.parametrize("method", ["default", "paper"])
def test_a_dc_offset_alone_is_silence(method):
    # a loud constant (a DC offset, no sound) once gave 33 beats of strength 0
    with pytest.warns(UserWarning, match="silent"):
        b = detect_beats(np.full(SR * 20, 0.3, dtype=np.float32), SR, method=method)
    assert len(b.times) == 0
    y, _ = click_track(120, 8.0)
    b = detect_beats(y + 0.3, SR)                 # an offset under music changes nothing
    assert b.bpm == pytest.approx(120, rel=0.02)


def test_short_audio():
    y, _ = click_track(120, 1.8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = detect_beats(y, SR)               # under 2 s still works
    assert 2 <= len(b.times) <= 5
    with pytest.warns(UserWarning, match="too short"):
        b = detect_beats(y[: SR // 2], SR)
    assert len(b.times) == 0


def test_bad_samples_raise_input_error():
    y = np.zeros(SR * 3, dtype=np.float32)
    y[100] = np.nan
    with pytest.raises(InputError, match="NaN"):
        detect_beats(y, SR)
    with pytest.raises(InputError):
        detect_beats(np.zeros((2, 2, 2)), SR)
    with pytest.raises(InputError):
        detect_beats(np.zeros(SR), 0)
    with pytest.raises(InputError, match="method"):
        detect_beats(np.zeros(SR * 3), SR, method="nope")
    with pytest.raises(InputError, match="parameter"):
        detect_beats(click_track(120, 4)[0], SR, no_such_param=1)
    with pytest.raises(InputError, match="cutoff"):
        detect_beats(click_track(120, 4)[0], SR, method="paper", cutoff_hz=20000)


def test_onset_envelope_peaks_at_the_kicks():
    y, ref = click_track(120, 6.0)
    env, fps = onset_envelope(y, SR)
    assert fps == pytest.approx(50.0)
    assert env.ndim == 1 and np.all(env >= 0)
    assert len(env) == pytest.approx(6.0 * fps, abs=2)
    peaks = [int(np.argmax(env[max(0, int(t * fps) - 5): int(t * fps) + 6])) - 5 +
             int(t * fps) for t in ref]
    assert np.all(np.abs(np.asarray(peaks) / fps - ref) < 0.03)
    env100, fps100 = onset_envelope(y, SR, fps=100)
    assert fps100 == pytest.approx(100, abs=0.5) and len(env100) > 1.9 * len(env)
    between = env[[int((t + 0.25) * fps) for t in ref[:-1]]]
    assert between.max() < 0.2 * env.max()


def test_beats_file_round_trip(tmp_path):
    p = tmp_path / "b.beats"
    t = np.array([0.5, 1.0123456, 1.5])
    write_beats_file(p, t)
    np.testing.assert_allclose(read_beats_file(p), t, atol=1e-6)
    with pytest.raises(OutputExistsError):
        write_beats_file(p, t)
    write_beats_file(p, t[:2], force=True)
    assert len(read_beats_file(p)) == 2


def test_read_beats_file_columns_comments_and_junk(tmp_path):
    p = tmp_path / "x.beats"
    p.write_text("# header\n0.5 1\n\n1.0\t2\n1.5,3\n")
    np.testing.assert_allclose(read_beats_file(p), [0.5, 1.0, 1.5])
    p.write_bytes(b"\xef\xbb\xbf0.5\r\n1.0\r\n")   # Notepad: a BOM and CRLF (the BOM was
    np.testing.assert_allclose(read_beats_file(p), [0.5, 1.0])   # "got '\\ufeff0.5'")
    p.write_text("0.5\nabc\n")
    with pytest.raises(InputError, match=r"x\.beats:2:"):
        read_beats_file(p)
    p.write_text("0.5\nnan\n")
    with pytest.raises(InputError, match=":2:"):
        read_beats_file(p)
    with pytest.raises(InputError, match="no such"):
        read_beats_file(tmp_path / "missing.beats")
    p.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(InputError):
        read_beats_file(p)


@pytest.mark.parametrize("text, line, what", [
    ("0.5\n1.0\n0.8\n2.0\n", 3, "must increase"),      # unsorted
    ("0.5\n0.5\n1.0\n", 2, "must increase"),            # duplicate (a zero interval)
    ("-1\n0.5\n1.0\n", 1, "negative"),                   # before the song starts
])
def test_read_beats_file_refuses_times_out_of_order(tmp_path, text, line, what):
    # Such a file used to be read as given: `structure --beats` then warned
    # "divide by zero" (duplicate) or built bars on beats that go backwards.
    p = tmp_path / "x.beats"
    p.write_text(text)
    with pytest.raises(InputError, match=rf"x\.beats:{line}: .*{what}"):
        read_beats_file(p)


def _shared_files():
    music = require_path(MUSIC)
    out = []
    for sub in ("annotated", "midi"):
        for f in sorted((music / sub).iterdir()):
            if f.suffix in (".wav", ".flac") and f.with_suffix(".beats").exists():
                ref = mir_eval.beat.trim_beats(read_beats_file(f.with_suffix(".beats")))
                if len(ref):
                    out.append((f, ref))
    return out


def test_shared_set_scores():
    """Mean scores over the 16 scored shared files (5 s trim).

    Measured on 2026-12-12: default F 0.947, AMLt 0.956 (0.889 / 0.947 before the
    swing check); paper F 0.44. The floors leave a margin for numerical differences
    across platforms. The shuffle blues must stay on the beat (F 0 before the swing
    check, which put its beats on the swung note).
    """
    files = _shared_files()
    assert len(files) >= 16
    fs, amls, fp = [], [], []
    for f, ref in files:
        y, sr = load_audio(f)
        b = detect_beats(y, sr)
        e = mir_eval.beat.trim_beats(b.times)
        fs.append(mir_eval.beat.f_measure(ref, e))
        if f.name.startswith(("gtzan_blues", "openmsx_boogi_marabi")):
            assert fs[-1] > 0.75, f.name   # 0.30 for boogi_marabi without swing_local
        amls.append(mir_eval.beat.continuity(ref, e)[3])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = detect_beats(y, sr, method="paper")
            fp.append(mir_eval.beat.f_measure(ref, mir_eval.beat.trim_beats(p.times)))
    assert np.mean(fs) >= 0.86
    assert np.mean(amls) >= 0.90
    assert np.mean(fp) >= 0.25


@pytest.mark.parametrize("bpm", [80, 120, 160])
def test_paper_method_on_kicks(bpm):
    y, ref = click_track(bpm, 20.0)
    b = detect_beats(y, SR, method="paper")
    f, _ = scores(ref, b.times)
    assert f > 0.95
    assert b.method == "paper" and len(b.downbeats) == 0
    assert b.bpm == pytest.approx(bpm, rel=0.05)
    assert len(b.tempo_curve) == len(b.times) == len(b.strength)


def test_paper_volume_and_parameters():
    y, _ = click_track(120, 6.0)
    t, v = paper_volume(y, SR)
    # frames of 1024 samples, hop 896 at the 22.05 kHz analysis rate
    assert len(t) == 1 + (len(y) - 1024) // 896
    assert t[1] - t[0] == pytest.approx(896 / 22050)
    # the same signal at 44.1 kHz gives the same frames (fixed analysis rate)
    t2, v2 = paper_volume(resample_audio(y, SR, 44100), 44100)
    assert len(t2) == len(t) and np.corrcoef(v, v2)[0, 1] > 0.99
    # a lower cutoff removes the kick's upper partials: less energy
    _, v_low = paper_volume(y, SR, cutoff_hz=40.0)
    assert np.max(v_low) < np.max(v) - 1.0
