"""`dancegraph render`: BVH + song (+ report) -> MP4."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from conftest import require_tool
from test_render import SIZE, decode, ffprobe, swinging_motion

from dancegraph.audio.io import save_audio
from dancegraph.cli import main
from dancegraph.cli.render import report_beats
from dancegraph.errors import InputError
from dancegraph.motion.bvh import save_bvh
from dancegraph.render.raster import Scene


@pytest.fixture()
def inputs(tmp_path):
    motion = swinging_motion(seconds=2.0, fps=60.0)
    bvh = tmp_path / "dance.bvh"
    save_bvh(motion, bvh)
    sr = 16000
    t = np.arange(2 * sr) / sr
    song = tmp_path / "song.wav"
    save_audio(song, 0.2 * np.sin(2 * np.pi * 330 * t), sr)
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"beats": [0.5, 1.0, 1.5], "seed": 0}))
    return {"bvh": bvh, "song": song, "report": report, "motion": motion, "dir": tmp_path}


def test_render_command(inputs, capsys):
    require_tool("ffmpeg")
    out = inputs["dir"] / "dance.mp4"
    w, h = SIZE
    code = main(["render", str(inputs["bvh"]), "--music", str(inputs["song"]), "-o", str(out),
                 "--report", str(inputs["report"]), "--size", f"{w}x{h}", "--fps", "25"])
    assert code == 0
    assert capsys.readouterr().out.strip() == str(out)
    info = ffprobe(out)
    v = [s for s in info["streams"] if s["codec_type"] == "video"][0]
    assert (v["width"], v["height"]) == SIZE
    assert int(v["nb_read_frames"]) == 50
    assert any(s["codec_type"] == "audio" for s in info["streams"])
    # The report's beats drive the indicator: lit at 1.0 s, dark 0.1 s before.
    frames = decode(out, SIZE).astype(np.float32)
    scene = Scene(inputs["motion"], SIZE, [])
    cx, cy = (int(c) for c in scene.indicator_centre)
    r = int(scene.indicator_radius)
    patch = frames[:, cy - r:cy + r, cx - r:cx + r].mean(axis=(1, 2, 3))
    assert patch[25] > patch[22] + 40


def test_render_command_refuses_overwrite(inputs, capsys):
    require_tool("ffmpeg")
    out = inputs["dir"] / "dance.mp4"
    out.write_bytes(b"old")
    args = ["render", str(inputs["bvh"]), "--music", str(inputs["song"]), "-o", str(out),
            "--report", str(inputs["report"]), "--size", "128x96"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and len(err.strip().splitlines()) == 1
    assert out.read_bytes() == b"old"
    assert main([*args, "--force"]) == 0
    assert out.stat().st_size > 1000


def test_render_command_bad_inputs(inputs, capsys):
    require_tool("ffmpeg")
    out = inputs["dir"] / "x.mp4"
    base = ["render", str(inputs["bvh"]), "--music", str(inputs["song"]), "-o", str(out)]
    assert main([*base, "--size", "big"]) == 2
    assert main([*base, "--size", "127x96"]) == 2     # odd: H.264 needs even sizes
    assert main([*base, "--fps", "nan"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "--size" in err[1] and "--fps" in err[2], err
    bad = inputs["dir"] / "bad.json"
    bad.write_text("{not json")
    assert main([*base, "--report", str(bad)]) == 2
    assert "bad.json" in capsys.readouterr().err
    missing = inputs["dir"] / "missing.bvh"
    assert main(["render", str(missing), "--music", str(inputs["song"]), "-o", str(out)]) == 2
    assert not out.exists()
    capsys.readouterr()
    empty = save_bvh(inputs["motion"][:0], inputs["dir"] / "empty.bvh")   # Frames: 0
    assert main(["render", str(empty), "--music", str(inputs["song"]), "-o", str(out)]) == 2
    err = capsys.readouterr().err     # it said "the motion has no frames", naming no file
    assert f"{empty}: the motion has no frames" in err and err.count("\n") == 1
    assert not out.exists()


def test_render_command_refuses_other_extensions_and_its_inputs(inputs, capsys):
    # -o out.gif wrote an MP4 named out.gif; -o SONG --force replaced the song by the video.
    require_tool("ffmpeg")
    song_bytes = inputs["song"].read_bytes()
    base = ["render", str(inputs["bvh"]), "--music", str(inputs["song"])]
    gif = inputs["dir"] / "out.gif"
    assert main([*base, "-o", str(gif)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dancegraph: error: {gif}: unsupported video extension '.gif'")
    assert main([*base, "-o", str(inputs["song"]), "--force"]) == 2
    assert "-o would overwrite the input --music" in capsys.readouterr().err
    assert main([*base, "-o", str(inputs["bvh"]), "--force"]) == 2
    assert "-o would overwrite the input MOTION" in capsys.readouterr().err
    assert inputs["song"].read_bytes() == song_bytes and not gif.exists()
    mkv = inputs["dir"] / "out.mkv"
    assert main([*base, "-o", str(mkv), "--size", "128x96"]) == 0
    assert ffprobe(mkv)["format"]["format_name"].startswith("matroska")


def test_report_beats_formats(tmp_path):
    p = tmp_path / "r.json"
    p.write_text(json.dumps({"beats": {"times": [1.0, 0.5], "downbeats": [0.5]}}))
    got = report_beats(p)
    assert got["times"].tolist() == [0.5, 1.0] and got["downbeats"].tolist() == [0.5]
    p.write_text(json.dumps({"beats": [0.25, 0.75], "downbeats": [0.25]}))
    assert report_beats(p)["downbeats"].tolist() == [0.25]
    p.write_text(json.dumps({"bpm": 120}))
    with pytest.raises(InputError, match='no "beats"'):
        report_beats(p)
    p.write_text(json.dumps({"beats": ["a", "b"]}))
    with pytest.raises(InputError, match="list of times"):
        report_beats(p)


def test_render_command_tracks_beats_without_report(inputs):
    require_tool("ffmpeg")
    out = inputs["dir"] / "tracked.mp4"
    code = main(["render", str(inputs["bvh"]), "--music", str(inputs["song"]), "-o", str(out),
                 "--size", "128x96"])
    assert code == 0
    probe = subprocess.run([require_tool("ffprobe"), "-v", "error", "-show_entries",
                            "stream=codec_type", "-of", "csv=p=0", str(out)],
                           capture_output=True, text=True, check=True).stdout.split()
    assert sorted(probe) == ["audio", "video"]


def test_render_command_motion_fps_override(inputs):
    require_tool("ffmpeg")
    out = inputs["dir"] / "half.mp4"
    # The BVH holds 2 s at 60 fps; read as 30 fps it lasts 4 s.
    code = main(["render", str(inputs["bvh"]), "--music", str(inputs["song"]), "-o", str(out),
                 "--report", str(inputs["report"]), "--size", "128x96", "--motion-fps", "30"])
    assert code == 0
    v = [s for s in ffprobe(out)["streams"] if s["codec_type"] == "video"][0]
    assert int(v["nb_read_frames"]) == 120
