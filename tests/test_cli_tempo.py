"""``dancegraph stretch``: whole-song and segment tempo edits, beats through the map."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf
from conftest import MUSIC, require_path

from dancegraph.cli import main


def _write_tone(path, sr=22050, seconds=4.0, channels=1):
    t = np.arange(int(sr * seconds)) / sr
    y = 0.3 * np.sin(2 * np.pi * 440 * t)
    if channels == 2:
        y = np.stack([y, 0.5 * y], axis=1)
    sf.write(path, y, sr, subtype="PCM_16")
    return y


def test_rate_whole_song_to_flac(tmp_path, capsys):
    src = tmp_path / "in.wav"
    y = _write_tone(src, channels=2)
    out = tmp_path / "out.flac"
    assert main(["stretch", str(src), str(out), "--rate", "1.25"]) == 0
    report = json.loads(capsys.readouterr().out)
    data, sr = sf.read(out)
    assert sr == 22050
    assert data.shape == (round(y.shape[0] / 1.25), 2)
    assert report["duration_out"] == pytest.approx(data.shape[0] / sr, abs=1e-6)
    # channel balance kept
    assert np.std(data[:, 1]) / np.std(data[:, 0]) == pytest.approx(0.5, rel=0.02)


def test_edits_and_beats_through_the_map(tmp_path, capsys):
    src = tmp_path / "in.wav"
    y = _write_tone(src, seconds=6.0)
    beats_in = tmp_path / "in.beats"
    beats_in.write_text("0.5\n1.5 1\n3.0\n5.0\n")
    out = tmp_path / "out.wav"
    beats_out = tmp_path / "out.beats"
    status = main(["stretch", str(src), str(out), "--edit", "1-2:2", "--edit", "4-5:0.5",
                   "--beats-in", str(beats_in), "--beats-out", str(beats_out)])
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    assert report["breakpoints_original"] == [0, 1, 2, 4, 5, 6]
    assert report["breakpoints_edited"] == [0, 1, 1.5, 3.5, 5.5, 6.5]
    data, sr = sf.read(out)
    assert data.shape == (round(6.5 * sr),)
    mapped = np.loadtxt(beats_out)
    np.testing.assert_allclose(mapped, [0.5, 1.25, 2.5, 5.5], atol=1e-6)
    assert y.shape[0] == 6 * sr


def test_refuses_to_overwrite_without_force(tmp_path, capsys):
    src = tmp_path / "in.wav"
    _write_tone(src, seconds=1.0)
    out = tmp_path / "out.wav"
    out.write_bytes(b"keep me")
    assert main(["stretch", str(src), str(out), "--rate", "0.9"]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and len(err.strip().splitlines()) == 1
    assert out.read_bytes() == b"keep me"
    assert main(["stretch", str(src), str(out), "--rate", "0.9", "--force"]) == 0
    assert sf.info(out).frames == round(22050 / 0.9)


@pytest.mark.parametrize("args,message", [
    (["--rate", "5"], "--rate: must be a number in [0.25, 4]"),
    (["--rate", "0"], "--rate: must be a number in [0.25, 4]"),
    (["--rate", "nan"], "--rate: must be a number in [0.25, 4]"),
    (["--edit", "1-3:1.1", "--edit", "2-4:0.9"], "2-4:0.9: overlaps"),
    (["--edit", "1-30:1.1"], "1-30:1.1: outside the song"),
    (["--edit", "oops"], "tempo edit 'oops'"),
    (["--rate", "1.1", "--beats-out", "x.beats"], "--beats-out needs --beats-in"),
    (["--rate", "1.1", "--beats-in", "x.beats"], "--beats-in needs --beats-out"),  # was ignored
])
def test_errors_are_one_line(tmp_path, capsys, args, message):
    src = tmp_path / "in.wav"
    _write_tone(src, seconds=4.0)
    out = tmp_path / "out.wav"
    assert main(["stretch", str(src), str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1
    assert not out.exists()


def test_bad_beats_file_and_missing_input(tmp_path, capsys):
    src = tmp_path / "in.wav"
    _write_tone(src, seconds=2.0)
    bad = tmp_path / "bad.beats"
    bad.write_text("0.5\nnot-a-time\n")
    out = tmp_path / "o.wav"
    assert main(["stretch", str(src), str(out), "--rate", "1.1", "--beats-in", str(bad),
                 "--beats-out", str(tmp_path / "b.out")]) == 2
    assert "bad.beats:2:" in capsys.readouterr().err
    bad.write_text("0.5\n1.0\n9.0\n")      # past the 2 s song: was mapped on past its end
    assert main(["stretch", str(src), str(out), "--rate", "1.1", "--beats-in", str(bad),
                 "--beats-out", str(tmp_path / "b.out")]) == 2
    assert "bad.beats:3: time 9.0 s is after the end of the song" in capsys.readouterr().err
    assert main(["stretch", str(tmp_path / "nope.wav"), str(out), "--rate", "1.1"]) == 2
    assert "no such audio file" in capsys.readouterr().err
    assert not out.exists()


def test_an_output_its_format_cannot_hold_is_refused_before_the_stretch(tmp_path, capsys):
    # stretch IN6ch.wav OUT.mp3 stretched, then failed with a LibsndfileError traceback.
    src = tmp_path / "six.wav"
    sf.write(src, np.zeros((22050, 6), np.float32) + 0.1, 22050)
    out = tmp_path / "six.mp3"
    assert main(["stretch", str(src), str(out), "--rate", "1.1"]) == 2
    err = capsys.readouterr().err
    assert err == (f"dancegraph: error: {out}: MP3 holds at most 2 channels, the audio has "
                   "6; write .wav, .flac or .ogg\n")
    assert not out.exists()


def test_rate_or_edit_is_required(tmp_path, capsys):
    assert main(["stretch", "a.wav", "b.wav"]) == 2
    assert main(["stretch", "a.wav", "b.wav", "--rate", "1.1", "--edit", "1-2:1.1"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 2


def test_real_song_with_annotated_beats(tmp_path, capsys):
    song = require_path(MUSIC / "annotated" / "gtzan_disco.00000.wav")
    beats = song.with_suffix(".beats")
    out = tmp_path / "disco.ogg"
    beats_out = tmp_path / "disco.beats"
    assert main(["stretch", str(song), str(out), "--edit", "4-10:1.2",
                 "--beats-in", str(beats), "--beats-out", str(beats_out)]) == 0
    capsys.readouterr()
    info = sf.info(out)
    dur_in = sf.info(song).duration
    assert info.duration == pytest.approx(dur_in - 6 + 6 / 1.2, abs=0.01)
    ref = np.loadtxt(beats)
    mapped = np.loadtxt(beats_out)
    assert mapped.shape == ref.shape
    inside = (ref > 4) & (ref < 10)
    np.testing.assert_allclose(np.diff(mapped)[inside[1:] & inside[:-1]],
                               np.diff(ref)[inside[1:] & inside[:-1]] / 1.2, atol=1e-5)


def test_unknown_output_extension_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    import dancegraph.audio.io as audio_io

    src = tmp_path / "in.wav"
    _write_tone(src, seconds=1.0)

    def no_load(*args, **kwargs):
        raise AssertionError("the input was read before the output was checked")

    monkeypatch.setattr(audio_io, "load_audio", no_load)
    out = tmp_path / "out.aiff"
    assert main(["stretch", str(src), str(out), "--rate", "1.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{out}: unsupported audio extension '.aiff'" in err and len(err.splitlines()) == 1
    assert not out.exists()
