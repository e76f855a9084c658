"""The local web app: pick or upload a song, edit its tempo, press Dance, watch in 3D.

A :class:`http.server.ThreadingHTTPServer` (standard library only) serves the page
(``static/``), the vendored three.js files (``static/vendor``, see
:mod:`dancegraph.web.assets`) and a small JSON API. Choreography runs through
:func:`dancegraph.pipeline.run_dance` in a bounded worker pool
(:class:`~dancegraph.web.jobs.JobManager`); the page polls a status endpoint.

API (all JSON unless noted)::

    GET  /api/config                    limits, versions, whether MP4 export works
    GET  /api/songs                     [{id, name, duration, sr, kind, edits}]
    POST /api/upload                    raw audio bytes as the body (X-Filename: display name)
    GET  /api/songs/<id>/audio          the song as 16-bit WAV (Range requests supported)
    GET  /api/songs/<id>/analysis       waveform peaks, beats, downbeats, bpm
    POST /api/songs/<id>/tempo          {"start": s, "end": s, "rate": r | "bpm": b} -> new song
    POST /api/dance                     {"song": id, "seed": n} -> job
    GET  /api/jobs/<id>                 {status, progress, message, files, report, error}
    GET  /api/jobs/<id>/files/<key>     a file the job wrote (dance.bvh, report, audio, mp4)
    POST /api/jobs/<id>/video           render the dance as MP4 -> job

Safety: uploads are capped in bytes (``max_upload_mb``) and seconds
(``max_duration``) and must decode (:func:`~dancegraph.audio.io.load_audio`);
they are stored under generated names in per-song / per-job temporary folders
(nothing the client sends is ever used as a path); finished jobs and old uploads
expire; the server binds 127.0.0.1 by default and rejects requests whose ``Host``
header is not the address it serves (DNS-rebinding guard).
"""

from __future__ import annotations

import json
import math
import os
import re
import secrets
import shutil
import tempfile
import threading
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DanceGraphError, InputError, ToolMissingError
from . import assets
from .jobs import JobManager, QueueFullError

__all__ = ["ServerConfig", "DanceApp", "make_server", "serve", "AssetsMissingError"]

STATIC = Path(__file__).resolve().parent / "static"
STATIC_FILES = ("index.html", "app.js", "style.css")
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8", ".json": "application/json",
    ".wav": "audio/wav", ".bvh": "text/plain; charset=utf-8", ".mp4": "video/mp4",
    ".txt": "text/plain; charset=utf-8", ".png": "image/png",
}
_ID = r"[A-Za-z0-9-]{1,40}"
_KEY = r"[A-Za-z0-9_]{1,40}"
#: magic bytes -> extension, so a decoder sees a file name of our choosing
_MAGIC = ((b"RIFF", ".wav"), (b"fLaC", ".flac"), (b"OggS", ".ogg"), (b"ID3", ".mp3"),
          (b"\xff\xfb", ".mp3"), (b"\xff\xf3", ".mp3"), (b"\xff\xf2", ".mp3"))


class AssetsMissingError(DanceGraphError):
    """The vendored three.js files are not installed."""


class HTTPError(Exception):
    """An error answered to the client with a status and a one-line message."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = int(status)
        self.message = message


@dataclass
class ServerConfig:
    """Settings of :func:`serve` (every limit is per request or per server).

    Parameters
    ----------
    host, port : str, int
        Where to listen (127.0.0.1 by default: this machine only). Port 0 picks one.
    library : Path, optional
        Motion library folder (else ``DANCEGRAPH_LIBRARY`` / the fetched copy).
    graph : MotionGraph or Path, optional
        A prebuilt motion graph (object or saved file); skips building one.
    songs_dir : Path, optional
        A folder of audio files offered as sample songs (besides the demo song).
    max_upload_mb : float
        Largest upload accepted, in MiB.
    max_duration : float
        Longest song accepted, in seconds (checked by decoding).
    workers : int
        Dance jobs running at once.
    max_pending : int
        Jobs waiting or running at once; more get HTTP 503.
    job_ttl : float
        Seconds a finished job or an uploaded song is kept.
    max_songs : int
        Uploaded or edited songs kept at most (the oldest go first).
    work_dir : Path, optional
        Where job and upload folders go (default: a new temporary folder, removed on exit).
    video : bool, optional
        Offer MP4 export (default: when ffmpeg is found).
    demo : bool
        Offer the synthesised demo song.
    dance_kwargs : dict
        Extra keyword arguments for :func:`~dancegraph.pipeline.run_dance`.
    """

    host: str = "127.0.0.1"
    port: int = 8000
    library: Path | None = None
    graph: Any = None
    songs_dir: Path | None = None
    max_upload_mb: float = 50.0
    max_duration: float = 600.0
    workers: int = 2
    max_pending: int = 32
    job_ttl: float = 3600.0
    max_songs: int = 100
    work_dir: Path | None = None
    video: bool | None = None
    demo: bool = True
    dance_kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass
class Song:
    """A song the page can pick. ``path`` is always a name the server chose."""

    id: str
    name: str
    kind: str                      # demo | library | upload | edit
    path: Path                     # the audio as served (16-bit WAV, or a library file)
    duration: float = 0.0
    sr: int = 0
    source: Path | None = None     # original audio when this is a tempo edit
    edits: tuple[str, ...] = ()    # tempo edits of ``source`` (parse_edit text, its seconds)
    timemap: Any = None            # source time <-> this song's time, for an edit
    created: float = field(default_factory=time.time)
    analysis: dict[str, Any] | None = None

    def info(self) -> dict[str, Any]:
        """JSON-ready description (no server paths)."""
        return {"id": self.id, "name": self.name, "kind": self.kind,
                "duration": round(self.duration, 3), "sr": self.sr, "edits": list(self.edits)}


def _safe_name(text: str, default: str = "song") -> str:
    """A display name: the last path part, printable, at most 80 characters."""
    text = urllib.parse.unquote(text or "").replace("\\", "/").rsplit("/", 1)[-1]
    text = re.sub(r"[^\w .()+-]", "_", text).strip(" .")[:80]
    return text or default


def _peaks(samples: np.ndarray, n: int = 1200) -> list[list[float]]:
    """Min and max of ``samples`` in ``n`` equal buckets (for drawing the waveform)."""
    if samples.size == 0:
        return []
    n = max(1, min(n, samples.size))
    edges = np.linspace(0, samples.size, n + 1).astype(np.int64)
    mins = np.minimum.reduceat(samples, edges[:-1])
    maxs = np.maximum.reduceat(samples, edges[:-1])
    return np.round(np.stack([mins, maxs], axis=1), 4).tolist()


class DanceApp:
    """The state behind the HTTP handler: songs, jobs, the motion graph.

    Parameters
    ----------
    config : ServerConfig
    dance_fn : callable, optional
        Replaces :func:`dancegraph.pipeline.run_dance` (same signature).
    """

    def __init__(self, config: ServerConfig, *, dance_fn: Callable[..., dict] | None = None):
        self.config = config
        self._own_work = config.work_dir is None
        self.work = Path(config.work_dir or tempfile.mkdtemp(prefix="dancegraph-web-"))
        self.work.mkdir(parents=True, exist_ok=True)
        (self.work / "songs").mkdir(exist_ok=True)
        self.jobs = JobManager(self.work / "jobs", workers=config.workers,
                               max_pending=config.max_pending, ttl=config.job_ttl)
        self._dance_fn = dance_fn
        self._songs: dict[str, Song] = {}
        self._lock = threading.Lock()
        self._graph_lock = threading.Lock()
        self._graph: Any = None
        self._last_housekeeping = time.monotonic()
        self._scan_songs_dir()

    # -- resources ----------------------------------------------------------------------
    def _scan_songs_dir(self) -> None:
        from ..audio.io import AUDIO_EXTENSIONS

        d = self.config.songs_dir
        if d is None:
            return
        d = Path(d)
        if not d.is_dir():
            raise InputError("songs folder not found", path=d)
        for p in sorted(d.rglob("*")):
            if p.is_file() and p.suffix.lower() in AUDIO_EXTENSIONS:
                sid = "lib-" + secrets.token_hex(6)
                self._songs[sid] = Song(id=sid, name=_safe_name(p.name), kind="library", path=p)

    def graph(self) -> Any:
        """The motion graph (loaded or built once, on first use)."""
        with self._graph_lock:
            if self._graph is None:
                g = self.config.graph
                if g is None or isinstance(g, (str, os.PathLike)):
                    from ..pipeline import load_graph  # a graph file, a folder, or the default

                    g = load_graph(g if g is not None else self.config.library)
                self._graph = g
            return self._graph

    def warm_up(self) -> threading.Thread:
        """Load or build the motion graph in the background, so the first dance is quick.

        A failure (no library, say) is not raised here: the first dance job reports it.
        """
        def run() -> None:
            try:
                self.graph()
            except Exception:  # noqa: BLE001 - reported by the job that needs the graph
                pass

        t = threading.Thread(target=run, name="dancegraph-graph", daemon=True)
        t.start()
        return t

    def video_available(self) -> bool:
        """Whether MP4 export can run (ffmpeg found, unless configured off)."""
        if self.config.video is not None:
            return bool(self.config.video)
        try:
            from ..render.video import find_ffmpeg

            find_ffmpeg()
        except (ImportError, ToolMissingError):
            return False
        return True

    def close(self) -> None:
        """Wait for running jobs; delete the work folder if this app created it."""
        self.jobs.shutdown(remove=self._own_work)
        if self._own_work:
            shutil.rmtree(self.work, ignore_errors=True)

    # -- songs --------------------------------------------------------------------------
    def _demo(self) -> Song:
        with self._lock:
            song = self._songs.get("demo")
        if song is not None:
            return song
        from ..audio.io import save_audio
        from ..pipeline import demo_song

        y, sr = demo_song()
        folder = self.work / "songs" / "demo"
        folder.mkdir(exist_ok=True)
        path = save_audio(folder / "audio.wav", y, sr, force=True)
        song = Song(id="demo", name="demo song (synthesised)", kind="demo", path=path,
                    duration=len(y) / sr, sr=sr)
        with self._lock:
            return self._songs.setdefault("demo", song)

    def songs(self) -> list[Song]:
        """Every song offered, demo first."""
        out = []
        if self.config.demo:
            try:
                out.append(self._demo())
            except ImportError:
                pass
        with self._lock:
            out += sorted((s for s in self._songs.values() if s.id != "demo"),
                          key=lambda s: (s.kind != "library", s.created))
        return out

    def song(self, song_id: str) -> Song:
        """The song ``song_id`` (HTTP 404 if unknown or expired)."""
        if song_id == "demo" and self.config.demo:
            return self._demo()
        with self._lock:
            song = self._songs.get(song_id)
        if song is None:
            raise HTTPError(404, f"no such song: {song_id}")
        if not song.sr:
            import soundfile as sf

            try:
                info = sf.info(str(song.path))
            except Exception:
                raise HTTPError(422, f"cannot decode {song.name}") from None
            song.duration, song.sr = float(info.duration), int(info.samplerate)
        return song

    def _new_song_folder(self, prefix: str) -> tuple[str, Path]:
        sid = f"{prefix}-{secrets.token_hex(8)}"
        folder = self.work / "songs" / sid
        folder.mkdir()
        return sid, folder

    def _register(self, song: Song) -> Song:
        with self._lock:
            self._songs[song.id] = song
        self._expire_songs()
        return song

    def _expire_songs(self) -> None:
        """Delete uploaded/edited songs older than ``job_ttl`` or beyond ``max_songs``."""
        with self._lock:
            mine = sorted((s for s in self._songs.values() if s.kind in ("upload", "edit")),
                          key=lambda s: s.created)
            now = time.time()
            drop = [s for s in mine if now - s.created > self.config.job_ttl]
            extra = len(mine) - len(drop) - self.config.max_songs
            if extra > 0:
                drop += [s for s in mine if s not in drop][:extra]
            for s in drop:
                del self._songs[s.id]
        for s in drop:
            shutil.rmtree(s.path.parent, ignore_errors=True)

    def housekeep(self, *, every: float = 30.0) -> None:
        """Expire old jobs and songs (at most once per ``every`` seconds)."""
        now = time.monotonic()
        if now - self._last_housekeeping < every:
            return
        self._last_housekeeping = now
        self.jobs.cleanup()
        self._expire_songs()

    def add_upload(self, data: bytes, name: str = "") -> Song:
        """Store an uploaded song after checking it decodes and is short enough.

        Raises
        ------
        HTTPError
            413 if too large or too long, 415 if not a known audio container,
            422 if it does not decode.
        """
        import soundfile as sf

        from ..audio.io import load_audio, save_audio

        limit = int(self.config.max_upload_mb * 1024 * 1024)
        if len(data) > limit:
            raise HTTPError(413, f"upload larger than {self.config.max_upload_mb:g} MiB")
        ext = next((e for magic, e in _MAGIC if data.startswith(magic)), None)
        if ext is None:
            raise HTTPError(415, "not an audio file (expected WAV, FLAC, Ogg or MP3)")
        sid, folder = self._new_song_folder("up")
        try:
            raw = folder / f"upload{ext}"
            raw.write_bytes(data)
            try:
                declared = float(sf.info(str(raw)).duration)
            except Exception:
                raise HTTPError(422, "cannot decode the uploaded audio") from None
            if declared > self.config.max_duration:
                raise HTTPError(413, f"song longer than {self.config.max_duration:g} s "
                                     f"({declared:.1f} s)")
            try:
                y, sr = load_audio(raw)
            except InputError as exc:
                raise HTTPError(422, f"cannot decode the uploaded audio ({exc.reason})") from None
            duration = len(y) / sr
            if duration > self.config.max_duration:
                raise HTTPError(413, f"song longer than {self.config.max_duration:g} s")
            if duration < 1.0:
                raise HTTPError(422, f"song too short ({duration:.2f} s; need at least 1 s)")
            path = save_audio(folder / "audio.wav", y, sr, force=True)
            raw.unlink()
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        return self._register(Song(id=sid, name=_safe_name(name, "upload"), kind="upload",
                                   path=path, duration=duration, sr=sr))

    def analysis(self, song_id: str) -> dict[str, Any]:
        """Waveform peaks and the beat track of a song (computed once)."""
        song = self.song(song_id)
        if song.analysis is not None:
            return song.analysis
        from ..audio.io import load_audio

        y, sr = load_audio(song.path)
        result: dict[str, Any] = {"id": song.id, "duration": len(y) / sr, "sr": sr,
                                  "peaks": _peaks(y), "beats": [], "downbeats": [],
                                  "bpm": None, "beat_method": None}
        try:
            from ..audio.beats import detect_beats
        except ImportError as exc:
            result["beat_error"] = f"beat tracker unavailable ({exc})"
        else:
            b = detect_beats(y, sr)
            result.update(beats=np.round(b.times, 4).tolist(),
                          downbeats=np.round(b.downbeats, 4).tolist(),
                          bpm=float(b.bpm), beat_method=b.method)
        song.analysis = result
        return result

    def tempo(self, song_id: str, start: float, end: float, *, rate: float | None = None,
              bpm: float | None = None) -> Song:
        """A new song: ``song_id`` with ``[start, end)`` (seconds) played at a new tempo.

        Give ``rate`` (tempo factor: 1.25 = 25 % faster) or ``bpm`` (the region's new
        tempo; :func:`dancegraph.audio.tsm.edit_tempo` divides it by the region's
        tracked tempo). WSOLA keeps the pitch. ``end`` is clipped to the song. Edits
        are kept in the original song's seconds (``START-END:RATE``), so editing an
        edited song adds an edit to the original (not overlapping the earlier ones),
        and a dance of it runs :func:`~dancegraph.pipeline.run_dance` with ``edits``.
        """
        from ..audio.io import load_audio, save_audio
        from ..audio.tsm import edit_tempo, parse_edit

        song = self.song(song_id)
        if not (math.isfinite(start) and math.isfinite(end)) or not 0 <= start < end:
            raise HTTPError(400, "the region needs 0 <= start < end (seconds)")
        end = min(end, song.duration)
        if end - start < 0.25:
            raise HTTPError(400, "select a region of at least 0.25 s")
        # an edit of an edited song: its region goes back to the original's seconds, and
        # the new song is the original with every edit applied (as run_dance does it)
        source = song.source or song.path
        o_start, o_end = start, end
        if song.timemap is not None:
            o_start = float(song.timemap.to_original(start))
            o_end = float(song.timemap.to_original(end))
        span = f"{o_start:.3f}-{o_end:.3f}"
        if bpm is not None:
            if not math.isfinite(bpm) or not 20 <= bpm <= 400:
                raise HTTPError(400, "bpm must be between 20 and 400")
            text = f"{span}@{bpm:.2f}"  # edit_tempo tracks the region's own tempo
        else:
            if rate is None or not math.isfinite(rate) or not 0.25 <= rate <= 4.0:
                raise HTTPError(400, "tempo rate must be between 0.25 and 4")
            text = f"{span}:{rate:.4f}"
        edits = (*song.edits, text)
        try:
            parsed = [parse_edit(e) for e in edits]
        except InputError as exc:
            raise HTTPError(400, str(exc)) from None
        for e in parsed[:-1]:
            if e.start < o_end and o_start < e.end:
                raise HTTPError(400, f"the region overlaps the earlier edit {e.text}; "
                                     "pick another region or start from the original song")
        y, sr = load_audio(source)
        try:
            y2, timemap = edit_tempo(y, sr, parsed)
        except InputError as exc:
            raise HTTPError(400, str(exc)) from None
        sid, folder = self._new_song_folder("ed")
        path = save_audio(folder / "audio.wav", y2, sr, force=True)
        change = f"x{rate:.2f}" if bpm is None else f"{bpm:.0f} bpm"
        name = f"{song.name} [{start:.1f}-{end:.1f} s {change}]"
        return self._register(Song(id=sid, name=name[:120], kind="edit", path=path,
                                   duration=len(y2) / sr, sr=sr, source=source, edits=edits,
                                   timemap=timemap))

    # -- jobs ---------------------------------------------------------------------------
    def start_dance(self, song_id: str, *, seed: int = 0) -> Any:
        """Queue a dance for the song; returns the job."""
        song = self.song(song_id)
        dance_fn = self._dance_fn
        if dance_fn is None:
            from ..pipeline import run_dance as dance_fn
        extra = dict(self.config.dance_kwargs)

        def work(folder: Path, progress: Callable[[float, str], None]) -> dict[str, Any]:
            progress(0.01, "loading the motion graph")
            graph = self.graph()
            progress(0.05, "choreographing")
            kwargs = dict(graph=graph, seed=int(seed), video=False, force=True,
                          on_progress=lambda f, m="": progress(0.05 + 0.95 * float(f), m),
                          **extra)
            if song.kind == "edit":
                # run_dance stretches the original itself and moves its beats through the
                # time map; the page then plays the edited audio run_dance wrote
                out = dance_fn(song.source, folder / "out", edits=list(song.edits), **kwargs)
            else:
                out = dance_fn(song.path, folder / "out", **kwargs)
            return _job_result(out, folder)

        return self.jobs.submit("dance", work, meta={"song": song.id, "seed": int(seed)})

    def start_video(self, job_id: str) -> Any:
        """Queue an MP4 render of a finished dance job; returns the new job."""
        parent = self.jobs.get(job_id)
        if parent is None or parent.status != "done" or parent.kind != "dance":
            raise HTTPError(404, f"no finished dance job {job_id}")
        if not self.video_available():
            raise HTTPError(501, "MP4 export needs ffmpeg (install ffmpeg or imageio-ffmpeg)")
        files = parent.result["files"]
        song = self.song(parent.meta["song"])
        audio = files.get("audio") or song.path
        bvh = files["bvh"]
        report = files.get("report")

        def work(folder: Path, progress: Callable[[float, str], None]) -> dict[str, Any]:
            from ..motion.io import load_motion
            from ..render.video import render

            motion = load_motion(bvh)
            beats = None  # the report's beats when it has them, else render tracks them
            if report:
                rep = json.loads(Path(report).read_text(encoding="utf-8"))
                if isinstance(rep.get("beats"), (dict, list)):
                    beats = rep["beats"]
            out = render(motion, audio, folder / "dance.mp4", beats=beats, force=True,
                         on_progress=progress)
            return {"files": {"mp4": Path(out)}}

        return self.jobs.submit("video", work, meta={"parent": job_id})

    def job_status(self, job_id: str) -> dict[str, Any]:
        """The status snapshot the page polls."""
        job = self.jobs.get(job_id)
        if job is None:
            raise HTTPError(404, f"no such job: {job_id}")
        st = job.status_dict()
        if job.status == "done":
            st["files"] = {k: f"/api/jobs/{job.id}/files/{k}"
                           for k in job.result.get("files", {})}
            if "report" in job.result:
                st["report"] = job.result["report"]
            if job.kind == "dance" and "audio" not in st["files"]:
                st["files"]["audio"] = f"/api/songs/{job.meta['song']}/audio"
        return st

    def job_file(self, job_id: str, key: str) -> Path:
        """The path of file ``key`` of a finished job (keys come from the job itself)."""
        job = self.jobs.get(job_id)
        if job is None or job.status != "done":
            raise HTTPError(404, f"no finished job {job_id}")
        path = job.result.get("files", {}).get(key)
        if path is None or not Path(path).is_file():
            raise HTTPError(404, f"job {job_id} has no file {key!r}")
        return Path(path)


def _job_result(out: dict[str, Any], folder: Path) -> dict[str, Any]:
    """Pick the files a dance wrote (inside its job folder) and its report."""
    files: dict[str, Path] = {}
    root = folder.resolve()
    for key, value in (out or {}).items():
        if isinstance(value, (str, os.PathLike)) and key != "out_dir":
            p = Path(value)
            try:
                inside = p.resolve().is_relative_to(root)
            except OSError:
                inside = False
            if inside and p.is_file():
                files[_file_key(key, p)] = p
    if "bvh" not in files:
        found = sorted(folder.rglob("*.bvh"))
        if not found:
            raise DanceGraphError("the dance wrote no BVH file")
        files["bvh"] = found[0]
    if "report" not in files:
        found = sorted((folder / "out").rglob("*report*.json")) if (folder / "out").is_dir() else []
        if found:
            files["report"] = found[0]
    report = out.get("report") if isinstance(out, dict) else None
    if not isinstance(report, dict) and "report" in files:
        report = json.loads(files["report"].read_text(encoding="utf-8"))
    return {"files": files, "report": _jsonable(report) if isinstance(report, dict) else None}


def _file_key(key: str, path: Path) -> str:
    ext = path.suffix.lower()
    if ext == ".bvh":
        return "bvh"
    if ext == ".mp4":
        return "mp4"
    if ext in (".wav", ".flac", ".ogg", ".mp3"):
        return "audio"
    if ext == ".json" and "report" in key:
        return "report"
    return re.sub(r"[^A-Za-z0-9_]", "_", key)[:40] or "file"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return obj.name
    return obj


# -- HTTP -------------------------------------------------------------------------------
class Handler(BaseHTTPRequestHandler):
    """Routes requests to the :class:`DanceApp` held by the server."""

    server_version = "dancegraph"
    protocol_version = "HTTP/1.1"
    app: DanceApp  # set on the subclass made by make_server

    routes_get = (
        (re.compile(r"/"), "page"),
        (re.compile(r"/static/([A-Za-z0-9_.-]+)"), "static"),
        (re.compile(r"/static/vendor/([A-Za-z0-9_.-]+)"), "vendor"),
        (re.compile(r"/api/config"), "config"),
        (re.compile(r"/api/songs"), "songs"),
        (re.compile(rf"/api/songs/({_ID})/audio"), "song_audio"),
        (re.compile(rf"/api/songs/({_ID})/analysis"), "song_analysis"),
        (re.compile(rf"/api/jobs/({_ID})"), "job"),
        (re.compile(rf"/api/jobs/({_ID})/files/({_KEY})"), "job_file"),
    )
    routes_post = (
        (re.compile(r"/api/upload"), "upload"),
        (re.compile(rf"/api/songs/({_ID})/tempo"), "tempo"),
        (re.compile(r"/api/dance"), "dance"),
        (re.compile(rf"/api/jobs/({_ID})/video"), "video"),
    )

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        if os.environ.get("DANCEGRAPH_WEB_LOG"):
            super().log_message(format, *args)

    # -- plumbing -----------------------------------------------------------------------
    def _dispatch(self, routes: tuple, method: str) -> None:
        try:
            self._check_host()
            self.app.housekeep()
            path = urllib.parse.urlsplit(self.path).path
            for pattern, name in routes:
                m = pattern.fullmatch(path)
                if m:
                    getattr(self, f"{method}_{name}")(*m.groups())
                    return
            raise HTTPError(404, f"not found: {path}")
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True
            return
        except HTTPError as exc:
            status, message = exc.status, exc.message
        except QueueFullError as exc:
            status, message = 503, str(exc)
        except DanceGraphError as exc:
            status, message = 422, str(exc)
        except Exception as exc:  # a bug: answer 500 and keep the trace in the log
            import traceback

            traceback.print_exc()
            status, message = 500, f"internal error: {type(exc).__name__}"
        if method == "post":
            self.close_connection = True  # the body may be unread: do not reuse the socket
        try:
            self._send_json({"error": message}, status)
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True

    def do_GET(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch(self.routes_get, "get")

    def do_HEAD(self) -> None:  # noqa: N802
        self._head_only = True
        self._dispatch(self.routes_get, "get")

    def do_POST(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch(self.routes_post, "post")

    def _check_host(self) -> None:
        host = self.app.config.host
        if host in ("0.0.0.0", "::", ""):
            return
        got = (self.headers.get("Host") or "").strip().lower()
        name = got.rsplit(":", 1)[0] if not got.endswith("]") else got
        if name not in {host.lower(), "localhost", "127.0.0.1", "[::1]"}:
            raise HTTPError(421, f"unexpected Host header {got!r}")

    def _send(self, body: bytes, status: int = 200, ctype: str = "application/json",
              headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not getattr(self, "_head_only", False):
            self.wfile.write(body)

    def _send_json(self, obj: Any, status: int = 200) -> None:
        body = json.dumps(_jsonable(obj)).encode("utf-8")
        self._send(body, status, "application/json", {"Cache-Control": "no-store"})

    def _send_file(self, path: Path, *, download: str | None = None) -> None:
        ctype = CONTENT_TYPES.get(path.suffix.lower(), "application/octet-stream")
        size = path.stat().st_size
        headers = {"Accept-Ranges": "bytes", "Cache-Control": "no-cache"}
        if download:
            headers["Content-Disposition"] = f'attachment; filename="{download}"'
        start, end, status = 0, size - 1, 200
        rng = self.headers.get("Range")
        m = re.fullmatch(r"bytes=(\d*)-(\d*)", rng.strip()) if rng else None
        if m and (m.group(1) or m.group(2)):
            if m.group(1):
                start = int(m.group(1))
                end = min(int(m.group(2)), size - 1) if m.group(2) else size - 1
            else:
                start = max(0, size - int(m.group(2)))
            if start > end or start >= size:
                self._send(b"", 416, ctype, {"Content-Range": f"bytes */{size}"})
                return
            status = 206
            headers["Content-Range"] = f"bytes {start}-{end}/{size}"
        length = end - start + 1
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(length))
        for k, v in headers.items():
            self.send_header(k, v)
        self.end_headers()
        if getattr(self, "_head_only", False):
            return
        with open(path, "rb") as f:
            f.seek(start)
            left = length
            while left > 0:
                chunk = f.read(min(1 << 16, left))
                if not chunk:
                    break
                self.wfile.write(chunk)
                left -= len(chunk)

    def _read_body(self, limit: int) -> bytes:
        n = self.headers.get("Content-Length")
        if n is None:
            self.close_connection = True
            raise HTTPError(411, "Content-Length required")
        try:
            size = int(n)
        except ValueError:
            self.close_connection = True
            raise HTTPError(400, "bad Content-Length") from None
        if size < 0 or size > limit:
            self.close_connection = True  # do not read a body we refuse
            raise HTTPError(413, f"request body larger than {limit / 1048576:g} MiB")
        data = bytearray()
        while len(data) < size:
            chunk = self.rfile.read(min(1 << 16, size - len(data)))
            if not chunk:
                raise HTTPError(400, "request body ended early")
            data += chunk
        return bytes(data)

    def _json_body(self) -> dict[str, Any]:
        raw = self._read_body(64 * 1024)
        try:
            obj = json.loads(raw.decode("utf-8") or "{}")
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise HTTPError(400, "body is not JSON") from None
        if not isinstance(obj, dict):
            raise HTTPError(400, "body must be a JSON object")
        return obj

    # -- GET ----------------------------------------------------------------------------
    def get_page(self) -> None:
        self.get_static("index.html")

    def get_static(self, name: str) -> None:
        if name not in STATIC_FILES:
            raise HTTPError(404, f"not found: {name}")
        self._send_file(STATIC / name)

    def get_vendor(self, name: str) -> None:
        if name not in assets.VENDOR_FILES:
            raise HTTPError(404, f"not found: {name}")
        path = assets.vendor_dir() / name
        if not path.is_file():
            raise HTTPError(404, f"three.js asset {name} is not installed: {assets.INSTALL_HINT}")
        self._send_file(path)

    def get_config(self) -> None:
        from .. import __version__

        cfg = self.app.config
        self._send_json({"version": __version__, "three": assets.three_version(),
                         "assets_missing": assets.missing_assets(),
                         "max_upload_mb": cfg.max_upload_mb, "max_duration": cfg.max_duration,
                         "workers": cfg.workers, "video": self.app.video_available()})

    def get_songs(self) -> None:
        self._send_json({"songs": [s.info() for s in self.app.songs()]})

    def get_song_audio(self, song_id: str) -> None:
        song = self.app.song(song_id)
        self._send_file(song.path)

    def get_song_analysis(self, song_id: str) -> None:
        self._send_json(self.app.analysis(song_id))

    def get_job(self, job_id: str) -> None:
        self._send_json(self.app.job_status(job_id))

    def get_job_file(self, job_id: str, key: str) -> None:
        path = self.app.job_file(job_id, key)
        names = {"bvh": "dance.bvh", "report": "report.json", "mp4": "dance.mp4",
                 "audio": "audio" + path.suffix}
        self._send_file(path, download=names.get(key, f"{key}{path.suffix}"))

    # -- POST ---------------------------------------------------------------------------
    def post_upload(self) -> None:
        limit = int(self.app.config.max_upload_mb * 1024 * 1024)
        data = self._read_body(limit)
        song = self.app.add_upload(data, self.headers.get("X-Filename", ""))
        self._send_json({"song": song.info()}, 201)

    def post_tempo(self, song_id: str) -> None:
        body = self._json_body()
        try:
            start, end = float(body["start"]), float(body["end"])
            rate = None if body.get("rate") in (None, "") else float(body["rate"])
            bpm = None if body.get("bpm") in (None, "") else float(body["bpm"])
        except (KeyError, TypeError, ValueError):
            raise HTTPError(400, "give numbers start, end and rate (or bpm)") from None
        if (rate is None) == (bpm is None):
            raise HTTPError(400, "give exactly one of rate and bpm")
        song = self.app.tempo(song_id, start, end, rate=rate, bpm=bpm)
        self._send_json({"song": song.info()}, 201)

    def post_dance(self) -> None:
        body = self._json_body()
        song_id = str(body.get("song", ""))
        if not re.fullmatch(_ID, song_id):
            raise HTTPError(400, "give the id of a song")
        try:
            seed = int(body.get("seed", 0))
        except (TypeError, ValueError):
            raise HTTPError(400, "seed must be an integer") from None
        if not 0 <= seed < 2**32:
            raise HTTPError(400, "seed must be in [0, 2**32)")
        job = self.app.start_dance(song_id, seed=seed)
        self._send_json({"job": job.id, "status": f"/api/jobs/{job.id}"}, 202)

    def post_video(self, job_id: str) -> None:
        self._read_body(64 * 1024)
        job = self.app.start_video(job_id)
        self._send_json({"job": job.id, "status": f"/api/jobs/{job.id}"}, 202)


class DanceServer(ThreadingHTTPServer):
    """ThreadingHTTPServer that owns a :class:`DanceApp` (closed with the server)."""

    daemon_threads = True
    allow_reuse_address = True
    app: DanceApp

    def server_close(self) -> None:
        super().server_close()
        self.app.close()

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{'localhost' if host in ('127.0.0.1', '::1') else host}:{port}"


def make_server(config: ServerConfig | None = None, *, app: DanceApp | None = None,
                require_assets: bool = True) -> DanceServer:
    """Create (but do not start) the HTTP server.

    Parameters
    ----------
    config : ServerConfig, optional
    app : DanceApp, optional
        Use this app (its config wins) instead of making one.
    require_assets : bool
        Raise :class:`AssetsMissingError` if the three.js files are missing.

    Examples
    --------
    >>> srv = make_server(ServerConfig(port=0))       # doctest: +SKIP
    >>> threading.Thread(target=srv.serve_forever, daemon=True).start()  # doctest: +SKIP
    >>> srv.url                                       # doctest: +SKIP
    'http://localhost:43127'
    """
    if require_assets:
        missing = assets.missing_assets()
        if missing:
            raise AssetsMissingError(f"three.js assets missing from {assets.vendor_dir()} "
                                     f"({', '.join(missing)}): {assets.INSTALL_HINT}")
    app = app or DanceApp(config or ServerConfig())
    handler = type("BoundHandler", (Handler,), {"app": app})
    try:
        srv = DanceServer((app.config.host, int(app.config.port)), handler)
    except OSError as exc:
        app.close()
        raise DanceGraphError(f"cannot listen on {app.config.host}:{app.config.port}: "
                              f"{exc.strerror or exc}") from None
    srv.app = app
    return srv


def serve(config: ServerConfig | None = None) -> None:
    """Run the web app until interrupted (Ctrl-C)."""
    srv = make_server(config)
    srv.app.warm_up()
    print(f"dancegraph: serving on {srv.url}  (Ctrl-C to stop)", flush=True)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        srv.server_close()
