"""Motion I/O benchmark: read + forward kinematics, dancegraph next to pybvh.

Run: /work/venv/bin/python benchmarks/io.py [--repeat 5] [--data ../shared/data/mocap]

Rows:
* the whole shared library (35 CMU ASF/AMC clips + the DAZ BVH) through
  ``load_motion`` + ``forward_kinematics`` (pybvh reads no ASF/AMC, so only its BVH);
* the DAZ BVH (1198 frames, 43 joints) and two 12,000-frame BVH files written for
  the benchmark (the DAZ skeleton, and a CMU skeleton converted from 05_02.amc),
  read + FK by dancegraph and by pybvh in the same run;
* the six-channel Bandai Namco layout (position channels on every joint, a static root):
  the walk, and its frame lines repeated to 12,000 frames. pybvh refuses position
  channels on non-root joints, so these rows have no peer.

Since issue 14 a read also finds the unit and up axis from the motion (FK of up to 400
frames) and re-roots or keeps translation tracks; the figures include that.

Each figure is the median of ``--repeat`` runs; dancegraph and pybvh alternate.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def timed(fn) -> tuple[float, float]:
    """(wall, CPU) seconds of one call; CPU time is less disturbed by a loaded machine."""
    t, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t, time.process_time() - c


def medians(runs: list[tuple[float, float]]) -> tuple[float, float]:
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def tile(motion, n_frames: int):
    """A motion of ``n_frames`` frames: the clip repeated (root path restarts)."""
    k = -(-n_frames // motion.n_frames)
    return motion.with_arrays(np.tile(motion.root_positions, (k, 1))[:n_frames],
                              np.tile(motion.rotations, (k, 1, 1))[:n_frames])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "mocap")
    args = ap.parse_args()

    import pybvh

    from dancegraph.motion.bvh import save_bvh
    from dancegraph.motion.io import load_motion
    from dancegraph.motion.kinematics import forward_kinematics

    cmu = args.data / "cmu"
    daz = args.data / "bvh" / "cmu_60_10_daz.bvh"
    with open(args.data / "MANIFEST.csv", newline="") as f:
        fps = {r["file"]: float(r["fps_nominal"] or 120) for r in csv.DictReader(f)}
    clips = sorted(cmu.glob("*.amc"))

    def ours_library() -> int:
        frames = 0
        for c in clips:
            m = load_motion(c, fps=fps.get(f"cmu/{c.name}", 120.0))
            frames += forward_kinematics(m).shape[0]
        m = load_motion(daz, fps=60)
        return frames + forward_kinematics(m).shape[0]

    def ours(path: Path):
        return lambda: forward_kinematics(load_motion(path))

    def peer(path: Path):
        return lambda: pybvh.read_bvh_file(str(path), world_up="+y").node_positions()

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        big_daz = Path(tmp) / "daz_12000.bvh"
        save_bvh(tile(load_motion(daz, fps=60), 12000), big_daz)
        big_cmu = Path(tmp) / "cmu_05_02_12000.bvh"
        save_bvh(tile(load_motion(cmu / "05_02.amc"), 12000), big_cmu)

        bandai = args.data / "bvh" / "bandai_namco" / "dataset-1_walk_normal_001.bvh"
        big_bandai = Path(tmp) / "bandai_12000.bvh"
        if bandai.is_file():
            head, _, body = bandai.read_text().partition("MOTION")
            lines = body.strip("\n").split("\n")
            frames_ = lines[2:]
            reps = (frames_ * (-(-12000 // len(frames_))))[:12000]
            big_bandai.write_text(f"{head}MOTION\nFrames: 12000\n{lines[1]}\n"
                                  + "\n".join(reps) + "\n")

        n_lib = ours_library()
        rows.append((f"shared library: {len(clips)} ASF/AMC + 1 BVH, {n_lib} frames",
                     medians([timed(ours_library) for _ in range(args.repeat)]), None))
        for label, path in [("DAZ BVH, 1198 frames x 43 joints", daz),
                            ("BVH 12,000 frames x 43 joints (DAZ skeleton)", big_daz),
                            ("BVH 12,000 frames x 31 joints (CMU skeleton)", big_cmu)]:
            a, b = ours(path), peer(path)
            ta, tb = [], []
            for _ in range(args.repeat):
                ta.append(timed(a))
                tb.append(timed(b))
            # Same answer (pybvh reports positions in file units).
            diff = np.abs(a() * 1.0 - b() * load_motion(path).skeleton.unit).max()
            assert diff < 1e-6, diff
            rows.append((label, medians(ta), medians(tb)))
        if bandai.is_file():
            for label, path in [("Bandai six-channel BVH, 195 frames x 21 joints", bandai),
                                ("Bandai six-channel BVH, 12,000 frames", big_bandai)]:
                rows.append((label, medians([timed(ours(path)) for _ in range(args.repeat)]),
                             "refused"))

    print(f"median of {args.repeat} runs, read + forward kinematics, seconds wall (CPU)\n")
    print("| input | dancegraph | pybvh | pybvh / dancegraph, wall (CPU) |")
    print("|---|---:|---:|---:|")
    for label, ta, tb in rows:
        ours_s = f"{ta[0]:.3f} ({ta[1]:.3f})"
        if tb is None:
            print(f"| {label} | {ours_s} | n/a (reads no ASF/AMC) | |")
        elif tb == "refused":
            print(f"| {label} | {ours_s} | n/a (refuses position channels on non-root "
                  "joints) | |")
        else:
            print(f"| {label} | {ours_s} | {tb[0]:.3f} ({tb[1]:.3f}) | "
                  f"{tb[0] / ta[0]:.2f}x ({tb[1] / ta[1]:.2f}x) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
