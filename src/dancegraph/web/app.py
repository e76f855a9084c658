"""The web app's state: its settings, the motion graph, songs and dance / video jobs.

:class:`ServerConfig` holds every setting and limit; :class:`DanceApp` is what the HTTP
handler talks to: it owns the work folder, the motion graph (loaded or built once), the
songs (:class:`~dancegraph.web.songs.SongsMixin`) and the job pool
(:class:`~dancegraph.web.jobs.JobManager`) that runs :func:`dancegraph.pipeline.run_dance`
and MP4 renders.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import DanceGraphError, ToolMissingError
from .handler import HTTPError, _jsonable
from .jobs import JobManager
from .songs import Song, SongsMixin

__all__ = ["ServerConfig", "DanceApp"]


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


class DanceApp(SongsMixin):
    """The state behind the HTTP handler: songs, jobs, the motion graph.

    The song methods (``songs``, ``song``, ``add_upload``, ``analysis``, ``tempo``) are
    in :class:`~dancegraph.web.songs.SongsMixin`.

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

    def housekeep(self, *, every: float = 30.0) -> None:
        """Expire old jobs and songs (at most once per ``every`` seconds)."""
        now = time.monotonic()
        if now - self._last_housekeeping < every:
            return
        self._last_housekeeping = now
        self.jobs.cleanup()
        self._expire_songs()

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
