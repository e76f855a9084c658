"""reproduce-paper: the song rule, Tables 2-4 and their files."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import MUSIC, require_path
from test_search import shared_graph

from dancegraph.errors import OutputExistsError
from dancegraph.reproduce import (
    PAPER_LENGTHS,
    choose_songs,
    onset_density,
    reproduce_paper,
    sigma_stats,
    synthetic_songs,
    table2,
    table3,
)


def test_synthetic_songs_have_the_papers_lengths_and_their_beats():
    songs = synthetic_songs()
    assert [s.key for s in songs] == ["A", "B", "C"]
    for s in songs:
        assert s.duration == pytest.approx(PAPER_LENGTHS[s.key], abs=1e-3)
        assert np.all(np.diff(s.beats) > 0) and s.beats[-1] < s.duration


def test_onset_density_ranks_a_sparse_song_below_a_busy_one():
    a, b, c = synthetic_songs()
    assert onset_density(b.samples, b.sr) < onset_density(a.samples, a.sr)
    assert onset_density(b.samples, b.sr) < onset_density(c.samples, c.sr)


def test_choose_songs_on_the_shared_music_follows_the_rule():
    require_path(MUSIC / "annotated")
    a, b, c = choose_songs(MUSIC)
    assert a.name.startswith("tutorial_easy_pop")
    assert c.name.startswith("gtzan_disco") and c.duration == pytest.approx(5.561, abs=1e-3)
    assert b.duration == pytest.approx(11.716, abs=1e-3)
    # B has the lowest onset density of the annotated recordings
    from dancegraph.audio.io import load_audio

    dens = {}
    for f in (MUSIC / "annotated").iterdir():
        if f.suffix in (".wav", ".flac") and f.with_suffix(".beats").exists():
            dens[f.name] = onset_density(*load_audio(f))
    assert b.name == min(dens, key=dens.get)
    assert np.all(b.beats < b.duration) and np.all(c.beats < c.duration)


def test_tables_2_and_3_on_a_song_with_known_beats():
    songs = synthetic_songs()
    t2 = table2(songs)
    assert len(t2) == 9
    ours = [r for r in t2 if r["tracker"] == "dancegraph default"]
    # a synthetic drum loop is easy: our tracker finds its beats
    assert all(r["missing_rate"] <= 0.15 and r["redundant_rate"] <= 0.15 for r in ours)
    t3 = table3(songs)
    ref = {r["song"]: r for r in t3 if r["beats"] == "reference"}
    assert ref["B"]["mean_s"] == pytest.approx(60 / 64, rel=1e-6)
    assert ref["B"]["mean_frames_30"] == pytest.approx(30 * 60 / 64, rel=1e-6)
    assert ref["A"]["var_s2"] == pytest.approx(0.0, abs=1e-12)


def test_sigma_stats_is_the_papers_weighted_average():
    reps = [{"segments": [{"set": 0, "transition": True, "sigma": 2.0},
                          {"set": 0, "transition": False, "sigma": 1.0},
                          {"set": 1, "transition": False, "sigma": 0.5},
                          {"set": -1, "transition": False, "sigma": 9.0}]}]
    st = sigma_stats(reps)
    assert st["transition"] == 2.0 and st["other"] == 0.75
    assert st["average"] == pytest.approx((2.0 * 1 + 0.75 * 2) / 3)


def test_reproduce_paper_writes_every_table_and_refuses_to_overwrite(tmp_path):
    graph = shared_graph()
    out = tmp_path / "paper"
    res = reproduce_paper(out, graph, music_dir=None, sequences=2)
    for k in (2, 3, 4):
        md = (out / f"table{k}.md").read_text()
        assert "SYNTHETIC SONGS" in md and "paper" in md
        rows = list(csv.DictReader((out / f"table{k}.csv").open()))
        assert rows and len(rows) == len(res[f"table{k}"])
    t4 = res["table4"]
    assert {r["song"] for r in t4} == {"A", "B", "C"}
    for r in t4:
        assert 0.45 <= r["average"] <= 2.1 and r["n_other"] + r["n_transition"] > 0
    assert {(r["song"], r["preset"]) for r in t4} == {(k, p) for k in "ABC"
                                                      for p in ("paper", "default")}
    assert {r["tau"] for r in t4 if r["preset"] == "paper"} == {0.02}
    assert all(math.isnan(r["tau"]) for r in t4 if r["preset"] == "default")
    assert "tau" in (out / "table4.md").read_text().splitlines()[2]
    assert len(list(out.glob("sigma_*_paper.png"))) == 3
    with pytest.raises(OutputExistsError):
        reproduce_paper(out, graph, music_dir=None, sequences=1)


def test_cli_refuses_existing_tables_before_loading_the_graph(tmp_path):
    """An existing table file is refused (one line, exit 2) before the graph is loaded:
    the library given does not even exist, so loading it would be another error."""
    out = tmp_path / "paper"
    out.mkdir()
    (out / "table3.csv").write_text("old\n")
    r = subprocess.run([sys.executable, "-m", "dancegraph", "reproduce-paper", str(out),
                        "--library", str(tmp_path / "no-such-library")],
                       capture_output=True, text=True, timeout=120,
                       stdin=subprocess.DEVNULL)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "table3.csv" in lines[0] and "no-such-library" not in lines[0]
    assert (out / "table3.csv").read_text() == "old\n"


@pytest.mark.parametrize("how", ["--music", "DANCEGRAPH_MUSIC"])
def test_a_music_folder_without_the_songs_is_refused(tmp_path, how):
    """A misspelt --music (or DANCEGRAPH_MUSIC) was replaced by synthesised songs without
    a word on the command line; it is refused before the graph is loaded."""
    wrong = tmp_path / "musik"
    (wrong / "annotated").mkdir(parents=True)
    out = tmp_path / "paper"
    argv = [sys.executable, "-m", "dancegraph", "reproduce-paper", str(out),
            "--library", str(tmp_path / "no-such-library")]
    env = {k: v for k, v in os.environ.items() if k != "DANCEGRAPH_MUSIC"}
    if how == "--music":
        argv += ["--music", str(wrong)]
    else:
        env["DANCEGRAPH_MUSIC"] = str(wrong)
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=env,
                       stdin=subprocess.DEVNULL)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"dancegraph: error: {wrong}: {how}: not the shared music")
    assert not out.exists()
