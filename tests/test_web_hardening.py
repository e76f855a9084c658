"""The web app under attack, load and failure (issue 17), over HTTP on 127.0.0.1 only.

Each test starts a real server on a loopback port (a thread, or ``dancegraph serve`` as
a subprocess) and talks to it with urllib / http.client / raw sockets. A server that
behaves as if it listened on every interface is made by giving its app a ``0.0.0.0``
config while the socket itself is bound to 127.0.0.1, so nothing here is ever reachable
from the network.
"""

from __future__ import annotations

import http.client
import io
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT


# ------------------------------------------------------------------------------- helpers
def _wav_bytes(seconds: float, sr: int = 8000, bpm: float = 120.0) -> bytes:
    """A click track (a beat every 60/bpm s) as 16-bit WAV bytes."""
    import soundfile as sf

    n = int(seconds * sr)
    y = np.zeros(n, np.float32)
    step = int(sr * 60 / bpm)
    click = (0.8 * np.sin(2 * np.pi * 1000 * np.arange(400) / sr)).astype(np.float32)
    for i in range(0, n - 400, step):
        y[i:i + 400] += click
    buf = io.BytesIO()
    sf.write(buf, y, sr, format="WAV", subtype="PCM_16")
    return buf.getvalue()


class Client:
    """HTTP to the server under test (127.0.0.1 only), with the page's request token."""

    def __init__(self, port: int, token: str | None) -> None:
        self.base = f"http://127.0.0.1:{port}"
        self.port = port
        self.token = token

    def request(self, method: str, path: str, body: bytes | None = None,
                headers: dict[str, str] | None = None, token: bool = True):
        headers = dict(headers or {})
        if token and self.token and method not in ("GET", "HEAD"):
            headers.setdefault("X-DanceGraph-Token", self.token)
        req = urllib.request.Request(self.base + path, data=body, method=method,
                                     headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return r.status, dict(r.headers), r.read()
        except urllib.error.HTTPError as e:
            return e.code, dict(e.headers), e.read()

    def json(self, method: str, path: str, obj=None, raw: bytes | None = None, **kw):
        body = raw if raw is not None else (None if obj is None else json.dumps(obj).encode())
        h = {"Content-Type": "application/json"} if body is not None else {}
        h.update(kw.pop("headers", {}))
        status, _, data = self.request(method, path, body, h, **kw)
        return status, json.loads(data or b"null")

    def upload(self, data: bytes, name: str = "song.wav", **kw):
        status, _, body = self.request("POST", "/api/upload", data, {"X-Filename": name}, **kw)
        return status, json.loads(body)

    def wait(self, job: str, timeout: float = 120.0) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            status, st = self.json("GET", f"/api/jobs/{job}")
            assert status == 200, st
            if st["status"] not in ("queued", "running"):
                return st
            time.sleep(0.05)
        raise AssertionError(f"job {job} did not finish in {timeout} s")


class FakeDance:
    """A stand-in for run_dance: reports stages, can be held at a gate, writes a BVH."""

    def __init__(self) -> None:
        self.gate = threading.Event()
        self.gate.set()
        self.started = threading.Event()
        self.calls = 0

    def __call__(self, audio, out_dir, *, on_progress=None, **kw):
        self.calls += 1
        self.started.set()
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "partial.tmp").write_bytes(b"x" * 1000)
        for i, stage in enumerate(("reading the song", "finding the beats",
                                   "choreographing", "writing the dance")):
            on_progress(0.2 * (i + 1), stage)
            while not self.gate.wait(0.02):
                on_progress(0.2 * (i + 1), stage)
        bvh = out / "dance.bvh"
        bvh.write_text("HIERARCHY\n")
        return {"bvh": bvh, "report": {"ok": True}}


def _serve(config, *, dance_fn=None):
    from dancegraph.web.app import DanceApp
    from dancegraph.web.server import make_server

    app = DanceApp(config, dance_fn=dance_fn) if dance_fn else None
    srv = make_server(config, app=app, require_assets=False)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def _bind_loopback_as(config, host: str, *, dance_fn=None):
    """A server whose app believes it listens on ``host`` (socket on 127.0.0.1)."""
    from dataclasses import replace

    from dancegraph.web.app import DanceApp
    from dancegraph.web.server import DanceServer, Handler

    app = DanceApp(replace(config, host=host), dance_fn=dance_fn)
    handler = type("H", (Handler,), {"app": app})
    srv = DanceServer(("127.0.0.1", 0), handler)
    srv.app = app
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def _stop(srv) -> None:
    srv.shutdown()
    srv.server_close()


@pytest.fixture()
def fake():
    return FakeDance()


@pytest.fixture()
def server(tmp_path, fake):
    from dancegraph.web.server import ServerConfig

    cfg = ServerConfig(port=0, graph=object(), jobs=2, max_upload_mb=4, max_duration=30,
                       video=False, work_dir=tmp_path / "work")
    srv = _serve(cfg, dance_fn=fake)
    yield srv
    fake.gate.set()
    _stop(srv)


@pytest.fixture()
def client(server) -> Client:
    return Client(server.server_address[1], server.app.csrf_token)


# ---------------------------------------------------------------- cross-site requests
def _routes(client: Client, fake: FakeDance) -> dict[str, tuple[str, str, bytes, str]]:
    """Every state-changing route with a valid body (method, path, body, content type)."""
    _, up = client.upload(_wav_bytes(3.0))
    sid = up["song"]["id"]
    _, d = client.json("POST", "/api/dance", {"song": sid, "seed": 1})
    done = client.wait(d["job"])
    fake.gate.clear()
    _, running = client.json("POST", "/api/dance", {"song": sid, "seed": 2})
    return {
        "upload": ("POST", "/api/upload", _wav_bytes(3.0), "application/octet-stream"),
        "tempo": ("POST", f"/api/songs/{sid}/tempo",
                  b'{"start": 0.5, "end": 2.0, "rate": 1.1}', "application/json"),
        "dance": ("POST", "/api/dance", json.dumps({"song": sid}).encode(), "application/json"),
        "video": ("POST", f"/api/jobs/{done['id']}/video", b"{}", "application/json"),
        "cancel": ("DELETE", f"/api/jobs/{running['job']}", b"", "application/json"),
    }


@pytest.mark.parametrize("route", ["upload", "tempo", "dance", "video", "cancel"])
def test_cross_site_requests_are_refused_on_every_route(client, fake, route):
    method, path, body, ctype = _routes(client, fake)[route]
    port = client.port
    forged = [
        # what a page on another origin can send without a preflight: text/plain, no token
        {"Content-Type": "text/plain", "Origin": "http://evil.example"},
        {"Content-Type": "text/plain", "Sec-Fetch-Site": "cross-site"},
        {"Content-Type": ctype},  # no token at all (curl, a form, a no-cors fetch)
        {"Content-Type": ctype, "X-DanceGraph-Token": "guess"},
    ]
    for headers in forged:
        status, _, answer = client.request(method, path, body, headers, token=False)
        assert status == 403, (route, headers, answer)
    # the token alone does not let another site in: the browser names the site
    for headers in ({"Origin": "http://evil.example"}, {"Sec-Fetch-Site": "cross-site"},
                    {"Origin": f"http://127.0.0.1:{port + 1}"}):
        status, _, answer = client.request(method, path, body,
                                           {"Content-Type": ctype, **headers})
        assert status == 403, (route, headers, answer)
    # the app's own page: same origin, its token
    status, _, answer = client.request(method, path, body, {
        "Content-Type": ctype, "Origin": f"http://127.0.0.1:{port}",
        "Sec-Fetch-Site": "same-origin"})
    fake.gate.set()
    # (this server offers no MP4 export: the video route, once past the guard, says so)
    assert status in ((501,) if route == "video" else (200, 201, 202)), (route, status, answer)


def test_the_page_gets_its_token_from_config_and_reads_are_open(client):
    status, cfg = client.json("GET", "/api/config")
    assert status == 200 and cfg["token"] == client.token and len(cfg["token"]) >= 24
    assert cfg["token_header"] == "X-DanceGraph-Token"
    assert client.json("GET", "/api/songs")[0] == 200  # GETs change nothing: no token
    # no CORS grant: a preflight is never answered with Access-Control-Allow-*
    status, headers, _ = client.request("OPTIONS", "/api/dance", None,
                                        {"Origin": "http://evil.example",
                                         "Access-Control-Request-Method": "POST"})
    assert status != 200 and not any(k.lower().startswith("access-control") for k in headers)


# -------------------------------------------------------------- beyond loopback
def test_listening_beyond_loopback_needs_the_access_token(tmp_path):
    from dancegraph.web.server import ServerConfig

    cfg = ServerConfig(port=0, graph=object(), video=False, work_dir=tmp_path / "w",
                       allow_hosts=("dance.lan",))
    srv = _bind_loopback_as(cfg, "0.0.0.0")
    try:
        app = srv.app
        port = srv.server_address[1]
        token = app.access_token
        assert token and len(token) >= 24 and f"?token={token}" in srv.url
        c = Client(port, app.csrf_token)
        status, _, body = c.request("GET", "/api/songs")
        assert status == 403 and b"token" in body
        status, headers, _ = c.request("GET", f"/?token={token}")
        assert status == 200
        cookie = headers["Set-Cookie"]
        assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
        jar = {"Cookie": cookie.split(";", 1)[0]}
        assert c.request("GET", "/api/songs", headers=jar)[0] == 200
        wrong = token[:-1] + ("y" if token.endswith("x") else "x")    # one character off
        assert c.request("GET", f"/api/songs?token={wrong}")[0] == 403
        # the Host check stays on: IP literals and --allow-host names only
        for host, code in ((f"192.168.1.20:{port}", 200), (f"dance.lan:{port}", 200),
                           (f"evil.example:{port}", 421), ("[fe80::1]", 200)):
            status, _, _ = c.request("GET", "/api/songs", headers={**jar, "Host": host})
            assert status == code, host
        # and writes still need the request token
        status, _, _ = c.request("POST", "/api/dance", b'{"song": "demo"}',
                                 {**jar, "Content-Type": "application/json"}, token=False)
        assert status == 403
    finally:
        _stop(srv)


def test_loopback_server_refuses_foreign_host_names(client):
    assert client.request("GET", "/api/songs", headers={"Host": "10.0.0.1"})[0] == 421
    assert client.request("GET", "/api/songs", headers={"Host": "evil.example"})[0] == 421


def test_serve_help_says_what_listening_beyond_loopback_exposes(capsys):
    from dancegraph.cli import main

    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--allow-host" in text and "beyond loopback" in text and "access token" in text
    assert "--audio-cache-mb" in text and "least recently used" in text


# ------------------------------------------------------------ the one bounded pool
def test_identical_analyses_in_flight_are_computed_once(client, monkeypatch):
    from dancegraph.web import beats as beats_mod

    calls, threads = [], set()
    real = beats_mod.song_beats

    def counting(y, sr, **kw):
        calls.append(y.dtype)
        threads.add(threading.current_thread().name)
        time.sleep(0.3)  # keep the first in flight while the others arrive
        return real(y, sr, **kw)

    monkeypatch.setattr(beats_mod, "song_beats", counting)
    _, up = client.upload(_wav_bytes(6.0))
    sid = up["song"]["id"]
    with ThreadPoolExecutor(10) as pool:
        answers = list(pool.map(lambda _: client.json("GET", f"/api/songs/{sid}/analysis"),
                                range(10)))
    assert all(s == 200 for s, _ in answers)
    assert len({json.dumps(a) for _, a in answers}) == 1
    assert len(calls) == 1 and calls[0] == np.float32  # float32 samples, computed once
    assert all(t.startswith("dancegraph-work") for t in threads)  # on the pool


def test_tempo_edits_run_on_the_pool_one_at_a_time(tmp_path, monkeypatch):
    from dancegraph.web import songs as songs_mod
    from dancegraph.web.server import ServerConfig

    running, peak, names = [0], [0], []
    lock = threading.Lock()
    real = songs_mod.edit_tempo

    def tracked(y, sr, edits, **kw):
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
            names.append(threading.current_thread().name)
        try:
            time.sleep(0.1)
            return real(y, sr, edits, **kw)
        finally:
            with lock:
                running[0] -= 1

    monkeypatch.setattr(songs_mod, "edit_tempo", tracked)
    srv = _serve(ServerConfig(port=0, graph=object(), jobs=1, video=False,
                              work_dir=tmp_path / "w"), dance_fn=FakeDance())
    try:
        c = Client(srv.server_address[1], srv.app.csrf_token)
        _, up = c.upload(_wav_bytes(8.0))
        sid = up["song"]["id"]
        loads = []
        monkeypatch.setattr(songs_mod, "load_audio",
                            lambda p, **kw: loads.append(p) or pytest.fail("decoded again"))
        with ThreadPoolExecutor(6) as pool:
            answers = list(pool.map(lambda i: c.json(
                "POST", f"/api/songs/{sid}/tempo",
                {"start": 1.0, "end": 3.0, "rate": 1.0 + 0.1 * i}), range(6)))
        assert all(s == 201 for s, _ in answers), answers
        assert peak[0] == 1 and len(names) == 6  # the pool of one ran them in turn
        assert all(n.startswith("dancegraph-work") for n in names)
        assert not loads  # the upload's decoded audio was reused, not read again
        y, _ = srv.app.songs.audio(srv.app.songs.get(sid))
        assert y.dtype == np.float32 and y.ndim == 1
    finally:
        _stop(srv)


def test_pool_refuses_work_beyond_max_pending_with_503(tmp_path, fake):
    from dancegraph.web.server import ServerConfig

    srv = _serve(ServerConfig(port=0, graph=object(), jobs=1, max_pending=2, video=False,
                              work_dir=tmp_path / "w"), dance_fn=fake)
    try:
        c = Client(srv.server_address[1], srv.app.csrf_token)
        fake.gate.clear()
        codes = [c.json("POST", "/api/dance", {"song": "demo", "seed": i})[0]
                 for i in range(3)]
        assert codes == [202, 202, 503]
        status, body = c.json("GET", "/api/songs/demo/analysis")  # heavy too: same pool
        assert status == 503 and "try again" in body["error"]
    finally:
        fake.gate.set()
        _stop(srv)


def test_uploads_are_streamed_to_disk(client, server, monkeypatch):
    from dancegraph.web.handler import RequestHandler

    monkeypatch.setattr(RequestHandler, "_read_body",
                        lambda self, limit: pytest.fail("upload read whole into memory"))
    status, body = client.upload(_wav_bytes(3.0))
    assert status == 201, body


# ----------------------------------------------------------- limits on made songs
def test_tempo_edit_cannot_exceed_max_duration(client, server):
    _, up = client.upload(_wav_bytes(20.0))  # cap 30 s: x0.25 over 16 s would give 68 s
    sid = up["song"]["id"]
    before = set((server.app.work / "songs").iterdir())
    status, body = client.json("POST", f"/api/songs/{sid}/tempo",
                               {"start": 2.0, "end": 18.0, "rate": 0.25})
    assert status == 413 and "30 s" in body["error"], body
    assert set((server.app.work / "songs").iterdir()) == before
    status, body = client.json("POST", f"/api/songs/{sid}/tempo",  # 20 + 2 s: fine
                               {"start": 2.0, "end": 6.0, "rate": 0.6667})
    assert status == 201 and body["song"]["duration"] <= 30


def test_bpm_edit_over_the_cap_is_refused_after_stretching(client, server):
    _, up = client.upload(_wav_bytes(20.0, bpm=120))
    sid = up["song"]["id"]
    before = set((server.app.work / "songs").iterdir())
    status, body = client.json("POST", f"/api/songs/{sid}/tempo",
                               {"start": 0.0, "end": 20.0, "bpm": 40})
    assert status == 413 and "30 s" in body["error"], body
    assert set((server.app.work / "songs").iterdir()) == before


# --------------------------------------------------------------------- cancelling
def test_cancel_a_running_job_stops_it_and_leaves_no_files(client, server, fake):
    fake.gate.clear()
    status, body = client.json("POST", "/api/dance", {"song": "demo", "seed": 1})
    assert status == 202
    job = body["job"]
    assert fake.started.wait(10)
    folder = server.app.jobs.get(job).folder
    assert folder.is_dir()
    status, st = client.json("DELETE", f"/api/jobs/{job}")
    assert status == 200
    st = client.wait(job)
    assert st["status"] == "cancelled" and "files" not in st
    assert not folder.exists()
    assert client.json("GET", f"/api/jobs/{job}/files/bvh")[0] == 404
    assert fake.calls == 1
    assert client.json("DELETE", "/api/jobs/0123456789abcdef")[0] == 404


def test_cancel_a_queued_job_never_starts_it(tmp_path, fake):
    from dancegraph.web.server import ServerConfig

    srv = _serve(ServerConfig(port=0, graph=object(), jobs=1, video=False,
                              work_dir=tmp_path / "w"), dance_fn=fake)
    try:
        c = Client(srv.server_address[1], srv.app.csrf_token)
        fake.gate.clear()
        first = c.json("POST", "/api/dance", {"song": "demo", "seed": 1})[1]["job"]
        second = c.json("POST", "/api/dance", {"song": "demo", "seed": 2})[1]["job"]
        assert fake.started.wait(10)
        folder = srv.app.jobs.get(second).folder
        assert c.json("DELETE", f"/api/jobs/{second}")[1]["status"] == "cancelled"
        assert not folder.exists()
        fake.gate.set()
        assert c.wait(first)["status"] == "done"
        assert fake.calls == 1
    finally:
        fake.gate.set()
        _stop(srv)


# ------------------------------------------------------------------ bounded caches
def test_audio_cache_is_bounded_by_bytes(tmp_path):
    from dancegraph.web.server import ServerConfig

    # 8 kHz float32: a 6 s song is 192 kB; the cache holds 0.5 MiB, so two songs
    srv = _serve(ServerConfig(port=0, graph=object(), audio_cache_mb=0.5, video=False,
                              work_dir=tmp_path / "w"), dance_fn=FakeDance())
    try:
        c = Client(srv.server_address[1], srv.app.csrf_token)
        ids = [c.upload(_wav_bytes(6.0 + 0.1 * i))[1]["song"]["id"] for i in range(5)]
        for sid in ids:
            assert c.json("GET", f"/api/songs/{sid}/analysis")[0] == 200
        cache = srv.app.songs.audio_cache
        assert cache.nbytes <= 0.5 * 1024 * 1024 and len(cache) == 2
        assert cache.get(ids[-1]) is not None and cache.get(ids[0]) is None  # LRU
    finally:
        _stop(srv)


def test_bytes_lru_keeps_the_most_recent():
    from dancegraph.web.songs import BytesLRU

    c = BytesLRU(10, size=len)
    c.put("a", b"1234")
    c.put("b", b"1234")
    assert c.get("a") == b"1234"  # a is now the most recent
    c.put("c", b"1234")
    assert c.get("b") is None and c.get("a") and c.get("c") and c.nbytes == 8
    c.put("huge", b"x" * 11)
    assert c.get("huge") is None and c.nbytes == 8


# --------------------------------------------------------- edited songs and sources
def test_an_edited_song_keeps_its_source(client, server, fake):
    store = server.app.songs
    _, up = client.upload(_wav_bytes(8.0))
    sid = up["song"]["id"]
    status, ed = client.json("POST", f"/api/songs/{sid}/tempo",
                             {"start": 1.0, "end": 3.0, "rate": 1.2})
    assert status == 201 and ed["song"]["source"] == sid
    eid = ed["song"]["id"]
    upload = store.get(sid)
    upload.created = upload.used = time.time() - 10_000  # the upload is long unused ...
    store.get(eid)                                        # ... but its edit was just used
    assert store.expire() == []
    status, body = client.json("POST", "/api/dance", {"song": eid, "seed": 0})
    assert status == 202
    assert client.wait(body["job"])["status"] == "done"
    # once the whole group is unused, both go, folders and all
    group = (store.get(sid), store.get(eid))
    folders = [s.path.parent for s in group]
    for s in group:
        s.used = time.time() - 10_000
    assert sorted(store.expire()) == sorted([sid, eid])
    assert not any(f.exists() for f in folders)


def test_song_limit_removes_an_upload_with_its_edits(tmp_path):
    from dancegraph.web.server import ServerConfig

    srv = _serve(ServerConfig(port=0, graph=object(), max_songs=3, video=False,
                              work_dir=tmp_path / "w"), dance_fn=FakeDance())
    try:
        c = Client(srv.server_address[1], srv.app.csrf_token)
        a = c.upload(_wav_bytes(4.0))[1]["song"]["id"]
        e = c.json("POST", f"/api/songs/{a}/tempo",
                   {"start": 1.0, "end": 2.0, "rate": 1.5})[1]["song"]["id"]
        b = c.upload(_wav_bytes(4.0))[1]["song"]["id"]
        c.upload(_wav_bytes(4.0))
        ids = {s["id"] for s in c.json("GET", "/api/songs")[1]["songs"]}
        assert a not in ids and e not in ids and b in ids  # the group went together
    finally:
        _stop(srv)


# ------------------------------------------------------------- malformed JSON values
@pytest.mark.parametrize("raw, field", [
    (b'{"song": "demo", "seed": Infinity}', "seed"),
    (b'{"song": "demo", "seed": NaN}', "seed"),
    (b'{"song": "demo", "seed": -Infinity}', "seed"),
    (b'{"song": "demo", "seed": 1e400}', "seed"),
    (b'{"song": "demo", "seed": ' + b"[" * 5000 + b"]" * 5000 + b"}", "seed"),
    (b'{"song": ' + b'{"a": ' * 3000 + b"1" + b"}" * 3000 + b"}", "song"),
    (b'{"song": "demo", "seed": 1' + b"0" * 5000 + b"}", "body"),
])
def test_malformed_json_values_are_400_naming_the_field(client, raw, field):
    status, body = client.json("POST", "/api/dance", raw=raw)
    assert status == 400, body
    assert field in body["error"], body


@pytest.mark.parametrize("obj, field", [({"start": 0, "end": 1e400, "rate": 1.2}, "end"),
                                        ({"start": "x", "end": 2, "rate": 1.2}, "start"),
                                        ({"start": 0, "end": 2, "rate": [1]}, "rate")])
def test_malformed_tempo_values_are_400_naming_the_field(client, obj, field):
    raw = json.dumps(obj).replace("Infinity", "1e400").encode()
    status, body = client.json("POST", "/api/songs/demo/tempo", raw=raw)
    assert status == 400 and field in body["error"], body


def test_unknown_keys_name_the_nearest_valid_one(client):
    status, body = client.json("POST", "/api/dance", {"song": "demo", "sed": 3})
    assert status == 400
    assert body["error"] == "unknown dance request parameter 'sed' (did you mean 'seed'?)"
    status, body = client.json("POST", "/api/songs/demo/tempo",
                               {"start": 0, "end": 2, "rat": 1.2})
    assert status == 400 and "'rat'" in body["error"] and "'rate'" in body["error"]


def test_seed_must_be_a_whole_number(client):
    assert client.json("POST", "/api/dance", {"song": "demo", "seed": 2.5})[0] == 400
    assert client.json("POST", "/api/dance", {"song": "demo", "seed": True})[0] == 400
    status, body = client.json("POST", "/api/dance", {"song": "demo", "seed": 1000.0})
    assert status == 202
    assert client.wait(body["job"])["seed"] == 1000


def test_error_table_maps_domain_errors():
    from dancegraph.errors import InputError, LibraryError, SearchError, ToolMissingError
    from dancegraph.web.handler import HTTPError, error_response
    from dancegraph.web.jobs import QueueFullError

    assert error_response(QueueFullError("busy"))[0] == 503
    assert error_response(LibraryError("no library"))[0] == 503
    assert error_response(ToolMissingError("no ffmpeg"))[0] == 501
    assert error_response(SearchError("no path"))[0] == 422
    status, body = error_response(InputError("no beats", path="x.wav"))
    assert status == 422 and body["reason"] == "no beats" and body["error"] == "x.wav: no beats"
    status, body = error_response(SearchError("no path", path="/srv/w/songs/up-1/audio.wav"),
                                  Path("/srv/w"))
    assert body == {"error": "no path", "reason": "no path", "remedy": "search"}
    assert error_response(HTTPError(418, "teapot")) == (418, {"error": "teapot"})
    assert error_response(KeyError("bug"))[0] == 500


# ------------------------------------------------------------------ connections
def _mixed(c: Client, i: int, song: str, wav: bytes) -> int:
    kind = i % 5
    try:
        if kind == 0:
            return c.request("GET", "/")[0]
        if kind == 1:
            return c.request("GET", "/api/songs")[0]
        if kind == 2:
            return c.json("POST", "/api/dance", {"song": song, "seed": i})[0]
        if kind == 3:
            return c.request("GET", f"/api/songs/{song}/analysis")[0]
        return c.upload(wav)[0]
    except (ConnectionError, http.client.HTTPException, urllib.error.URLError) as exc:
        return f"no HTTP answer: {exc!r}"


def test_hundred_concurrent_mixed_requests_each_get_an_answer(client, fake):
    wav = _wav_bytes(3.0)
    song = client.upload(wav)[1]["song"]["id"]
    barrier = threading.Barrier(100)

    def one(i: int):
        barrier.wait()
        return _mixed(client, i, song, wav)

    with ThreadPoolExecutor(100) as pool:
        codes = list(pool.map(one, range(100)))
    bad = [c for c in codes if c not in (200, 201, 202, 503)]
    assert not bad, bad


def test_connections_beyond_the_limit_get_503_not_a_reset(tmp_path):
    from dancegraph.web.server import ServerConfig

    srv = _serve(ServerConfig(port=0, graph=object(), max_connections=2, video=False,
                              work_dir=tmp_path / "w"), dance_fn=FakeDance())
    try:
        port = srv.server_address[1]
        idle = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(2)]
        time.sleep(0.3)
        extra = socket.create_connection(("127.0.0.1", port), timeout=5)
        extra.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        answer = extra.recv(4096)
        assert answer.startswith(b"HTTP/1.1 503") and b"Retry-After" in answer
        for s in (*idle, extra):
            s.close()
        time.sleep(0.3)
        assert Client(port, None).request("GET", "/api/songs")[0] == 200  # freed again
    finally:
        _stop(srv)


def test_slow_clients_are_timed_out(tmp_path):
    from dancegraph.web.server import ServerConfig

    srv = _serve(ServerConfig(port=0, graph=object(), client_timeout=0.5, video=False,
                              work_dir=tmp_path / "w"), dance_fn=FakeDance())
    try:
        s = socket.create_connection(("127.0.0.1", srv.server_address[1]), timeout=10)
        s.sendall(b"GET /api/songs HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # ... and stalls
        t0 = time.monotonic()
        data = s.recv(4096)
        waited = time.monotonic() - t0
        assert data == b"" or data.startswith(b"HTTP/1.1 408")  # closed by the server
        assert waited < 9  # not the client's own 10 s timeout
        s.close()
    finally:
        _stop(srv)


def test_listen_backlog_is_large():
    from dancegraph.web.server import DanceServer

    assert DanceServer.request_queue_size >= 128


# -------------------------------------------------------------- serve and its folder
def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ, DANCEGRAPH_CACHE=str(cache), PYTHONPATH=str(ROOT / "src"))
    env.pop("DANCEGRAPH_WEB_LOG", None)
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("port", ["busy", "80000", "-1"])
def test_serve_on_a_bad_port_is_one_line_and_leaks_nothing(tmp_path, port):
    cache = tmp_path / "cache"
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    try:
        p = str(holder.getsockname()[1]) if port == "busy" else port
        r = subprocess.run([sys.executable, "-m", "dancegraph", "serve", "--port", p,
                            "--no-video"], capture_output=True, text=True, timeout=120,
                           env=_env(cache))
    finally:
        holder.close()
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert p in lines[0] or "port" in lines[0]
    web = cache / "web"
    assert not web.exists() or not list(web.glob("run-*"))


_SCRIPT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import dancegraph.web.app as app_mod
    from dancegraph.web.server import ServerConfig, serve

    def slow_dance(audio, out_dir, *, on_progress=None, **kw):
        out = Path(out_dir); out.mkdir(parents=True, exist_ok=True)
        (out / "partial.tmp").write_bytes(b"x")
        for i in range(600):
            on_progress(i / 600, "choreographing")
            time.sleep(0.1)
        (out / "dance.bvh").write_text("HIERARCHY\\n")
        return {"bvh": out / "dance.bvh"}

    app_mod.run_dance = slow_dance
    serve(ServerConfig(port=int(sys.argv[1]), graph=object(), video=False))
""")


def _spawn(tmp_path: Path, cache: Path, port: int):
    script = tmp_path / "serve_slow.py"
    script.write_text(_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), str(port)], env=_env(cache),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert "serving on" in line, line + proc.stderr.read()
    return proc


def _token(port: int) -> str:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/config", timeout=30) as r:
        return json.loads(r.read())["token"]


def test_work_folder_lives_in_the_cache_and_a_killed_servers_is_removed(tmp_path):
    cache = tmp_path / "cache"
    port = _free_port()
    proc = _spawn(tmp_path, cache, port)
    try:
        c = Client(port, _token(port))
        assert c.upload(_wav_bytes(3.0))[0] == 201
        runs = list((cache / "web").glob("run-*"))
        assert len(runs) == 1 and list(runs[0].rglob("audio.wav"))
        assert (cache / "web" / "CACHEDIR.TAG").read_text().startswith(
            "Signature: 8a477f597d28d172789f06886806bc55")
    finally:
        proc.kill()
        proc.wait(30)
    assert runs[0].exists()  # SIGKILL: nothing could clean up ...
    port = _free_port()
    proc = _spawn(tmp_path, cache, port)
    try:
        assert not runs[0].exists()  # ... so the next start removed it
        assert len(list((cache / "web").glob("run-*"))) == 1
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    assert not list((cache / "web").glob("run-*"))  # SIGTERM cleans up at once


def test_ctrl_c_waits_for_running_jobs_and_a_second_stops_at_once(tmp_path):
    cache = tmp_path / "cache"
    port = _free_port()
    proc = _spawn(tmp_path, cache, port)
    try:
        c = Client(port, _token(port))
        status, body = c.json("POST", "/api/dance", {"song": "demo", "seed": 1})
        assert status == 202
        for _ in range(100):
            if c.json("GET", f"/api/jobs/{body['job']}")[1]["status"] == "running":
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        line = proc.stderr.readline()
        assert "waiting for 1 running job" in line and "Ctrl-C again" in line, line
        assert proc.poll() is None  # still waiting for the job
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(15) != 0
        assert "stopping now" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    assert not list((cache / "web").glob("run-*"))


# ------------------------------------------------------------- upload messages, stages
@pytest.mark.parametrize("data, words", [
    (b"", ["empty", "WAV, FLAC, Ogg or MP3"]),
    (b"\0\0\0\x20ftypM4A \0\0\0\0M4A mp42isom" + bytes(2000), ["M4A", "convert"]),
])
def test_empty_and_m4a_uploads_get_a_clear_message(client, server, data, words):
    before = set((server.app.work / "songs").iterdir())
    status, body = client.upload(data, "tune.m4a")
    assert status == 415, body
    assert all(w in body["error"] for w in words) and "tune.m4a" in body["error"], body
    assert set((server.app.work / "songs").iterdir()) == before


def test_dance_status_reports_its_stages(client):
    status, body = client.json("POST", "/api/dance", {"song": "demo", "seed": 0})
    st = client.wait(body["job"])
    names = [s["name"] for s in st["stages"]]
    assert names[:2] == ["loading the motion graph", "reading the song"]
    assert "choreographing" in names and "writing the dance" in names
    starts = [s["start"] for s in st["stages"]]
    assert starts == sorted(starts) and 0 < starts[-1] < 1


def test_search_parameters_go_through_search_params(client, fake):
    from dancegraph.synth.params import SearchParams

    status, body = client.json("POST", "/api/dance",
                               {"song": "demo", "params": {"w_beats": 2}})
    assert status == 400
    assert body["error"] == "unknown search parameter 'w_beats' (did you mean 'w_beat'?)"
    status, body = client.json("POST", "/api/dance", {"song": "demo", "params": {"beam": 0}})
    assert status == 400 and "beam" in body["error"]
    try:
        SearchParams(beam=0)
    except Exception as exc:  # the very message of the API
        assert body["error"] == str(exc)
    assert client.json("POST", "/api/dance", {"song": "demo", "params": [1]})[0] == 400
    status, body = client.json("POST", "/api/dance", {"song": "demo", "params": {"beam": 4}})
    assert status == 202
    client.wait(body["job"])
    status, cfg = client.json("GET", "/api/config")
    assert cfg["search_params"]["beam"] == SearchParams().beam
    assert cfg["limits"]["tempo_rate"] == [0.25, 4.0]


@pytest.mark.parametrize("field, value", [("preset", ["paper"]), ("preset", {"a": 1}),
                                          ("source", ["grid"]), ("tracker", ["paper"])])
def test_a_beats_field_of_the_wrong_type_is_400_naming_it(client, field, value):
    # {"preset": ["paper"]} was a 500 'internal error: TypeError' (a list is unhashable)
    status, body = client.json("POST", "/api/dance", {"song": "demo", field: value})
    assert status == 400 and field in body["error"], body


def test_an_unknown_query_parameter_is_named_once(client):
    # it said "unknown analysis parameter parameter 'zz'"
    status, body = client.json("GET", "/api/songs/demo/analysis?zz=1")
    assert status == 400, body
    assert body["error"].startswith("unknown analysis parameter 'zz' (valid: beats_file,")


@pytest.mark.parametrize("request_bytes, status", [
    (b"PUT /api/dance HTTP/1.1\r\nHost: localhost\r\nContent-Length: 0\r\n\r\n", 405),
    (b"OPTIONS /api/dance HTTP/1.1\r\nHost: localhost\r\n\r\n", 405),
    (b"PATCH /api/nowhere HTTP/1.1\r\nHost: localhost\r\n\r\n", 404),
    (b"BREW /api/dance HTTP/1.1\r\nHost: localhost\r\n\r\n", 501),
    (b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 414),
    (b"GET /api/config HTTP/1.1\r\nHost: localhost\r\n" + b"X-A: b\r\n" * 200 + b"\r\n", 431),
])
def test_requests_refused_before_routing_get_a_json_error(server, request_bytes, status):
    # PUT/OPTIONS/PATCH were 501 'Unsupported method' and these an HTML error page
    with socket.create_connection(("127.0.0.1", server.server_address[1]), timeout=10) as s:
        s.sendall(request_bytes)
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    assert head.split(b"\r\n")[0].split(b" ")[1] == str(status).encode(), head
    assert b"application/json" in head and "error" in json.loads(body), data[:300]


def test_a_tempo_region_after_the_song_says_so(client):
    # it said 'select a region of at least 0.25 s' for 40-45 s of the 30.5 s demo song
    status, body = client.json("POST", "/api/songs/demo/tempo",
                               {"start": 40, "end": 45, "rate": 1.2})
    assert status == 400 and body["error"] == "the region starts after the song's end (30.50 s)"


def test_a_body_that_takes_no_keys_says_so(client, fake):
    # 'unknown video request parameter 'x' (valid: )'
    _, up = client.upload(_wav_bytes(3.0))
    _, d = client.json("POST", "/api/dance", {"song": up["song"]["id"]})
    client.wait(d["job"])
    status, body = client.json("POST", f"/api/jobs/{d['job']}/video", {"x": 1})
    assert status == 400 and body["error"] == "unknown video request parameter 'x' (it takes none)"


def test_a_dance_error_about_the_uploaded_beats_names_the_upload(tmp_path):
    # the job's error gave the server's own path: '/…/web/run-…/beats/bt-….beats: time
    # 17.097 s is after the end of the song'
    from dancegraph.errors import InputError
    from dancegraph.web.server import ServerConfig

    def dance_fn(audio, out_dir, *, beats_file=None, **kw):
        raise InputError("time 9 s is after the end of the song", path=beats_file)

    cfg = ServerConfig(port=0, graph=object(), video=False, work_dir=tmp_path / "work")
    srv = _serve(cfg, dance_fn=dance_fn)
    try:
        c = Client(srv.server_address[1], srv.app.csrf_token)
        _, up = c.upload(_wav_bytes(3.0))
        status, _, body = c.request("POST", "/api/beats", b"0.5\n1.0\n9.0\n",
                                    {"X-Filename": "other song.beats"})
        assert status == 201, body
        bf = json.loads(body)["id"]
        _, d = c.json("POST", "/api/dance", {"song": up["song"]["id"], "source": "file",
                                             "beats_file": bf})
        st = c.wait(d["job"])
        assert st["status"] == "error"
        assert st["error"] == "other song.beats: time 9 s is after the end of the song", st
    finally:
        _stop(srv)


def test_a_songs_file_that_does_not_decode_leaves_the_list_working(tmp_path, fake):
    # one junk .wav in --songs made GET /api/songs a 422 'cannot decode junk.wav (...)':
    # the page had no songs at all
    from dancegraph.web.server import ServerConfig

    songs = tmp_path / "songs"
    songs.mkdir()
    (songs / "good.wav").write_bytes(_wav_bytes(3.0))
    (songs / "junk.wav").write_bytes(b"junk")
    cfg = ServerConfig(port=0, graph=object(), video=False, songs_dir=songs,
                       work_dir=tmp_path / "work")
    srv = _serve(cfg, dance_fn=fake)
    try:
        c = Client(srv.server_address[1], srv.app.csrf_token)
        status, body = c.json("GET", "/api/songs")
        assert status == 200, body
        assert [s["name"] for s in body["songs"]] == ["demo song (synthesised)", "good.wav"]
        assert [u["name"] for u in body["unreadable"]] == ["junk.wav"]
        assert "cannot decode junk.wav" in body["unreadable"][0]["error"]
    finally:
        _stop(srv)


def test_the_page_sets_no_data_as_markup():
    """Names from the user's library (style tags, clip names) reach the page; no script of
    the page may put a value into ``innerHTML`` / ``outerHTML`` / ``insertAdjacentHTML``
    (a style tag ``<img onerror=...>`` in library.json ran as script in the style menu):
    every markup assignment is a constant string."""
    import re

    from dancegraph.web import server

    static = Path(server.__file__).resolve().parent / "static"
    bad = []
    for js in sorted(static.glob("*.js")):
        text = js.read_text("utf-8")
        for m in re.finditer(r"(innerHTML|outerHTML)\s*\+?=|insertAdjacentHTML\(", text):
            stmt = text[m.end():text.find(";", m.end())]
            # a constant: only quoted literals without interpolation, joined by +
            parts = re.sub(r"'[^'\n]*'|\"[^\"\n]*\"", "", stmt)
            if "${" in stmt or re.sub(r"[\s+]", "", parts):
                line = text.count("\n", 0, m.start()) + 1
                bad.append(f"{js.name}:{line}: {stmt.strip()[:60]}")
    assert not bad, bad
