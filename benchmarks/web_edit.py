"""Browser timing of a Re-roll (issue 13 section 4): key press to the new motion playing.

Serves the web app on 127.0.0.1 with the shared CMU library's graph (or ``--clips``
clips of it), dances a song (default: the synthesised demo song, 30 s, or ``--song``),
then presses R over a ``--range`` second range ``--n`` times in Debian's chromium and
prints, per edit, the server's part (plan + realise + answer, as the server measured
it, and the request's round trip as the page saw it) and the page's part (unpack,
write the frames in place, hash), with the median. Not a test: nothing is asserted.

    PYTHONPATH=src python benchmarks/web_edit.py --song ../shared/data/music/annotated/X.wav
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import threading
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--song", type=Path, default=None)
    ap.add_argument("--range", type=float, default=15.0, dest="span")
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--library", type=Path, default=None)
    ap.add_argument("--paused", action="store_true",
                    help="leave the audio paused (the software-rendered 3D view then draws "
                         "only on changes, so the page's main thread is free)")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from dancegraph.pipeline import load_graph
    from dancegraph.web.server import ServerConfig, make_server

    graph = load_graph(args.library)
    songs = None
    if args.song is not None:
        songs = Path(tempfile.mkdtemp())
        (songs / args.song.name).symlink_to(args.song.resolve())
    cfg = ServerConfig(port=0, graph=graph, jobs=2, video=False, songs_dir=songs,
                       work_dir=Path(tempfile.mkdtemp()))
    srv = make_server(cfg)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                   args=["--no-sandbox", "--use-gl=swiftshader",
                                         "--enable-unsafe-swiftshader"])
            page = b.new_page(viewport={"width": 1200, "height": 1000})
            page.goto(f"http://127.0.0.1:{srv.server_address[1]}/")
            page.wait_for_function("window.dancegraph && window.dancegraph.loaded()",
                                   timeout=120_000)
            if args.song is not None:
                sid = page.evaluate(f"""Array.from(document.querySelectorAll(
                    '#song-select option')).find(o => o.textContent.startsWith(
                    {json.dumps(args.song.name)})).value""")
                page.select_option("#song-select", sid)
            page.wait_for_function("window.dancegraph.analysis() !== null", timeout=300_000)
            page.click("#dance-btn")
            page.wait_for_function("window.dancegraph.editable() || window.dancegraph.error()",
                                   timeout=900_000)
            err = page.evaluate("window.dancegraph.error()")
            if err:
                raise SystemExit(err)
            dur = page.evaluate("window.dancegraph.plan().duration")
            if not args.paused:
                page.evaluate("document.getElementById('audio').play()")
            rows = []
            for k in range(args.n):
                t0 = (k * 3.0) % max(1.0, dur - args.span)
                page.evaluate(f"window.dancegraph.setSelection({t0}, {t0 + args.span})")
                n0 = page.evaluate("window.dancegraph.editTimings().length")
                page.keyboard.press("r")
                page.wait_for_function(f"window.dancegraph.editTimings().length > {n0} || "
                                       "window.dancegraph.error()", timeout=120_000)
                t = page.evaluate("window.dancegraph.editTimings()")[-1]
                rows.append(t)
                print(f"edit {k}: server {t['server_ms']['total']:.0f} ms (plan "
                      f"{t['server_ms']['plan']:.0f}, realise {t['server_ms']['realise']:.0f}),"
                      f" request {t['fetch_ms']:.0f} ms, page {t['page_ms']:.1f} ms, "
                      f"frames {t['frames']}")
            med = lambda xs: statistics.median(xs)  # noqa: E731
            server = med([r["server_ms"]["total"] for r in rows])
            print(f"median over {len(rows)}: server {server:.0f}"
                  f" ms, request round trip {med([r['fetch_ms'] for r in rows]):.0f} ms, page "
                  f"{med([r['page_ms'] for r in rows]):.1f} ms; load average "
                  f"{os.getloadavg()[0]:.2f}")
            b.close()
    finally:
        srv.shutdown()
        srv.server_close()


if __name__ == "__main__":
    main()
