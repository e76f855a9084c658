"""The dance as a video: software-rasterised frames piped into ffmpeg, music muxed in.

Frames come from :class:`dancegraph.render.raster.Scene` (numpy rasteriser: shaded
capsule figure, floor grid, soft shadow, following camera, beat indicator) and are
written as raw RGB over a pipe to an ``ffmpeg`` subprocess that encodes H.264
(yuv420p) and muxes the song as AAC. Rendering (this process) and encoding (ffmpeg)
run on different cores at the same time.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .._util import atomic_path, check_writable, progress
from ..audio.beats import detect_beats
from ..audio.io import load_audio
from ..errors import DanceGraphError, InputError, ToolMissingError
from ..motion.kinematics import resample
from ..motion.skeleton import Motion
from .raster import Scene

__all__ = ["render", "find_ffmpeg", "render_frames", "ffmpeg_command", "check_video_path",
           "VIDEO_EXTENSIONS"]

_FORMATS = {".mp4": "mp4", ".m4v": "mp4", ".mov": "mov", ".mkv": "matroska"}
VIDEO_EXTENSIONS = tuple(_FORMATS)
"""The video files :func:`render` writes (another extension is refused)."""


def find_ffmpeg() -> str:
    """Path of an ffmpeg executable.

    Looks, in order, at ``$DANCEGRAPH_FFMPEG``, ``ffmpeg`` on the ``PATH``, and the
    binary shipped with the ``imageio-ffmpeg`` wheel (``pip install dancegraph[video]``).

    Raises
    ------
    ToolMissingError
        If none is available.

    Examples
    --------
    >>> Path(find_ffmpeg()).is_file()       # e.g. /usr/bin/ffmpeg
    True
    """
    env = os.environ.get("DANCEGRAPH_FFMPEG")
    if env:
        if Path(env).is_file() and os.access(env, os.X_OK):
            return env
        raise ToolMissingError(f"DANCEGRAPH_FFMPEG={env} is not an executable file",
                               remedy="install_ffmpeg")
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg  # type: ignore[import-not-found]

        exe = imageio_ffmpeg.get_ffmpeg_exe()
        if exe and Path(exe).is_file():
            return str(exe)
    except Exception:  # noqa: BLE001 - any failure of the optional wheel means "not there"
        pass
    raise ToolMissingError(
        "ffmpeg not found: install it (Debian/Ubuntu: apt-get install ffmpeg; macOS: brew "
        "install ffmpeg) or install the optional wheel with pip install 'dancegraph[video]'",
        remedy="install_ffmpeg",
    )


def _beat_arrays(beats: Any) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(times, downbeats, strength) from a Beats object, an array of times, or a dict."""
    if isinstance(beats, dict):
        times = np.asarray(beats.get("times", beats.get("beats", [])), np.float64)
        down = beats.get("downbeats")
        return times, None if down is None else np.asarray(down, np.float64), None
    if hasattr(beats, "times"):
        times = np.asarray(beats.times, np.float64)
        down = getattr(beats, "downbeats", None)
        strength = getattr(beats, "strength", None)
        return (times, None if down is None else np.asarray(down, np.float64),
                None if strength is None else np.asarray(strength, np.float64))
    return np.asarray(beats, np.float64).ravel(), None, None


def _track_beats(audio_path: Path) -> Any:
    samples, sr = load_audio(audio_path)
    return detect_beats(samples, sr)


def ffmpeg_command(ffmpeg: str, out: Path, size: tuple[int, int], fps: float,
                   audio_path: Path | None, duration: float) -> list[str]:
    """The ffmpeg command line: raw RGB frames on stdin, H.264 + AAC out."""
    w, h = size
    fmt = _FORMATS.get(out.suffix.lower(), "mp4")
    cmd = [ffmpeg, "-hide_banner", "-nostdin", "-loglevel", "error", "-y",
           "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
           "-framerate", f"{fps:g}", "-i", "pipe:0"]
    if audio_path is not None:
        cmd += ["-i", str(audio_path)]
    cmd += ["-map", "0:v:0"]
    if audio_path is not None:
        cmd += ["-map", "1:a:0", "-c:a", "aac", "-aac_coder", "fast", "-b:a", "160k",
                "-af", "apad"]
    cmd += ["-c:v", "libx264", "-preset", "ultrafast", "-tune", "animation", "-crf", "21",
            "-pix_fmt", "yuv420p", "-threads", "2", "-t", f"{duration:.6f}"]
    if fmt in ("mp4", "mov"):
        cmd += ["-movflags", "+faststart"]
    cmd += ["-f", fmt, str(out)]
    return cmd


def render_frames(motion: Motion, *, beats: Any = (), size: tuple[int, int] = (1280, 720),
                  fps: float = 30, sections: Any = None) -> Iterator[np.ndarray]:
    """Yield the video frames (``[H, W, 3]`` uint8 arrays, reused) without encoding.

    Useful for previews and tests; :func:`render` uses the same scene. The array
    yielded is overwritten by the next frame: copy it to keep it.
    """
    motion = resample(motion, fps)
    times, down, strength = _beat_arrays(beats)
    scene = Scene(motion, size, times, downbeats=down, strength=strength, sections=sections)
    buf = np.empty((scene.height, scene.width, 3), np.uint8)
    for i in range(scene.n_frames):
        yield scene.frame(i, buf)


def _set_pipe_size(pipe: Any, nbytes: int) -> None:
    with contextlib.suppress(Exception):
        import fcntl

        fcntl.fcntl(pipe.fileno(), 1031, nbytes)  # F_SETPIPE_SZ (Linux)


def check_video_path(path: str | os.PathLike[str]) -> Path:
    """Refuse a video file name whose extension :func:`render` does not write (an
    ``out.gif`` or ``out.avi`` was an MP4 under that name)."""
    p = Path(path)
    if p.suffix.lower() not in VIDEO_EXTENSIONS:
        raise InputError(f"unsupported video extension {p.suffix.lower() or '(none)'!r} "
                         f"(use {', '.join(VIDEO_EXTENSIONS)})", path=p, remedy="output_path")
    return p


def render(motion: Motion, audio_path: str | os.PathLike[str] | None,
           out_path: str | os.PathLike[str], *, beats: Any = None,
           size: tuple[int, int] = (1280, 720), fps: float = 30, force: bool = False,
           on_progress: Callable[[float, str], None] | None = None,
           sections: Any = None) -> Path:
    """Render ``motion`` as an MP4 video with ``audio_path`` as its soundtrack.

    Parameters
    ----------
    motion : Motion
        The dance, at any frame rate (resampled to ``fps``). The video lasts
        ``motion.duration`` seconds; the music is cut or padded with silence to match.
    audio_path : path-like or None
        The song (any format ffmpeg reads), muxed in as AAC. ``None``: a silent video.
    out_path : path-like
        Destination (``.mp4``; ``.mov``/``.mkv`` also work). Written atomically.
    beats : Beats, array of seconds, dict or None
        Beat times for the beat indicator; ``None`` tracks them in the song with
        :func:`dancegraph.audio.beats.detect_beats` (none if there is no song).
    size : (int, int)
        Width and height in pixels (even numbers, at least 64 x 64).
    fps : float
        Video frame rate.
    force : bool
        Overwrite ``out_path`` if it exists (else :class:`OutputExistsError`).
    on_progress : callable, optional
        Called as ``on_progress(fraction, message)`` while frames are rendered.
    sections : sequence, optional
        The song's sections (``(start, end, label)`` or ``report.json``'s
        ``structure.sections``): the playing section's label is shown top left.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ToolMissingError
        No ffmpeg (see :func:`find_ffmpeg`).
    InputError
        Bad size/fps, an extension other than :data:`VIDEO_EXTENSIONS`, an empty
        motion, a missing or undecodable song.

    Examples
    --------
    >>> from dancegraph.audio.io import save_audio
    >>> from dancegraph.examples import example_beats, example_motion, example_song
    >>> song = save_audio("song.wav", *example_song())
    >>> out = render(example_motion()[:60], song, "dance.mp4", beats=example_beats(),
    ...              size=(128, 96))
    >>> out.name, out.stat().st_size > 1000
    ('dance.mp4', True)
    """
    out = Path(out_path)
    check_video_path(out)
    check_writable(out, force)
    try:
        w, h = (int(size[0]), int(size[1]))
    except (TypeError, ValueError, IndexError):
        raise InputError(f"size must be (width, height), got {size!r}") from None
    if w < 64 or h < 64 or w % 2 or h % 2 or w > 7680 or h > 4320:
        raise InputError(f"size must be even numbers from 64x64 to 7680x4320, got {w}x{h}")
    if not (np.isfinite(fps) and 1 <= fps <= 240):
        raise InputError(f"fps must be between 1 and 240, got {fps}")
    if motion.n_frames < 1:
        raise InputError("the motion has no frames")
    audio = None if audio_path is None else Path(audio_path)
    if audio is not None and not audio.is_file():
        raise InputError("audio file not found", path=audio, remedy="audio_file")
    ffmpeg = find_ffmpeg()

    def report(frac: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(float(frac), msg)

    if beats is None:
        if audio is not None:
            report(0.0, "tracking beats")
            beats = _track_beats(audio)
        else:
            beats = ()
    report(0.0, "preparing scene")
    motion = resample(motion, float(fps))
    times, down, strength = _beat_arrays(beats)
    scene = Scene(motion, (w, h), times, downbeats=down, strength=strength, sections=sections)
    n = scene.n_frames
    duration = n / float(fps)

    with atomic_path(out, force=force) as tmp, tempfile.TemporaryFile() as err:
        cmd = ffmpeg_command(ffmpeg, tmp, (w, h), float(fps), audio, duration)
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                    stderr=err)
        except OSError as exc:
            raise ToolMissingError(f"cannot run ffmpeg ({ffmpeg}): {exc}",
                                   remedy="install_ffmpeg") from exc
        assert proc.stdin is not None
        _set_pipe_size(proc.stdin, 1 << 20)
        buf = np.empty((h, w, 3), np.uint8)
        every = max(1, n // 100)
        broken = False
        try:
            # a caller's on_progress draws its own bar (the CLI's StageProgress)
            for i in progress(range(n), total=n, desc="render", unit="frame",
                              enable=False if on_progress is not None else None):
                scene.frame(i, buf)
                try:
                    proc.stdin.write(buf.data)
                except BrokenPipeError:
                    broken = True
                    break
                if (i + 1) % every == 0 or i + 1 == n:
                    report((i + 1) / n, f"frame {i + 1}/{n}")
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        finally:
            with contextlib.suppress(BrokenPipeError, OSError):
                proc.stdin.close()
        code = proc.wait()
        if code != 0 or broken:
            err.seek(0)
            message = err.read().decode("utf-8", "replace").strip().splitlines()
            tail = "; ".join(message[-3:]) or f"exit status {code}"
            if audio is not None and any(str(audio) in line for line in message):
                raise InputError(f"ffmpeg cannot use the audio: {tail}", path=audio,
                                 remedy="audio_file")
            raise DanceGraphError(f"ffmpeg failed writing {out}: {tail}")
    report(1.0, "done")
    return out
