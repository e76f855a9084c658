"""The dance video: ffmpeg output, frame content, beat pulse, camera, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, MOCAP, require_path, require_tool

from dancegraph.audio.io import save_audio
from dancegraph.errors import InputError, OutputExistsError, ToolMissingError
from dancegraph.motion import quat
from dancegraph.motion.skeleton import Motion, Skeleton
from dancegraph.render import video
from dancegraph.render.raster import Scene, bone_styles
from dancegraph.render.video import find_ffmpeg, render, render_frames

SIZE = (320, 240)


# ----------------------------------------------------------------------------- fixtures
def stick_skeleton() -> Skeleton:
    """A 1.75 m stick figure: hips, spine, head, two arms, two legs."""
    joints = [  # name, parent, offset (m)
        ("hips", -1, (0, 0, 0)),
        ("spine", 0, (0, 0.25, 0)),
        ("neck", 1, (0, 0.3, 0)),
        ("head", 2, (0, 0.1, 0)),
        ("head_end", 3, (0, 0.2, 0)),
        ("l_shoulder", 2, (0.18, 0, 0)),
        ("l_elbow", 5, (0.28, 0, 0)),
        ("l_hand", 6, (0.26, 0, 0)),
        ("l_hand_end", 7, (0.08, 0, 0)),
        ("r_shoulder", 2, (-0.18, 0, 0)),
        ("r_elbow", 9, (-0.28, 0, 0)),
        ("r_hand", 10, (-0.26, 0, 0)),
        ("r_hand_end", 11, (-0.08, 0, 0)),
        ("l_hip", 0, (0.1, 0, 0)),
        ("l_knee", 13, (0, -0.45, 0)),
        ("l_ankle", 14, (0, -0.43, 0)),
        ("l_toe", 15, (0, -0.05, 0.14)),
        ("r_hip", 0, (-0.1, 0, 0)),
        ("r_knee", 17, (0, -0.45, 0)),
        ("r_ankle", 18, (0, -0.43, 0)),
        ("r_toe", 19, (0, -0.05, 0.14)),
    ]
    rot = ("Zrotation", "Xrotation", "Yrotation")
    names = [j[0] for j in joints]
    parents = [j[1] for j in joints]
    has_child = set(parents)
    channels = []
    for k in range(len(names)):
        if k == 0:
            channels.append(("Xposition", "Yposition", "Zposition", *rot))
        elif k in has_child:
            channels.append(rot)
        else:
            channels.append(())
    return Skeleton(names, np.array(parents), np.array([j[2] for j in joints], float),
                    channels)


def swinging_motion(seconds: float = 2.0, fps: float = 60.0, walk: float = 0.0) -> Motion:
    """Arms and legs swinging at 1 Hz; optionally walking ``walk`` m/s along +x."""
    sk = stick_skeleton()
    n = int(round(seconds * fps))
    t = np.arange(n) / fps
    rot = quat.identity((n, sk.n_joints))
    swing = 0.8 * np.sin(2 * np.pi * t)
    x_axis, z_axis = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    rot[:, sk.index("l_hip")] = quat.from_axis_angle(x_axis, swing)
    rot[:, sk.index("r_hip")] = quat.from_axis_angle(x_axis, -swing)
    rot[:, sk.index("l_knee")] = quat.from_axis_angle(x_axis, 0.5 + 0.5 * swing)
    rot[:, sk.index("l_shoulder")] = quat.from_axis_angle(z_axis, -1.2 + swing)
    rot[:, sk.index("r_shoulder")] = quat.from_axis_angle(z_axis, 1.2 + swing)
    rot[:, sk.index("r_elbow")] = quat.from_axis_angle(z_axis, 0.6 * np.abs(swing))
    root = np.zeros((n, 3))
    root[:, 1] = 0.93 + 0.03 * np.cos(4 * np.pi * t)
    root[:, 0] = walk * t
    return Motion(sk, fps, root, rot, name="stick")


@pytest.fixture(scope="module")
def song(tmp_path_factory) -> Path:
    """2.5 s of clicks at 120 bpm (first at 0.5 s) over a quiet tone."""
    sr = 22050
    t = np.arange(int(2.5 * sr)) / sr
    y = 0.05 * np.sin(2 * np.pi * 220 * t)
    for b in np.arange(0.5, 2.5, 0.5):
        k = int(b * sr)
        m = min(len(y) - k, int(0.03 * sr))
        y[k:k + m] += 0.8 * np.exp(-np.arange(m) / (0.005 * sr)) * np.sin(
            2 * np.pi * 1000 * np.arange(m) / sr)
    path = tmp_path_factory.mktemp("song") / "clicks.wav"
    save_audio(path, y, sr)
    return path


def ffprobe(path: Path) -> dict:
    exe = require_tool("ffprobe")
    out = subprocess.run(
        [exe, "-v", "error", "-count_frames", "-show_streams", "-show_format",
         "-of", "json", str(path)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def decode(path: Path, size: tuple[int, int]) -> np.ndarray:
    """All frames of a video as ``[N, H, W, 3]`` uint8."""
    exe = require_tool("ffmpeg")
    raw = subprocess.run([exe, "-v", "error", "-i", str(path), "-f", "rawvideo",
                          "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    w, h = size
    return np.frombuffer(raw, np.uint8).reshape(-1, h, w, 3)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory, song) -> dict:
    """One video of the swinging figure (60 fps motion -> 30 fps video), beats given."""
    require_tool("ffmpeg")
    out = tmp_path_factory.mktemp("video") / "dance.mp4"
    motion = swinging_motion(seconds=2.0, fps=60.0)
    beats = np.array([0.5, 1.0, 1.5])
    calls: list[tuple[float, str]] = []
    path = render(motion, song, out, beats=beats, size=SIZE, fps=30,
                  on_progress=lambda f, m: calls.append((f, m)))
    return {"path": path, "motion": motion, "beats": beats, "calls": calls,
            "frames": decode(path, SIZE)}


# ------------------------------------------------------------------------------ video
def test_video_has_size_frames_duration_and_audio(rendered):
    info = ffprobe(rendered["path"])
    v = [s for s in info["streams"] if s["codec_type"] == "video"]
    a = [s for s in info["streams"] if s["codec_type"] == "audio"]
    assert len(v) == 1 and len(a) == 1
    assert (v[0]["width"], v[0]["height"]) == SIZE
    assert v[0]["codec_name"] == "h264" and v[0]["pix_fmt"] == "yuv420p"
    assert int(v[0]["nb_read_frames"]) == 60  # 2 s at 30 fps, from a 60 fps motion
    assert a[0]["codec_name"] == "aac"
    assert float(info["format"]["duration"]) == pytest.approx(2.0, abs=0.1)
    # The song is 2.5 s long: it is cut to the dance.
    assert float(a[0]["duration"]) == pytest.approx(2.0, abs=0.1)
    assert len(rendered["frames"]) == 60


def test_audio_shorter_than_dance_is_padded(tmp_path, song):
    require_tool("ffmpeg")
    motion = swinging_motion(seconds=3.0, fps=30.0)  # the song lasts 2.5 s
    out = render(motion, song, tmp_path / "long.mp4", beats=[], size=(128, 96))
    info = ffprobe(out)
    a = [s for s in info["streams"] if s["codec_type"] == "audio"][0]
    v = [s for s in info["streams"] if s["codec_type"] == "video"][0]
    assert int(v["nb_read_frames"]) == 90
    assert float(a["duration"]) == pytest.approx(3.0, abs=0.1)


def test_frames_are_not_blank_and_the_figure_moves(rendered):
    frames = rendered["frames"].astype(np.float32)
    for k in (0, 30, 59):
        assert frames[k].std() > 10.0  # a picture, not a flat colour
    # The figure swings at 1 Hz: frames half a period apart differ a lot,
    # frames a full period apart (t = 0.25 s and 1.25 s) are nearly the same pose.
    diff_half = np.abs(frames[7] - frames[22]).mean()
    diff_full = np.abs(frames[7] - frames[37]).mean()
    assert diff_half > 0.8
    assert diff_half > 1.5 * diff_full


def test_figure_is_drawn_in_its_colours(rendered):
    frame = rendered["frames"][10].astype(int)
    r, g, b = frame[..., 0], frame[..., 1], frame[..., 2]
    shirt = (r > 140) & (g < 110) & (b < 110)
    trousers = (b > 90) & (b > r + 40)
    assert shirt.sum() > 150 and trousers.sum() > 150
    # The figure stands in the middle of the picture.
    ys, xs = np.nonzero(shirt)
    assert SIZE[0] * 0.3 < xs.mean() < SIZE[0] * 0.7
    assert SIZE[1] * 0.15 < ys.mean() < SIZE[1] * 0.7


def test_beat_indicator_pulses_on_every_beat(rendered):
    frames = rendered["frames"].astype(np.float32)
    scene = Scene(video.resample(rendered["motion"], 30), SIZE, rendered["beats"])
    cx, cy = scene.indicator_centre
    r = int(scene.indicator_radius)
    patch = frames[:, int(cy) - r:int(cy) + r, int(cx) - r:int(cx) + r].mean(axis=(1, 2, 3))
    for beat in rendered["beats"]:
        on = int(round(beat * 30))
        before = on - 3  # 0.1 s before the beat, 0.4 s after the previous one
        assert patch[on] > patch[before] + 40, (beat, patch[on], patch[before])
    assert patch[5] < patch[15] - 40  # nothing before the first beat


def test_progress_reported(rendered):
    fractions = [f for f, _ in rendered["calls"]]
    assert fractions[-1] == 1.0
    assert np.all(np.diff(fractions) >= 0)
    assert len(fractions) >= 10


def test_refuses_to_overwrite(rendered, song, tmp_path):
    out = tmp_path / "exists.mp4"
    out.write_bytes(b"keep me")
    with pytest.raises(OutputExistsError):
        render(rendered["motion"][:30], song, out, beats=[], size=(128, 96), force=False)
    assert out.read_bytes() == b"keep me"
    render(rendered["motion"][:30], song, out, beats=[], size=(128, 96), force=True)
    assert out.read_bytes()[4:8] == b"ftyp"
    assert not list(tmp_path.glob(".*part*"))  # no temporary left behind


def test_tracked_beats_when_none_given(song, tmp_path):
    require_tool("ffmpeg")
    motion = swinging_motion(seconds=2.5, fps=30)
    out = render(motion, song, tmp_path / "tracked.mp4", size=(160, 120))
    frames = decode(out, (160, 120)).astype(np.float32)
    scene = Scene(motion, (160, 120), [])
    cx, cy = scene.indicator_centre
    r = max(2, int(scene.indicator_radius) - 1)
    patch = frames[:, int(cy) - r:int(cy) + r, int(cx) - r:int(cx) + r].mean(axis=(1, 2, 3))
    # The clicks at 1.0, 1.5 and 2.0 s are tracked: the indicator lights up near each
    # of them (within 70 ms) and has faded in between.
    for beat in (1.0, 1.5, 2.0):
        k = int(round(beat * 30))
        assert patch[k - 2:k + 3].max() > patch[k - 5] + 30, (beat, patch[k - 5:k + 3])


def test_silent_video_without_audio(tmp_path):
    require_tool("ffmpeg")
    out = render(swinging_motion(1.0, 30), None, tmp_path / "silent.mp4", size=(128, 96))
    streams = ffprobe(out)["streams"]
    assert [s["codec_type"] for s in streams] == ["video"]


def test_real_cmu_clip(tmp_path, song):
    require_tool("ffmpeg")
    amc = require_path(CMU / "05_02.amc")
    from dancegraph.motion.io import load_motion

    motion = load_motion(amc)[:240]  # 2 s at 120 fps
    out = render(motion, song, tmp_path / "cmu.mp4", beats=[0.5, 1.0, 1.5], size=(256, 192),
                 fps=25)
    info = ffprobe(out)
    v = [s for s in info["streams"] if s["codec_type"] == "video"][0]
    assert int(v["nb_read_frames"]) == 50
    frames = decode(out, (256, 192)).astype(np.float32)
    assert np.abs(frames[5] - frames[45]).mean() > 0.5


# ------------------------------------------------------------------------------ errors
def test_missing_ffmpeg_raises_tool_missing(monkeypatch, tmp_path, song):
    monkeypatch.delenv("DANCEGRAPH_FFMPEG", raising=False)
    monkeypatch.setattr(video.shutil, "which", lambda name: None)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails
    with pytest.raises(ToolMissingError, match="ffmpeg"):
        find_ffmpeg()
    out = tmp_path / "x.mp4"
    with pytest.raises(ToolMissingError):
        render(swinging_motion(0.5), song, out, beats=[], size=(128, 96))
    assert not out.exists()


def test_ffmpeg_from_the_imageio_ffmpeg_wheel(monkeypatch, tmp_path, song):
    import types

    system = require_tool("ffmpeg")
    monkeypatch.delenv("DANCEGRAPH_FFMPEG", raising=False)
    monkeypatch.setattr(video.shutil, "which", lambda name: None)
    fake = types.ModuleType("imageio_ffmpeg")
    fake.get_ffmpeg_exe = lambda: system  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", fake)
    assert find_ffmpeg() == system
    out = render(swinging_motion(0.5), song, tmp_path / "wheel.mp4", beats=[], size=(128, 96))
    assert out.stat().st_size > 1000


def test_ffmpeg_from_env_variable(monkeypatch, tmp_path):
    monkeypatch.setenv("DANCEGRAPH_FFMPEG", str(tmp_path / "nope"))
    with pytest.raises(ToolMissingError, match="DANCEGRAPH_FFMPEG"):
        find_ffmpeg()


def test_bad_arguments(tmp_path, song):
    require_tool("ffmpeg")
    m = swinging_motion(0.5)
    with pytest.raises(InputError, match="even"):
        render(m, song, tmp_path / "a.mp4", beats=[], size=(321, 240))
    with pytest.raises(InputError, match="fps"):
        render(m, song, tmp_path / "a.mp4", beats=[], size=(128, 96), fps=0)
    with pytest.raises(InputError, match="not found"):
        render(m, tmp_path / "missing.wav", tmp_path / "a.mp4", beats=[], size=(128, 96))
    junk = tmp_path / "junk.wav"
    junk.write_text("this is not audio\n")
    with pytest.raises(InputError, match="junk.wav"):
        render(m, junk, tmp_path / "a.mp4", beats=[], size=(128, 96))
    assert not (tmp_path / "a.mp4").exists()


# --------------------------------------------------------------------------- rasteriser
def test_camera_follows_the_root():
    motion = swinging_motion(seconds=6.0, fps=30, walk=1.0)  # walks 6 m along +x
    shirt_x = []
    for k, frame in enumerate(render_frames(motion, beats=[], size=SIZE, fps=30)):
        if k % 30 == 0:
            f = frame.astype(int)
            shirt = (f[..., 0] > 140) & (f[..., 1] < 110) & (f[..., 2] < 110)
            assert shirt.sum() > 100, k
            shirt_x.append(np.nonzero(shirt)[1].mean())
    # The figure has moved 6 m but stays within the middle of the picture.
    assert np.all(np.abs(np.array(shirt_x) - SIZE[0] / 2) < SIZE[0] * 0.25)


def test_camera_projection_and_floor_rows():
    from dancegraph.render.camera import Camera

    w, h = 320, 240
    pos = np.zeros((3, 2, 3))
    pos[:, 0, 0] = [0.0, 1.0, 2.0]                    # the root walks along x
    pos[:, 1] = pos[:, 0] + [0.0, 1.0, 0.0]           # a joint 1 m above it
    cam = Camera.following(pos, 30.0, (w, h), 1.75)
    assert cam.path.shape == (3, 3) and (cam.cx, cam.cy) == ((w - 1) / 2, (h - 1) / 2)
    assert np.all(cam.path[:, 1] > 1.75) and np.all(cam.path[:, 2] > 3.0)  # above, behind
    u, v, z = cam.project(pos)
    assert u.dtype == np.float32 and u.shape == (3, 2)
    # the smoothed camera stays near the middle of the walk: the root is left of the
    # centre column, then on it, then right of it; the joint above it is higher on screen
    np.testing.assert_allclose(cam.path[:, 0], 1.0, atol=0.05)
    assert u[0, 0] < cam.cx - 10 and u[1, 0] == pytest.approx(cam.cx) and u[2, 0] > cam.cx + 10
    assert np.all(v[:, 1] < v[:, 0]) and np.all(z > 0)
    # a floor point projected to row v is seen by that row at the distance row_dist says
    rows = np.array([h - 1.0, cam.horizon + 20.0])
    d = cam.row_dist(rows, float(cam.path[0, 1]))
    assert d[0] < d[1]                                # lower rows see nearer floor
    floor = np.array([[[cam.path[0, 0], 0.0, cam.path[0, 2] - d[0]]]]).repeat(3, axis=0)
    assert cam.project(floor)[1][0, 0] == pytest.approx(rows[0], abs=1e-3)
    assert np.isinf(cam.ray_t(np.array([cam.horizon - 1.0]))).all()  # the sky


def test_floor_grid_moves_with_the_camera():
    motion = swinging_motion(seconds=4.0, fps=30, walk=1.0)
    frames = [f.copy() for f in render_frames(motion, beats=[], size=SIZE, fps=30)]
    # Bottom band (floor only): the grid scrolls as the camera travels.
    band = slice(int(SIZE[1] * 0.92), int(SIZE[1] * 0.96))
    a = frames[60][band].astype(float)
    b = frames[75][band].astype(float)
    assert a.std() > 3  # lines are visible
    assert np.abs(a - b).mean() > 1.0


def test_bone_styles_on_cmu_skeleton():
    amc = require_path(CMU / "05_02.amc")
    from dancegraph.motion.io import load_motion

    sk = load_motion(amc)[:1].skeleton
    styles = bone_styles(sk)
    by_child = {sk.names[s.child]: s for s in styles}
    assert "head_end" in by_child and by_child["head_end"].shrink > 0
    assert by_child["ltibia"].radius > by_child["lradius"].radius  # legs thicker than arms
    assert by_child["thorax"].radius > by_child["ltibia"].radius  # torso thickest
    assert all(s.radius > 0 for s in styles)
    # The five finger bones of each hand become one capsule.
    assert "lfingers" not in by_child and "lthumb" not in by_child
    assert len(styles) < sk.n_joints - 1


def test_bone_styles_stick_figure_classification():
    sk = stick_skeleton()
    styles = {sk.names[s.child]: s for s in bone_styles(sk)}
    assert styles["l_knee"].radius > styles["l_elbow"].radius
    assert styles["neck"].radius > styles["l_knee"].radius
    assert styles["head_end"].shrink > 0 and styles["head_end"].radius > styles["neck"].radius / 2
    assert set(styles) >= {"l_knee", "r_knee", "l_ankle", "l_elbow", "r_hand", "neck"}


def test_downbeats_flash_in_their_own_colour():
    motion = swinging_motion(seconds=2.0, fps=30)
    beats = np.array([0.5, 1.0, 1.5])
    scene = Scene(motion, SIZE, beats, downbeats=np.array([1.0]))
    cx, cy = (int(c) for c in scene.indicator_centre)
    r = int(scene.indicator_radius) // 2

    def centre_rgb(k: int) -> np.ndarray:
        return scene.frame(k)[cy - r:cy + r, cx - r:cx + r].reshape(-1, 3).mean(axis=0)

    beat, down, off = centre_rgb(15), centre_rgb(30), centre_rgb(27)
    assert beat.sum() > off.sum() + 150 and down.sum() > off.sum() + 150
    # Downbeat: pinker (more red than green); ordinary beat: yellow.
    assert down[0] - down[1] > 80 and abs(beat[0] - beat[1]) < 60


def test_motion_far_above_the_floor_is_put_on_it():
    motion = swinging_motion(seconds=1.0, fps=30)
    lifted = motion.with_arrays(root_positions=motion.root_positions + [0.0, 5.0, 0.0])
    scene = Scene(lifted, SIZE, [])
    assert scene.floor_shift == pytest.approx(5.0, abs=0.1)
    frame = scene.frame(10).astype(int)
    shirt = (frame[..., 0] > 140) & (frame[..., 1] < 110) & (frame[..., 2] < 110)
    assert shirt.sum() > 150
    assert Scene(motion, SIZE, []).floor_shift == 0.0


def test_bone_styles_on_daz_bvh_skeleton():
    bvh = require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh")
    from dancegraph.motion.io import load_motion

    sk = load_motion(bvh, fps=60)[:1].skeleton
    styles = bone_styles(sk)
    pairs = {(sk.names[s.parent], sk.names[s.child]): s for s in styles}
    heads = [s for s in styles if s.shrink > 0]
    assert len(heads) == 1 and sk.names[heads[0].parent] == "head"  # eyes folded in
    assert not any("Eye" in sk.names[s.parent] for s in styles)
    assert pairs[("chest", "neck")].radius > pairs[("lThigh", "lShin")].radius  # torso
    assert pairs[("neck", "head")].radius < pairs[("chest", "neck")].radius / 2


def test_unsorted_beats_keep_their_strength():
    motion = swinging_motion(seconds=2.0, fps=30)
    scene = Scene(motion, SIZE, [1.5, 0.5, float("nan"), 1.0], strength=[0.0, 1.0, 1.0, 0.5])
    assert scene.beats.tolist() == [0.5, 1.0, 1.5]
    assert scene.strength.tolist() == [1.0, 0.5, 0.0]
    # Weaker beats pulse less, but every beat pulses.
    p = scene.pulse
    assert p[15] > p[30] > p[45] > p[44]


def test_a_beat_between_frames_lights_the_nearest_frame():
    motion = swinging_motion(seconds=2.0, fps=30)
    # 0.51 s and 1.21 s lie 0.3 frame after frames 15 and 36: those, the nearest, light up.
    scene = Scene(motion, SIZE, np.array([0.51, 1.21]))
    p = scene.pulse
    assert p[15] == pytest.approx(1.0) and p[14] < 0.01
    assert p[36] == pytest.approx(1.0) and p[35] < p[16]
    assert p[16] < p[15]
