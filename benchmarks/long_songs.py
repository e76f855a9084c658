"""Time and peak memory of the CLI on long songs (10 and 30 minutes by default).

Run: /work/venv/bin/python benchmarks/long_songs.py [--minutes 10,30] [--out DIR]
[--commands beats,structure,stretch,dance,dance-cmu]

Each song is the shared recordings (``../shared/data/music/unannotated/*.ogg``, then
``annotated/*.flac``) mixed to mono at 44.1 kHz and joined end to end with 2 s linear
crossfades, cycling through them until it is long enough, cut to length and written as a
16-bit WAV. Every command runs in a fresh process (``python -m dancegraph ...`` with this
checkout's ``src`` first on the path, ``DANCEGRAPH_NO_PROGRESS=1``) and is measured with
``os.wait4``: wall seconds and the child's peak resident memory (``ru_maxrss``). The
commands: ``beats SONG -o``, ``structure SONG --json``, ``stretch SONG OUT.ogg --rate 1.2``,
``dance SONG`` on the embedded library and (``dance-cmu``) on ``../shared/data/mocap/cmu``
(its graph built once into a fresh ``DANCEGRAPH_CACHE`` before the timed runs).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy.signal import resample_poly

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
MUSIC = DATA / "music"
CMU = DATA / "mocap" / "cmu"
SR = 44100


def long_song(path: Path, seconds: float, *, crossfade: float = 2.0) -> Path:
    """Write a song of ``seconds`` from the shared recordings (see the module doc)."""
    files = sorted((MUSIC / "unannotated").glob("*.ogg")) + sorted(
        (MUSIC / "annotated").glob("*.flac"))
    if not files:
        raise SystemExit(f"no shared recordings in {MUSIC}")
    xf = int(crossfade * SR)
    ramp = np.linspace(0.0, 1.0, xf, dtype=np.float32)
    parts: list[np.ndarray] = []
    total, i = 0, 0
    while total < seconds * SR:
        y, sr = sf.read(files[i % len(files)], dtype="float32", always_2d=True)
        y = y.mean(axis=1)
        if sr != SR:
            y = resample_poly(y, SR, sr).astype(np.float32)
        if parts:
            prev = parts[-1]
            prev[-xf:] = prev[-xf:] * (1 - ramp) + y[:xf] * ramp
            y = y[xf:]
        parts.append(y)
        total += len(y)
        i += 1
    song = np.concatenate(parts)[:int(seconds * SR)]
    sf.write(path, song, SR, subtype="PCM_16")
    return path


def measure(argv: list[str], env: dict[str, str]) -> tuple[float, float, int]:
    """(wall seconds, peak RSS in MB, exit status) of one command in a fresh process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "dancegraph", *argv], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode:
        print(f"  {' '.join(argv)}: exit {proc.returncode}: {err.strip()[-300:]}",
              file=sys.stderr)
    return seconds, usage.ru_maxrss / 1024.0, proc.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", default="10,30")
    ap.add_argument("--commands", default="beats,structure,stretch,dance,dance-cmu")
    ap.add_argument("--out", help="folder for the songs and outputs (default: a temporary)")
    a = ap.parse_args()
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="dancegraph-long-"))
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "DANCEGRAPH_NO_PROGRESS": "1",
           "DANCEGRAPH_CACHE": str(out / "cache")}
    commands = a.commands.split(",")
    if "dance-cmu" in commands:          # the graph's build is not part of a dance's time
        warm = long_song(out / "warm.wav", 20.0)
        measure(["dance", str(warm), "--library", str(CMU), "-o", str(out / "warm"),
                 "--force"], env)
    print("| song | command | seconds | peak RSS (MB) | exit |")
    print("|---|---|---:|---:|---:|")
    for minutes in (float(m) for m in a.minutes.split(",")):
        song = long_song(out / f"song{minutes:g}.wav", 60.0 * minutes)
        o = out / f"out{minutes:g}"
        runs = {
            "beats": ["beats", str(song), "-o", str(o) + ".beats", "--force"],
            "structure": ["structure", str(song), "--json"],
            "stretch": ["stretch", str(song), str(o) + ".ogg", "--rate", "1.2", "--force"],
            "dance": ["dance", str(song), "-o", str(o) + "-dance", "--force"],
            "dance-cmu": ["dance", str(song), "--library", str(CMU), "-o",
                          str(o) + "-cmu", "--force"],
        }
        for name in commands:
            seconds, mb, code = measure(runs[name], env)
            print(f"| {minutes:g} min | {name} | {seconds:.1f} | {mb:.0f} | {code} |",
                  flush=True)


if __name__ == "__main__":
    main()
