"""The paper's beat tracker on every annotated file, before and after the correction fix.

Run::

    python benchmarks/paper_tracker.py [--data ../shared/data/music]

For every audio file of ``annotated/`` and ``midi/`` with a ``.beats`` file beside it, the
paper's tracker (:func:`dancegraph.audio.paper.paper_beats`) runs with the causal filter
(the paper's) and the zero-phase one, each with the correction step as it is now (a
cluster spans less than one beat period) and as it was before the fix (a cluster ended
only at a gap of 0.4 periods: re-created here, for comparison only). The table gives the
paper's redundant and missing rates (one-to-one matching, +-70 ms) and mir_eval's F, all
after mir_eval's standard 5 s trim, mean over the files with reference beats after 5 s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import dancegraph.audio.paper as paper  # noqa: E402
from dancegraph.audio.beats import read_beats_file  # noqa: E402
from dancegraph.audio.io import load_audio  # noqa: E402
from dancegraph.metrics.beats import beat_scores, paper_rates  # noqa: E402

_FIXED = paper._correct


def _before_fix(cand, tq, vol, win, period, shift_db):
    """The correction step before the fix: no bound on a cluster's span."""
    keep, start = [], 0
    for k in range(1, len(cand) + 1):
        if k == len(cand) or tq[cand[k]] - tq[cand[k - 1]] >= win:
            cl = cand[start:k]
            keep.append(int(cl[vol[cl] >= vol[cl].max() - shift_db][0]))
            start = k
    return np.asarray(keep, dtype=int)


def files(data: Path) -> list[tuple[Path, Path]]:
    out = []
    for sub in ("annotated", "midi"):
        for f in sorted((data / sub).iterdir()):
            if f.suffix in (".wav", ".flac", ".ogg", ".mp3") and f.with_suffix(".beats").exists():
                out.append((f, f.with_suffix(".beats")))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "music")
    args = ap.parse_args()
    rows = {}
    songs = files(args.data)
    for audio, beats in songs:
        y, sr = load_audio(audio)
        ref = read_beats_file(beats)
        if np.sum(ref >= 5.0) == 0:
            continue
        for fix in ("after", "before"):
            paper._correct = _FIXED if fix == "after" else _before_fix
            for zp in (False, True):
                est = paper.paper_beats(y, sr, zero_phase=zp)[0]
                r = paper_rates(ref, est)
                f = beat_scores(ref, est)["f_measure"]
                rows.setdefault((fix, zp), []).append(
                    (r["redundant_rate"], r["missing_rate"], f))
    paper._correct = _FIXED
    n = len(next(iter(rows.values())))
    print(f"{n} files (annotated/ and midi/ with reference beats after 5 s; 5 s trim, "
          "+-70 ms one-to-one)\n")
    print("| correction step | filter | redundant | missing | F |")
    print("|---|---|---|---|---|")
    for (fix, zp), vals in rows.items():
        a = np.array(vals)
        print(f"| {fix} the fix | {'zero-phase' if zp else 'causal (paper)'} | "
              f"{a[:, 0].mean():.3f} | {a[:, 1].mean():.3f} | {a[:, 2].mean():.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
