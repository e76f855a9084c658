"""End-to-end jobs: run_dance, run_demo, bad input (the demo song and the beat sources
are tested in test_sources.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import MUSIC, require_path
from test_search import SCHEMA_METRICS, SCHEMA_SEGMENT, shared_graph

from dancegraph import pipeline
from dancegraph.audio import demo, onset, sources
from dancegraph.audio.beats import read_beats_file
from dancegraph.audio.io import load_audio, save_audio
from dancegraph.errors import InputError, OutputExistsError
from dancegraph.motion.io import load_motion
from dancegraph.pipeline import run_dance, run_demo

SONG = MUSIC / "annotated" / "gtzan_blues.00001.wav"
BEATS = MUSIC / "annotated" / "gtzan_blues.00001.beats"


@pytest.fixture(scope="module")
def graph_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("graph") / "lib.graph"
    shared_graph().save(path)
    return path


def test_run_dance_writes_bvh_and_report(tmp_path, graph_file):
    require_path(SONG)
    progress = []
    out = run_dance(SONG, tmp_path / "out", library=graph_file, seed=2, beats_file=BEATS,
                    on_progress=lambda f, m: progress.append(f))
    rep = json.loads(out["report_json"].read_text())
    assert rep == out["report"]
    assert rep["schema"] == 3 and rep["music"] == SONG.name
    assert all(set(s) == SCHEMA_SEGMENT for s in rep["segments"])
    # schema 3: the structure metrics beside the others, each defined
    structure_metrics = {"motif_repeat", "energy_corr", "diversity", "big_kept",
                         "tiny_changed", "style_switches_within_sections", "style_compliance"}
    assert set(rep["metrics"]) == SCHEMA_METRICS | {"baseline_random_walk"} | structure_metrics
    assert set(rep["definitions"]) == structure_metrics
    assert {"bars", "meter", "phrases", "sections"} <= set(rep["structure"])
    assert rep["metrics"]["beat_sets_filled"] == 1.0
    assert progress == sorted(progress) and progress[-1] == 1.0
    m = load_motion(out["bvh"])
    y, sr = load_audio(SONG)
    assert m.n_frames == round(len(y) / sr * 30) and m.fps == pytest.approx(30.0)
    assert m.skeleton.names == shared_graph().skeleton.names
    # Never overwrite without force.
    before = out["bvh"].read_bytes()
    with pytest.raises(OutputExistsError):
        run_dance(SONG, tmp_path / "out", library=graph_file, seed=3, beats_file=BEATS)
    assert out["bvh"].read_bytes() == before
    run_dance(SONG, tmp_path / "out", library=graph_file, seed=3, beats_file=BEATS, force=True)
    assert out["bvh"].read_bytes() != before


def test_same_seed_gives_byte_identical_bvh(tmp_path, graph_file):
    require_path(SONG)
    a = run_dance(SONG, tmp_path / "a", library=graph_file, seed=5, beats_file=BEATS)
    b = run_dance(SONG, tmp_path / "b", library=graph_file, seed=5, beats_file=BEATS)
    assert a["bvh"].read_bytes() == b["bvh"].read_bytes()
    assert a["report_json"].read_bytes() == b["report_json"].read_bytes()


def test_no_beats_suggests_bpm(tmp_path, graph_file):
    sr = 22050
    silent = tmp_path / "silent.wav"
    save_audio(silent, np.zeros(5 * sr, np.float32), sr)
    with pytest.raises(InputError, match="--bpm"):
        run_dance(silent, tmp_path / "o", library=graph_file)
    assert not (tmp_path / "o" / "dance.bvh").exists()


def test_song_shorter_than_two_beats(tmp_path, graph_file):
    sr = 22050
    y = np.zeros(int(1.0 * sr), np.float32)
    y[int(0.2 * sr):int(0.2 * sr) + 200] = 0.8
    short = tmp_path / "short.wav"
    save_audio(short, y, sr)
    with pytest.raises(InputError, match="shorter than two beats"):
        run_dance(short, tmp_path / "o", library=graph_file, bpm=60)


def test_tempo_edit_stretches_song_and_moves_beats(tmp_path, graph_file):
    require_path(SONG)
    out = run_dance(SONG, tmp_path / "e", library=graph_file, beats_file=BEATS,
                    edits=["4-8:0.8"])
    edited = out["audio"]
    assert edited.name == "gtzan_blues.00001-edited.wav" and edited.is_file()
    y0, sr0 = load_audio(SONG)
    y1, sr1 = load_audio(edited)
    assert len(y1) / sr1 == pytest.approx(len(y0) / sr0 + 1.0, abs=0.01)
    ref = read_beats_file(BEATS)
    rep = out["report"]
    expect = np.where(ref < 4, ref, np.where(ref < 8, 4 + (ref - 4) / 0.8, ref + 1.0))
    np.testing.assert_allclose(rep["beats"], expect[expect <= len(y1) / sr1], atol=1e-6)
    assert rep["music"] == edited.name


def test_run_demo_writes_song_dance_and_report(tmp_path, graph_file, monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_FFMPEG", str(tmp_path / "no-ffmpeg"))   # skip the video
    out = run_demo(library=graph_file, out_dir=tmp_path / "demo")
    assert (tmp_path / "demo" / "demo-song.wav").is_file()
    assert out["bvh"].is_file() and out["report_json"].is_file()
    assert "video_skipped" in out
    rep = out["report"]
    true_bpm = 60.0 / float(np.median(np.diff(demo.demo_song_beats()[0])))     # 128; 125 detected
    assert abs(rep["bpm"] - true_bpm) < 5.0 and rep["metrics"]["beat_sets_filled"] == 1.0
    with pytest.raises(OutputExistsError):
        run_demo(library=graph_file, out_dir=tmp_path / "demo")


def test_run_dance_computes_the_onset_stft_once(tmp_path, graph_file, monkeypatch):
    """One short-window STFT serves the tracker, the downbeats and the search; the
    downbeats' chromagram (a long window) is the only other (there were three)."""
    song = require_path(MUSIC / "midi" / "openmsx_chemistry_lab_0s-30s.wav")
    sizes = []
    stft = onset._stft_mag

    def counted(y, n_fft, hop):
        sizes.append(n_fft)
        return stft(y, n_fft, hop)

    monkeypatch.setattr(onset, "_stft_mag", counted)
    run_dance(song, tmp_path / "o", library=graph_file)
    assert len(sizes) == 2 and len(set(sizes)) == 2, sizes


def test_pipeline_re_exports_the_audio_helpers():
    """The web app and older callers import these from the pipeline."""
    assert pipeline.demo_song is demo.demo_song
    assert pipeline.demo_song_beats is demo.demo_song_beats
    assert pipeline.song_beats is sources.song_beats
    assert pipeline.DEMO_SECTIONS == demo.DEMO_SECTIONS


def test_a_failing_video_says_the_dance_is_written_and_how_to_make_the_video(
        tmp_path, graph_file, monkeypatch):
    """ffmpeg failing at the end of ``dance --video`` (after dance.bvh, report.json and
    plan.json are written): the error keeps its type and says what was written and the
    render command that makes the video from it (QA: a rerun needed --force, unexplained)."""
    require_path(SONG)
    from dancegraph.errors import DanceGraphError

    def broken(*_a, **_k):
        raise DanceGraphError("ffmpeg failed writing dance.mp4: Conversion failed!")

    monkeypatch.setattr(pipeline, "find_ffmpeg", lambda: "ffmpeg")
    monkeypatch.setattr(pipeline, "render", broken)
    out = tmp_path / "out"
    with pytest.raises(DanceGraphError) as info:
        run_dance(SONG, out, library=graph_file, seed=2, beats_file=BEATS, video=True)
    msg = str(info.value)
    assert type(info.value) is DanceGraphError and "Conversion failed!" in msg
    assert f"dance.bvh, report.json and plan.json are written in {out}" in msg
    assert f"dancegraph render {out / 'dance.bvh'} --music {SONG} -o {out / 'dance.mp4'}" in msg
    assert all((out / n).is_file() for n in ("dance.bvh", "report.json", "plan.json"))
    assert not (out / "dance.mp4").exists()
