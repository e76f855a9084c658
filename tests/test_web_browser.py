"""The web app in a real browser: Debian's chromium driven by Playwright for Python.

The test serves the app on 127.0.0.1, uploads a shared song through the page's file
input, presses Dance, plays the audio and checks that

* three.js's BVHLoader parsed our BVH in the page (bone names, bone and frame counts
  and frame rate agree with :func:`dancegraph.motion.io.load_motion` of the same file);
* the 3D canvas and the waveform canvas are not blank (pixel variance);
* the animation follows the audio clock: ``frame()`` is within one frame of
  ``audioTime() * fps`` while playing, and once paused the root bone sits where our
  forward kinematics puts it at that time.

A screenshot goes to ``test-artifacts/web_dance.png`` (not committed). Playwright
never downloads a browser here: it launches the system chromium by path.
"""

from __future__ import annotations

import io
import json
import shutil
import threading
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, MUSIC, ROOT, require_module, require_path, require_tool

SONG = "annotated/gtzan_disco.00000.wav"
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
    "--autoplay-policy=no-user-gesture-required", "--mute-audio",
    "--disable-background-networking", "--disable-component-update", "--no-first-run",
]
ARTIFACTS = ROOT / "test-artifacts"


@pytest.fixture(scope="module")
def web(tmp_path_factory):
    """The app on a free loopback port, with a graph from nine CMU clips (05_02-05_10)."""
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library
    from dancegraph.web.server import ServerConfig, make_server

    lib = tmp_path_factory.mktemp("lib9")
    for name in ("05.asf", *(f"05_{i:02d}.amc" for i in range(2, 11))):
        (lib / name).symlink_to(require_path(CMU / name))
    graph = build_graph(load_library(lib), cache=False)
    srv = make_server(ServerConfig(port=0, graph=graph, jobs=1, video=False,
                                   work_dir=tmp_path_factory.mktemp("webwork")))
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield srv
    srv.shutdown()
    srv.server_close()


def _variance(png: bytes) -> float:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)
    return float(img.reshape(-1, 3).var(axis=0).sum())


# The page's own rAF callback runs first in a frame, so the frame shown and the audio
# clock read here belong to one frame; poseAge (ms since the page computed the pose)
# tells a clean reading from one where the machine stalled the page in between.
SAMPLE = """() => new Promise(r => requestAnimationFrame(() => r([window.dancegraph.frame(),
    window.dancegraph.audioTime(), window.dancegraph.poseAge()])))"""


def _clean_samples(page, n: int = 6, max_age_ms: float = 8.0, tries: int = 60) -> list:
    """``n`` readings of (frame, audio time) taken within ``max_age_ms`` of the pose."""
    out = []
    for _ in range(tries):
        frame, t, age = page.evaluate(SAMPLE)
        if age <= max_age_ms:
            out.append((frame, t))
            if len(out) == n:
                break
    assert len(out) == n, f"only {len(out)} clean readings in {tries}"
    return out


def test_dance_in_the_browser(web, tmp_path):
    chromium = require_tool("chromium")
    require_module("playwright.sync_api")
    from playwright.sync_api import sync_playwright
    song = require_path(MUSIC / SONG)
    from dancegraph.motion.io import load_motion
    from dancegraph.motion.kinematics import forward_kinematics

    url = f"http://127.0.0.1:{web.server_address[1]}/"
    errors: list[str] = []
    profile = tmp_path / "chromium-profile"
    profile.mkdir()
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(profile), executable_path=chromium, headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": 1100, "height": 960}, accept_downloads=False)
        try:
            page = ctx.new_page()
            page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
            page.on("console", lambda m: m.type == "error" and errors.append(m.text))
            page.goto(url)
            page.wait_for_function("window.dancegraph && window.dancegraph.loaded()",
                                   timeout=60_000)

            # upload the shared song through the page's file input
            page.set_input_files("#upload", str(song))
            page.wait_for_function("""(window.dancegraph.song() || '').startsWith('up-')
                                      && window.dancegraph.analysis() !== null""",
                                   timeout=60_000)
            analysis = page.evaluate("window.dancegraph.analysis()")
            assert len(analysis["beats"]) > 10 and analysis["duration"] == pytest.approx(
                17.1, abs=0.1)
            assert _variance(page.locator("#waveform").screenshot()) > 100.0

            # Dance: the job runs on the server, the page polls it and loads the BVH
            page.click("#dance-btn")
            page.wait_for_function("window.dancegraph.ready() || window.dancegraph.error()",
                                   timeout=180_000)
            assert page.evaluate("window.dancegraph.error()") is None
            files = page.evaluate("window.dancegraph.files()")
            bvh_path = tmp_path / "dance.bvh"
            with urllib.request.urlopen(url.rstrip("/") + files["bvh"]) as r:
                bvh_path.write_bytes(r.read())
            ours = load_motion(bvh_path)
            sk = ours.skeleton

            # three.js's BVHLoader parsed the same file in the page
            got = page.evaluate("""[dancegraph.boneCount(), dancegraph.nFrames(),
                                    dancegraph.fps(), dancegraph.boneNames()]""")
            n_bones, n_frames, fps, names = got
            assert n_bones == sk.n_joints
            assert n_frames == ours.n_frames
            assert fps == pytest.approx(ours.fps, rel=1e-5)
            ends = sk.end_sites
            assert [n for n, e in zip(names, ends, strict=True) if not e] == \
                [n for n, e in zip(sk.names, ends, strict=True) if not e]

            # play: the animation clock is the audio element's currentTime
            page.evaluate("document.getElementById('audio').play()")
            page.wait_for_function("window.dancegraph.audioTime() > 1.0", timeout=30_000)
            samples = _clean_samples(page)
            times = [t for _, t in samples]
            assert all(b > a for a, b in zip(times, times[1:], strict=False)), samples
            for frame, t in samples:
                assert abs(frame - t * fps) <= 1.0, samples
            png = page.locator("#view").screenshot()
            assert _variance(png) > 100.0

            # paused: the displayed pose is our FK at the audio time (file units)
            page.evaluate("document.getElementById('audio').pause()")
            last = None
            for _ in range(50):  # until the paused clock and the pose stand still
                frame, t, _ = page.evaluate(SAMPLE)
                if last == (frame, t):
                    break
                last = (frame, t)
            root = np.asarray(page.evaluate("window.dancegraph.rootPosition()"))
            assert page.evaluate("window.dancegraph.renderedTime()") == t
            assert abs(frame - t * fps) <= 0.5 + 1e-6, (frame, t)
            fk_root = forward_kinematics(ours)[:, 0] / sk.unit
            x = min(t * ours.fps, ours.n_frames - 1)
            i = int(np.floor(x))
            j = min(i + 1, ours.n_frames - 1)
            expected = fk_root[i] + (x - i) * (fk_root[j] - fk_root[i])
            np.testing.assert_allclose(root, expected, atol=1e-3)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "web_dance.png"), full_page=True)
            (ARTIFACTS / "web_dance.json").write_text(json.dumps(
                {"samples": samples, "paused": [frame, t], "bones": n_bones,
                 "frames": n_frames, "fps": fps}, indent=1))
        finally:
            ctx.close()
    assert not errors, errors


def test_playwright_uses_the_system_chromium():
    """Guard: the browser comes from Debian's package, never a Playwright download."""
    chromium = require_tool("chromium")
    assert Path(shutil.which("chromium")) == Path(chromium)
    assert Path(chromium).resolve().is_relative_to("/usr")
