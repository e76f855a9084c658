"""The ``dance`` and ``demo`` commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import MUSIC, require_path, require_tool
from test_search import shared_graph

from dancegraph.audio.io import save_audio
from dancegraph.cli import build_parser, main
from dancegraph.synth.params import SearchParams

SONG = MUSIC / "midi" / "openmsx_city_blues_redfarn_0s-30s.wav"
BEATS = MUSIC / "midi" / "openmsx_city_blues_redfarn_0s-30s.beats"


@pytest.fixture(scope="module")
def graph_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("graph") / "lib.graph"
    shared_graph().save(path)
    return path


def test_dance_prints_summary_and_refuses_to_overwrite(tmp_path, graph_file, capsys):
    require_path(SONG)
    out = tmp_path / "out"
    argv = ["dance", str(SONG), "--library", str(graph_file), "-o", str(out), "--beats",
            str(BEATS), "--seed", "4"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for word in ("bpm 120.0", "beat sets", "mean sigma", "BAS (FACT)", "random walk",
                 "foot skating", "dance.bvh"):
        assert word in text
    assert (out / "dance.bvh").is_file() and (out / "report.json").is_file()
    assert main(argv) == 2
    assert "already exists" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0


def test_dance_errors_are_one_line(tmp_path, graph_file, capsys):
    sr = 22050
    silent = tmp_path / "silent.wav"
    save_audio(silent, np.zeros(4 * sr, np.float32), sr)
    assert main(["dance", str(silent), "--library", str(graph_file), "-o",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--bpm" in err
    assert main(["dance", str(tmp_path / "missing.wav"), "--library", str(graph_file), "-o",
                 str(tmp_path / "o")]) == 2


def test_options_that_would_be_ignored_are_refused(tmp_path, graph_file, capsys):
    # `dance --plan P --seed 4 --style salsa` played the plan as it was (seed and style
    # unused), and `--tracker paper --cutoff 100 --beats F` danced to the file's beats.
    require_path(SONG)
    out = tmp_path / "d"
    assert main(["dance", str(SONG), "--library", str(graph_file), "-o", str(out),
                 "--beats", str(BEATS)]) == 0
    capsys.readouterr()
    plan = str(out / "plan.json")
    for extra, named in ((["--seed", "4", "--style", "salsa"], "--seed, --style"),
                         (["--bpm", "100"], "--bpm"), (["--param", "beam=4"], "--param"),
                         (["--tracker", "paper"], "--tracker")):
        assert main(["dance", "--plan", plan, "--library", str(graph_file), "-o",
                     str(tmp_path / "p"), *extra]) == 2
        err = capsys.readouterr().err
        assert err == (f"dancegraph: error: --plan plays the plan as it was made: {named} "
                       "cannot change it (use `dancegraph edit PLAN.json`, or dance the song "
                       "again)\n")
    for extra, named in ((["--beats", str(BEATS), "--tracker", "paper", "--cutoff", "100"],
                          "--tracker, --cutoff: no beats are tracked with --beats"),
                         (["--bpm", "120", "--tracker", "default"],
                          "--tracker: no beats are tracked with --bpm")):
        assert main(["dance", str(SONG), "--library", str(graph_file), "-o",
                     str(tmp_path / "t"), *extra]) == 2
        assert capsys.readouterr().err == f"dancegraph: error: {named}\n"
    # --style "" or "," danced every style, as without --style; edit --style without
    # --regenerate was unused
    assert main(["dance", str(SONG), "--library", str(graph_file), "-o", str(tmp_path / "t"),
                 "--beats", str(BEATS), "--style", ","]) == 2
    assert capsys.readouterr().err == \
        "dancegraph: error: --style ',': no style named (e.g. --style salsa)\n"
    assert main(["edit", plan, "--library", str(graph_file), "-o", str(tmp_path / "t"),
                 "--pin", "1", "--style", "salsa"]) == 2
    assert "--style applies to --regenerate" in capsys.readouterr().err
    assert main(["edit", plan, "--library", str(graph_file), "-o", str(tmp_path / "t"),
                 "--regenerate", "2-4", "--style", " "]) == 2
    assert "--style: no style named" in capsys.readouterr().err
    assert not (tmp_path / "p").exists() and not (tmp_path / "t").exists()
    assert main(["dance", "--plan", plan, "--library", str(graph_file), "-o",
                 str(tmp_path / "p")]) == 0


def test_dance_with_bpm_and_edit(tmp_path, graph_file, capsys):
    require_path(SONG)
    out = tmp_path / "e"
    assert main(["dance", str(SONG), "--library", str(graph_file), "-o", str(out), "--bpm",
                 "120", "--edit", "10-20:1.25"]) == 0
    assert (out / f"{SONG.stem}-edited.wav").is_file()
    assert "edited song" in capsys.readouterr().out


def test_demo_command(tmp_path, graph_file, capsys, monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_FFMPEG", str(tmp_path / "no-ffmpeg"))
    out = tmp_path / "demo"
    assert main(["demo", "--library", str(graph_file), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert str(out / "dance.bvh") in text and "demo-song.wav" in text
    assert (out / "report.json").is_file()


def test_demo_of_a_song_without_beats_names_options_it_has(tmp_path, capsys, monkeypatch):
    # demo said "give the tempo with --bpm B (or ... --beats FILE)": demo has neither
    from dancegraph.examples import example_graph

    monkeypatch.setenv("DANCEGRAPH_FFMPEG", str(tmp_path / "no-ffmpeg"))
    lib = example_graph().save(tmp_path / "example.graph")
    silent = tmp_path / "silent.wav"
    save_audio(silent, np.zeros(4 * 22050, np.float32), 22050)
    assert main(["demo", "--music", str(silent), "--library", str(lib), "-o",
                 str(tmp_path / "demo")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no beats detected" in err
    assert f"`dancegraph dance {silent} --bpm B`" in err


def _click_song(path, seconds: float = 6.0, period: float = 0.5, sr: int = 22050):
    y = np.zeros(int(seconds * sr), np.float32)
    for t in 0.4 + period * np.arange(int((seconds - 0.4) / period)):
        y[int(t * sr):int(t * sr) + 300] = 0.8
    save_audio(path, y, sr)
    return path


def test_dance_video_renders_the_dance_with_its_music(tmp_path, graph_file, capsys):
    """``dance --video`` writes OUTDIR/dance.mp4: the dance's frames, the song's sound."""
    ffprobe = require_tool("ffprobe")
    require_tool("ffmpeg")
    song = _click_song(tmp_path / "clicks.wav")
    out = tmp_path / "v"
    assert main(["dance", str(song), "--library", str(graph_file), "-o", str(out), "--bpm",
                 "120", "--video"]) == 0
    assert f"wrote video: {out / 'dance.mp4'}" in capsys.readouterr().out
    info = json.loads(subprocess.run(
        [ffprobe, "-v", "error", "-count_frames", "-show_streams", "-of", "json",
         str(out / "dance.mp4")], capture_output=True, text=True, check=True).stdout)
    kinds = sorted(s["codec_type"] for s in info["streams"])
    assert kinds == ["audio", "video"]
    video = next(s for s in info["streams"] if s["codec_type"] == "video")
    assert (video["width"], video["height"]) == (1280, 720)
    assert int(video["nb_read_frames"]) == 180          # 6 s at 30 fps, like dance.bvh
    assert "Frames: 180" in (out / "dance.bvh").read_text()


def test_same_seed_same_bvh_across_processes(tmp_path, graph_file):
    """Two separate processes (different hash seeds) write byte-identical dances."""
    require_path(SONG)
    outs = []
    for hash_seed in ("1", "2"):
        out = tmp_path / f"p{hash_seed}"
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        proc = subprocess.run(
            [sys.executable, "-m", "dancegraph", "dance", str(SONG), "--library",
             str(graph_file), "-o", str(out), "--beats", str(BEATS), "--seed", "11"],
            capture_output=True, text=True, env=env, timeout=300)
        assert proc.returncode == 0, proc.stderr
        outs.append(out)
    a, b = ((o / "dance.bvh").read_bytes() for o in outs)
    assert a == b and len(a) > 10_000
    assert (outs[0] / "report.json").read_bytes() == (outs[1] / "report.json").read_bytes()


@pytest.mark.parametrize("command", ["dance", "demo"])
def test_bad_param_exits_2_with_one_line(tmp_path, command, capsys):
    # Refused before any work: no library, song or output is touched.
    head = ["dance", str(tmp_path / "missing.wav")] if command == "dance" else ["demo"]
    for bad, message in (("w_beats=2", "unknown search parameter 'w_beats' (did you mean "
                                       "'w_beat'?)"),
                         ("beam=0", "search parameter beam=0: must be >= 1"),
                         ("rank_bias", "expected NAME=VALUE"),
                         ("set_sizes=0,1", "must be integers >= 1")):
        assert main([*head, "-o", str(tmp_path / "o"), "--param", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o").exists()


def test_param_help_shows_every_default():
    sub = build_parser()._subparsers._group_actions[0].choices
    for command in ("dance", "demo"):
        text = " ".join(sub[command].format_help().split())
        for name, value in SearchParams().as_dict().items():
            shown = ",".join(map(str, value)) if isinstance(value, tuple) else (
                str(value).lower() if value is None or isinstance(value, bool) else str(value))
            assert f"{name}={shown}" in text, name


def test_dance_params_reach_the_search(tmp_path, graph_file):
    require_path(SONG)
    base = ["dance", str(SONG), "--library", str(graph_file), "--beats", str(BEATS),
            "--seed", "2"]
    assert main([*base, "-o", str(tmp_path / "a")]) == 0
    assert main([*base, "-o", str(tmp_path / "b"), "--param", "beam=16",
                 "--param", "set_sizes=1,2,4"]) == 0          # the defaults, spelled out
    assert main([*base, "-o", str(tmp_path / "c"), "--param", "set_sizes=1"]) == 0
    bvh = {k: (tmp_path / k / "dance.bvh").read_bytes() for k in "abc"}
    assert bvh["a"] == bvh["b"] and bvh["a"] != bvh["c"]
    report = json.loads((tmp_path / "c" / "report.json").read_text())
    assert {s["beat_end"] - s["beat_start"] for s in report["segments"] if s["set"] >= 0} == {1}
