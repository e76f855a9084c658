"""Progress of long work: one bar per stage (with rate and ETA for counted stages), and
``render`` reporting its frames per second."""

from __future__ import annotations

import io
import re
import threading

import numpy as np
from conftest import require_tool
from test_render import swinging_motion

from dancegraph._util import StageProgress
from dancegraph.audio.io import save_audio
from dancegraph.cli import main
from dancegraph.motion.bvh import save_bvh


def test_stage_bars_one_per_stage_with_a_counted_bar():
    out = io.StringIO()
    bars = StageProgress(enable=True, file=out)
    bars(0.02, "reading the song")
    bars(0.1, "finding the beats")
    bars(0.85, "rendering the video")
    for i in range(1, 11):
        bars(0.85 + 0.015 * i, f"frame {i}/10")
    bars(1.0, "done")
    assert bars.stages == ["reading the song", "finding the beats", "rendering the video",
                           "frames"]
    text = out.getvalue()
    for stage in ("reading the song: ", "finding the beats: ", "rendering the video: "):
        assert stage in text
    assert re.search(r"frames: 100%\|.*\| 10/10 \[", text)
    assert "frame/s" in text
    assert bars._bar is None               # "done" closed the last bar


def test_stage_bars_off_draw_nothing_but_follow_the_stages():
    out = io.StringIO()
    bars = StageProgress(enable=False, file=out)
    bars(0.1, "a")
    bars(0.2, "item 1/3")
    bars(0.3, "item 2/3")
    bars(0.5, "b")
    bars(1.0, "done")
    assert bars.stages == ["a", "items", "b"] and out.getvalue() == ""


def test_stage_bars_respect_no_progress(monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_NO_PROGRESS", "1")
    assert StageProgress().enable is False


def test_render_prints_frames_per_second(tmp_path, capsys):
    require_tool("ffmpeg")
    bvh = tmp_path / "m.bvh"
    save_bvh(swinging_motion(seconds=2.0, fps=30.0), bvh)
    song = tmp_path / "s.wav"
    save_audio(song, np.zeros(44100 * 2, np.float32), 44100)
    out = tmp_path / "m.mp4"
    assert main(["render", str(bvh), "--music", str(song), "-o", str(out),
                 "--size", "128x96", "--report", str(_report(tmp_path))]) == 0
    cap = capsys.readouterr()
    assert cap.out.strip() == str(out)
    m = re.search(r"rendered (\d+) frames \(128x96\) in ([\d.]+) s: ([\d.]+) frames/s",
                  cap.err)
    assert m and int(m.group(1)) == 60 and float(m.group(3)) > 0


def _report(d):
    p = d / "report.json"
    p.write_text('{"beats": [0.5, 1.0, 1.5]}')
    return p


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_an_error_on_a_terminal_starts_a_line_of_its_own(tmp_path, monkeypatch):
    # it ran on after the stage's bar: "finding the beats: 0.0 sdancegraph: error: ..."
    monkeypatch.delenv("DANCEGRAPH_NO_PROGRESS", raising=False)
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    silent = tmp_path / "silent.wav"
    save_audio(silent, np.zeros(4 * 22050, np.float32), 22050)
    assert main(["dance", str(silent), "-o", str(tmp_path / "o")]) == 2
    text = term.getvalue()
    assert "finding the beats: " in text           # the bars were drawn
    lines = re.split(r"[\r\n]", text)
    errors = [ln for ln in lines if "dancegraph: error:" in ln]
    assert errors and all(ln.startswith("dancegraph: error: ") for ln in errors), lines


def test_beats_and_structure_show_their_stages_on_a_terminal(tmp_path, monkeypatch, capsys):
    # a 30-minute song took 15 s (`beats`) and 26 s (`structure`) with nothing on screen
    monkeypatch.delenv("DANCEGRAPH_NO_PROGRESS", raising=False)
    song = tmp_path / "song.wav"
    y = np.zeros(22050 * 8, np.float32)
    y[(np.arange(16) * 0.5 * 22050).astype(int)] = 1.0           # clicks at 120 bpm
    save_audio(song, y, 22050)
    for argv, stages in ((["beats", str(song)], ["reading the song", "finding the beats"]),
                         (["structure", str(song)], ["reading the song", "finding the beats",
                                                     "finding the sections"])):
        term = _Terminal()
        monkeypatch.setattr("sys.stderr", term)
        assert main(argv) == 0
        for stage in stages:
            assert f"{stage}: " in term.getvalue()
        assert "finding" not in capsys.readouterr().out         # stdout stays clean
        monkeypatch.setenv("DANCEGRAPH_NO_PROGRESS", "1")
        term = _Terminal()
        monkeypatch.setattr("sys.stderr", term)
        assert main(argv) == 0 and "finding" not in term.getvalue()
        monkeypatch.delenv("DANCEGRAPH_NO_PROGRESS")


def test_a_stage_clock_runs_while_the_stage_works():
    # a stage drew "choreographing: 0.0 s" once and nothing more until it ended (a minute
    # on a 30-minute song: it looked hung); its clock is now redrawn while it works
    out = io.StringIO()
    bars = StageProgress(enable=True, file=out)
    bars.tick = 0.02
    bars(0.5, "choreographing")
    moved = re.compile(r"choreographing: (?!0\.0 s)\d+\.\d s")
    for _ in range(500):                     # wait for a redraw (at most ~10 s)
        if moved.search(out.getvalue()):
            break
        threading.Event().wait(0.02)
    assert moved.search(out.getvalue())
    bars(1.0, "done")
    assert bars._ticker is None and out.getvalue().endswith("\n")
    text = out.getvalue()
    bars.tick = 0.01
    threading.Event().wait(0.1)
    assert out.getvalue() == text            # nothing drawn after the stage closed


def test_plots_and_the_click_track_show_their_stages(tmp_path, monkeypatch, capsys):
    # `beats --plot --click` of a 30-minute song spent 30 s after the beats with nothing
    # on screen (15 s to plot, 15 s to encode an OGG click track)
    monkeypatch.delenv("DANCEGRAPH_NO_PROGRESS", raising=False)
    song = tmp_path / "song.wav"
    y = np.zeros(22050 * 8, np.float32)
    y[(np.arange(16) * 0.5 * 22050).astype(int)] = 1.0
    save_audio(song, y, 22050)
    for argv, stages in (
            (["beats", str(song), "--plot", str(tmp_path / "b.png"), "--click",
              str(tmp_path / "c.wav")], ["plotting", "writing the click track"]),
            (["structure", str(song), "--plot", str(tmp_path / "s.png")], ["plotting"])):
        term = _Terminal()
        monkeypatch.setattr("sys.stderr", term)
        assert main(argv) == 0
        for stage in stages:
            assert f"{stage}: " in term.getvalue()
    capsys.readouterr()


def test_dance_plan_shows_its_stages(tmp_path, monkeypatch, capsys):
    # `dance --plan` of a 30-minute song played for 13 s with nothing on screen
    from dancegraph.examples import example_graph

    monkeypatch.delenv("DANCEGRAPH_NO_PROGRESS", raising=False)
    lib = example_graph().save(tmp_path / "example.graph")
    song = tmp_path / "song.wav"
    y = np.zeros(22050 * 8, np.float32)
    y[(np.arange(16) * 0.5 * 22050).astype(int)] = 1.0
    save_audio(song, y, 22050)
    assert main(["dance", str(song), "--library", str(lib), "-o", str(tmp_path / "a")]) == 0
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    assert main(["dance", "--plan", str(tmp_path / "a" / "plan.json"), "--library", str(lib),
                 "-o", str(tmp_path / "b")]) == 0
    assert "playing the plan: " in term.getvalue()
    capsys.readouterr()
