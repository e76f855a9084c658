"""The web server: routes, upload safety, tempo edits, the job pool, 20 concurrent dances.

A real :class:`~dancegraph.web.server.DanceServer` runs on 127.0.0.1 in a thread;
requests go over HTTP with urllib. Dances run the real pipeline
(:func:`dancegraph.pipeline.run_dance`) on a motion graph built from a small
library (CMU 05_02 to 05_10, symlinked from the shared data) and on short
excerpts of shared songs, so the whole file stays fast.
"""

from __future__ import annotations

import io
import json
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, MUSIC, require_path, require_tool

EXCERPT_SONGS = ("annotated/gtzan_disco.00000.wav", "annotated/gtzan_pop.00001.wav",
                 "annotated/gtzan_rock.00002.wav", "midi/openmsx_city_blues_redfarn_0s-30s.wav")


# ------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def small_library(tmp_path_factory) -> Path:
    """A nine-clip CMU library (05_02-05_10) folder (symlinks to the shared files)."""
    d = tmp_path_factory.mktemp("lib9")
    for name in ("05.asf", *(f"05_{i:02d}.amc" for i in range(2, 11))):
        (d / name).symlink_to(require_path(CMU / name))
    return d


@pytest.fixture(scope="module")
def small_graph(small_library):
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library

    return build_graph(load_library(small_library), cache=False)


def _excerpt(src: Path, out: Path, start: float, seconds: float) -> Path:
    from dancegraph.audio.io import load_audio, save_audio

    y, sr = load_audio(src)
    a = int(start * sr)
    return save_audio(out, y[a:a + int(seconds * sr)], sr)


@pytest.fixture(scope="module")
def excerpts(tmp_path_factory) -> list[Path]:
    """Twenty real song excerpts of distinct lengths (4.0, 4.3, ..., 9.7 s)."""
    d = tmp_path_factory.mktemp("excerpts")
    out = []
    for i in range(20):
        src = require_path(MUSIC / EXCERPT_SONGS[i % len(EXCERPT_SONGS)])
        out.append(_excerpt(src, d / f"song{i:02d}.wav", 1.0 + 0.5 * (i // 4), 4.0 + 0.3 * i))
    return out


class Client:
    """A tiny HTTP client for the server under test."""

    def __init__(self, url: str, token: str | None = None) -> None:
        self.url = url
        self.token = token
        if token is None:  # what the page does: read the request token from /api/config
            with urllib.request.urlopen(url + "/api/config", timeout=60) as r:
                self.token = json.loads(r.read())["token"]

    def request(self, method: str, path: str, body: bytes | None = None,
                headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
        headers = dict(headers or {})
        if method not in ("GET", "HEAD") and self.token:
            headers.setdefault("X-DanceGraph-Token", self.token)
        req = urllib.request.Request(self.url + path, data=body, method=method,
                                     headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return r.status, dict(r.headers), r.read()
        except urllib.error.HTTPError as e:
            return e.code, dict(e.headers), e.read()

    def json(self, method: str, path: str, obj=None, **kw):
        body = None if obj is None else json.dumps(obj).encode()
        status, _, data = self.request(method, path, body,
                                       {"Content-Type": "application/json"} if body else None)
        return status, json.loads(data or b"null")

    def upload(self, path: Path | bytes, name: str = "song.wav"):
        data = path if isinstance(path, bytes) else Path(path).read_bytes()
        status, _, body = self.request("POST", "/api/upload", data, {"X-Filename": name})
        return status, json.loads(body)

    def wait(self, job: str, timeout: float = 180.0) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            status, st = self.json("GET", f"/api/jobs/{job}")
            assert status == 200, st
            if st["status"] in ("done", "error"):
                return st
            time.sleep(0.1)
        raise AssertionError(f"job {job} did not finish in {timeout} s")


def _start(config, **kw):
    from dancegraph.web.server import make_server

    srv = make_server(config, **kw)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def _stop(srv) -> None:
    srv.shutdown()
    srv.server_close()


@pytest.fixture(scope="module")
def server(small_graph, tmp_path_factory):
    from dancegraph.web.server import ServerConfig

    cfg = ServerConfig(port=0, graph=small_graph, jobs=2, max_upload_mb=4,
                       max_duration=30, max_pending=40,
                       work_dir=tmp_path_factory.mktemp("webwork"))
    srv = _start(cfg)
    yield srv
    _stop(srv)


@pytest.fixture()
def client(server) -> Client:
    return Client(f"http://127.0.0.1:{server.server_address[1]}")


def _wav_bytes(seconds: float, sr: int = 8000) -> bytes:
    import soundfile as sf

    t = np.arange(int(seconds * sr)) / sr
    y = (0.3 * np.sin(2 * np.pi * 440 * t) * (np.sin(2 * np.pi * 2 * t) > 0)).astype(np.float32)
    buf = io.BytesIO()
    sf.write(buf, y, sr, format="WAV", subtype="PCM_16")
    return buf.getvalue()


# ----------------------------------------------------------------------------- the page
def test_binds_loopback_by_default():
    from dancegraph.web.server import ServerConfig

    assert ServerConfig().host == "127.0.0.1"


def test_page_and_assets_are_served_locally(client):
    status, headers, body = client.request("GET", "/")
    assert status == 200 and headers["Content-Type"].startswith("text/html")
    html = body.decode()
    assert "/static/app.js" in html and "/static/vendor/three.module.js" in html
    assert "http://" not in html and "https://" not in html  # no CDN
    status, _, js = client.request("GET", "/static/app.js")
    assert status == 200 and b"window.dancegraph" in js and b"currentTime" in js
    for name in ("three.module.js", "three.core.js", "BVHLoader.js", "OrbitControls.js"):
        status, headers, body = client.request("GET", f"/static/vendor/{name}")
        assert status == 200 and headers["Content-Type"].startswith("text/javascript"), name
        assert len(body) > 1000
    status, cfg = client.json("GET", "/api/config")
    assert status == 200 and cfg["assets_missing"] == [] and cfg["max_duration"] == 30


@pytest.mark.parametrize("path", ["/static/../server.py", "/static/%2e%2e/server.py",
                                  "/static/vendor/../../server.py", "/static/server.py",
                                  "/static/vendor/package.json", "/api/jobs/../../etc",
                                  "/api/songs/..%2f..%2fetc/audio", "/nope"])
def test_no_path_outside_the_served_files(client, path):
    status, _, body = client.request("GET", path)
    assert status == 404, (path, body)


def test_keep_alive_connection_survives_head_and_errors(server):
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=10)
    conn.request("HEAD", "/static/style.css")
    r = conn.getresponse()
    assert r.status == 200 and r.read() == b"" and int(r.headers["Content-Length"]) > 100
    conn.request("GET", "/nope")
    r = conn.getresponse()
    assert r.status == 404 and b"not found" in r.read()
    conn.request("GET", "/static/style.css")  # same socket: a full body again
    r = conn.getresponse()
    assert r.status == 200 and len(r.read()) == int(r.headers["Content-Length"]) > 100
    conn.close()


def test_foreign_host_header_is_refused(client):
    status, _, body = client.request("GET", "/api/songs", headers={"Host": "evil.example:80"})
    assert status == 421 and b"Host" in body


def test_missing_assets_give_a_clear_error(tmp_path, monkeypatch):
    from dancegraph.web.server import AssetsMissingError, ServerConfig, make_server

    monkeypatch.setenv("DANCEGRAPH_WEB_VENDOR", str(tmp_path / "nothing"))
    with pytest.raises(AssetsMissingError, match="python -m dancegraph.web.assets"):
        make_server(ServerConfig(port=0))


def test_asset_check_command(tmp_path, monkeypatch, capsys):
    from dancegraph.web import assets

    assert assets.main(["--check"]) == 0
    assert assets.main(["--check", "--dest", str(tmp_path)]) == 1
    assert "BVHLoader.js" in capsys.readouterr().err
    assert assets.three_version().count(".") == 2  # an exact pin like 0.187.0
    lock = json.loads((Path(assets.__file__).parent / "package-lock.json").read_text())
    assert lock["packages"]["node_modules/three"]["version"] == assets.three_version()


# --------------------------------------------------------------------------- uploads
def test_upload_is_decoded_and_stored_under_a_generated_name(client, server, excerpts):
    status, body = client.upload(excerpts[0], name="../../../etc/passwd.wav")
    assert status == 201, body
    song = body["song"]
    assert song["name"] == "passwd.wav" and song["kind"] == "upload"
    assert song["duration"] == pytest.approx(4.0, abs=0.01)
    stored = server.app.songs.get(song["id"]).path
    assert stored.name == "audio.wav"
    assert stored.resolve().is_relative_to(server.app.work.resolve())
    status, headers, audio = client.request("GET", f"/api/songs/{song['id']}/audio")
    assert status == 200 and audio[:4] == b"RIFF" and headers["Accept-Ranges"] == "bytes"
    status, headers, part = client.request("GET", f"/api/songs/{song['id']}/audio",
                                           headers={"Range": "bytes=100-199"})
    assert status == 206 and part == audio[100:200]
    assert headers["Content-Range"] == f"bytes 100-199/{len(audio)}"


def test_upload_too_large_is_refused_before_reading(server):
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=10)
    conn.putrequest("POST", "/api/upload")
    conn.putheader("X-DanceGraph-Token", server.app.csrf_token)
    conn.putheader("Content-Length", str(100 * 1024 * 1024))  # declared 100 MiB, cap 4
    conn.endheaders()
    conn.send(b"RIFF" + b"\0" * 1000)  # the server answers without waiting for the rest
    r = conn.getresponse()
    assert r.status == 413 and b"4 MiB" in r.read()
    conn.close()


def test_upload_too_long_is_refused(client):
    status, body = client.upload(_wav_bytes(31.0))  # 0.5 MB, but over 30 s
    assert status == 413 and "30" in body["error"]


@pytest.mark.parametrize("data, code", [(b"hello world" * 100, 415),
                                        (b"RIFF" + bytes(range(256)) * 8, 422),
                                        (b"OggS" + b"\x00garbage" * 50, 422)])
def test_upload_that_is_not_audio_is_refused(client, server, data, code):
    before = set((server.app.work / "songs").iterdir())
    status, body = client.upload(data)
    assert status == code and body["error"]
    assert set((server.app.work / "songs").iterdir()) == before  # nothing left behind


def test_upload_needs_content_length(server):
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=10)
    conn.putrequest("POST", "/api/upload")
    conn.putheader("X-DanceGraph-Token", server.app.csrf_token)
    conn.endheaders()
    r = conn.getresponse()
    assert r.status == 411
    conn.close()


def test_analysis_gives_waveform_and_beats(client, excerpts):
    _, body = client.upload(excerpts[0])
    status, a = client.json("GET", f"/api/songs/{body['song']['id']}/analysis")
    assert status == 200
    peaks = np.asarray(a["peaks"])
    assert peaks.shape == (1200, 2) and np.all(peaks[:, 0] <= peaks[:, 1])
    assert np.abs(peaks).max() <= 1.0 and np.abs(peaks).max() > 0.05
    beats = np.asarray(a["beats"])
    assert len(beats) >= 4 and np.all(np.diff(beats) > 0) and beats[-1] <= 4.0
    assert 60 <= a["bpm"] <= 200  # disco excerpt at about 115 bpm (or a metrical multiple)


def test_tempo_edit_makes_a_new_song(client, excerpts):
    _, body = client.upload(excerpts[0])
    sid = body["song"]["id"]
    status, body = client.json("POST", f"/api/songs/{sid}/tempo",
                               {"start": 1.0, "end": 3.0, "rate": 1.6})
    assert status == 201, body
    new = body["song"]
    assert new["kind"] == "edit" and new["edits"] == ["1.000-3.000:1.6000"]
    assert new["duration"] == pytest.approx(4.0 - 2.0 + 2.0 / 1.6, abs=0.03)
    status, _, audio = client.request("GET", f"/api/songs/{new['id']}/audio")
    assert status == 200 and audio[:4] == b"RIFF"
    for bad in ({"start": 3, "end": 1, "rate": 1.2}, {"start": 0, "end": 2, "rate": 9},
                {"start": 0, "end": 2}, {"start": "x", "end": 2, "rate": 1},
                {"start": 0, "end": 2, "rate": 1.1, "bpm": 120}):
        status, body = client.json("POST", f"/api/songs/{sid}/tempo", bad)
        assert status == 400 and body["error"], bad
    status, _ = client.json("POST", "/api/songs/up-doesnotexist/tempo",
                            {"start": 0, "end": 1, "rate": 1.2})
    assert status == 404


def test_dance_of_a_tempo_edited_song(client, excerpts, tmp_path):
    """Edits stay in the original's seconds; the dance follows run_dance's edited audio."""
    from dancegraph.audio.io import load_audio
    from dancegraph.motion.io import load_motion

    _, body = client.upload(excerpts[6])                     # 5.8 s
    sid = body["song"]["id"]
    _, body = client.json("POST", f"/api/songs/{sid}/tempo", {"start": 1, "end": 3, "rate": 2})
    once = body["song"]
    assert once["duration"] == pytest.approx(4.8, abs=0.03)
    # 3.5-4.5 s of the edited song is 4.5-5.5 s of the original
    status, body = client.json("POST", f"/api/songs/{once['id']}/tempo",
                               {"start": 3.5, "end": 4.5, "rate": 0.5})
    assert status == 201, body
    twice = body["song"]
    assert twice["edits"] == ["1.000-3.000:2.0000", "4.500-5.500:0.5000"]
    assert twice["duration"] == pytest.approx(4.8 + 1.0, abs=0.03)
    status, body = client.json("POST", f"/api/songs/{twice['id']}/tempo",
                               {"start": 1.2, "end": 1.8, "rate": 1.5})
    assert status == 400 and "overlaps" in body["error"]

    _, body = client.json("POST", "/api/dance", {"song": twice["id"], "seed": 2})
    st = client.wait(body["job"])
    assert st["status"] == "done", st
    assert st["files"]["audio"].startswith(f"/api/jobs/{st['id']}/files/")
    status, _, wav = client.request("GET", st["files"]["audio"])
    assert status == 200
    (tmp_path / "a.wav").write_bytes(wav)
    y, sr = load_audio(tmp_path / "a.wav")
    _, _, ours = client.request("GET", f"/api/songs/{twice['id']}/audio")
    (tmp_path / "b.wav").write_bytes(ours)
    y2, _ = load_audio(tmp_path / "b.wav")
    np.testing.assert_array_equal(y, y2)  # what the page plays == what was danced to
    _, _, bvh = client.request("GET", st["files"]["bvh"])
    (tmp_path / "d.bvh").write_bytes(bvh)
    m = load_motion(tmp_path / "d.bvh")
    assert abs(m.n_frames / m.fps - len(y) / sr) < 0.1


def test_bad_dance_requests(client):
    assert client.json("POST", "/api/dance", {"song": "../x"})[0] == 400
    assert client.json("POST", "/api/dance", {"song": "up-nothere"})[0] == 404
    assert client.json("POST", "/api/dance", {"song": "demo", "seed": "x"})[0] == 400
    status, _, _ = client.request("POST", "/api/dance", b"not json",
                                  {"Content-Type": "application/json"})
    assert status == 400
    assert client.json("GET", "/api/jobs/0123456789abcdef")[0] == 404


def test_graph_from_a_file_or_a_library_folder(small_graph, small_library, tmp_path):
    from dancegraph.web.server import DanceApp, ServerConfig

    small_graph.save(tmp_path / "g.graph", force=True)
    for cfg in (ServerConfig(graph=tmp_path / "g.graph", work_dir=tmp_path / "w1"),
                ServerConfig(library=small_library, work_dir=tmp_path / "w2")):
        app = DanceApp(cfg)
        try:
            g = app.graph()
            assert g is app.graph()  # loaded once
            assert g.clip_names == small_graph.clip_names
            assert len(g.segments) == len(small_graph.segments)
        finally:
            app.close()


# ----------------------------------------------------------------------------- jobs
def test_job_pool_is_bounded_and_expires(tmp_path):
    from dancegraph.web.jobs import JobManager, QueueFullError

    jm = JobManager(tmp_path / "jobs", workers=2, max_pending=3, ttl=0.0)
    gate = threading.Event()
    running = []

    def work(folder, progress):
        running.append(folder)
        (folder / "out.txt").write_text("x")
        progress(0.5, "half")
        gate.wait(10)
        return {"n": len(running)}

    jobs = [jm.submit("t", work) for _ in range(3)]
    with pytest.raises(QueueFullError):
        jm.submit("t", work)
    time.sleep(0.3)
    assert len(running) == 2  # two workers, the third waits
    assert {j.status for j in jobs} == {"running", "queued"}
    gate.set()
    for j in jobs:
        assert jm.wait(j.id).status == "done"
    assert all(j.folder.name == j.id and len(j.id) == 16 for j in jobs)
    removed = jm.cleanup(now=time.time() + 1)
    assert sorted(removed) == sorted(j.id for j in jobs)
    assert not any(j.folder.exists() for j in jobs) and jm.get(jobs[0].id) is None
    jm.shutdown()


def test_job_errors_are_reported(tmp_path):
    from dancegraph.errors import SearchError
    from dancegraph.web.jobs import JobManager

    jm = JobManager(tmp_path / "jobs", workers=1)

    def fails(folder, progress):
        raise SearchError("no path through the graph")

    job = jm.wait(jm.submit("t", fails).id)
    assert job.status == "error" and job.error == "no path through the graph"
    jm.shutdown()


# ---------------------------------------------------------------------------- dances
def test_dance_of_the_demo_song(client, tmp_path):
    from dancegraph.motion.io import load_motion

    status, body = client.json("GET", "/api/songs")
    assert status == 200 and body["songs"][0]["id"] == "demo"
    demo_seconds = body["songs"][0]["duration"]
    status, body = client.json("POST", "/api/dance", {"song": "demo", "seed": 3})
    assert status == 202
    st = client.wait(body["job"])
    assert st["status"] == "done" and st["progress"] == 1.0, st
    assert set(st["files"]) >= {"bvh", "report", "audio"}
    status, headers, bvh = client.request("GET", st["files"]["bvh"])
    assert status == 200 and bvh.startswith(b"HIERARCHY")
    assert 'filename="dance.bvh"' in headers["Content-Disposition"]
    (tmp_path / "d.bvh").write_bytes(bvh)
    m = load_motion(tmp_path / "d.bvh")
    assert abs(m.n_frames / m.fps - demo_seconds) < 0.15
    status, _, report = client.request("GET", st["files"]["report"])
    assert status == 200 and json.loads(report) == st["report"]


def test_dance_with_search_parameters(client):
    """A dance request's ``params`` reach the search (a narrower beam, another dance)."""
    bvhs = []
    for params in ({}, {"beam": 8, "w_beat": 0.0}):
        status, body = client.json("POST", "/api/dance",
                                   {"song": "demo", "seed": 4, "params": params})
        assert status == 202, body
        st = client.wait(body["job"])
        assert st["status"] == "done", st.get("error")
        bvhs.append(client.request("GET", st["files"]["bvh"])[2])
    assert bvhs[0].startswith(b"HIERARCHY") and bvhs[0] != bvhs[1]


def test_twenty_concurrent_dances(client, excerpts, tmp_path):
    """20 dance requests at once -> 20 complete, correct, independent results."""
    from dancegraph.audio.io import load_audio
    from dancegraph.motion.io import load_motion

    durations = [len(y) / sr for y, sr in (load_audio(p) for p in excerpts)]
    with ThreadPoolExecutor(20) as pool:
        uploads = list(pool.map(lambda p: client.upload(p, p.name), excerpts))
    assert all(s == 201 for s, _ in uploads), uploads
    ids = [b["song"]["id"] for _, b in uploads]
    seeds = list(range(20))
    seeds[10] = seeds[0]
    ids[10] = ids[0]  # a repeat request: must give the very same dance
    durations[10] = durations[0]
    t0 = time.monotonic()
    with ThreadPoolExecutor(20) as pool:
        posted = list(pool.map(lambda a: client.json("POST", "/api/dance",
                                                     {"song": a[0], "seed": a[1]}),
                               zip(ids, seeds, strict=True)))
        assert all(s == 202 for s, _ in posted), posted
        states = list(pool.map(lambda p: client.wait(p[1]["job"]), posted))
    elapsed = time.monotonic() - t0
    print(f"20 concurrent dances: {elapsed:.1f} s")
    bvhs = []
    for i, st in enumerate(states):
        assert st["status"] == "done", (i, st)
        assert st["song"] == ids[i] and st["seed"] == seeds[i]
        status, _, bvh = client.request("GET", st["files"]["bvh"])
        assert status == 200
        path = tmp_path / f"dance{i}.bvh"
        path.write_bytes(bvh)
        m = load_motion(path)
        seconds = m.n_frames / m.fps
        # each dance covers its own song (the songs differ by 0.3 s, frames by 1/30 s)
        assert abs(seconds - durations[i]) < 0.15, (i, seconds, durations[i])
        assert np.all(np.isfinite(m.root_positions)) and np.all(np.isfinite(m.rotations))
        status, _, report = client.request("GET", st["files"]["report"])
        assert status == 200 and json.loads(report)
        bvhs.append(bvh)
    assert bvhs[10] == bvhs[0]
    assert len(set(bvhs)) == 19


def test_mp4_export_of_a_dance(client, excerpts):
    """Make MP4: the render job muxes the dance with its song (needs ffmpeg)."""
    require_tool("ffmpeg")
    _, body = client.upload(excerpts[0])
    _, body = client.json("POST", "/api/dance", {"song": body["song"]["id"], "seed": 5})
    dance = client.wait(body["job"])
    assert dance["status"] == "done", dance
    assert client.json("POST", "/api/jobs/0123456789abcdef/video", {})[0] == 404
    status, body = client.json("POST", f"/api/jobs/{dance['id']}/video", {})
    assert status == 202, body
    video = client.wait(body["job"], timeout=300)
    assert video["status"] == "done", video
    status, headers, mp4 = client.request("GET", video["files"]["mp4"])
    assert status == 200 and headers["Content-Type"] == "video/mp4"
    assert mp4[4:8] == b"ftyp" and len(mp4) > 10_000


def test_serve_command_starts_and_answers(tmp_path):
    """`dancegraph serve --port 0` listens on 127.0.0.1 and prints its URL."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "dancegraph", "serve", "--port", "0",
                             "--no-video", "--songs", str(require_path(MUSIC / "midi"))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "serving on http://localhost:" in line, line + proc.stderr.read()
        url = line.split("serving on ", 1)[1].split()[0]
        c = Client(url.replace("localhost", "127.0.0.1"))
        status, body = c.json("GET", "/api/songs")
        assert status == 200
        library = [s for s in body["songs"] if s["kind"] == "library"]
        assert {s["name"] for s in library} == {p.name for p in (MUSIC / "midi").glob("*.wav")}
        assert all(s["id"].startswith("lib-") for s in library)
        status, _, audio = c.request("GET", f"/api/songs/{library[0]['id']}/audio")
        assert status == 200 and audio[:4] == b"RIFF"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_serve_command_rejects_bad_limits(capsys):
    from dancegraph.cli import main

    assert main(["serve", "--jobs", "0"]) == 2
    assert "--jobs" in capsys.readouterr().err


def test_serve_refuses_a_graph_or_library_that_is_not_there(tmp_path, capsys):
    """`serve --graph typo.graph` (or --library) started serving, and every dance then
    failed; it is refused before the server starts."""
    from dancegraph.cli import main

    missing = tmp_path / "typo.graph"
    assert main(["serve", "--graph", str(missing), "--port", "0", "--no-video"]) == 2
    assert capsys.readouterr().err == \
        f"dancegraph: error: {missing}: --graph: no such graph file\n"
    assert main(["serve", "--library", str(tmp_path / "lib"), "--port", "0"]) == 2
    assert "--library: no such library folder or graph file" in capsys.readouterr().err
    # a file that is not a graph (a dance.bvh) also started serving, every dance then
    # failing with 'not a dancegraph motion graph'
    bvh = tmp_path / "dance.bvh"
    bvh.write_text("HIERARCHY\n")
    assert main(["serve", "--graph", str(bvh), "--port", "0", "--no-video"]) == 2
    assert capsys.readouterr().err == \
        f"dancegraph: error: {bvh}: not a dancegraph motion graph (not an npz archive)\n"
    assert main(["serve", "--library", str(bvh), "--port", "0", "--no-video"]) == 2
    assert capsys.readouterr().err == \
        f"dancegraph: error: {bvh}: not a dancegraph motion graph (not an npz archive)\n"
    # --songs naming one song said 'songs folder not found' of a file that is there
    assert main(["serve", "--songs", str(bvh), "--port", "0", "--no-video"]) == 2
    assert capsys.readouterr().err == \
        f"dancegraph: error: {bvh}: is a file: --songs takes a folder of songs\n"


def test_serve_workers_is_renamed_jobs(capsys):
    """Issue 15: --workers means Dask workers; the web app's concurrency is --jobs."""
    from dancegraph.cli import main

    assert main(["serve", "--workers", "3"]) == 2
    err = capsys.readouterr().err
    assert "--jobs 3" in err and "Traceback" not in err
    assert err.count("\n") == 1
