"""Browser timing of a Re-roll (issue 13 section 4): key press to the new motion playing.

Serves the web app on 127.0.0.1 with the shared CMU library's graph (or ``--library``),
dances a song (default: the synthesised demo song, 30 s, or ``--song``), then presses R
over a ``--range`` second range ``--n`` times in Debian's chromium, with the audio
playing (or ``--paused``), and prints per edit and as medians:

* **server**: the request on the wire to its last byte received, as the page's
  Resource Timing saw it (``requestStart`` to ``responseEnd``), and the server's own
  ``Server-Timing`` figures of it: wall clock and **CPU time** (``time.thread_time`` of
  the handler thread and of the pool thread that made the edit: plan, incremental
  realisation, channel conversion, hash, JSON and packing);
* **page**: key press (the key event's time stamp) to the request on the wire, plus the
  answer received to the first frame drawn with the new motion (unpack, write the
  changed frames into the animation tracks in place, redraw); its main-thread CPU is not
  separable from the drawing, so it is wall clock;
* the CPU time the browser's processes (chromium and the Playwright driver, from
  ``/proc``) used per second while the edits ran, and the load average before and after.

Not a test: nothing is asserted.

    PYTHONPATH=src python benchmarks/web_edit.py --song ../shared/data/music/annotated/X.wav
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path


def _descendants_cpu(root: int) -> float:
    """CPU seconds (user + system) of the live descendants of process ``root``."""
    parent: dict[int, int] = {}
    ticks: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()
        parent[int(d.name)] = int(fields[1])
        ticks[int(d.name)] = int(fields[11]) + int(fields[12])
    total, todo = 0, [root]
    while todo:
        p = todo.pop()
        for c, pp in parent.items():
            if pp == p:
                total += ticks[c]
                todo.append(c)
    return total / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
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
                time.sleep(1.0)
            load0 = os.getloadavg()
            w0, c0 = time.perf_counter(), _descendants_cpu(os.getpid())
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
                st = t["server_timing"]
                print(f"edit {k}: server CPU {st.get('cpu', float('nan')):.0f} ms (plan "
                      f"{t['server_cpu_ms']['plan']:.0f}, realise "
                      f"{t['server_cpu_ms']['realise']:.0f}), server wall "
                      f"{st.get('total', float('nan')):.0f} ms, on the wire "
                      f"{t['request_ms']:.0f} ms; page {t['page_ms']:.0f} ms (before "
                      f"{t['before_ms']:.0f}, answer to frame {t['after_ms']:.0f}, of it "
                      f"apply {t['apply_ms']:.1f}); key to frame {t['total_ms']:.0f} ms; "
                      f"frames {t['frames']}, {t['bytes'] / 1e3:.0f} kB", flush=True)
            browser_cpu = (_descendants_cpu(os.getpid()) - c0) / (time.perf_counter() - w0)
            load1 = os.getloadavg()
            playing = page.evaluate("!document.getElementById('audio').paused")
            b.close()
    finally:
        srv.shutdown()
        srv.server_close()

    def med(key, sub=None):
        xs = [r[key][sub] if sub else r[key] for r in rows]
        return statistics.median([x for x in xs if x is not None])

    print(f"median of {len(rows)} ({'audio playing' if playing else 'paused'}): "
          f"server CPU {med('server_timing', 'cpu'):.0f} ms (plan "
          f"{med('server_cpu_ms', 'plan'):.0f}, realise {med('server_cpu_ms', 'realise'):.0f}),"
          f" server wall {med('server_timing', 'total'):.0f} ms, on the wire "
          f"{med('request_ms'):.0f} ms; page {med('page_ms'):.0f} ms (before "
          f"{med('before_ms'):.0f}, answer to frame {med('after_ms'):.0f}, apply "
          f"{med('apply_ms'):.1f}); key to frame {med('total_ms'):.0f} ms; frames "
          f"{min(r['frames'] for r in rows)}-{max(r['frames'] for r in rows)}")
    print(f"browser processes' CPU while editing: {browser_cpu:.2f} cores; load average "
          f"{load0[0]:.2f} before, {load1[0]:.2f} after (2 cores)")


if __name__ == "__main__":
    main()
