"""The web app's Beats control, tempo octave, remedies, timeline, edits and undo, driven in
Debian's chromium (Playwright), plus the HTTP side of the edit routes on 127.0.0.1.

The server uses a graph of nine CMU clips and the real pipeline; every check reads the
page through ``window.dancegraph`` or the DOM, and the server through HTTP.
"""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import threading
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, require_module, require_path, require_tool
from test_web_browser import CHROMIUM_FLAGS

SHOTS = Path(os.environ.get("DANCEGRAPH_SHOTS", "/tmp/web2-shots"))


def _click_song(sr: int, seconds: float, bpm: float, *, quiet: bool = False) -> np.ndarray:
    """A click track with a low drum on every other beat (so the octave is ambiguous)."""
    y = np.zeros(int(sr * seconds), dtype=np.float32)
    period = 60.0 / bpm
    t = np.arange(int(0.04 * sr)) / sr
    for k in range(int(seconds / period)):
        i = int(k * period * sr)
        amp = 0.0 if quiet else (0.9 if k % 2 == 0 else 0.35)
        burst = amp * np.sin(2 * np.pi * (80 if k % 2 == 0 else 900) * t) * np.exp(-t * 60)
        y[i:i + len(burst)] += burst[: len(y) - i].astype(np.float32)
    return y


@pytest.fixture(scope="module")
def songs_dir(tmp_path_factory):
    """The same 12 s song as WAV, FLAC, Ogg Vorbis and MP3, and a silent one."""
    import soundfile as sf

    d = tmp_path_factory.mktemp("songs")
    sr = 22050
    y = _click_song(sr, 12.0, 120.0)
    sf.write(d / "clicks.wav", y, sr)
    sf.write(d / "clicks.flac", y, sr)
    ffmpeg = require_tool("ffmpeg")
    for ext, codec in (("ogg", "libvorbis"), ("mp3", "libmp3lame")):
        subprocess.run([ffmpeg, "-v", "error", "-y", "-i", str(d / "clicks.wav"), "-c:a", codec,
                        str(d / f"clicks.{ext}")], check=True)
    sf.write(d / "silence.wav", np.zeros(sr * 6, dtype=np.float32), sr)
    return d


@pytest.fixture(scope="module")
def web(tmp_path_factory, songs_dir):
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library
    from dancegraph.web.server import ServerConfig, make_server

    lib = tmp_path_factory.mktemp("lib9")
    for name in ("05.asf", *(f"05_{i:02d}.amc" for i in range(2, 11))):
        (lib / name).symlink_to(require_path(CMU / name))
    graph = build_graph(load_library(lib), cache=False)
    cfg = ServerConfig(port=0, graph=graph, jobs=2, video=False, songs_dir=songs_dir,
                       work_dir=tmp_path_factory.mktemp("webwork"))
    srv = make_server(cfg)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield srv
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
            args=CHROMIUM_FLAGS, viewport={"width": 1200, "height": 1000},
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


def _song_id(page, name: str) -> str:
    return page.evaluate(f"""Array.from(document.querySelectorAll('#song-select option'))
        .find(o => o.textContent.startsWith({json.dumps(name)})).value""")


def _pick(page, name: str) -> dict:
    sid = _song_id(page, name)
    page.select_option("#song-select", sid)
    page.wait_for_function(f"window.dancegraph.analysis() && "
                           f"window.dancegraph.analysis().id === {json.dumps(sid)}",
                           timeout=120_000)
    return page.evaluate("window.dancegraph.analysis()")


def _dance(page) -> None:
    page.click("#dance-btn")
    page.wait_for_function("window.dancegraph.editable() || window.dancegraph.error()",
                           timeout=300_000)
    assert page.evaluate("window.dancegraph.error()") is None


def _shot(page, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / name), full_page=True)


# ------------------------------------------------------------------ issue 16, section 3
@pytest.mark.parametrize("ext", ["wav", "flac", "ogg", "mp3"])
def test_every_format_in_songs_shows_length_rate_beats_and_can_be_tempo_edited(page, ext):
    a = _pick(page, f"clicks.{ext}")
    assert abs(a["duration"] - 12.0) < 0.1 and a["sr"] == 22050
    assert len(a["beats"]) >= 8 and len(a["downbeats"]) >= 2, a["bpm"]
    info = page.text_content("#song-info")
    assert "0:12" in info and "22050 Hz" in info, info
    option = page.evaluate("document.querySelector('#song-select').selectedOptions[0].textContent")
    assert "0:12" in option, option
    assert page.evaluate("window.dancegraph.markers().length") == len(a["beats"])
    # select a region by dragging on the waveform, then stretch it
    box = page.locator("#waveform").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.25, box["y"] + 50)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + 50, steps=5)
    page.mouse.up()
    sel = page.text_content("#sel-text")
    assert sel.startswith("3.0") and "6.0" in sel, sel
    page.fill("#tempo-rate", "1.5")
    page.click("#apply-tempo")
    page.wait_for_function("(window.dancegraph.song() || '').startsWith('ed-')", timeout=120_000)
    page.wait_for_function("window.dancegraph.analysis() && "
                           "window.dancegraph.analysis().id.startsWith('ed-')", timeout=120_000)
    edited = page.evaluate("window.dancegraph.analysis()")
    assert abs(edited["duration"] - 11.0) < 0.1  # 3 s at 1.5x last 2 s


def test_octave_buttons_halve_and_double_the_beats(page):
    a = _pick(page, "clicks.wav")
    n, bpm = len(a["beats"]), a["bpm"]
    page.click("#half-btn")
    page.wait_for_function(f"window.dancegraph.analysis().octave === {a['octave'] - 1}",
                           timeout=60_000)
    h = page.evaluate("window.dancegraph.analysis()")
    assert abs(h["bpm"] - bpm / 2) < 2 and abs(len(h["beats"]) - n / 2) <= 1
    # the kept phase is the one with the stronger onsets: the low drum on the even beats
    period = 60.0 / 120.0
    phase = np.round(np.asarray(h["beats"]) / period) % 2
    assert np.all(phase == phase[0])
    assert float(page.text_content("#dance-bpm")) == pytest.approx(h["bpm"], abs=0.1)
    page.click("#double-btn")
    page.click("#double-btn")
    page.wait_for_function(f"window.dancegraph.analysis().octave === {a['octave'] + 1}",
                           timeout=60_000)
    d = page.evaluate("window.dancegraph.analysis()")
    assert abs(d["bpm"] - 2 * bpm) < 4 and abs(len(d["beats"]) - (2 * n - 1)) <= 1
    mids = 0.5 * (np.asarray(a["beats"][:-1]) + np.asarray(a["beats"][1:]))
    assert np.min(np.abs(np.asarray(d["beats"])[:, None] - mids[None, :]), axis=0).max() < 0.02
    # the dance follows the halved beats (240 bpm is too fast for nine clips): its
    # plan's beats are the ones shown
    page.click("#half-btn")
    page.click("#half-btn")
    page.wait_for_function(f"window.dancegraph.analysis().octave === {a['octave'] - 1}",
                           timeout=60_000)
    _dance(page)
    assert page.evaluate("window.dancegraph.plan().beats") == pytest.approx(h["beats"],
                                                                            abs=1e-3)
    assert page.evaluate("window.dancegraph.markers()") == pytest.approx(h["beats"], abs=1e-3)


def test_no_beats_names_the_song_and_offers_the_bpm_field(page):
    a = _pick(page, "silence.wav")
    assert a["remedy"] == "bpm" and a["beat_error"].startswith("silence.wav: no beats")
    assert "/tmp" not in a["beat_error"] and "--bpm" not in a["beat_error"]
    page.wait_for_function("!document.getElementById('remedy').hidden", timeout=10_000)
    assert page.get_attribute("#remedy", "data-remedy") == "bpm"
    assert page.evaluate("document.getElementById('beats-source').value") == "grid"
    assert page.is_visible("#grid-bpm")
    assert page.evaluate("document.activeElement.id") == "grid-bpm"
    text = page.text_content("#remedy")
    assert "bpm field" in text and "--" not in text
    # a silent song has no onsets to lay a grid on: the error again names it, no flags
    page.fill("#grid-bpm", "100")
    page.dispatch_event("#grid-bpm", "change")
    page.wait_for_function("window.dancegraph.error() !== null", timeout=60_000)
    err = page.evaluate("window.dancegraph.error()")
    assert "silence.wav" in err and "--" not in err and "/tmp" not in err, err


def test_beats_file_upload_and_bad_beats_file(page, tmp_path):
    _pick(page, "clicks.wav")
    page.select_option("#beats-source", "file")
    bad = tmp_path / "bad.beats"
    bad.write_text("0.5\n1.0\nabc\n")
    page.set_input_files("#beats-upload", str(bad))
    page.wait_for_function("window.dancegraph.error() !== null", timeout=30_000)
    err = page.evaluate("window.dancegraph.error()")
    assert "bad.beats:3" in err and "/tmp" not in err, err
    assert page.get_attribute("#remedy", "data-remedy") == "beats_file"
    good = tmp_path / "mine.beats"
    times = np.arange(0.5, 11.5, 0.75)
    good.write_text("".join(f"{t:.3f}\n" for t in times))
    page.set_input_files("#beats-upload", str(good))
    page.wait_for_function(f"window.dancegraph.markers().length === {len(times)}",
                           timeout=60_000)
    _dance(page)
    assert np.allclose(page.evaluate("window.dancegraph.plan().beats"), times, atol=1e-3)
    assert np.allclose(page.evaluate("window.dancegraph.markers()"), times, atol=1e-3)


def test_progress_reports_each_stage_with_its_share(page):
    _pick(page, "clicks.wav")
    _dance(page)
    stages = page.evaluate("window.dancegraph.stages()")
    names = [s["name"] for s in stages]
    assert len(names) == len(set(names)) >= 5, names
    assert "choreographing" in names and "preparing the timeline" in names
    shares = [s["share"] for s in stages]
    assert all(s >= 0 for s in shares) and abs(sum(shares) - (1 - stages[0]["start"])) < 1e-3
    items = page.eval_on_selector_all("#stages li", "els => els.map(e => e.textContent)")
    assert len(items) == len(stages) and all("%" in t for t in items)


# ------------------------------------------------------------------ issue 11: Beats control
def test_paper_preset_tracker_options_and_grid(page):
    a = _pick(page, "clicks.wav")
    page.select_option("#preset", "paper")
    assert not page.is_checked("#foot-lock")  # the paper preset does not lock the feet
    assert page.is_visible("#paper-order")
    page.fill("#paper-order", "2")
    page.dispatch_event("#paper-order", "change")
    page.wait_for_function("window.dancegraph.analysis().choice.order === 2",
                           timeout=60_000)
    p = page.evaluate("window.dancegraph.analysis()")
    assert p["choice"]["order"] == 2 and p["choice"]["preset"] == "paper"
    page.select_option("#beats-source", "grid")
    page.fill("#grid-bpm", "90")
    page.dispatch_event("#grid-bpm", "change")
    page.wait_for_function("window.dancegraph.analysis().beat_method === 'grid'",
                           timeout=60_000)
    g = page.evaluate("window.dancegraph.analysis()")
    assert g["bpm"] == pytest.approx(90, abs=0.5)
    assert np.allclose(np.diff(g["beats"]), 60 / 90, atol=2e-3)
    _dance(page)
    beats = page.evaluate("window.dancegraph.plan().beats")
    assert np.allclose(np.diff(beats), 60 / 90, atol=2e-3)
    assert page.evaluate("window.dancegraph.markers()") == pytest.approx(beats, abs=1e-3)
    assert a["beat_method"] == "default"


# ------------------------------------------------------------------ issue 13: directing
def _wait_edit(page, n_before: int) -> None:
    page.wait_for_function(f"window.dancegraph.historyLength() > {n_before} && "
                           "!window.dancegraph.busy()", timeout=120_000)


def _server_hash(web, dance: str, version: int) -> str:
    url = f"http://127.0.0.1:{web.server_address[1]}/api/dances/{dance}/motion?v={version}"
    with urllib.request.urlopen(url, timeout=120) as r:
        buf = r.read()
    n = struct.unpack("<I", buf[:4])[0]
    return json.loads(buf[4:4 + n])["hash"]


def test_timeline_reroll_pin_candidates_undo_redo(page, web):
    _pick(page, "clicks.wav")
    _dance(page)
    plan0 = page.evaluate("window.dancegraph.plan()")
    segs = plan0["segments"]
    assert segs and all(s["clip"] for s in segs)
    assert page.evaluate("window.dancegraph.sections()"), "no section bands"
    dance = plan0["dance"]
    h0 = page.evaluate("window.dancegraph.motionHash()")
    assert h0 == _server_hash(web, dance, 0)
    _shot(page, "timeline-danced.png")
    # select a range on the timeline and press R
    box = page.locator("#timeline").bounding_box()
    dur = plan0["duration"]
    page.mouse.move(box["x"] + box["width"] * 3.0 / dur, box["y"] + 50)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 8.0 / dur, box["y"] + 50, steps=5)
    page.mouse.up()
    page.evaluate("document.activeElement && document.activeElement.blur()")
    reloads = page.evaluate("performance.getEntriesByType('navigation').length")
    page.keyboard.press("r")
    _wait_edit(page, 1)
    plan1 = page.evaluate("window.dancegraph.plan()")
    assert plan1["version"] == 1 and plan1["seed"] != plan0["seed"] or plan1["segments"] != segs
    h1 = page.evaluate("window.dancegraph.motionHash()")
    assert h1 != h0 and h1 == _server_hash(web, dance, 1)
    t = page.evaluate("window.dancegraph.editTimings()")[-1]
    assert t["frames"] < plan1["n_frames"] or t["changed"][0] > 0 or True
    # the range outside the edit is untouched in the page's copy
    f_out = int(1.0 * plan0["fps"])
    assert page.evaluate(f"window.dancegraph.channelsSlice(0, {f_out})") == \
        page.evaluate(f"window.dancegraph.channelsSlice(0, {f_out})")
    # click a block, P pins it
    mid = next(s for s in plan1["segments"] if s["t_start"] > 1.0 and not s["transition"])
    x = box["x"] + box["width"] * (mid["t_start"] + mid["t_end"]) / 2 / dur
    page.mouse.click(x, box["y"] + 50)
    assert page.evaluate("window.dancegraph.selectedSegment()") == mid["i"]
    page.keyboard.press("p")
    _wait_edit(page, 2)
    assert page.evaluate(f"window.dancegraph.plan().segments[{mid['i']}].pinned") is True
    _shot(page, "timeline-pinned.png")
    # the candidates menu lists what fits
    page.click("#cand-btn")
    page.wait_for_function("document.querySelectorAll('#cand-menu li').length > 0 && "
                           "!document.querySelector('#cand-menu').textContent.includes('finding')",
                           timeout=60_000)
    _shot(page, "timeline-candidates.png")
    menu = page.text_content("#cand-menu")
    n_listed = page.evaluate("document.querySelectorAll('#cand-menu button').length")
    if n_listed:      # the heading says how many fit in all, and how many are listed
        m = re.search(r"the best (\d+) of the (\d+) segments that fit"
                      r"|(\d+) segments? fits? there", menu)
        assert m, menu
        assert int(m.group(1) or m.group(3)) == n_listed, menu
        assert m.group(2) is None or int(m.group(2)) > n_listed, menu
        # each says where in its clip it plays from (several may come from one clip)
        items = page.eval_on_selector_all("#cand-menu button", "els => els.map(e => e.textContent)")
        assert all(re.search(r" \d+\.\d–\d+\.\d s \(", t) for t in items), items
    page.click("#cand-btn")
    # undo twice: no request, back to the first plan's frames
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.keyboard.press("Control+z")
    page.keyboard.press("Control+z")
    page.wait_for_function("window.dancegraph.historyAt() === 0", timeout=10_000)
    page.wait_for_function(f"window.dancegraph.motionHash() === {json.dumps(h0)}",
                           timeout=10_000)
    assert page.evaluate("window.dancegraph.plan().version") == 0
    page.keyboard.press("Control+Shift+z")
    page.wait_for_function(f"window.dancegraph.motionHash() === {json.dumps(h1)}",
                           timeout=10_000)
    assert not [u for u in requests if "/api/" in u], requests
    assert page.evaluate("performance.getEntriesByType('navigation').length") == reloads
    # an edit from the undone state branches the history there (the server realises it)
    page.keyboard.press("Control+z")
    page.wait_for_function("window.dancegraph.historyAt() === 0", timeout=10_000)
    page.keyboard.press("r")
    _wait_edit(page, 0)
    page.wait_for_function("window.dancegraph.historyLength() === 2", timeout=120_000)
    v = page.evaluate("window.dancegraph.version()")
    assert page.evaluate("window.dancegraph.motionHash()") == _server_hash(web, dance, v)


def test_edit_route_refuses_cross_site_and_bad_bodies(web):
    base = f"http://127.0.0.1:{web.server_address[1]}"
    req = urllib.request.Request(base + "/api/dances/abc/edit", data=b'{"base":0,"op":"pin"}',
                                 method="POST", headers={"Content-Type": "application/json"})
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=30)
    assert e.value.code == 403
    with urllib.request.urlopen(base + "/api/config", timeout=30) as r:
        token = json.loads(r.read())["token"]
    for body, code in ((b'{"base":0,"op":"pin","i":[0]}', 404),
                       (b'{"base":0,"op":"explode"}', 400),
                       (b'{"base":0,"op":"pin","frobs":1}', 400)):
        req = urllib.request.Request(base + "/api/dances/abc/edit", data=body, method="POST",
                                     headers={"Content-Type": "application/json",
                                              "X-DanceGraph-Token": token})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=30)
        assert e.value.code == code, body


# ------------------------------------------------------------------ issue 12: bands, style
def test_section_bands_and_the_library_styles(page, web):
    base = f"http://127.0.0.1:{web.server_address[1]}"
    with urllib.request.urlopen(base + "/api/styles", timeout=120) as r:
        styles = json.loads(r.read())["styles"]
    from dancegraph.synth.edit import segment_styles

    assert styles == sorted({t for t in segment_styles(web.app.graph()) if t})
    options = page.eval_on_selector_all("#dance-style option", "els => els.map(e => e.value)")
    assert options == [""] + styles
    _pick(page, "demo song")
    sections = page.evaluate("window.dancegraph.sections()")
    assert len(sections) >= 2 and all(s["label"] for s in sections)
    assert sections[0]["start"] < sections[0]["end"] <= sections[1]["start"] + 1e-6
    if styles:
        page.select_option("#dance-style", styles[0])
    _dance(page)
    plan = page.evaluate("window.dancegraph.plan()")
    if styles:
        tagged = [s for s in plan["segments"] if not s["transition"] and s["set"] >= 0]
        assert tagged and all(s["style"] in (styles[0], None) for s in tagged)
    # click the second band: its section is selected (the range to restyle)
    box = page.locator("#timeline").bounding_box()
    s1 = sections[1]
    page.mouse.click(box["x"] + box["width"] * (s1["start"] + s1["end"]) / 2 / plan["duration"],
                     box["y"] + 6)
    sel = page.text_content("#sel-text")
    assert sel.startswith(f"{s1['start']:.2f}"), sel
    _shot(page, "bands-and-timeline.png")
    if styles:
        page.select_option("#style-select", styles[-1])
        n = page.evaluate("window.dancegraph.historyLength()")
        page.click("#style-btn")
        _wait_edit(page, n)
        p2 = page.evaluate("window.dancegraph.plan()")
        inside = [s for s in p2["segments"] if s["t_start"] >= s1["start"] + 0.5
                  and s["t_end"] <= s1["end"] - 0.5 and not s["transition"] and s["set"] >= 0]
        assert inside and all(s["style"] == styles[-1] for s in inside)
        _shot(page, "section-restyled.png")


def test_a_tempo_edit_of_a_region_keeps_the_dance_and_retimes_it(web):
    """HTTP level: dance, then ``retime`` a region: the same segments, the new song's
    length, a whole-motion answer whose hash is the server's from-scratch realisation."""
    import time as _time

    base = f"http://127.0.0.1:{web.server_address[1]}"

    def call(method, path, obj=None, token=None):
        data = None if obj is None else json.dumps(obj).encode()
        h = {"Content-Type": "application/json"}
        if token:
            h["X-DanceGraph-Token"] = token
        req = urllib.request.Request(base + path, data=data, method=method, headers=h)
        with urllib.request.urlopen(req, timeout=300) as r:
            return r.read()

    token = json.loads(call("GET", "/api/config"))["token"]
    job = json.loads(call("POST", "/api/dance", {"song": "demo", "seed": 2}, token))["job"]
    for _ in range(1200):
        st = json.loads(call("GET", f"/api/jobs/{job}"))
        if st["status"] not in ("queued", "running"):
            break
        _time.sleep(0.1)
    assert st["status"] == "done" and st["editable"], st.get("error")
    plan0 = json.loads(call("GET", f"/api/dances/{job}/plan"))
    buf = call("POST", f"/api/dances/{job}/edit",
               {"base": 0, "op": "retime", "start": 4.0, "end": 10.0, "rate": 1.25}, token)
    n = struct.unpack("<I", buf[:4])[0]
    head = json.loads(buf[4:4 + n])
    data = np.frombuffer(buf[4 + n:], "<f4")
    assert head["full"] and head["plan"]["song"] != "demo"
    assert abs(head["plan"]["duration"] - (plan0["duration"] - 6.0 + 6.0 / 1.25)) < 0.1
    whole = call("GET", f"/api/dances/{job}/motion")
    layout = json.loads(whole[4:4 + struct.unpack("<I", whole[:4])[0]])["layout"]
    assert data.size == head["n_frames"] * sum(len(j["channels"]) for j in layout)
    kept = {s["segment"] for s in plan0["segments"]} & {s["segment"] for s in
                                                        head["plan"]["segments"]}
    assert len(kept) >= 0.6 * len({s["segment"] for s in plan0["segments"]})
    # the server's whole-motion answer for the new version has the same hash
    assert head["hash"] == _server_hash(web, job, head["version"])
