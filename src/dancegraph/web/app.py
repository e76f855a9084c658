"""The web app's state: its settings, work folder, the motion graph, songs and jobs.

:class:`ServerConfig` holds every setting and limit; :class:`DanceApp` is what the HTTP
handler talks to. It owns the work folder (in the dancegraph cache, locked while the
server runs; folders of servers that died are removed at the next start), the one
bounded :class:`~dancegraph.web.jobs.WorkPool` every heavy task runs on, the
:class:`~dancegraph.web.songs.SongStore`, the motion graph (loaded or built once), the
:class:`~dancegraph.web.jobs.JobManager` of dance and MP4 jobs, and the server's tokens
(see :mod:`dancegraph.web.handler`).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import secrets
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util import CACHEDIR_SIGNATURE, CACHEDIR_TAG, cache_dir, to_jsonable
from ..errors import DanceGraphError, ToolMissingError
from ..motion.io import load_motion
from ..pipeline import load_graph, run_dance
from ..render.video import find_ffmpeg, render
from ..synth import edit as ed
from ..synth.choreography import load_plan
from ..synth.params import SearchParams
from .beats import BEATS_FIELDS, BeatsChoice
from .direct import DanceSession, Sessions
from .handler import LOOPBACK_NAMES, HTTPError, error_fields, page_text
from .jobs import Job, JobManager, WorkPool
from .songs import Song, SongStore

__all__ = ["ServerConfig", "DanceApp", "work_root", "remove_stale_work"]

#: Keys a dance request may hold (besides these, the page sends nothing).
DANCE_FIELDS = ("song", "seed", "params", *BEATS_FIELDS)

def page_message(exc: BaseException, names: dict[str, str]) -> DanceGraphError:
    """The error as the page shows it: server paths replaced by the songs' display
    names, command-line advice dropped (the page maps ``remedy`` to its own).

    Examples
    --------
    >>> from dancegraph.errors import InputError
    >>> e = InputError("/tmp/w/songs/up-1/audio.wav: no beats detected (silent); give the "
    ...                "tempo with --bpm B (or beat times with --beats FILE)")
    >>> str(page_message(e, {"/tmp/w/songs/up-1/audio.wav": "my song.ogg"}))
    'my song.ogg: no beats detected (silent)'
    """
    reason = getattr(exc, "reason", None) or str(exc)
    path = getattr(exc, "path", None)
    text = reason if path is None else f"{path}: {reason}" if path not in names else \
        f"{names[path]}: {reason}"
    for server_path, name in sorted(names.items(), key=lambda kv: -len(kv[0])):
        text = text.replace(server_path, name)
    text = page_text(text)
    remedy = getattr(exc, "remedy", None)
    cls = type(exc) if isinstance(exc, DanceGraphError) else DanceGraphError
    try:
        return cls(text, remedy=remedy)
    except TypeError:
        return DanceGraphError(text, remedy=remedy)


@dataclass
class ServerConfig:
    """Settings of :func:`~dancegraph.web.server.serve` (every limit is per request or
    per server).

    Parameters
    ----------
    host, port : str, int
        Where to listen (127.0.0.1 by default: this machine only). Port 0 picks one.
    allow_hosts : tuple of str
        Extra names the ``Host`` header may carry (a server reachable from the network
        is asked for by its name; IP literals are always accepted there).
    library : Path, optional
        Motion library folder (else ``DANCEGRAPH_LIBRARY`` / the fetched copy).
    graph : MotionGraph or Path, optional
        A prebuilt motion graph (object or saved file); skips building one.
    songs_dir : Path, optional
        A folder of audio files offered as sample songs (besides the demo song).
    max_upload_mb : float
        Largest upload accepted, in MiB.
    max_duration : float
        Longest song accepted or made (uploads and tempo edits), in seconds.
    jobs : int
        Heavy tasks (analyses, tempo edits, dances, videos) running at once.
    max_pending : int
        Heavy tasks waiting or running at once; more get HTTP 503.
    job_ttl : float
        Seconds a finished job, or an upload not used, is kept.
    max_songs : int
        Uploaded or edited songs kept at most (the least recently used go first).
    audio_cache_mb : float
        Decoded audio kept in memory at most, MiB (least recently used dropped first).
    max_connections : int
        Connections served at once; more are answered 503 at once.
    client_timeout : float
        Seconds a connection may stay silent mid-request (or idle between requests)
        before the server drops it.
    access_token : str, optional
        Required of every request (query ``?token=`` once, then a cookie). Default:
        none on loopback, a random one when listening beyond it.
    work_dir : Path, optional
        Where job and song folders go (default: a new folder in the cache, removed on
        exit; left-overs of a killed server are removed at the next start).
    video : bool, optional
        Offer MP4 export (default: when ffmpeg is found).
    demo : bool
        Offer the synthesised demo song.
    dance_kwargs : dict
        Extra keyword arguments for :func:`~dancegraph.pipeline.run_dance`.
    """

    host: str = "127.0.0.1"
    port: int = 8000
    allow_hosts: tuple[str, ...] = ()
    library: Path | None = None
    graph: Any = None
    songs_dir: Path | None = None
    max_upload_mb: float = 50.0
    max_duration: float = 600.0
    jobs: int = 2
    max_pending: int = 32
    job_ttl: float = 3600.0
    max_songs: int = 100
    audio_cache_mb: float = 256.0
    max_connections: int = 64
    client_timeout: float = 20.0
    access_token: str | None = None
    work_dir: Path | None = None
    video: bool | None = None
    demo: bool = True
    dance_kwargs: dict[str, Any] = field(default_factory=dict)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a listen address) reaches this machine only."""
    return host.lower() in LOOPBACK_NAMES or host.startswith("127.")


# -- the work folder -----------------------------------------------------------------------
def work_root() -> Path:
    """The cache folder holding one work folder per running server (tagged as a cache)."""
    root = cache_dir("web")
    tag = root / CACHEDIR_TAG
    if not tag.exists():
        with contextlib.suppress(OSError):
            tag.write_text(CACHEDIR_SIGNATURE + "\n# dancegraph web work folders\n")
    return root


def remove_stale_work(root: Path) -> list[Path]:
    """Delete work folders under ``root`` whose server is gone (its lock is free)."""
    removed = []
    for d in sorted(root.glob("run-*")):
        lock = d / ".lock"
        try:
            fd = os.open(lock, os.O_RDWR)
        except FileNotFoundError:
            # a folder whose server died before taking its lock (or a foreign one):
            # only remove it once it is old enough not to be starting right now
            with contextlib.suppress(OSError):
                if time.time() - d.stat().st_mtime > 60:
                    shutil.rmtree(d, ignore_errors=True)
                    removed.append(d)
            continue
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue  # a running server holds it
        try:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
        finally:
            os.close(fd)
    return removed


class DanceApp:
    """The state behind the HTTP handler: songs, jobs, the motion graph.

    Parameters
    ----------
    config : ServerConfig
    dance_fn : callable, optional
        Replaces :func:`dancegraph.pipeline.run_dance` (same signature).

    Attributes
    ----------
    songs : SongStore
    jobs : JobManager
    pool : WorkPool
        The one pool of heavy work (shared by ``songs`` and ``jobs``).
    csrf_token : str
        What every state-changing request must send (``X-DanceGraph-Token``).
    access_token : str or None
        What every request must bring when listening beyond loopback.
    """

    def __init__(self, config: ServerConfig, *, dance_fn: Callable[..., dict] | None = None):
        self.config = config
        self.loopback_only = is_loopback(config.host)
        self.csrf_token = secrets.token_urlsafe(24)
        self.access_token = config.access_token or (
            None if self.loopback_only else secrets.token_urlsafe(24))
        self._own_work = config.work_dir is None
        self._lock_fd: int | None = None
        if self._own_work:
            root = work_root()
            remove_stale_work(root)
            self.work = root / f"run-{os.getpid()}-{secrets.token_hex(4)}"
            self.work.mkdir()
            self._lock_fd = os.open(self.work / ".lock", os.O_RDWR | os.O_CREAT, 0o600)
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        else:
            self.work = Path(config.work_dir)
            self.work.mkdir(parents=True, exist_ok=True)
        self.pool = WorkPool(config.jobs, config.max_pending)
        try:
            self.songs = SongStore(config, self.work / "songs", self.pool)
        except BaseException:
            self.close()
            raise
        self.jobs = JobManager(self.work / "jobs", pool=self.pool, ttl=config.job_ttl)
        self.sessions = Sessions()
        self._dance_fn = dance_fn or run_dance
        self._graph_lock = threading.Lock()
        self._graph: Any = None
        self._last_housekeeping = time.monotonic()
        self._closed = False

    # -- resources ----------------------------------------------------------------------
    def graph(self) -> Any:
        """The motion graph (loaded or built once, on first use)."""
        with self._graph_lock:
            if self._graph is None:
                g = self.config.graph
                if g is None or isinstance(g, (str, os.PathLike)):
                    g = load_graph(g if g is not None else self.config.library)
                self._graph = g
            return self._graph

    def warm_up(self) -> threading.Thread:
        """Load or build the motion graph in the background, so the first dance is quick.

        A failure (no library, say) is not raised here: the first dance job reports it.
        """
        def run() -> None:
            with contextlib.suppress(Exception):
                self.graph()

        t = threading.Thread(target=run, name="dancegraph-graph", daemon=True)
        t.start()
        return t

    def video_available(self) -> bool:
        """Whether MP4 export can run (ffmpeg found, unless configured off)."""
        if self.config.video is not None:
            return bool(self.config.video)
        try:
            find_ffmpeg()
        except ToolMissingError:
            return False
        return True

    def close(self, *, wait: bool = True) -> None:
        """Stop the jobs (waiting for running ones if ``wait``); delete the work folder
        if this app made it."""
        if getattr(self, "_closed", False):
            return
        if hasattr(self, "jobs"):
            self.jobs.shutdown(remove=self._own_work, wait=wait)
        if hasattr(self, "pool"):
            self.pool.shutdown(wait=wait)
        if self._own_work:
            shutil.rmtree(self.work, ignore_errors=True)
            if self._lock_fd is not None:
                os.close(self._lock_fd)
                self._lock_fd = None
        self._closed = True

    def housekeep(self, *, every: float = 30.0) -> None:
        """Expire old jobs and songs (at most once per ``every`` seconds)."""
        now = time.monotonic()
        if now - self._last_housekeeping < every:
            return
        self._last_housekeeping = now
        self.jobs.cleanup()
        self.songs.expire()

    # -- jobs ---------------------------------------------------------------------------
    def start_dance(self, song_id: str, *, seed: int = 0,
                    params: SearchParams | None = None,
                    beats: BeatsChoice | None = None) -> Job:
        """Queue a dance for the song (with these search parameters and the Beats
        control's choice); returns the job. A finished dance can be edited
        (:mod:`dancegraph.web.direct`)."""
        song = self.songs.get(song_id)
        choice = beats or BeatsChoice()
        extra = dict(self.config.dance_kwargs)
        if params is not None and params != SearchParams():
            # only the fields the page changed, applied over the preset's search
            default = SearchParams().as_dict()
            extra["params"] = {k: v for k, v in params.as_dict().items() if v != default[k]}
        extra.update(choice.dance_kwargs(self.songs.beats_files))
        dance_fn = self._dance_fn
        names = {str(song.path): song.name}
        if song.source is not None:
            names[str(song.source.path)] = song.source.name
        if "beats_file" in extra:  # an error about the uploaded beats names it as the page did
            names[str(extra["beats_file"])] = self.songs.beats_files.name(choice.beats_file)

        def work(folder: Path, progress: Callable[[float, str], None]) -> dict[str, Any]:
            job = self.jobs.get(folder.name)
            stages: list[dict[str, Any]] = job.meta.setdefault("stages", []) if job else []

            def report(fraction: float, message: str = "") -> None:
                if message == "done":
                    message = ""
                if message and all(s["name"] != message for s in stages):
                    stages.append({"name": message, "start": round(float(fraction), 4)})
                    if job is not None:
                        job.stage = message
                progress(fraction, message)

            report(0.01, "loading the motion graph")
            graph = self.graph()
            names[str(folder / "out")] = "the dance"
            kwargs = dict(graph=graph, seed=int(seed), video=False, force=True,
                          on_progress=lambda f, m="": report(0.05 + 0.85 * float(f), m),
                          **extra)
            try:
                if song.kind == "edit" and song.source is not None:
                    # run_dance stretches the original itself and moves its beats through
                    # the time map; the page then plays the edited audio run_dance wrote
                    out = dance_fn(song.source.path, folder / "out", edits=list(song.edits),
                                   **kwargs)
                else:
                    out = dance_fn(song.path, folder / "out", **kwargs)
                result = _job_result(out, folder)
                plan_path = (out or {}).get("plan_json") if isinstance(out, dict) else None
                if plan_path and Path(plan_path).is_file():
                    report(0.9, "preparing the timeline")
                    plan = load_plan(plan_path, graph)
                    self.sessions.add(DanceSession(folder.name, song.id, graph, plan,
                                                   lock_feet=choice.lock_feet()))
                    result["editable"] = True
            except DanceGraphError as exc:
                raise page_message(exc, names) from None
            return result

        return self.jobs.submit("dance", work, meta={"song": song.id, "seed": int(seed)})

    # -- directing a finished dance -----------------------------------------------------
    def edit_dance(self, dance_id: str, base: int, op: str, args: dict[str, Any], *,
                   timing: dict[str, float] | None = None) -> bytes:
        """Apply an edit to version ``base`` of a dance; the packed delta
        (:func:`dancegraph.web.direct.pack`). Runs on the pool (bounded like all heavy
        work); one edit of a dance at a time.

        ``timing``, when given, receives the seconds the work waited for the pool
        (``queue``, wall clock) and the CPU time of the pool thread doing it (``cpu``,
        :func:`time.thread_time`: the edit and its packing, not other threads' work).
        """
        session = self.sessions.get(dance_id)
        t_submit = time.perf_counter()

        def work() -> bytes:
            c0 = time.thread_time()
            if timing is not None:
                timing["queue"] = time.perf_counter() - t_submit
            try:
                with session.lock:
                    retimed = None
                    if op == "retime":
                        retimed = self._retimed(session, base, args)
                    try:
                        return session.edit(base, op, args, retimed=retimed)
                    except DanceGraphError as exc:
                        song = self.songs.get(session.songs.get(base, session.song_id))
                        raise page_message(exc, {str(song.path): song.name}) from None
            finally:
                if timing is not None:
                    timing["cpu"] = time.thread_time() - c0

        return self.pool.run(None, work)

    def _retimed(self, session: DanceSession, base: int, args: dict[str, Any]):
        """A tempo edit of a region that keeps the dance: the new song and the plan
        retimed onto its beats (the old beats moved through the tempo map)."""
        plan = session._check(base)
        old = self.songs.get(session.songs[base])
        new = self.songs.tempo(old.id, float(args["start"]), float(args["end"]),
                               rate=args.get("rate"), bpm=args.get("bpm"))
        times = np.asarray(plan.beats, dtype=np.float64)
        down = np.asarray(plan.downbeats, dtype=np.float64)
        if old.timemap is not None:
            times = np.asarray(old.timemap.to_original(times), dtype=np.float64)
            down = np.asarray(old.timemap.to_original(down), dtype=np.float64) \
                if len(down) else down
        times = np.atleast_1d(np.asarray(new.timemap.to_edited(times), dtype=np.float64))
        down = np.atleast_1d(np.asarray(new.timemap.to_edited(down), dtype=np.float64)) \
            if len(down) else np.zeros(0)
        retimed = ed.retime(plan, times, graph=session.graph, seed=plan.seed + base + 1,
                            downbeats=down, duration=new.duration,
                            song={"path": str(new.path), "sha256": "",
                                  "duration": new.duration},
                            tempo_edits=tuple(new.edits))
        return retimed, new.id

    def start_video(self, job_id: str) -> Job:
        """Queue an MP4 render of a finished dance job; returns the new job."""
        parent = self.jobs.get(job_id)
        if parent is None or parent.status != "done" or parent.kind != "dance":
            raise HTTPError(404, f"no finished dance job {job_id}")
        if not self.video_available():
            raise HTTPError(501, "MP4 export needs ffmpeg (install ffmpeg or imageio-ffmpeg)")
        files = parent.result["files"]
        song = self.songs.get(parent.meta["song"])
        audio = files.get("audio") or song.path
        bvh = files["bvh"]
        report = files.get("report")

        def work(folder: Path, progress: Callable[[float, str], None]) -> dict[str, Any]:
            motion = load_motion(bvh)
            beats = None  # the report's beats when it has them, else render tracks them
            if report:
                rep = json.loads(Path(report).read_text(encoding="utf-8"))
                if isinstance(rep.get("beats"), (dict, list)):
                    beats = rep["beats"]
            out = render(motion, audio, folder / "dance.mp4", beats=beats, force=True,
                         on_progress=progress)
            return {"files": {"mp4": Path(out)}}

        return self.jobs.submit("video", work, meta={"parent": job_id, "song": song.id})

    def cancel_job(self, job_id: str) -> dict[str, Any]:
        """Cancel a queued or running job (its files are deleted); its status."""
        job = self.jobs.cancel(job_id)
        if job is None:
            raise HTTPError(404, f"no such job: {job_id}")
        return self.job_status(job_id)

    def job_status(self, job_id: str) -> dict[str, Any]:
        """The status snapshot the page polls."""
        job = self.jobs.get(job_id)
        if job is None:
            raise HTTPError(404, f"no such job: {job_id}")
        st = job.status_dict()
        if st.get("stages"):
            st["stages"] = _with_shares(st["stages"], job.progress, job.active)
        err = job.meta.get("_error")
        if err is not None:
            st.update(error_fields(err, self.work))
        if job.status == "done":
            st["files"] = {k: f"/api/jobs/{job.id}/files/{k}"
                           for k in job.result.get("files", {})}
            if "report" in job.result:
                st["report"] = job.result["report"]
            st["editable"] = bool(job.result.get("editable"))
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


def _with_shares(stages: list[dict[str, Any]], progress: float, active: bool
                 ) -> list[dict[str, Any]]:
    """Each stage with its ``share`` of the whole job (to the next stage's start; the
    last one to the progress so far while running, to 1 when done) and ``done``."""
    out = []
    for k, s in enumerate(stages):
        end = stages[k + 1]["start"] if k + 1 < len(stages) else (
            max(progress, s["start"]) if active else 1.0)
        out.append({**s, "share": round(max(0.0, end - s["start"]), 4),
                    "done": k + 1 < len(stages) or not active})
    return out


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
    return {"files": files, "report": to_jsonable(report) if isinstance(report, dict) else None}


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


__all__ += ["Song", "DANCE_FIELDS", "is_loopback"]
