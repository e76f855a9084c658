"""Record the golden dances that pin dancegraph's behaviour.

Twelve dances: three songs of ``../shared/data/music`` (a GTZAN excerpt, the tutorial pop
song, a MIDI render) x seeds 0 and 1 x reference and detected beats, made by
:func:`dancegraph.pipeline.run_dance` from the shared CMU library's graph at 30 fps built
on the exact all-pairs path (``exact=True``). For each
dance this writes ``tests/golden/data/<case>.npz`` (the BVH's MOTION values as integers of
1e-6, exactly the 6 decimals the file holds) and one ``tests/golden/golden.json`` with each
case's path (segment ids), frame count, the BVH's sha256 and the numpy/scipy/python versions
it was recorded with.

Run it (from the project root) only when a change alters a dance on purpose, and say why in
the commit message::

    python tests/golden/record.py

``tests/test_golden.py`` replays every case and compares.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import scipy

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SHARED = ROOT.parent / "shared" / "data"
MUSIC = SHARED / "music"
CMU = SHARED / "mocap" / "cmu"

SONGS = {
    "disco": ("annotated/gtzan_disco.00000.wav", "annotated/gtzan_disco.00000.beats"),
    "pop": ("annotated/tutorial_easy_pop_Shampoo.flac",
            "annotated/tutorial_easy_pop_Shampoo.beats"),
    "midi": ("midi/openmsx_chemistry_lab_0s-30s.wav", "midi/openmsx_chemistry_lab_0s-30s.beats"),
}
SEEDS = (0, 1)
BEAT_SOURCES = ("reference", "detected")


def cases() -> list[dict]:
    """Every golden case: name, song, beats file (or None), seed."""
    out = []
    for song, (audio, beats) in SONGS.items():
        for seed in SEEDS:
            for source in BEAT_SOURCES:
                out.append({"name": f"{song}-s{seed}-{source}", "song": audio,
                            "beats": beats if source == "reference" else None, "seed": seed})
    return out


def environment() -> dict:
    """The versions that decide whether byte identity (sha256) is expected."""
    return {"numpy": np.__version__, "scipy": scipy.__version__,
            "python": platform.python_version()}


def motion_values(bvh_text: str) -> np.ndarray:
    """The MOTION section's values of a BVH text as int64 in units of 1e-6."""
    lines = bvh_text.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.strip() == "MOTION")
    rows = [ln.split() for ln in lines[i + 3:] if ln.strip()]
    vals = np.array(rows, dtype=np.float64)
    return np.rint(vals * 1e6).astype(np.int64)


def golden_graph():
    """The shared CMU library's motion graph at 30 fps, built on the exact all-pairs path.

    The golden dances pin the exact path (``BuildParams(exact=True)``, issue 15): it is
    today's build and the oracle of the sub-quadratic default, whose neighbour search
    may find a slightly different set of transitions.
    """
    from dancegraph.pipeline import load_graph

    return load_graph(CMU, fps=30.0, params={"exact": True})


def dance(case: dict, graph, out_dir: Path) -> tuple[list[int], str]:
    """Make one golden case's dance; return its path and its BVH text."""
    from dancegraph.pipeline import run_dance

    beats = MUSIC / case["beats"] if case["beats"] else None
    res = run_dance(MUSIC / case["song"], out_dir, graph=graph, seed=case["seed"],
                    beats_file=beats, force=True)
    return [int(i) for i in res["path"]], Path(res["bvh"]).read_text(encoding="ascii")


def main() -> int:
    if not SHARED.is_dir():
        print(f"record.py: shared data not found at {SHARED}", file=sys.stderr)
        return 2
    graph = golden_graph()
    data = HERE / "data"
    data.mkdir(exist_ok=True)
    recorded = {"environment": environment(), "cases": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases():
            path, text = dance(case, graph, Path(tmp) / case["name"])
            vals = motion_values(text)
            np.savez_compressed(data / f"{case['name']}.npz", values=vals)
            recorded["cases"][case["name"]] = {
                **case, "path": path, "frames": int(vals.shape[0]),
                "sha256": hashlib.sha256(text.encode("ascii")).hexdigest()}
            print(f"{case['name']}: {len(path)} segments, {vals.shape[0]} frames")
    (HERE / "golden.json").write_text(json.dumps(recorded, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    raise SystemExit(main())
