"""The page as a person (and a hostile page) uses it: Playwright in Debian's chromium.

The app serves on 127.0.0.1 with a graph of nine CMU clips; dances run the real
pipeline, held at a gate where a test needs a dance to stay running. Every check reads
the page through ``window.dancegraph`` or the DOM, and the server through HTTP.
"""

from __future__ import annotations

import http.server
import json
import threading
import time
import urllib.request

import pytest
from conftest import CMU, MUSIC, require_module, require_path, require_tool
from test_web_browser import CHROMIUM_FLAGS

SONG = "annotated/gtzan_disco.00000.wav"


class GatedDance:
    """run_dance, held before it starts while ``gate`` is clear (progress still polled)."""

    def __init__(self) -> None:
        from dancegraph.pipeline import run_dance

        self.run_dance = run_dance
        self.gate = threading.Event()
        self.gate.set()

    def __call__(self, audio, out_dir, *, on_progress=None, **kw):
        while not self.gate.wait(0.05):
            on_progress(0.0, "waiting")  # a cancelled job stops here
        return self.run_dance(audio, out_dir, on_progress=on_progress, **kw)


@pytest.fixture(scope="module")
def gated():
    return GatedDance()


@pytest.fixture(scope="module")
def web(tmp_path_factory, gated):
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library
    from dancegraph.web.app import DanceApp
    from dancegraph.web.server import ServerConfig, make_server

    lib = tmp_path_factory.mktemp("lib9")
    for name in ("05.asf", *(f"05_{i:02d}.amc" for i in range(2, 11))):
        (lib / name).symlink_to(require_path(CMU / name))
    graph = build_graph(load_library(lib), cache=False)
    cfg = ServerConfig(port=0, graph=graph, jobs=2, video=False,
                       work_dir=tmp_path_factory.mktemp("webwork"))
    srv = make_server(cfg, app=DanceApp(cfg, dance_fn=gated))
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield srv
    gated.gate.set()
    srv.shutdown()
    srv.server_close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    chromium = require_tool("chromium")
    require_module("playwright.sync_api")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("profile")), executable_path=chromium, headless=True,
            args=CHROMIUM_FLAGS, viewport={"width": 1100, "height": 900},
            accept_downloads=False)
        yield ctx
        ctx.close()


@pytest.fixture()
def page(browser, web):
    p = browser.new_page()
    errors: list[str] = []
    p.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    p.goto(f"http://127.0.0.1:{web.server_address[1]}/")
    p.wait_for_function("window.dancegraph && window.dancegraph.loaded()", timeout=60_000)
    p.wait_for_function("window.dancegraph.analysis() !== null", timeout=60_000)
    yield p
    p.close()
    assert not errors, errors


def _job(web, job_id: str) -> dict:
    url = f"http://127.0.0.1:{web.server_address[1]}/api/jobs/{job_id}"
    with urllib.request.urlopen(url, timeout=30) as r:
        return json.loads(r.read())


def _wait_job(web, job_id: str, timeout: float = 120.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        st = _job(web, job_id)
        if st["status"] not in ("queued", "running"):
            return st
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} still running")


def _upload(page, path, name=None) -> str:
    before = page.evaluate("window.dancegraph.song()")
    if name is None:
        page.set_input_files("#upload", str(path))
    else:
        page.set_input_files("#upload", {"name": name, "mimeType": "audio/wav",
                                         "buffer": path.read_bytes()})
    page.wait_for_function(f"""window.dancegraph.song() !== {json.dumps(before)}
        && (window.dancegraph.song() || '').startsWith('up-')
        && window.dancegraph.analysis() !== null""", timeout=60_000)
    return page.evaluate("window.dancegraph.song()")


# ------------------------------------------------------------------------- rendering
def test_idle_page_draws_nothing(page):
    page.wait_for_timeout(500)
    r0 = page.evaluate("window.dancegraph.renders()")
    page.wait_for_timeout(1500)
    assert page.evaluate("window.dancegraph.renders()") - r0 <= 1  # idle: no redraws
    page.evaluate("document.getElementById('audio').play()")  # playing: every frame
    page.wait_for_function("window.dancegraph.audioTime() > 0.8", timeout=30_000)
    r1 = page.evaluate("window.dancegraph.renders()")
    page.wait_for_function(f"window.dancegraph.renders() >= {r1 + 5}", timeout=20_000)
    page.evaluate("document.getElementById('audio').pause()")
    page.wait_for_timeout(300)
    r2 = page.evaluate("window.dancegraph.renders()")
    page.wait_for_timeout(1000)
    assert page.evaluate("window.dancegraph.renders()") - r2 <= 1


# --------------------------------------------------------------------- dances
def test_switching_song_while_a_dance_runs_drops_its_result(page, web, gated):
    song = require_path(MUSIC / SONG)
    other = _upload(page, song)
    page.select_option("#song-select", "demo")
    page.wait_for_function("window.dancegraph.song() === 'demo'")
    gated.gate.clear()
    try:
        page.click("#dance-btn")
        page.wait_for_function("window.dancegraph.job() !== null", timeout=30_000)
        job = page.evaluate("window.dancegraph.job()")
        page.select_option("#song-select", other)
        page.wait_for_function(f"window.dancegraph.song() === '{other}'")
    finally:
        gated.gate.set()
    st = _wait_job(web, job)
    assert st["status"] in ("cancelled", "done") and st["song"] == "demo"
    page.wait_for_timeout(1500)
    assert page.evaluate("window.dancegraph.ready()") is False
    assert page.evaluate("window.dancegraph.danceSong()") is None
    assert page.evaluate("document.getElementById('audio').src").endswith(
        f"/api/songs/{other}/audio")


def test_progress_shows_the_stages(page):
    page.evaluate("""() => { window.__msgs = [];
        new MutationObserver(() => window.__msgs.push(
            document.getElementById('job-msg').textContent))
          .observe(document.getElementById('job-msg'), {childList: true, characterData: true,
                                                        subtree: true}); }""")
    page.click("#dance-btn")
    page.wait_for_function("window.dancegraph.ready() || window.dancegraph.error()",
                           timeout=180_000)
    assert page.evaluate("window.dancegraph.error()") is None
    names = [s["name"] for s in page.evaluate("window.dancegraph.stages()")]
    assert "choreographing" in names and "writing the dance" in names
    shown = page.evaluate("window.__msgs")
    assert any("choreographing" in m for m in shown) or any("beats" in m for m in shown), shown


def test_seed_text_1e3_is_seed_1000_and_fractions_are_refused(page, web):
    page.fill("#seed", "1e3")
    page.click("#dance-btn")
    page.wait_for_function("window.dancegraph.lastSeed() !== null", timeout=30_000)
    assert page.evaluate("window.dancegraph.lastSeed()") == 1000
    page.wait_for_function("window.dancegraph.ready() || window.dancegraph.error()",
                           timeout=180_000)
    assert page.evaluate("window.dancegraph.error()") is None
    page.fill("#seed", "1.5")
    page.click("#dance-btn")
    page.wait_for_function("window.dancegraph.error() !== null")
    assert "whole number" in page.evaluate("window.dancegraph.error()")


def test_cancel_button_stops_the_dance(page, web, gated):
    gated.gate.clear()
    try:
        page.click("#dance-btn")
        page.wait_for_selector("#cancel-btn", state="visible", timeout=30_000)
        job = page.evaluate("window.dancegraph.job()")
        folder = web.app.jobs.get(job).folder
        page.click("#cancel-btn")
        page.wait_for_function("document.getElementById('status').textContent"
                               ".includes('cancelled')", timeout=30_000)
    finally:
        gated.gate.set()
    assert _wait_job(web, job)["status"] == "cancelled"
    assert not folder.exists()
    assert page.is_hidden("#cancel-btn")
    assert page.evaluate("window.dancegraph.ready()") is False


# --------------------------------------------------------------------- uploads
def test_upload_is_reachable_by_keyboard(page):
    song = require_path(MUSIC / SONG)
    for _ in range(15):
        if page.evaluate("document.activeElement && document.activeElement.id") == "upload-btn":
            break
        page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "upload-btn"
    chooser = None
    for key in ("Enter", "Space", "Enter"):     # keyboard only; a loaded machine may drop one
        try:
            with page.expect_file_chooser(timeout=30_000) as fc:
                assert page.evaluate("document.activeElement.id") == "upload-btn"
                page.keyboard.press(key)
            chooser = fc.value
            break
        except Exception as exc:                    # playwright's TimeoutError
            if type(exc).__name__ != "TimeoutError":
                raise
            continue
    assert chooser is not None, "the Upload button opened no file chooser from the keyboard"
    chooser.set_files(str(song))
    page.wait_for_function("(window.dancegraph.song() || '').startsWith('up-')",
                           timeout=180_000)


@pytest.mark.parametrize("name, data, words", [
    ("empty.wav", b"", ["empty"]),
    ("tune.m4a", b"\0\0\0\x20ftypM4A \0\0\0\0M4A mp42isom" + bytes(4000), ["M4A", "convert"]),
])
def test_empty_and_m4a_uploads_say_what_is_wrong(page, name, data, words):
    page.set_input_files("#upload", {"name": name, "mimeType": "audio/mp4", "buffer": data})
    page.wait_for_function("window.dancegraph.error() !== null", timeout=30_000)
    err = page.evaluate("window.dancegraph.error()")
    assert name in err and all(w in err for w in words), err
    assert "WAV, FLAC, Ogg or MP3" in err


def test_page_fits_a_390px_wide_phone(browser, web, tmp_path):
    song = require_path(MUSIC / SONG)
    p = browser.new_page()
    p.set_viewport_size({"width": 390, "height": 844})
    try:
        p.goto(f"http://127.0.0.1:{web.server_address[1]}/")
        p.wait_for_function("window.dancegraph && window.dancegraph.loaded()", timeout=60_000)
        long_name = tmp_path / ("a very long song name for a small screen " * 2 + ".wav")
        long_name.write_bytes(song.read_bytes())
        _upload(p, long_name)
        width = p.evaluate("document.documentElement.scrollWidth")
        assert width <= 390, width
        for sel in ("#dance-btn", "#upload-btn", "#song-select", "#view", "#waveform"):
            box = p.locator(sel).bounding_box()
            assert box["x"] >= 0 and box["x"] + box["width"] <= 390 + 0.5, (sel, box)
    finally:
        p.close()


# ------------------------------------------------------------------ a hostile page
def test_a_page_on_another_origin_cannot_start_work(browser, web):
    target = f"http://127.0.0.1:{web.server_address[1]}"
    evil = f"""<!doctype html><script>
      window.done = (async () => {{
        const out = [];
        const send = async (path, body, ctype) => {{
          try {{
            await fetch('{target}' + path, {{method: 'POST', mode: 'no-cors', body,
                                             headers: {{'Content-Type': ctype}}}});
            out.push('sent');
          }} catch (e) {{ out.push('blocked: ' + e); }}
        }};
        await send('/api/dance', JSON.stringify({{song: 'demo', seed: 7}}), 'text/plain');
        await send('/api/upload', new Uint8Array([82, 73, 70, 70, 0, 0]), 'text/plain');
        await send('/api/songs/demo/tempo', '{{"start":0,"end":2,"rate":1.5}}', 'text/plain');
        try {{  // with the token header a preflight is needed, which is never granted
          await fetch('{target}/api/dance', {{method: 'POST', body: '{{"song":"demo"}}',
            headers: {{'Content-Type': 'application/json', 'X-DanceGraph-Token': 'x'}}}});
          out.push('cors sent');
        }} catch (e) {{ out.push('cors blocked'); }}
        return out;
      }})();
    </script>""".encode()

    class Evil(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(evil)))
            self.end_headers()
            self.wfile.write(evil)

        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Evil)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    jobs_before = len(web.app.jobs.jobs())
    songs_before = {s.id for s in web.app.songs.list()}
    p = browser.new_page()
    try:
        p.goto(f"http://127.0.0.1:{srv.server_address[1]}/evil.html")
        out = p.evaluate("window.done")
        assert out[-1] == "cors blocked", out
        time.sleep(0.5)
        assert len(web.app.jobs.jobs()) == jobs_before
        assert {s.id for s in web.app.songs.list()} == songs_before
    finally:
        p.close()
        srv.shutdown()
        srv.server_close()


def test_mp4_export_has_its_own_progress_bar(browser, web, tmp_path):
    """Make MP4: a second bar fills while the dance's own bar stays where it was."""
    require_tool("ffmpeg")
    from dancegraph.audio.io import load_audio, save_audio
    from dancegraph.web.server import ServerConfig, make_server

    y, sr = load_audio(require_path(MUSIC / SONG))
    short = save_audio(tmp_path / "short.wav", y[sr:5 * sr], sr)
    cfg = ServerConfig(port=0, graph=web.app.graph(), jobs=2, video=True,
                       work_dir=tmp_path / "work")
    srv = make_server(cfg)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    p = browser.new_page()
    try:
        p.goto(f"http://127.0.0.1:{srv.server_address[1]}/")
        p.wait_for_function("window.dancegraph && window.dancegraph.loaded()", timeout=60_000)
        _upload(p, short)
        p.click("#dance-btn")
        p.wait_for_function("window.dancegraph.ready() || window.dancegraph.error()",
                            timeout=180_000)
        assert p.evaluate("window.dancegraph.error()") is None
        dance_bar = p.evaluate("document.getElementById('progress').value")
        p.evaluate("""() => { window.__video = [];
            new MutationObserver(() => window.__video.push(
                document.getElementById('video-msg').textContent))
              .observe(document.getElementById('video-msg'),
                       {childList: true, characterData: true, subtree: true}); }""")
        p.click("#downloads button")
        p.wait_for_selector("#video-progress", state="visible", timeout=30_000)
        p.wait_for_selector("#downloads a[download='dance.mp4']", timeout=300_000)
        assert p.evaluate("document.getElementById('video-progress').value") > 0
        assert p.evaluate("document.getElementById('progress').value") == dance_bar
        assert any("%" in m for m in p.evaluate("window.__video"))
        assert p.is_hidden("#video-progress")
    finally:
        p.close()
        srv.shutdown()
        srv.server_close()
