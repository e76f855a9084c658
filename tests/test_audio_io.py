"""audio/io.py: formats, bit depths, rates, mixdown, resampling, bad files."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from conftest import MUSIC, require_path

from dancegraph.audio.io import AUDIO_EXTENSIONS, load_audio, resample_audio, save_audio
from dancegraph.errors import InputError, OutputExistsError

SRC = str(Path(__file__).resolve().parents[1] / "src")


def tone(sr: int, seconds: float = 0.5, f: float = 440.0, amp: float = 0.5) -> np.ndarray:
    t = np.arange(int(sr * seconds)) / sr
    return (amp * np.sin(2 * np.pi * f * t)).astype(np.float32)


@pytest.mark.parametrize("subtype,tol", [("PCM_U8", 1 / 64), ("PCM_16", 1e-4),
                                         ("PCM_24", 1e-6), ("PCM_32", 1e-6),
                                         ("FLOAT", 1e-7), ("DOUBLE", 1e-7)])
def test_wav_bit_depths(tmp_path, subtype, tol):
    x = tone(16000)
    p = tmp_path / f"t_{subtype}.wav"
    sf.write(p, x, 16000, subtype=subtype)
    y, sr = load_audio(p)
    assert sr == 16000 and y.dtype == np.float32 and y.shape == x.shape
    assert np.max(np.abs(y - x)) < tol


@pytest.mark.parametrize("ext,fmt,subtype,tol", [(".flac", "FLAC", "PCM_16", 1e-4),
                                                 (".flac", "FLAC", "PCM_24", 1e-6),
                                                 (".flac", "FLAC", "PCM_S8", 1 / 64),
                                                 (".ogg", "OGG", "VORBIS", 0.05)])
def test_flac_and_ogg(tmp_path, ext, fmt, subtype, tol):
    x = tone(22050)
    p = tmp_path / f"t{ext}"
    sf.write(p, x, 22050, format=fmt, subtype=subtype)
    y, sr = load_audio(p)
    assert sr == 22050 and abs(len(y) - len(x)) < 2048
    n = min(len(x), len(y))
    # lossy vorbis: compare energy and correlation rather than samples
    assert np.corrcoef(x[:n], y[:n])[0, 1] > 0.99
    assert np.sqrt(np.mean(y ** 2)) == pytest.approx(np.sqrt(np.mean(x ** 2)), abs=tol)


def test_mp3_round_trip(tmp_path):
    if "MP3" not in sf.available_formats():
        pytest.skip("this libsndfile has no MP3 support")
    x = tone(44100, 1.0)
    p = save_audio(tmp_path / "t.mp3", x, 44100)
    y, sr = load_audio(p)
    assert sr == 44100
    assert np.sqrt(np.mean(y ** 2)) == pytest.approx(np.sqrt(np.mean(x ** 2)), rel=0.1)


@pytest.mark.parametrize("rate", [8000, 11025, 32000, 44100, 48000, 96000])
def test_any_rate_and_resampling(tmp_path, rate):
    x = tone(rate, 0.5, f=300.0)
    p = tmp_path / "r.wav"
    sf.write(p, x, rate, subtype="PCM_16")
    y, sr = load_audio(p)
    assert sr == rate and len(y) == len(x)
    z, sr2 = load_audio(p, sr=22050)
    assert sr2 == 22050
    assert len(z) == pytest.approx(len(x) * 22050 / rate, abs=2)
    # the tone survives resampling: same frequency, same level
    spec = np.abs(np.fft.rfft(z * np.hanning(len(z))))
    peak_hz = np.argmax(spec) * 22050 / len(z)
    assert peak_hz == pytest.approx(300.0, abs=5)
    assert np.sqrt(np.mean(z[500:-500] ** 2)) == pytest.approx(0.5 / np.sqrt(2), rel=0.02)


def test_stereo_mixdown_and_multichannel(tmp_path):
    left, right = tone(8000, f=200.0), tone(8000, f=200.0, amp=0.1)
    p = tmp_path / "s.wav"
    sf.write(p, np.stack([left, right], axis=1), 8000, subtype="FLOAT")
    y, _ = load_audio(p)
    np.testing.assert_allclose(y, (left + right) / 2, atol=1e-6)
    st, _ = load_audio(p, mono=False)
    assert st.shape == (len(left), 2)
    np.testing.assert_allclose(st[:, 1], right, atol=1e-6)
    st2, sr = load_audio(p, mono=False, sr=16000)
    assert sr == 16000 and st2.shape[1] == 2
    six = np.tile(left[:, None], (1, 6))
    sf.write(tmp_path / "six.wav", six, 8000, subtype="PCM_16")
    y6, _ = load_audio(tmp_path / "six.wav")
    assert y6.ndim == 1 and np.max(np.abs(y6 - left)) < 1e-3


def test_resample_audio_identity_and_dtype():
    x = tone(8000).astype(np.float64)
    y = resample_audio(x, 8000, 8000)
    assert y.dtype == np.float32 and np.allclose(y, x, atol=1e-7)
    assert len(resample_audio(x, 8000, 12000)) == len(x) * 3 // 2


def test_corrupt_unsupported_missing_and_nan(tmp_path):
    bad = tmp_path / "corrupt.wav"
    bad.write_bytes(b"RIFF\x10\x00\x00\x00WAVEfmt junkjunkjunk")
    with pytest.raises(InputError, match="corrupt.wav"):
        load_audio(bad)
    txt = tmp_path / "notes.flac"
    txt.write_text("this is not audio\n")
    with pytest.raises(InputError, match="notes.flac"):
        load_audio(txt)
    with pytest.raises(InputError, match="no such"):
        load_audio(tmp_path / "missing.wav")
    x = tone(8000)
    x[10] = np.nan
    p = tmp_path / "nan.wav"
    sf.write(p, x, 8000, subtype="FLOAT")
    with pytest.raises(InputError, match=r"nan\.wav.*NaN"):
        load_audio(p)
    x[10] = np.inf
    sf.write(p, x, 8000, subtype="FLOAT")
    with pytest.raises(InputError, match="NaN or infinite"):
        load_audio(p)
    with pytest.raises(InputError):
        load_audio(tmp_path / "nan.wav", sr=0)


def test_truncated_file_is_an_input_error_or_shorter(tmp_path):
    p = tmp_path / "full.flac"
    sf.write(p, tone(22050, 2.0), 22050, format="FLAC")
    data = p.read_bytes()
    cut = tmp_path / "cut.flac"
    cut.write_bytes(data[: len(data) // 3])
    try:
        y, _ = load_audio(cut)
    except InputError as exc:
        assert "cut.flac" in str(exc)
    else:
        assert len(y) < 2 * 22050


def test_truncated_wav_and_empty_files_are_refused(tmp_path):
    # A WAV cut to a third of its declared data was read as its first third (beats, dance
    # and stretch went on with 2.7 s of an 8 s song); a WAV or Ogg holding no samples was
    # "silent" (exit 0, no beats).
    full = tmp_path / "full.wav"
    sf.write(full, tone(22050, 8.0), 22050, subtype="PCM_16")
    data = full.read_bytes()
    cut = tmp_path / "cut.wav"
    cut.write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError, match=r"cut\.wav: truncated WAV file: its header declares "
                       r"352800 bytes of audio, the file holds 117570 \(33%\)"):
        load_audio(cut)
    head = tmp_path / "head.wav"
    head.write_bytes(data[:44])
    with pytest.raises(InputError, match=r"head\.wav: holds no audio samples"):
        load_audio(head)
    ogg = tmp_path / "full.ogg"
    sf.write(ogg, tone(22050, 8.0), 22050, format="OGG", subtype="VORBIS")
    short = tmp_path / "cut.ogg"
    short.write_bytes(ogg.read_bytes()[:2000])
    try:
        y, _ = load_audio(short)
    except InputError as exc:
        assert "cut.ogg" in str(exc)
    else:
        assert 0 < len(y) < 8 * 22050
    # A WAV streamed to a pipe never gets its sizes (0xFFFFFFFF): not a truncation.
    piped = tmp_path / "piped.wav"
    k = data.index(b"data")
    piped.write_bytes(data[:4] + b"\xff" * 4 + data[8:k + 4] + b"\xff" * 4 + data[k + 8:])
    np.testing.assert_array_equal(load_audio(piped)[0], load_audio(full)[0])
    # A file as long as declared, or a sample short of it (a sloppy writer), loads.
    assert len(load_audio(full)[0]) == 8 * 22050
    (tmp_path / "sloppy.wav").write_bytes(data[:-2])
    assert len(load_audio(tmp_path / "sloppy.wav")[0]) == 8 * 22050 - 1


@pytest.mark.parametrize("sr, channels, message", [
    (96000, 1, "MP3 cannot hold 96000 Hz audio"),
    (22050, 6, "MP3 holds at most 2 channels, the audio has 6"),
])
def test_an_mp3_its_format_cannot_hold_is_an_input_error(tmp_path, sr, channels, message):
    # It was libsndfile's LibsndfileError traceback, after the stretch's work.
    x = np.tile(tone(sr, 0.5)[:, None], (1, channels))
    out = tmp_path / "x.mp3"
    with pytest.raises(InputError, match=rf"x\.mp3: {message}.*write \.wav"):
        save_audio(out, x, sr)
    assert list(tmp_path.iterdir()) == []
    save_audio(tmp_path / "x.flac", x, sr)            # FLAC holds it
    assert sf.info(tmp_path / "x.flac").channels == channels


def test_save_audio(tmp_path):
    x = tone(16000)
    p = save_audio(tmp_path / "o.wav", x * 3, 16000)     # clipped to ±1
    y, sr = load_audio(p)
    assert sr == 16000 and np.max(np.abs(y)) <= 1.0
    with pytest.raises(OutputExistsError):
        save_audio(p, x, 16000, force=False)
    save_audio(p, x, 16000, force=True)
    with pytest.raises(InputError, match="extension"):
        save_audio(tmp_path / "o.xyz", x, 16000)
    for ext in (".flac", ".ogg"):
        q = save_audio(tmp_path / f"o{ext}", np.stack([x, x], axis=1), 16000)
        y, _ = load_audio(q, mono=False)
        assert y.shape[1] == 2
    assert set(AUDIO_EXTENSIONS) == {".wav", ".flac", ".ogg", ".mp3"}


def test_a_long_ogg_is_written_without_crashing(tmp_path):
    # one write of a 75 s OGG overflowed libvorbis's stack: `stretch song.wav out.ogg`
    # of any song over about a minute died with SIGSEGV; a subprocess, so a crash fails
    code = ("import sys, numpy as np; from dancegraph.audio.io import save_audio; "
            "y = np.random.default_rng(0).uniform(-0.3, 0.3, 44100 * 75).astype('float32'); "
            "save_audio(sys.argv[1], y, 44100)")
    out = tmp_path / "long.ogg"
    run = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                         text=True, timeout=600, env={**os.environ, "PYTHONPATH": SRC})
    assert run.returncode == 0, run.stderr[-500:] or f"exit status {run.returncode}"
    info = sf.info(out)
    assert info.samplerate == 44100 and info.frames == 44100 * 75


def test_an_ogg_over_200_khz_is_refused_not_a_crash(tmp_path):
    # libvorbis dies with SIGSEGV on a rate over 200 kHz: `stretch a_384k.wav out.ogg`
    # crashed after the stretching; now exit 2 and a one-line error, before the work
    sf.write(tmp_path / "in.wav", tone(384000, 0.5), 384000)
    out = tmp_path / "out.ogg"
    run = subprocess.run([sys.executable, "-m", "dancegraph", "stretch", str(tmp_path / "in.wav"),
                          str(out), "--rate", "1.1"], capture_output=True, text=True,
                         timeout=600, env={**os.environ, "PYTHONPATH": SRC})
    assert run.returncode == 2, f"exit status {run.returncode}"
    assert "out.ogg: OGG Vorbis holds at most 200000 Hz, the audio has 384000 Hz" in run.stderr
    assert "Traceback" not in run.stderr and not out.exists()
    save_audio(tmp_path / "ok.ogg", tone(200000, 0.5), 200000)     # the limit itself holds
    assert sf.info(tmp_path / "ok.ogg").samplerate == 200000


def test_channels_that_cancel_in_the_mono_mix_are_an_input_error(tmp_path):
    # a stereo song with one channel's polarity inverted mixed to silence: `beats` said
    # "audio is silent" of a loud file and `dance` found no beats; now it says why
    x = tone(22050, 4.0)
    p = tmp_path / "inverted.wav"
    sf.write(p, np.stack([x, -x], axis=1), 22050)
    with pytest.raises(InputError, match=r"inverted\.wav: its channels cancel out when "
                       r"mixed to mono .*polarity is inverted"):
        load_audio(p)
    assert load_audio(p, mono=False)[0].shape == (len(x), 2)     # the channels load
    quiet = tmp_path / "quiet.wav"                               # a quiet file is not that
    sf.write(quiet, np.stack([x, -x], axis=1) * 1e-4, 22050, subtype="FLOAT")
    assert len(load_audio(quiet)[0]) == len(x)
    partial = tmp_path / "partial.wav"                           # nor a mix that keeps sound
    sf.write(partial, np.stack([x, -0.5 * x], axis=1), 22050)
    assert len(load_audio(partial)[0]) == len(x)


def test_a_folder_is_not_called_missing(tmp_path):
    # `dancegraph beats songs.wav/` (a folder) said "no such audio file"
    (tmp_path / "songs.wav").mkdir()
    with pytest.raises(InputError, match=r"songs\.wav: is a folder, not an audio file"):
        load_audio(tmp_path / "songs.wav")
    with pytest.raises(InputError, match="no such audio file"):
        load_audio(tmp_path / "missing.wav")


def test_shared_music_loads():
    music = require_path(MUSIC)
    f = music / "annotated" / "tutorial_easy_pop_Shampoo.flac"
    y, sr = load_audio(f)
    assert sr == 44100 and y.ndim == 1 and len(y) / sr == pytest.approx(23.66, abs=0.05)
    ogg = sorted((music / "unannotated").glob("*.ogg"))[0]
    y2, sr2 = load_audio(ogg, sr=22050)
    assert sr2 == 22050 and y2.ndim == 1 and np.all(np.isfinite(y2))
