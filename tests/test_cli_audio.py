"""The ``dancegraph beats`` and ``dancegraph eval-beats`` commands."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import soundfile as sf
from conftest import MUSIC, require_path

from dancegraph.audio.beats import read_beats_file
from dancegraph.cli import main
from dancegraph.examples import example_graph

SR = 22050


def kick_song(path, bpm=120.0, seconds=12.0, sr=SR, start=0.25):
    t = np.arange(int(0.12 * sr)) / sr
    k = (np.sin(2 * np.pi * np.cumsum(45 + 75 * np.exp(-t / 0.03)) / sr)
         * np.exp(-t / 0.05)).astype(np.float32)
    y = np.zeros(int(seconds * sr), dtype=np.float32)
    times = np.arange(start, seconds - 0.2, 60 / bpm)
    for i, tt in enumerate(times):
        a = int(tt * sr)
        y[a:a + len(k)] += k * (1.0 if i % 4 == 0 else 0.5)
    sf.write(path, 0.8 * y, sr, subtype="PCM_16")
    return times


def test_beats_to_stdout_file_json(tmp_path, capsys):
    song = tmp_path / "song.wav"
    ref = kick_song(song)
    assert main(["beats", str(song)]) == 0
    out = capsys.readouterr().out.split()
    times = np.array([float(x) for x in out])
    assert len(times) == pytest.approx(len(ref), abs=1)
    o = tmp_path / "b.txt"
    assert main(["beats", str(song), "-o", str(o)]) == 0
    np.testing.assert_allclose(read_beats_file(o), times, atol=1e-3)
    capsys.readouterr()
    assert main(["beats", str(song), "-o", str(o)]) == 2          # exists, no --force
    assert "exists" in capsys.readouterr().err
    assert main(["beats", str(song), "-o", str(o), "--force", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["bpm"] == pytest.approx(120, rel=0.02)
    for key in ("beats", "downbeats", "tempo_curve", "strength", "meter", "method"):
        assert key in obj
    assert obj["meter"] == 4 and len(obj["downbeats"]) >= 4
    assert main(["beats", str(song), "--method", "paper", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["method"] == "paper" and obj["downbeats"] == []


def test_beats_plot_click_ref(tmp_path, capsys):
    song = tmp_path / "song.wav"
    ref = kick_song(song)
    rp = tmp_path / "song.ref"
    rp.write_text("".join(f"{t:.4f}\n" for t in ref))
    png, click = tmp_path / "b.png", tmp_path / "c.wav"
    assert main(["beats", str(song), "--plot", str(png), "--click", str(click),
                 "--ref", str(rp), "-o", str(tmp_path / "o.txt")]) == 0
    out = capsys.readouterr().out
    assert "F 1.000" in out and "5 s" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10000
    y, sr = sf.read(click)
    x, _ = sf.read(song)
    assert sr == SR and len(y) == len(x)
    assert np.abs(y - 0.7 * x).max() > 0.1                      # clicks were added
    assert main(["beats", str(song), "--plot", str(png)]) == 2   # no --force


def test_beats_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"not a wav file at all")
    assert main(["beats", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.wav" in err and err.count("\n") == 1
    silent = tmp_path / "silent.wav"
    sf.write(silent, np.zeros(SR * 3, dtype=np.float32), SR)
    assert main(["beats", str(silent), "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["n_beats"] == 0
    assert "warning" in cap.err and "silent" in cap.err


def test_eval_beats_json_csv_and_skips(tmp_path, capsys):
    d = tmp_path / "set"
    d.mkdir()
    for name, bpm in (("a", 100.0), ("b", 140.0)):
        ref = kick_song(d / f"{name}.wav", bpm=bpm, seconds=15.0)
        (d / f"{name}.beats").write_text("".join(f"{t:.4f}\n" for t in ref))
    ref_b = read_beats_file(d / "b.beats")
    (d / "b.downbeats").write_text("".join(f"{t:.4f}\n" for t in ref_b[::4]))
    kick_song(d / "short.wav", seconds=4.0)
    (d / "short.beats").write_text("0.25\n0.75\n")
    kick_song(d / "unannotated.wav")
    csv_path = tmp_path / "r.csv"
    assert main(["eval-beats", str(d), "--json", "--csv", str(csv_path)]) == 0
    obj = json.loads(capsys.readouterr().out)
    names = [f["file"].rsplit("/", 1)[-1] for f in obj["files"]]
    assert names == ["a.wav", "b.wav", "short.wav"]
    assert [s.rsplit("/", 1)[-1] for s in obj["skipped"]] == ["short.wav"]
    mean = obj["mean"]
    for key in ("f_measure", "cmlt", "amlt", "p_score", "redundant_rate", "missing_rate",
                "seconds_per_file"):
        assert key in mean
    assert mean["f_measure"] > 0.95 and mean["n_files"] == 2
    b = next(f for f in obj["files"] if f["file"].endswith("b.wav"))
    assert b["downbeat_f_measure"] > 0.9
    assert "5 s" in obj["trim"]
    rows = list(csv.DictReader(csv_path.open()))
    assert [r["file"].rsplit("/", 1)[-1] for r in rows] == ["a.wav", "b.wav", "short.wav",
                                                            "MEAN"]
    assert main(["eval-beats", str(d), "--csv", str(csv_path)]) == 2   # exists
    capsys.readouterr()
    assert main(["eval-beats", str(d), "--tracker", "paper"]) == 0
    out = capsys.readouterr().out
    assert "MEAN" in out and "skipped" in out and "5 s" in out and "method paper" in out
    assert main(["eval-beats", str(d), "--method", "paper"]) == 0      # its old name
    assert "method paper" in capsys.readouterr().out
    assert main(["eval-beats", str(tmp_path / "nowhere")]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["eval-beats", str(empty)]) == 2


def test_eval_beats_refuses_reference_beats_after_the_song(tmp_path, capsys):
    # a 6 s song with a .beats file of a longer song was scored (F 0, in the mean) in silence
    d = tmp_path / "set"
    d.mkdir()
    ref = kick_song(d / "a.wav", seconds=15.0)
    (d / "a.beats").write_text("".join(f"{t:.4f}\n" for t in ref))
    kick_song(d / "b.wav", seconds=6.0)
    (d / "b.beats").write_text("".join(f"{t:.4f}\n" for t in ref))   # a's beats
    assert main(["eval-beats", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert f"{d / 'b.beats'}:" in err and "after the end of the song (6.000 s)" in err
    (d / "b.beats").write_text("".join(f"{t:.4f}\n" for t in ref if t <= 6.0))
    (d / "b.downbeats").write_text("0.25\n2.25\n9.0\n")
    assert main(["eval-beats", str(d)]) == 2
    assert "b.downbeats:3: time 9.0 s is after the end" in capsys.readouterr().err


def test_a_click_track_the_format_cannot_hold_is_refused_before_tracking(tmp_path, capsys,
                                                                         monkeypatch):
    # `beats song96k.wav --click c.mp3` tracked the whole song, then refused the MP3
    import dancegraph.audio.beats as beats_mod

    song = tmp_path / "song.wav"
    kick_song(song, sr=96000, seconds=3.0)
    tracked = []
    real = beats_mod.detect_beats
    monkeypatch.setattr(beats_mod, "detect_beats",
                        lambda *a, **k: tracked.append(1) or real(*a, **k))
    assert main(["beats", str(song), "--click", str(tmp_path / "c.mp3")]) == 2
    assert "c.mp3: MP3 cannot hold 96000 Hz audio" in capsys.readouterr().err
    assert tracked == [] and not (tmp_path / "c.mp3").exists()


def test_eval_beats_on_shared_midi(tmp_path, capsys):
    midi = require_path(MUSIC / "midi")
    d = tmp_path / "m"
    d.mkdir()
    for stem in ("openmsx_city_blues_redfarn_0s-30s", "openmsx_chemistry_lab_0s-30s"):
        for ext in (".wav", ".beats", ".downbeats"):
            shutil.copy(midi / f"{stem}{ext}", d / f"{stem}{ext}")
    assert main(["eval-beats", str(d), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["mean"]["f_measure"] > 0.9
    assert all("downbeat_f_measure" in f for f in obj["files"])


@pytest.mark.parametrize("cmd", ["beats", "structure", "graph plot"])
def test_a_plot_in_a_format_matplotlib_cannot_write_is_refused_first(tmp_path, capsys, cmd):
    # `beats --plot beats.txt` tracked the beats, then failed with matplotlib's ValueError
    # traceback ("Format 'txt' is not supported"), exit 1.
    song = tmp_path / "song.wav"
    kick_song(song, seconds=4.0)
    out = tmp_path / "plot.txt"
    if cmd == "graph plot":
        argv = ["graph", "plot", str(example_graph().save(tmp_path / "ex.graph")), "-o",
                str(out)]
    else:
        argv = [cmd, str(song), "--plot", str(out)]
    assert main(argv) == 2
    cap = capsys.readouterr()
    assert cap.err == f"dancegraph: error: {out}: cannot write a plot as '.txt' (use .png, " \
        ".pdf or .svg)\n"
    assert cap.out == "" and not out.exists()


@pytest.mark.parametrize("extra, message", [
    # -o was written, then the click failed on its extension: exit 2 with an output left
    (["-o", "{d}/b.txt", "--click", "{d}/c.txt"], "{d}/c.txt: unsupported audio extension"),
    (["-o", "{d}/b.txt", "--click", "{d}/b.txt"], "{d}/b.txt: given as both -o and --click"),
    (["-o", "{d}/b.txt", "--plot", "{d}/b.txt"], "{d}/b.txt: given as both -o and --plot"),
    # --force replaced the song with its click track
    (["--click", "{song}", "--force"], "{song}: --click would overwrite the input AUDIO"),
])
def test_beats_outputs_are_checked_against_each_other_first(tmp_path, capsys, extra, message):
    song = tmp_path / "song.wav"
    kick_song(song, seconds=4.0)
    before = song.read_bytes()
    fill = {"d": str(tmp_path), "song": str(song)}
    assert main(["beats", str(song), *[a.format(**fill) for a in extra]]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dancegraph: error: {message.format(**fill)}") and \
        err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["song.wav"]
    assert song.read_bytes() == before


def test_stretch_and_structure_outputs_are_not_their_inputs(tmp_path, capsys):
    song = tmp_path / "song.wav"
    times = kick_song(song, seconds=4.0)
    beats = tmp_path / "song.beats"
    beats.write_text("".join(f"{t:.4f}\n" for t in times))
    before = beats.read_bytes()
    assert main(["stretch", str(song), str(tmp_path / "x.wav"), "--rate", "1.1",
                 "--beats-in", str(beats), "--beats-out", str(beats), "--force"]) == 2
    assert "--beats-out would overwrite the input --beats-in" in capsys.readouterr().err
    assert main(["stretch", str(song), str(tmp_path / "x.wav"), "--rate", "1.1",
                 "--beats-in", str(beats), "--beats-out", str(tmp_path / "x.wav")]) == 2
    assert "given as both OUT and --beats-out" in capsys.readouterr().err
    assert main(["structure", str(song), "--beats", str(beats), "--plot", str(beats),
                 "--force"]) == 2
    assert "--plot would overwrite the input --beats" in capsys.readouterr().err
    assert beats.read_bytes() == before and not (tmp_path / "x.wav").exists()


def test_structure_analyses_the_song_once(tmp_path, capsys, monkeypatch):
    # `structure` ran the spectrogram and chromagram twice (for the beats, then again for
    # the sections): a 10-minute song took 10 s instead of 4; now one analysis, as `dance`
    import dancegraph.audio.onset as onset

    song = tmp_path / "song.wav"
    kick_song(song, seconds=20.0)
    calls = []
    real = onset._stft_mag
    monkeypatch.setattr(onset, "_stft_mag", lambda *a: calls.append(a[1:]) or real(*a))
    y, sr = sf.read(song, dtype="float32")
    onset.onset_features(y, sr, chroma=True)
    once = len(calls)
    calls.clear()
    assert main(["structure", str(song), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sections"]
    assert len(calls) == once, calls
