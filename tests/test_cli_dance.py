"""The ``dance`` and ``demo`` commands."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MUSIC, require_path
from test_search import shared_graph

from dancegraph.audio.io import save_audio
from dancegraph.cli import main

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
