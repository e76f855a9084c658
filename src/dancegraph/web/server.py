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

The parts: :mod:`~dancegraph.web.app` (settings, :class:`DanceApp`, jobs),
:mod:`~dancegraph.web.songs` (songs, uploads, tempo edits), :mod:`~dancegraph.web.handler`
(HTTP plumbing); this module holds the routes, the server and :func:`serve`, and
re-exports ``ServerConfig``, ``DanceApp``, ``Song`` and ``HTTPError``.
"""

from __future__ import annotations

import re
from http.server import ThreadingHTTPServer
from pathlib import Path

from ..errors import DanceGraphError
from . import assets
from .app import DanceApp, ServerConfig
from .handler import CONTENT_TYPES as CONTENT_TYPES
from .handler import HTTPError, RequestHandler
from .songs import Song as Song

__all__ = ["ServerConfig", "DanceApp", "make_server", "serve", "AssetsMissingError"]

STATIC = Path(__file__).resolve().parent / "static"
STATIC_FILES = ("index.html", "app.js", "style.css")
_ID = r"[A-Za-z0-9-]{1,40}"
_KEY = r"[A-Za-z0-9_]{1,40}"


class AssetsMissingError(DanceGraphError):
    """The vendored three.js files are not installed."""


# -- routes -----------------------------------------------------------------------------
class Handler(RequestHandler):
    """Routes requests to the :class:`DanceApp` held by the server."""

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
