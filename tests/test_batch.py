"""``dancegraph batch``: one task per song, resumable, failures as rows, Dask or not."""

from __future__ import annotations

import csv
import json
import os
import shutil

import numpy as np
import pytest
from conftest import MUSIC, require_module, require_path

from dancegraph import distributed
from dancegraph.audio.io import save_audio
from dancegraph.batch import (
    DONE_MARKER,
    STARTED_MARKER,
    SUMMARY_COLUMNS,
    Song,
    find_songs,
    run_batch,
)
from dancegraph.cli import main
from dancegraph.errors import InputError, OutputExistsError, ToolMissingError
from dancegraph.examples import example_graph, example_song

MADMOM = MUSIC / "annotated" / "madmom_sample.wav"


@pytest.fixture(scope="module")
def songs_dir(tmp_path_factory):
    """Three short songs: the example song, its first 6 s, and madmom's 2.8 s sample with
    its beats file beside it (the synthesised ones are detected)."""
    d = tmp_path_factory.mktemp("songs")
    y, sr = example_song()
    save_audio(d / "loop.wav", y, sr)
    save_audio(d / "short.wav", y[: 6 * sr], sr)
    if MADMOM.is_file():
        shutil.copy(MADMOM, d / "madmom.wav")
        shutil.copy(MADMOM.with_suffix(".beats"), d / "madmom.beats")
    else:   # without shared data: a third synthesised song (with a beats file of its own)
        save_audio(d / "madmom.wav", y[: 4 * sr], sr)
        (d / "madmom.beats").write_text("\n".join(f"{0.5 + 0.5 * k:.3f}" for k in range(7)))
    return d


@pytest.fixture(scope="module")
def graph_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("graph") / "example.graph"
    example_graph().save(path)
    return path


def _read_summary(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _outputs(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name in
            ("dance.bvh", "report.json")}


def test_find_songs_folders_files_beats_and_name_clash(tmp_path, songs_dir):
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(songs_dir / "loop.wav", other / "loop.wav")
    shutil.copy(songs_dir / "loop.wav", other / "LOOP-2.wav")   # collides with the suffix
    (other / "notes.txt").write_text("not audio")
    songs = find_songs([songs_dir, other / "loop.wav", other / "LOOP-2.wav"])
    assert [s.name for s in songs] == ["loop", "madmom", "short", "loop-2", "LOOP-2-2"]
    beats = {s.name: s.beats for s in songs}
    assert beats["madmom"] == songs_dir / "madmom.beats"
    assert beats["loop"] is None
    # A file given again (by name, in its folder, by another path) was danced twice,
    # into loop/ and loop-2/.
    again = find_songs([songs_dir, songs_dir / "loop.wav",
                        os.path.relpath(songs_dir / "loop.wav")])
    assert [s.name for s in again] == ["loop", "madmom", "short"]
    with pytest.raises(InputError, match="not an audio file"):
        find_songs([other / "notes.txt"])
    with pytest.raises(InputError, match="no such file"):
        find_songs([tmp_path / "missing.wav"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no audio files"):
        find_songs([empty])
    # '..wav' was danced into OUTDIR itself (folder '.'), 'summary.csv.wav' into a folder
    # named like the summary (it failed: 'summary.csv: exists and was not written by a batch')
    odd = tmp_path / "odd"
    odd.mkdir()
    for name in ("..wav", "summary.csv.wav", "...wav"):
        shutil.copy(songs_dir / "loop.wav", odd / name)
    assert sorted(s.name for s in find_songs([odd])) == [".-2", "..-2", "summary.csv-2"]


def test_a_song_without_beats_is_told_the_batch_remedy(tmp_path):
    # The row said "give the tempo with --bpm B (or beat times with --beats FILE)", options
    # batch does not have; batch reads NAME.beats beside the song.
    song = save_audio(tmp_path / "quiet.wav", np.zeros(22050 * 3, np.float32), 22050)
    res = run_batch([song], tmp_path / "out", graph=example_graph())
    (row,) = res.rows
    assert row["status"] == "failed"
    assert row["error"] == (f"{song}: no beats detected (silent, too short, or no steady "
                            "pulse); put its beat times in quiet.beats beside it (one time "
                            "in seconds per line)")


def test_batch_in_process_resume_force(tmp_path, songs_dir):
    graph = example_graph()
    out = tmp_path / "out"
    res = run_batch([songs_dir], out, graph=graph, seed=3)
    assert [r["status"] for r in res.rows] == ["done"] * 3
    assert res.task_workers == ["in-process"] * 3
    rows = _read_summary(out / "summary.csv")
    assert tuple(rows[0]) == SUMMARY_COLUMNS
    assert [r["folder"] for r in rows] == ["loop", "madmom", "short"]
    for r in rows:
        assert r["status"] == "done" and r["error"] == ""
        assert 0 <= float(r["mean_abs_sigma_minus_1"]) < 1 and 0 <= float(r["bas"]) <= 1
        assert float(r["bpm"]) > 0
        marker = json.loads((out / r["folder"] / DONE_MARKER).read_text())
        assert marker["status"] == "done" and marker["bas"] == pytest.approx(float(r["bas"]))
        assert not (out / r["folder"] / STARTED_MARKER).exists()
    # the beats file beside madmom.wav was used (no detection): the report says so
    rep = json.loads((out / "madmom" / "report.json").read_text())
    want = np.loadtxt(songs_dir / "madmom.beats", ndmin=1)
    assert np.allclose(rep["beats"][: len(want)], want[: len(rep["beats"])], atol=1e-6)
    # the same seed for every song, and the same bytes as a dance of one song
    single = run_batch([songs_dir / "short.wav"], tmp_path / "single", graph=graph, seed=3)
    assert single.rows[0]["status"] == "done"
    assert (_outputs(tmp_path / "single")["short/dance.bvh"]
            == _outputs(out)["short/dance.bvh"])

    before = {p: p.stat().st_mtime_ns for p in out.rglob("dance.bvh")}
    again = run_batch([songs_dir], out, graph=graph, seed=3)
    assert [r["status"] for r in again.rows] == ["skipped"] * 3
    assert again.task_workers == []
    assert {p: p.stat().st_mtime_ns for p in out.rglob("dance.bvh")} == before
    assert [r["bas"] for r in again.rows] == [r["bas"] for r in res.rows]

    # an unfinished song (started marker, partial output, no done.json) is danced again
    (out / "short" / DONE_MARKER).unlink()
    (out / "short" / STARTED_MARKER).write_text("")
    (out / "short" / "dance.bvh").write_text("partial")
    resumed = run_batch([songs_dir], out, graph=graph, seed=3)
    assert [r["status"] for r in resumed.rows] == ["skipped", "skipped", "done"]
    assert _outputs(out)["short/dance.bvh"] == _outputs(tmp_path / "single")["short/dance.bvh"]

    forced = run_batch([songs_dir], out, graph=graph, seed=3, force=True)
    assert [r["status"] for r in forced.rows] == ["done"] * 3
    assert {p: p.stat().st_mtime_ns for p in out.rglob("dance.bvh")} != before


def test_failure_is_a_row_and_the_others_go_on(tmp_path, songs_dir, graph_file, capsys):
    d = tmp_path / "songs"
    d.mkdir()
    shutil.copy(songs_dir / "short.wav", d / "a.wav")
    (d / "broken.wav").write_bytes(b"RIFF....WAVEfmt not really a wav file")
    shutil.copy(songs_dir / "short.wav", d / "c.wav")
    (tmp_path / "out" / "c").mkdir(parents=True)
    (tmp_path / "out" / "c" / "mine.txt").write_text("a folder the batch did not write")
    out = tmp_path / "out"
    status = main(["batch", str(d), "-o", str(out), "--library", str(graph_file)])
    assert status == 2
    text = capsys.readouterr().out
    assert "3 songs: 1 danced, 0 already done, 2 failed" in text
    # each failure names its song once (the error of the broken file names it already)
    lines = [line for line in text.splitlines() if line.startswith("failed: ")]
    assert len(lines) == 2, lines
    for name in ("broken.wav", "c.wav"):
        song = str(d / name)
        assert any(line.startswith(f"failed: {song}: ") for line in lines), lines
        assert not any(line.startswith(f"failed: {song}: {song}:") for line in lines), lines
    rows = {r["folder"]: r for r in _read_summary(out / "summary.csv")}
    assert rows["a"]["status"] == "done"
    assert rows["broken"]["status"] == "failed" and "broken.wav" in rows["broken"]["error"]
    assert rows["broken"]["bas"] == "" and "\n" not in rows["broken"]["error"]
    assert rows["c"]["status"] == "failed" and "--force" in rows["c"]["error"]
    assert not (out / "broken" / DONE_MARKER).exists()
    assert (out / "c" / "mine.txt").is_file() and not (out / "c" / "dance.bvh").exists()
    # a rerun does only the failed ones again
    status = main(["batch", str(d), "-o", str(out), "--library", str(graph_file)])
    assert "3 songs: 0 danced, 1 already done, 2 failed" in capsys.readouterr().out


def test_cli_backend_options_and_missing_dask(tmp_path, songs_dir, graph_file, capsys,
                                              monkeypatch):
    argv = ["batch", str(songs_dir / "short.wav"), "-o", str(tmp_path / "o"), "--library",
            str(graph_file)]
    assert main(argv + ["--workers", "0"]) == 2
    assert "--workers must be a whole number >= 1" in capsys.readouterr().err
    # it tried to start 100000 worker processes (the batch hung, the machine with it)
    assert main(argv + ["--workers", "100000"]) == 2
    assert "--workers 100000: more worker processes than this machine runs (at most " \
        f"{distributed.max_local_workers()}, 4 per CPU)" in capsys.readouterr().err
    assert main(argv + ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "not allowed with" in capsys.readouterr().err
    monkeypatch.setattr(distributed, "have_dask", lambda: False)
    for extra in (["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:8786"]):
        assert main(argv + extra) == 2
        err = capsys.readouterr().err
        assert 'pip install "dancegraph[dask]"' in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ToolMissingError):
        with distributed.open_backend(1, cluster=True):
            pass
    assert not (tmp_path / "o").exists()          # refused before any work
    assert main(argv + ["--workers", "1", "--param", "beam=8"]) == 0   # in process
    assert _read_summary(tmp_path / "o" / "summary.csv")[0]["status"] == "done"
    assert main(argv + ["--param", "bem=8"]) == 2
    assert "did you mean 'beam'" in capsys.readouterr().err


def test_inputs_the_batch_sets_itself_are_refused(tmp_path, songs_dir):
    with pytest.raises(InputError, match="'seed' is set by the batch"):
        run_batch([songs_dir / "short.wav"], tmp_path / "o", graph=example_graph(),
                  options={"seed": 2})
    song = Song(path=songs_dir / "short.wav", name="x")
    with pytest.raises(InputError, match="share a folder name"):
        run_batch([song, song], tmp_path / "o", graph=example_graph())


def _worker_config(keys: list[str]) -> list[str]:
    import dask

    return [str(dask.config.get(k)) for k in keys]


def test_backend_records_each_tasks_cpu_time():
    with distributed.open_backend(1) as backend:
        out = backend.map(_spin, [0.05, 0.0])
    assert out == [0.05, 0.0]
    assert len(backend.task_cpu) == 2 and backend.task_cpu[0] >= 0.04
    assert backend.task_cpu[1] < backend.task_cpu[0]


def _spin(seconds: float) -> float:
    import time

    t = time.thread_time()
    while time.thread_time() - t < seconds:
        pass
    return seconds


def test_two_worker_cluster_gives_the_in_process_bytes(tmp_path, songs_dir):
    require_module("distributed")
    require_path(MADMOM)
    graph = example_graph()
    local = run_batch([songs_dir], tmp_path / "local", graph=graph, seed=1)
    with distributed.open_backend(2) as backend:
        assert isinstance(backend, distributed.DaskBackend) and backend.n_workers == 2
        res = run_batch([songs_dir], tmp_path / "dask", graph=graph, seed=1, backend=backend)
        # the workers run with the dashboard's profiler and fast monitors off
        quiet = backend.client.run(_worker_config, list(distributed.QUIET_CLUSTER_CONFIG))
    assert [r["status"] for r in res.rows] == ["done"] * 3
    assert len(res.task_workers) == 3 and "in-process" not in res.task_workers
    assert len(res.task_cpu) == 3 and all(c > 0 for c in res.task_cpu)
    want = [str(v) for v in distributed.QUIET_CLUSTER_CONFIG.values()]
    assert list(quiet.values()) == [want, want]
    assert _outputs(tmp_path / "dask") == _outputs(tmp_path / "local")
    assert len(_outputs(tmp_path / "local")) == 6
    strip = [{k: r[k] for k in SUMMARY_COLUMNS if k != "seconds"} for r in local.rows]
    assert [{k: r[k] for k in SUMMARY_COLUMNS if k != "seconds"} for r in res.rows] == strip


def test_a_summary_csv_the_batch_did_not_write_is_kept(tmp_path, songs_dir):
    # OUTDIR/summary.csv of the user's own was replaced without --force (a song folder of
    # theirs was refused)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.csv").write_text("my notes\n")
    with pytest.raises(OutputExistsError, match=r"summary\.csv: exists and was not written "
                                                r"by a batch; use --force to replace it"):
        run_batch([songs_dir / "short.wav"], out, graph=example_graph())
    assert (out / "summary.csv").read_text() == "my notes\n" and not (out / "short").exists()
    res = run_batch([songs_dir / "short.wav"], out, graph=example_graph(), force=True)
    assert res.rows[0]["status"] == "done"
    again = run_batch([songs_dir / "short.wav"], out, graph=example_graph())  # its own: fine
    assert again.rows[0]["status"] == "skipped"
