"""The local web app: pick or upload a song, edit its tempo, press Dance, watch in 3D.

A :class:`http.server.ThreadingHTTPServer` (standard library only; its measured load
figures are in BENCHMARKS.md) serves the page (``static/``, ES modules), the vendored
three.js files (``static/vendor``, see :mod:`dancegraph.web.assets`) and a small JSON
API. Every heavy task runs on the app's one bounded pool; the page polls job status.

API (all JSON unless noted; every POST and DELETE needs the ``X-DanceGraph-Token``
header, see :mod:`dancegraph.web.handler`)::

    GET    /api/config                  limits, versions, the request token, MP4 export
    GET    /api/songs                   [{id, name, duration, sr, kind, edits, source}]
                                        (and unreadable: the --songs files that do not decode)
    POST   /api/upload                  raw audio bytes as the body (X-Filename: name)
    GET    /api/songs/<id>/audio        the song as 16-bit WAV (Range requests supported)
    GET    /api/songs/<id>/analysis     waveform peaks, beats, downbeats, bpm, sections
                                        (?preset, source, tracker, order, cutoff_hz,
                                        zero_phase, bpm, beats_file, octave: the Beats
                                        control, see :mod:`dancegraph.web.beats`)
    POST   /api/songs/<id>/tempo        {"start": s, "end": s, "rate": r | "bpm": b} -> song
    POST   /api/beats                   a beats file as the body (X-Filename) -> {id, times}
    POST   /api/dance                   {"song": id, "seed": n, ...Beats control} -> job
    GET    /api/styles                  the library's style tags and the repeats modes
    GET    /api/dances/<id>/plan        the plan's timeline (?v=version)
    GET    /api/dances/<id>/motion      the motion as float32 BVH channels (binary, ?v=)
    GET    /api/dances/<id>/candidates  what fits at segment ?i= (of version ?v=)
    POST   /api/dances/<id>/edit        {"base": v, "op": regenerate|pin|unpin|replace|
                                        retime, ...} -> the changed frames (binary, see
                                        :mod:`dancegraph.web.direct`)
    GET    /api/jobs/<id>               {status, progress, stage, stages, files, report, error}
    DELETE /api/jobs/<id>               cancel the job (its files are deleted)
    GET    /api/jobs/<id>/files/<key>   a file the job wrote (dance.bvh, report, audio, mp4)
    POST   /api/jobs/<id>/video         render the dance as MP4 -> job

Safety: uploads are capped in bytes (``max_upload_mb``, streamed to disk) and seconds
(``max_duration``, also for tempo edits) and must decode; files get generated names in
per-song / per-job folders (nothing the client sends is used as a path); jobs and songs
expire; caches are bounded by bytes; connections beyond ``max_connections`` get 503 and
silent clients are dropped after :attr:`~dancegraph.web.handler.RequestHandler.timeout`.

The parts: :mod:`~dancegraph.web.app` (settings, :class:`DanceApp`),
:mod:`~dancegraph.web.songs` (:class:`~dancegraph.web.songs.SongStore`),
:mod:`~dancegraph.web.jobs` (the pool and jobs), :mod:`~dancegraph.web.handler` (HTTP
plumbing, checks, the error table); this module holds the routes, the server and
:func:`serve`, and re-exports ``ServerConfig``, ``DanceApp``, ``Song`` and ``HTTPError``.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import sys
import threading
import time
import urllib.parse
from http.server import ThreadingHTTPServer
from pathlib import Path
from typing import Any

from .. import __version__
from .._params import unknown_name_error
from ..errors import DanceGraphError, InputError
from ..limits import BPM_RANGE, MIN_EDIT_SECONDS, RATE_RANGE
from ..synth.edit import segment_styles
from ..synth.params import REPEAT_MODES, SearchParams
from . import assets
from .app import DANCE_FIELDS, DanceApp, ServerConfig
from .beats import BEATS_FIELDS, BeatsChoice
from .direct import OPS
from .handler import CONTENT_TYPES as CONTENT_TYPES
from .handler import TOKEN_HEADER, HTTPError, RequestHandler
from .songs import Song as Song
from .songs import _safe_name

__all__ = ["ServerConfig", "DanceApp", "DanceServer", "make_server", "serve",
           "AssetsMissingError", "HTTPError", "Song"]

STATIC = Path(__file__).resolve().parent / "static"
#: the page's files: the HTML, the style sheet and the ES modules of the page
STATIC_FILES = ("index.html", "style.css", "app.js", "api.js", "songs.js", "waveform.js",
                "viewer.js", "jobs.js", "timeline.js", "direct.js")
_ID = r"[A-Za-z0-9-]{1,40}"
#: Keys of an edit request.
EDIT_FIELDS = ("base", "op", "t0", "t1", "seed", "style", "i", "segment", "start", "end",
               "rate", "bpm")
_KEY = r"[A-Za-z0-9_]{1,40}"


class AssetsMissingError(DanceGraphError):
    """The vendored three.js files are not installed."""


def _number(body: dict[str, Any], key: str) -> float | None:
    value = body.get(key)
    if value is None or value == "":
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise HTTPError(400, f"field {key!r} must be a number")
    try:
        return float(value)
    except ValueError:
        raise HTTPError(400, f"field {key!r} must be a number, got {value!r}") from None


def _seed(value: Any) -> int:
    if isinstance(value, bool):
        raise HTTPError(400, "field 'seed' must be an integer")
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, str) and re.fullmatch(r"\d{1,10}", value.strip()):
        value = int(value)
    if not isinstance(value, int):
        raise HTTPError(400, f"field 'seed' must be an integer, got {value!r}")
    if not 0 <= value < 2**32:
        raise HTTPError(400, "field 'seed' must be in [0, 2**32)")
    return value


# -- routes -----------------------------------------------------------------------------
class Handler(RequestHandler):
    """Routes requests to the :class:`DanceApp` held by the server."""

    routes = (
        ("get", re.compile(r"/"), "page"),
        ("get", re.compile(r"/static/([A-Za-z0-9_.-]+)"), "static"),
        ("get", re.compile(r"/static/vendor/([A-Za-z0-9_.-]+)"), "vendor"),
        ("get", re.compile(r"/api/config"), "config"),
        ("get", re.compile(r"/api/songs"), "songs"),
        ("get", re.compile(rf"/api/songs/({_ID})/audio"), "song_audio"),
        ("get", re.compile(rf"/api/songs/({_ID})/analysis"), "song_analysis"),
        ("get", re.compile(rf"/api/jobs/({_ID})"), "job"),
        ("get", re.compile(rf"/api/jobs/({_ID})/files/({_KEY})"), "job_file"),
        ("get", re.compile(r"/api/styles"), "styles"),
        ("get", re.compile(rf"/api/dances/({_ID})/plan"), "plan"),
        ("get", re.compile(rf"/api/dances/({_ID})/motion"), "motion"),
        ("get", re.compile(rf"/api/dances/({_ID})/candidates"), "candidates"),
        ("post", re.compile(rf"/api/dances/({_ID})/edit"), "edit"),
        ("post", re.compile(r"/api/beats"), "beats"),
        ("post", re.compile(r"/api/upload"), "upload"),
        ("post", re.compile(rf"/api/songs/({_ID})/tempo"), "tempo"),
        ("post", re.compile(r"/api/dance"), "dance"),
        ("post", re.compile(rf"/api/jobs/({_ID})/video"), "video"),
        ("delete", re.compile(rf"/api/jobs/({_ID})"), "job"),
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
        cfg = self.app.config
        self._send_json({"version": __version__, "three": assets.three_version(),
                         "assets_missing": assets.missing_assets(),
                         "max_upload_mb": cfg.max_upload_mb, "max_duration": cfg.max_duration,
                         "jobs": cfg.jobs, "pending": self.app.pool.pending,
                         "video": self.app.video_available(),
                         "token": self.app.csrf_token, "token_header": TOKEN_HEADER,
                         "limits": {"tempo_rate": list(RATE_RANGE), "bpm": list(BPM_RANGE),
                                    "min_edit_seconds": MIN_EDIT_SECONDS,
                                    "seed": [0, 2**32 - 1]},
                         "search_params": SearchParams().as_dict()})

    def get_songs(self) -> None:
        songs = [s.info() for s in self.app.songs.list()]
        bad = [{"name": k, "error": v} for k, v in sorted(self.app.songs.unreadable.items())]
        self._send_json({"songs": songs, **({"unreadable": bad} if bad else {})})

    def get_song_audio(self, song_id: str) -> None:
        self._send_file(self.app.songs.get(song_id).path)

    def get_song_analysis(self, song_id: str) -> None:
        query = self._query(BEATS_FIELDS, "analysis")
        self._send_json(self.app.songs.analysis(song_id, BeatsChoice.parse(query)))

    def _query(self, fields: tuple[str, ...], kind: str) -> dict[str, str]:
        q = urllib.parse.parse_qs(urllib.parse.urlsplit(self.path).query)
        q.pop("token", None)
        for key in q:
            if key not in fields:
                raise HTTPError(400, str(unknown_name_error(kind, key, list(fields))))
        return {k: v[-1] for k, v in q.items()}

    def _version(self, q: dict[str, str], session) -> int:
        v = q.get("v", "")
        if v == "":
            return max(session.plans)
        if not re.fullmatch(r"\d{1,6}", v):
            raise HTTPError(400, f"field 'v' must be a plan version number, got {v!r}")
        return int(v)

    def get_styles(self) -> None:
        """The library's style tags (the page's style choice; none when untagged) and the
        repeats modes."""
        graph = self.app.pool.run(("graph",), self.app.graph)
        styles = sorted({t for t in segment_styles(graph) if t})
        self._send_json({"styles": styles, "repeats": list(REPEAT_MODES)})

    def get_plan(self, dance_id: str) -> None:
        session = self.app.sessions.get(dance_id)
        self._send_json(session.summary(self._version(self._query(("v",), "plan"),
                                                      session)))

    def get_motion(self, dance_id: str) -> None:
        session = self.app.sessions.get(dance_id)
        v = self._version(self._query(("v",), "motion"), session)
        body = self.app.pool.run(None, lambda: session.motion(v))
        self._send(body, 200, "application/octet-stream", {"Cache-Control": "no-store"})

    def get_candidates(self, dance_id: str) -> None:
        session = self.app.sessions.get(dance_id)
        q = self._query(("v", "i"), "candidates")
        if not re.fullmatch(r"\d{1,6}", q.get("i", "")):
            raise HTTPError(400, "field 'i' must be a segment index")
        v = self._version(q, session)
        out, total = self.app.pool.run(None, lambda: session.candidates(v, int(q["i"])))
        self._send_json({"version": v, "i": int(q["i"]), "candidates": out, "total": total})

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
        size = self._body_size(limit)
        sid, raw = self.app.songs.new_upload_file()
        try:
            self._read_body_to(raw, size)
        except BaseException:
            shutil.rmtree(raw.parent, ignore_errors=True)
            raise
        song = self.app.songs.add_upload(sid, raw, self.headers.get("X-Filename", ""))
        self._send_json({"song": song.info()}, 201)

    def post_tempo(self, song_id: str) -> None:
        body = self._json_body(("start", "end", "rate", "bpm"), "tempo edit")
        start, end = _number(body, "start"), _number(body, "end")
        if start is None or end is None:
            raise HTTPError(400, "give numbers start, end and rate (or bpm)")
        rate, bpm = _number(body, "rate"), _number(body, "bpm")
        if (rate is None) == (bpm is None):
            raise HTTPError(400, "give exactly one of rate and bpm")
        song = self.app.songs.tempo(song_id, start, end, rate=rate, bpm=bpm)
        self._send_json({"song": song.info()}, 201)

    def post_dance(self) -> None:
        body = self._json_body(DANCE_FIELDS, "dance request")
        song_id = body.get("song")
        if not isinstance(song_id, str) or not re.fullmatch(_ID, song_id):
            raise HTTPError(400, "field 'song' must be the id of a song")
        raw = body.get("params") or {}
        if not isinstance(raw, dict):
            raise HTTPError(400, "field 'params' must be an object of search parameters")
        try:  # the same object and messages as the API and the CLI's --param
            params = SearchParams.from_kwargs(raw)
        except InputError as exc:
            raise HTTPError(400, str(exc)) from None
        choice = BeatsChoice.parse({k: body.get(k) for k in BEATS_FIELDS})
        job = self.app.start_dance(song_id, seed=_seed(body.get("seed", 0)), params=params,
                                   beats=choice)
        self._send_json({"job": job.id, "status": f"/api/jobs/{job.id}"}, 202)

    def post_beats(self) -> None:
        raw = self._read_body(1024 * 1024)
        name = _safe_name(self.headers.get("X-Filename", ""), "beats file")
        self._send_json(self.app.songs.beats_files.add(raw, name), 201)

    def post_edit(self, dance_id: str) -> None:
        body = self._json_body(EDIT_FIELDS, "edit")
        op = body.get("op")
        if op not in OPS:
            raise HTTPError(400, f"field 'op' must be one of {', '.join(OPS)}")
        base = body.get("base")
        if isinstance(base, bool) or not isinstance(base, int) or base < 0:
            raise HTTPError(400, "field 'base' must be the plan version the edit starts from")
        args: dict[str, Any] = {}
        if op == "regenerate":
            for k in ("t0", "t1"):
                v = _number(body, k)
                if v is None:
                    raise HTTPError(400, f"field {k!r}: give the range in seconds")
                args[k] = v
            args["seed"] = _seed(body.get("seed", 0))
            style = body.get("style")
            if style is not None and not isinstance(style, str):
                raise HTTPError(400, "field 'style' must be a style name")
            args["style"] = style
        elif op in ("pin", "unpin"):
            idx = body.get("i")
            idx = [idx] if isinstance(idx, int) and not isinstance(idx, bool) else idx
            if not isinstance(idx, list) or not idx or not all(
                    isinstance(i, int) and not isinstance(i, bool) for i in idx):
                raise HTTPError(400, "field 'i' must be a segment index or a list of them")
            args["i"] = idx
        elif op == "replace":
            for k in ("i", "segment"):
                v = body.get(k)
                if isinstance(v, bool) or not isinstance(v, int):
                    raise HTTPError(400, f"field {k!r} must be a whole number")
                args[k] = v
        else:  # retime: a tempo edit of a region that keeps the dance
            start, end = _number(body, "start"), _number(body, "end")
            rate, bpm = _number(body, "rate"), _number(body, "bpm")
            if start is None or end is None or (rate is None) == (bpm is None):
                raise HTTPError(400, "a retime needs start, end and one of rate and bpm")
            args.update(start=start, end=end, rate=rate, bpm=bpm)
        timing: dict[str, float] = {}
        data = self.app.edit_dance(dance_id, int(base), op, args, timing=timing)
        # the server's part as the page's Resource Timing sees it (PerformanceServerTiming):
        # wall clock from the request's headers read to the answer ready, the CPU time of
        # the handler and pool threads, and the wait for a pool place
        cpu = timing.get("cpu", 0.0) + time.thread_time() - self._c_start
        server_timing = (f"total;dur={1000 * (time.perf_counter() - self._t_start):.1f}, "
                         f"cpu;dur={1000 * cpu:.1f}, "
                         f"queue;dur={1000 * timing.get('queue', 0.0):.1f}")
        self._send(data, 200, "application/octet-stream",
                   {"Cache-Control": "no-store", "Server-Timing": server_timing})

    def post_video(self, job_id: str) -> None:
        self._json_body((), "video request")
        job = self.app.start_video(job_id)
        self._send_json({"job": job.id, "status": f"/api/jobs/{job.id}"}, 202)

    # -- DELETE -------------------------------------------------------------------------
    def delete_job(self, job_id: str) -> None:
        self._send_json(self.app.cancel_job(job_id))


_BUSY = (b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
         b"Content-Length: 48\r\nRetry-After: 1\r\nConnection: close\r\n\r\n"
         b'{"error": "too many connections; retry shortly"}')


class DanceServer(ThreadingHTTPServer):
    """ThreadingHTTPServer that owns a :class:`DanceApp` (closed with the server).

    It keeps a listen backlog of ``request_queue_size`` and serves at most
    ``app.config.max_connections`` connections at once; one more is answered 503 at
    once (never reset).
    """

    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 256
    app: DanceApp | None = None

    def __init__(self, *args: Any, **kw: Any) -> None:
        self._active = 0
        self._active_lock = threading.Lock()
        super().__init__(*args, **kw)

    def process_request(self, request: Any, client_address: Any) -> None:
        limit = self.app.config.max_connections if self.app is not None else 64
        with self._active_lock:
            busy = self._active >= limit
            if not busy:
                self._active += 1
        if busy:
            try:
                request.settimeout(2.0)
                request.sendall(_BUSY)
            except OSError:
                pass
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._active_lock:
                self._active -= 1

    def server_close(self) -> None:
        super().server_close()
        if self.app is not None:
            self.app.close()

    @property
    def url(self) -> str:
        """The address to open (with the access token when one is needed)."""
        host, port = self.server_address[:2]
        allow = self.app.config.allow_hosts if self.app is not None else ()
        if host in ("127.0.0.1", "::1"):
            name = "localhost"
        elif host in ("0.0.0.0", "::", ""):
            # a name the Host check accepts: the first --allow-host, else this machine
            name = allow[0] if allow else "127.0.0.1"
        else:
            name = f"[{host}]" if ":" in host else host
        url = f"http://{name}:{port}/"
        token = self.app.access_token if self.app is not None else None
        return url + (f"?token={token}" if token else "")


def make_server(config: ServerConfig | None = None, *, app: DanceApp | None = None,
                require_assets: bool = True) -> DanceServer:
    """Create (but do not start) the HTTP server.

    The port is bound before the app (and its work folder) is made, so a port in use
    costs nothing and leaves nothing behind.

    Parameters
    ----------
    config : ServerConfig, optional
    app : DanceApp, optional
        Use this app (its config wins) instead of making one.
    require_assets : bool
        Raise :class:`AssetsMissingError` if the three.js files are missing.

    Raises
    ------
    InputError
        The port is not in 0-65535, or the address cannot be listened on.
    AssetsMissingError

    Examples
    --------
    >>> srv = make_server(ServerConfig(port=0))       # doctest: +SKIP
    >>> threading.Thread(target=srv.serve_forever, daemon=True).start()  # doctest: +SKIP
    >>> srv.url                                       # doctest: +SKIP
    'http://localhost:43127/'
    """
    config = app.config if app is not None else (config or ServerConfig())
    if require_assets:
        missing = assets.missing_assets()
        if missing:
            raise AssetsMissingError(f"three.js assets missing from {assets.vendor_dir()} "
                                     f"({', '.join(missing)}): {assets.INSTALL_HINT}")
    port = int(config.port)
    if not 0 <= port <= 65535:
        raise InputError(f"--port must be in 0-65535, got {port}")
    handler = type("BoundHandler", (Handler,), {"timeout": float(config.client_timeout)})
    try:
        srv = DanceServer((config.host, port), handler)
    except (OSError, OverflowError) as exc:
        if app is not None:
            app.close()
        reason = getattr(exc, "strerror", None) or exc
        raise InputError(f"cannot listen on {config.host}:{port}: {reason}") from None
    try:
        app = app or DanceApp(config)
    except BaseException:
        srv.server_close()
        raise
    handler.app = app
    srv.app = app
    return srv


def serve(config: ServerConfig | None = None) -> None:
    """Run the web app until Ctrl-C or SIGTERM.

    The first Ctrl-C stops taking requests and waits for the running jobs (it says how
    many); a second one stops at once. Either way the work folder is removed.
    """
    srv = make_server(config)
    app = srv.app
    assert app is not None
    app.warm_up()

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        # inside the try: a SIGTERM right after the line is printed (before serving) must
        # still clean up, not escape as an uncaught KeyboardInterrupt (exit by SIGINT)
        print(f"dancegraph: serving on {srv.url}  (Ctrl-C to stop)", flush=True)
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    try:
        running = [j for j in app.jobs.active() if j.status == "running"]
        if running:
            print(f"dancegraph: waiting for {len(running)} running job"
                  f"{'s' if len(running) != 1 else ''} (Ctrl-C again to stop at once)",
                  file=sys.stderr, flush=True)
        srv.socket.close()
        app.close(wait=True)
    except KeyboardInterrupt:
        print("dancegraph: stopping now", file=sys.stderr, flush=True)
        app.close(wait=False)
        srv.server_close()
        os._exit(130)  # running jobs are told to stop; do not wait for their threads
    finally:
        srv.server_close()
        signal.signal(signal.SIGTERM, old)
