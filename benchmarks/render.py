"""Benchmark: the dance video renderer against a matplotlib 3D line-skeleton animation.

Renders the same 30 s dance (CMU 05_02, a modern-dance phrase, looped with its floor
position carried over, resampled to 30 fps) at 640x480:

* ours: ``dancegraph.render.video.render`` -- shaded capsule figure, anti-aliased floor
  grid, soft shadow, following camera, beat indicator and floor ring, timeline, music
  muxed as AAC; H.264 through an ffmpeg pipe;
* baseline: matplotlib ``Axes3D`` with one line per bone (no floor, no shading, no
  audio), camera limits following the root, written with ``matplotlib.animation.
  FFMpegWriter`` (libx264, ``-preset ultrafast``, yuv420p: the same encoder settings).

Wall-clock frames per second, end to end (scene setup and encoding included).

Run: ``/work/venv/bin/python benchmarks/render.py [--seconds 30] [--hd]``
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("DANCEGRAPH_SHARED", ROOT.parent / "shared"))
CLIP = SHARED / "data/mocap/cmu/05_02.amc"
SONG = SHARED / "data/music/midi/openmsx_chemistry_lab_0s-30s.wav"
BEATS = SHARED / "data/music/midi/openmsx_chemistry_lab_0s-30s.beats"


def dance(seconds: float, fps: float = 30.0):
    """05_02 looped to ``seconds``: each repeat starts where the previous one ended."""
    from dancegraph.motion.io import load_motion
    from dancegraph.motion.kinematics import concatenate, resample, transform_floor

    clip = resample(load_motion(CLIP), fps)
    parts, have = [], 0
    offset = np.zeros(2)
    while have < seconds * fps:
        part = transform_floor(clip, 0.0, float(offset[0]), float(offset[1]))
        parts.append(part)
        have += part.n_frames
        offset = part.root_positions[-1, [0, 2]] - clip.root_positions[0, [0, 2]]
    return concatenate(parts)[: int(round(seconds * fps))].with_arrays(name="05_02 looped")


def cpu() -> np.ndarray:
    """CPU seconds used so far by this process and by its (finished) children."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return np.array([me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime])


def run_ours(motion, out: Path, size, beats) -> tuple[float, np.ndarray]:
    from dancegraph.render.video import render

    c0, t0 = cpu(), time.perf_counter()
    render(motion, SONG, out, beats=beats, size=size, fps=30, force=True)
    return time.perf_counter() - t0, cpu() - c0


def run_matplotlib(motion, out: Path, size) -> tuple[float, np.ndarray]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter

    from dancegraph.motion.kinematics import forward_kinematics
    from dancegraph.render.video import find_ffmpeg

    matplotlib.rcParams["animation.ffmpeg_path"] = find_ffmpeg()
    c0, t0 = cpu(), time.perf_counter()
    pos = forward_kinematics(motion)  # [F, J, 3], Y up
    parents = motion.skeleton.parents
    bones = [(int(parents[j]), j) for j in range(1, motion.skeleton.n_joints)]
    dpi = 100
    fig = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    lines = [ax.plot([], [], [], lw=2, color="C0")[0] for _ in bones]
    ax.set_box_aspect((1, 1, 1))
    writer = FFMpegWriter(fps=30, codec="libx264",
                          extra_args=["-preset", "ultrafast", "-pix_fmt", "yuv420p"])
    with writer.saving(fig, str(out), dpi):
        for i in range(motion.n_frames):
            p = pos[i]
            for line, (a, b) in zip(lines, bones, strict=True):
                # matplotlib's z is up: plot (x, -z, y).
                line.set_data_3d([p[a, 0], p[b, 0]], [-p[a, 2], -p[b, 2]], [p[a, 1], p[b, 1]])
            cx, cz = p[0, 0], -p[0, 2]
            ax.set_xlim(cx - 1, cx + 1)
            ax.set_ylim(cz - 1, cz + 1)
            ax.set_zlim(0, 2)
            writer.grab_frame()
    plt.close(fig)
    return time.perf_counter() - t0, cpu() - c0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--hd", action="store_true", help="also time ours at 1280x720")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    for p in (CLIP, SONG, BEATS):
        if not p.exists():
            print(f"missing shared data: {p}", file=sys.stderr)
            return 1
    from dancegraph.audio.beats import read_beats_file

    beats = read_beats_file(BEATS)
    motion = dance(args.seconds)
    n = motion.n_frames
    size = (640, 480)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        ours = [run_ours(motion, Path(tmp) / f"ours{k}.mp4", size, beats) for k in range(2)]
        wall, cpu_s = min(ours, key=lambda r: r[0])
        rows.append(("dancegraph render (shaded capsules, floor, shadow, beat, audio)",
                     "640x480", wall, cpu_s))
        base_wall, base_cpu = run_matplotlib(motion, Path(tmp) / "mpl.mp4", size)
        rows.append(("matplotlib 3D lines + FFMpegWriter (no floor, no audio)", "640x480",
                     base_wall, base_cpu))
        if args.hd:
            w2, c2 = run_ours(motion, Path(tmp) / "hd.mp4", (1280, 720), beats)
            rows.append(("dancegraph render", "1280x720", w2, c2))
    print(f"{n} frames ({args.seconds:g} s at 30 fps), CMU 05_02 looped, "
          f"song {SONG.name}; load average at start: {load:.1f} (2 cores)\n")
    print("| renderer | size | wall s | frames/s (wall) | CPU s: renderer + ffmpeg "
          "| frames/s, CPU-bound on 2 idle cores* | vs matplotlib (wall) "
          "| vs matplotlib (CPU-bound) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    base_est = n / base_cpu.max()
    for name, sz, wall, c in rows:
        est = n / c.max()
        print(f"| {name} | {sz} | {wall:.2f} | {n / wall:.0f} | {c[0]:.2f} + {c[1]:.2f} | "
              f"{est:.0f} | {base_wall / wall:.1f}x | {est / base_est:.1f}x |")
    print("\nOurs at 640x480, every run: "
          + ", ".join(f"{n / r[0]:.0f} frames/s ({r[0]:.2f} s)" for r in ours)
          + "; the table shows the fastest.")
    print("\n*frames / max(renderer CPU s, ffmpeg CPU s): the two processes run in "
          "parallel, so on an otherwise idle 2-core machine the slower one sets the pace.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
