"""Regenerate the timeline screenshots of docs/screenshots/ (issue 13, the web app).

Serves the web app on 127.0.0.1 with the default library's graph, opens it in Debian's
chromium (headless, SwiftShader) and does what a new user would: pick the demo song (or
``--song``), dance, drag a range on the timeline, press R, click a block and press P,
open its "⋯" menu, click a section band and give that section a style. After each step
the song panel (waveform, timeline, controls, legend) is saved as a PNG here. Not a test:
nothing is asserted beyond the steps completing.

    PYTHONPATH=src python docs/screenshots/shoot.py [--song FILE] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
from pathlib import Path

HERE = Path(__file__).resolve().parent
FLAGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--autoplay-policy=no-user-gesture-required", "--mute-audio",
         "--disable-background-networking", "--disable-component-update", "--no-first-run",
         "--hide-scrollbars"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--song", type=Path, default=None, help="a song (default: the demo song)")
    ap.add_argument("--out", type=Path, default=HERE)
    ap.add_argument("--seed", type=int, default=1, help="the dance's seed")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from dancegraph.pipeline import load_graph
    from dancegraph.web.server import ServerConfig, make_server

    songs = None
    if args.song is not None:
        songs = Path(tempfile.mkdtemp())
        (songs / args.song.name).symlink_to(args.song.resolve())
    cfg = ServerConfig(port=0, graph=load_graph(None), jobs=2, video=False, songs_dir=songs,
                       work_dir=Path(tempfile.mkdtemp()))
    srv = make_server(cfg)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    args.out.mkdir(parents=True, exist_ok=True)
    shots: list[Path] = []
    try:
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                   args=FLAGS)
            page = b.new_page(viewport={"width": 1100, "height": 1000})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"http://127.0.0.1:{srv.server_address[1]}/")
            page.wait_for_function("window.dancegraph && window.dancegraph.loaded()",
                                   timeout=120_000)
            name = args.song.name if args.song is not None else "demo song"
            sid = page.evaluate(f"""Array.from(document.querySelectorAll(
                '#song-select option')).find(o => o.textContent.startsWith(
                {json.dumps(name)})).value""")
            page.select_option("#song-select", sid)
            page.wait_for_function(f"window.dancegraph.analysis() && "
                                   f"window.dancegraph.analysis().id === {json.dumps(sid)}",
                                   timeout=300_000)
            page.fill("#seed", str(args.seed))
            page.click("#dance-btn")
            page.wait_for_function("window.dancegraph.editable() || window.dancegraph.error()",
                                   timeout=900_000)
            if page.evaluate("window.dancegraph.error()"):
                raise SystemExit(page.evaluate("window.dancegraph.error()"))
            plan = page.evaluate("window.dancegraph.plan()")
            dur = plan["duration"]
            panel = page.locator("#song-panel")
            box = page.locator("#timeline").bounding_box()
            x_at = lambda t: box["x"] + box["width"] * t / dur  # noqa: E731
            y_blocks = box["y"] + box["height"] * 0.7

            def shot(name: str) -> None:
                page.evaluate("window.dancegraph.requestRender()")
                page.wait_for_timeout(300)
                path = args.out / name
                panel.screenshot(path=str(path))
                shots.append(path)

            def wait_edit(n: int) -> None:
                page.wait_for_function(f"window.dancegraph.historyLength() > {n} && "
                                       "!window.dancegraph.busy()", timeout=300_000)

            # the playhead a little into the song, paused
            page.evaluate(f"document.getElementById('audio').currentTime = {0.3 * dur}")
            shot("timeline-danced.png")
            # drag a range on the timeline (about a fifth of the song)
            a, c = 0.42 * dur, 0.62 * dur
            page.mouse.move(x_at(a), y_blocks)
            page.mouse.down()
            page.mouse.move(x_at(c), y_blocks, steps=8)
            page.mouse.up()
            shot("timeline-range-selected.png")
            n = page.evaluate("window.dancegraph.historyLength()")
            page.keyboard.press("r")
            wait_edit(n)
            shot("timeline-rerolled.png")
            # click the widest danced block before the range and pin it
            p1 = page.evaluate("window.dancegraph.plan()")
            before = [s for s in p1["segments"] if s["t_end"] < a]
            wide = max((s for s in before if not s["transition"]),
                       key=lambda s: s["t_end"] - s["t_start"])
            page.mouse.click(x_at((wide["t_start"] + wide["t_end"]) / 2), y_blocks)
            n = page.evaluate("window.dancegraph.historyLength()")
            page.keyboard.press("p")
            wait_edit(n)
            shot("timeline-pinned.png")
            # the "⋯" menu of the block with the most alternatives (few blocks have any:
            # most fit only between their neighbours as they are)
            fits = page.evaluate(f"""Promise.all({json.dumps([s["i"] for s in before])}.map(
                (i) => fetch('/api/dances/{p1["dance"]}/candidates?v=' +
                window.dancegraph.version() + '&i=' + i).then(r => r.json())
                .then(j => j.candidates.length)))""")
            pick = max(zip(fits, before, strict=True),
                       key=lambda x: (x[0], not x[1]["transition"],
                                      x[1]["t_end"] - x[1]["t_start"]))[1]
            page.mouse.click(x_at((pick["t_start"] + pick["t_end"]) / 2), y_blocks)
            page.click("#cand-btn")
            page.wait_for_function("document.querySelectorAll('#cand-menu li').length > 0 && "
                                   "!document.querySelector('#cand-menu').textContent"
                                   ".includes('finding')", timeout=120_000)
            shot("timeline-candidates.png")
            page.click("#cand-btn")
            # a section band: click it, choose a style
            sections = page.evaluate("window.dancegraph.sections()")
            k = min(1, len(sections) - 1)
            s = sections[k]
            page.mouse.click(x_at((s["start"] + s["end"]) / 2), box["y"] + 8)
            styles = page.eval_on_selector_all("#style-select option",
                                               "els => els.map(e => e.value).filter(Boolean)")
            if styles:
                page.select_option("#style-select", styles[0])
            shot("section-style-chosen.png")
            if styles:
                n = page.evaluate("window.dancegraph.historyLength()")
                page.click("#style-btn")
                wait_edit(n)
                shot("section-restyled.png")
            b.close()
            if errors:
                raise SystemExit(f"page errors: {errors}")
    finally:
        srv.shutdown()
        srv.server_close()
    for p in shots:
        print(f"{p} ({p.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
