"""Web server under load: concurrency, memory and latency (127.0.0.1 only).

Run::

    /work/venv/bin/python benchmarks/web.py [--phases load,slow,memory] [--songs 30]
        [--seconds 300] [--rounds 2]

The server runs as its own process (``dancegraph.web.server.serve``, the real dance
pipeline on a graph of nine CMU clips saved to a temporary file; the cache in a
temporary folder) on a free port of 127.0.0.1; every request of this script goes to
127.0.0.1 and every loop is bounded. Phases:

* ``load``: ``--rounds`` rounds of 100 requests released at once by a barrier, 20 each
  of ``GET /``, ``GET /api/songs``, ``POST /api/dance``, ``GET .../analysis`` and
  ``POST /api/upload`` (a 10 s song); counts the HTTP answers by status and the
  requests that got no HTTP answer (reset, refused), while another thread times
  ``GET /`` (median, p90 of 40).
* ``slow``: 60 clients open a connection and send half a request line, then stall; the
  server must drop them after its client timeout (``--client-timeout``) while ``GET /``
  keeps answering (median, p90 of 40).
* ``memory``: ``--songs`` concurrent uploads of a ``--seconds`` s song (44.1 kHz
  stereo, 16-bit WAV), then as many concurrent tempo edits of it (distinct regions, so
  nothing is shared); the server's peak RSS (``VmHWM``) and its RSS before, after each
  step and 5 s after the load.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
import urllib.error
import urllib.request
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("DANCEGRAPH_SHARED", ROOT.parent / "shared")).resolve()
CMU = SHARED / "data" / "mocap" / "cmu"
HOST = "127.0.0.1"  # never any other address

SERVER = textwrap.dedent("""
    import dataclasses, sys
    from pathlib import Path
    from dancegraph.web.server import ServerConfig, serve
    kw = dict(host="127.0.0.1", port=int(sys.argv[1]), graph=Path(sys.argv[2]), video=False,
              max_upload_mb=80, max_duration=900, client_timeout=float(sys.argv[3]))
    known = {f.name for f in dataclasses.fields(ServerConfig)}  # (--src of older code)
    serve(ServerConfig(**{k: v for k, v in kw.items() if k in known}))
""")


def wav_bytes(seconds: float, sr: int = 44100, channels: int = 2, seed: int = 0) -> bytes:
    """A beat-like test song: clicks at 120 bpm over quiet noise, 16-bit WAV."""
    import soundfile as sf

    n = int(seconds * sr)
    rng = np.random.default_rng(seed)
    y = (0.05 * rng.standard_normal(n)).astype(np.float32)
    click = (0.7 * np.sin(2 * np.pi * 900 * np.arange(600) / sr)).astype(np.float32)
    for i in range(0, n - 600, sr // 2):
        y[i:i + 600] += click
    buf = io.BytesIO()
    sf.write(buf, np.repeat(y[:, None], channels, axis=1), sr, format="WAV", subtype="PCM_16")
    return buf.getvalue()


def make_graph(path: Path) -> Path:
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library

    lib = path.parent / "lib9"
    lib.mkdir(exist_ok=True)
    for name in ("05.asf", *(f"05_{i:02d}.amc" for i in range(2, 11))):
        if not (lib / name).exists():
            (lib / name).symlink_to(CMU / name)
    build_graph(load_library(lib), cache=False).save(path, force=True)
    return path


class Server:
    """The server process on a free loopback port."""

    def __init__(self, work: Path, graph: Path, client_timeout: float, src: Path) -> None:
        with socket.socket() as s:
            s.bind((HOST, 0))
            self.port = s.getsockname()[1]
        script = work / "serve.py"
        script.write_text(SERVER)
        env = dict(os.environ, DANCEGRAPH_CACHE=str(work / "cache"),
                   PYTHONPATH=str(src))
        self.proc = subprocess.Popen([sys.executable, str(script), str(self.port), str(graph),
                                      str(client_timeout)], env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if "serving on" not in line:
            raise RuntimeError(line + self.proc.stderr.read())
        self.base = f"http://{HOST}:{self.port}"
        self.token = self.get_json("/api/config").get("token", "")

    def status(self, key: str) -> float:
        """A /proc status field of the server process, MiB."""
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
        return float("nan")

    def request(self, method: str, path: str, body: bytes | None = None,
                headers: dict[str, str] | None = None, timeout: float = 300) -> int | str:
        h = dict(headers or {})
        if method != "GET":
            h["X-DanceGraph-Token"] = self.token
        req = urllib.request.Request(self.base + path, data=body, method=method, headers=h)
        try:
            with urllib.request.urlopen(req, timeout=timeout) as r:
                r.read()
                return r.status
        except urllib.error.HTTPError as e:
            e.read()
            return e.code
        except (OSError, urllib.error.URLError) as exc:
            return f"no answer ({type(exc).__name__})"

    def get_json(self, path: str) -> dict:
        with urllib.request.urlopen(self.base + path, timeout=60) as r:
            return json.loads(r.read())

    def post_json(self, path: str, obj: dict) -> tuple[int, dict]:
        req = urllib.request.Request(self.base + path, data=json.dumps(obj).encode(),
                                     method="POST",
                                     headers={"Content-Type": "application/json",
                                              "X-DanceGraph-Token": self.token})
        try:
            with urllib.request.urlopen(req, timeout=600) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"{}")

    def upload(self, data: bytes) -> tuple[int, dict]:
        req = urllib.request.Request(self.base + "/api/upload", data=data, method="POST",
                                     headers={"X-Filename": "song.wav",
                                              "X-DanceGraph-Token": self.token})
        try:
            with urllib.request.urlopen(req, timeout=600) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"{}")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(60)


def time_page(srv: Server, n: int, stop: threading.Event) -> list[float]:
    """Up to ``n`` timings of GET / (ms), one every 50 ms, until ``stop``."""
    out: list[float] = []
    for _ in range(n):
        if stop.is_set():
            break
        t0 = time.perf_counter()
        code = srv.request("GET", "/", timeout=30)
        if code == 200:
            out.append(1000 * (time.perf_counter() - t0))
        time.sleep(0.05)
    return out


def summary(ms: list[float]) -> str:
    if not ms:
        return "no answers"
    q = np.percentile(ms, [50, 90])
    return f"median {q[0]:.1f} ms, p90 {q[1]:.1f} ms (n={len(ms)})"


def phase_load(srv: Server, rounds: int) -> None:
    song = wav_bytes(10.0, sr=22050, channels=1)
    _, up = srv.upload(song)
    sid = up["song"]["id"]
    srv.get_json(f"/api/songs/{sid}/analysis")
    for r in range(rounds):
        barrier = threading.Barrier(100)

        def one(i: int, r: int = r, barrier: threading.Barrier = barrier) -> int | str:
            barrier.wait()
            kind = i % 5
            if kind == 0:
                return srv.request("GET", "/")
            if kind == 1:
                return srv.request("GET", "/api/songs")
            if kind == 2:
                return srv.request("POST", "/api/dance", json.dumps(
                    {"song": sid, "seed": 100 * r + i}).encode(),
                    {"Content-Type": "application/json"})
            if kind == 3:
                return srv.request("GET", f"/api/songs/{sid}/analysis")
            return srv.request("POST", "/api/upload", song, {"X-Filename": "s.wav"})

        stop = threading.Event()
        with ThreadPoolExecutor(101) as pool:
            timer = pool.submit(time_page, srv, 40, stop)
            t0 = time.perf_counter()
            codes = list(pool.map(one, range(100)))
            took = time.perf_counter() - t0
            stop.set()
            page = timer.result()
        counts = Counter(codes)
        print(f"load round {r + 1}: 100 concurrent mixed requests in {took:.1f} s: "
              f"{dict(sorted(counts.items(), key=str))}; GET / meanwhile: {summary(page)}",
              flush=True)
    # let the queued dances finish (bounded)
    for _ in range(600):
        if srv.get_json("/api/config").get("pending", 0) == 0:
            break
        time.sleep(1)


def phase_slow(srv: Server, timeout: float) -> None:
    socks = []
    for _ in range(60):
        s = socket.create_connection((HOST, srv.port), timeout=timeout + 30)
        s.sendall(b"GET /api/so")  # half a request line, then nothing
        socks.append(s)
    stop = threading.Event()
    ms = time_page(srv, 40, stop)
    t0 = time.perf_counter()
    dropped = 0
    busy = 0
    for s in socks:
        try:
            data = s.recv(4096)
            if data.startswith(b"HTTP/1.1 503"):
                busy += 1
            else:
                dropped += 1
        except TimeoutError:
            pass
        s.close()
    print(f"slow clients: 60 stalled connections; {busy} answered 503 at once (beyond the "
          f"connection limit), {dropped} dropped by the server within "
          f"{time.perf_counter() - t0 + 2:.1f} s (client timeout {timeout:g} s); "
          f"GET / meanwhile: {summary(ms)}", flush=True)


def phase_memory(srv: Server, songs: int, seconds: float) -> None:
    data = wav_bytes(seconds)
    print(f"memory: idle server RSS {srv.status('VmRSS'):.0f} MiB; song {seconds:g} s "
          f"44.1 kHz stereo, {len(data) / 2**20:.1f} MiB", flush=True)
    peak = [0.0]
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], srv.status("VmRSS"))
            time.sleep(0.05)

    w = threading.Thread(target=watch, daemon=True)
    w.start()
    t0 = time.perf_counter()
    with ThreadPoolExecutor(songs) as pool:
        ups = list(pool.map(lambda _: srv.upload(data), range(songs)))
    codes = Counter(s for s, _ in ups)
    print(f"  {songs} concurrent uploads: {dict(codes)} in {time.perf_counter() - t0:.1f} s; "
          f"RSS now {srv.status('VmRSS'):.0f} MiB, peak so far {srv.status('VmHWM'):.0f} MiB",
          flush=True)
    sid = next(b["song"]["id"] for s, b in ups if s == 201)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(songs) as pool:
        edits = list(pool.map(lambda i: srv.post_json(f"/api/songs/{sid}/tempo", {
            "start": 5.0 + i, "end": 5.0 + i + seconds / 3, "rate": 0.8 + 0.01 * i}),
            range(songs)))
    codes = Counter(s for s, _ in edits)
    print(f"  {songs} concurrent tempo edits (distinct regions): {dict(codes)} in "
          f"{time.perf_counter() - t0:.1f} s; RSS now {srv.status('VmRSS'):.0f} MiB", flush=True)
    time.sleep(5)
    srv.get_json("/api/songs")
    stop.set()
    w.join()
    print(f"  peak RSS (VmHWM) {srv.status('VmHWM'):.0f} MiB (sampled peak {peak[0]:.0f}); "
          f"5 s after the load {srv.status('VmRSS'):.0f} MiB", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", default="load,slow,memory")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--songs", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--client-timeout", type=float, default=5.0)
    ap.add_argument("--src", type=Path, default=ROOT / "src",
                    help="the dancegraph source tree the server runs (default: this one; "
                         "e.g. an export of an older commit, for before/after figures)")
    args = ap.parse_args(argv)
    phases = set(args.phases.split(","))
    print(f"load average {os.getloadavg()[0]:.1f}; cores {os.cpu_count()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="dancegraph-webbench-") as tmp:
        work = Path(tmp)
        graph = make_graph(work / "g.graph")
        srv = Server(work, graph, args.client_timeout, args.src)
        try:
            if "load" in phases:
                phase_load(srv, args.rounds)
            if "slow" in phases:
                phase_slow(srv, args.client_timeout)
            if "memory" in phases:
                phase_memory(srv, args.songs, args.seconds)
        finally:
            srv.stop()
    print(f"load average {os.getloadavg()[0]:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
