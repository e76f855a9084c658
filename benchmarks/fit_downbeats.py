"""Fit the downbeat weights of :mod:`dancegraph.audio.downbeats` on the training set.

Run (after ``python benchmarks/structure_train.py`` and ``python benchmarks/structure_set.py``)::

    python benchmarks/fit_downbeats.py [--train DIR [--train DIR2 ...]] [--set DIR]
                                       [--cache FILE] [--lam 1] [--loo]

Material: every piece of the training sets (``structure_train.py``, disjoint from the
constructed set's sources; the constants in the code were fitted on two, the default seed
and ``--seed 720261216``, 80 pieces, each ``--train``) and the constructed set's *tuning*
half (``split == "tune"``); the held-out half is never read. Each piece contributes
twice: with its reference beats and with the beats our default tracker detects
(automatic tempo octave), so the weights see both clean and real beat grids.

Model: for every (bar length ``m``, phase ``k``) candidate
(:func:`~dancegraph.audio.downbeats.bar_candidates`: cue contrasts, bar-length indicators,
lag similarity) the score is ``w · x``; the candidates' softmax is fitted by weighted
cross-entropy against a soft target ``q ∝ exp((F - max F) / 0.05)``, ``F`` each
candidate's downbeat F-measure (mir_eval, ±70 ms) against the reference downbeats, each
example weighted by its best ``F`` (examples whose best ``F`` is below 0.3 — beats no bar
choice can fix — are left out), with an L2 penalty ``lam/2 |w - w0|²`` towards ``w0``,
the previous hand-set rule (equal cue weights 6, meter priors -1.5 / -1.0 for 2 / 3, no
lag term, the two low-band cues added since at 0); ``lam`` = :data:`LAM`. Prints the
constants to paste into ``audio/downbeats.py`` and, with ``--loo``, leave-one-piece-out
downbeat F of the training and tuning pieces.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import mir_eval  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from dancegraph.audio.beats import detect_beats  # noqa: E402
from dancegraph.audio.downbeats import (  # noqa: E402
    CUE_NAMES,
    bar_candidates,
    downbeat_cues,
    lag_similarity,
)
from dancegraph.audio.io import load_audio  # noqa: E402
from dancegraph.audio.onset import chromagram, onset_features  # noqa: E402

#: The prior of the fit: the rule before the fit (equal weights 6, meter priors).
W0 = np.concatenate([[6.0] * 4 + [0.0] * (len(CUE_NAMES) - 4), [-1.5, -1.0], [0.0, 0.0]])
TAU = 0.05
MIN_F = 0.3
#: The L2 penalty adopted (the most regularised of 1, 3, 10 within one paired standard
#: error of the best leave-one-piece-out downbeat F, BENCHMARKS.md ``## structure``).
LAM = 3.0
#: The second training set's seed (``structure_train.py --seed``).
SEED2 = 720261216


def examples(trains: list[Path], set_dir: Path) -> list[dict]:
    """Per piece and beat source: the candidates, their features and downbeat F."""
    out = []
    pieces = [(t, d) for t in trains for d in json.loads((t / "index.json").read_text())]
    pieces += [(set_dir, d) for d in json.loads((set_dir / "index.json").read_text())
               if d["split"] == "tune"]
    for root, d in pieces:
        truth = json.loads((root / f"{d['name']}.json").read_text())
        y, sr = load_audio(root / f"{d['name']}.wav")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = onset_features(y, sr)
            det = detect_beats(y, sr, features=f).times
        chroma = chromagram(y, sr)
        ref_down = np.asarray(truth["downbeats"])
        for src, times in (("detected", det), ("reference", np.asarray(truth["beats"]))):
            cues, bc, tb = downbeat_cues(f.spec, f.flux, f.centres, f.fps, times, chroma)
            cands, x = bar_candidates(cues, lag_similarity(bc, tb))
            fs = np.array([mir_eval.beat.f_measure(ref_down, times[k::m]) for m, k in cands])
            out.append({"name": f"{root.name}/{d['name']}", "split": d["split"], "src": src,
                        "meter": truth["meter"], "cands": cands, "x": x, "f": fs})
        print(f"{d['name']}: {len(det)} beats", file=sys.stderr, flush=True)
    return out


def fit(exs: list[dict], lam: float = LAM, w0: np.ndarray = W0) -> np.ndarray:
    """The weights minimising the weighted cross-entropy + ``lam/2 |w - w0|²``."""
    data = []
    for e in exs:
        if len(e["f"]) == 0 or e["f"].max() < MIN_F:
            continue
        q = np.exp((e["f"] - e["f"].max()) / TAU)
        data.append((e["x"], q / q.sum(), float(e["f"].max())))

    def obj(w: np.ndarray) -> tuple[float, np.ndarray]:
        loss, grad = 0.5 * lam * float((w - w0) @ (w - w0)), lam * (w - w0)
        for x, q, wt in data:
            s = x @ w
            s = s - s.max()
            p = np.exp(s) / np.exp(s).sum()
            loss -= wt * float(q @ np.log(p + 1e-300))
            grad = grad - wt * (x.T @ (q - p))
        return loss, grad

    return minimize(obj, w0.copy(), jac=True, method="L-BFGS-B").x


def choose(e: dict, w: np.ndarray) -> tuple[int, float]:
    """The chosen candidate's bar length and downbeat F."""
    i = int(np.argmax(e["x"] @ w))
    return e["cands"][i][0], float(e["f"][i])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", type=Path, action="append", default=None,
                    help="a structure_train.py output (repeatable)")
    ap.add_argument("--set", type=Path, default=None, help="structure_set.py output")
    ap.add_argument("--cache", type=Path, default=None,
                    help="pickle of the examples (written if absent, read if present)")
    ap.add_argument("--lam", type=float, default=LAM)
    ap.add_argument("--loo", action="store_true", help="leave-one-piece-out scores")
    args = ap.parse_args()
    from dancegraph._util import cache_dir

    trains = args.train or [cache_dir("structure-train")]
    set_dir = args.set or cache_dir("structure-set")
    if args.cache is not None and args.cache.exists():
        exs = pickle.loads(args.cache.read_bytes())
    else:
        exs = examples(trains, set_dir)
        if args.cache is not None:
            args.cache.write_bytes(pickle.dumps(exs))
    w = fit(exs, args.lam)
    nc = len(CUE_NAMES)
    print("CUE_WEIGHTS = (" + ", ".join(f"{v:.3f}" for v in w[:nc]) + ")  # "
          + ", ".join(CUE_NAMES))
    print(f"METER_BIAS = {{2: {w[nc]:.3f}, 3: {w[nc + 1]:.3f}, 4: 0.0}}")
    print(f"LAG_WEIGHTS = ({w[nc + 2]:.3f}, {w[nc + 3]:.3f})")
    rows = [("fitted (in sample)", lambda e: w), ("prior w0", lambda e: W0)]
    if args.loo:
        loo = {}
        for name in sorted({e["name"] for e in exs}):
            loo[name] = fit([e for e in exs if e["name"] != name], args.lam)
        rows.append(("leave one piece out", lambda e: loo[e["name"]]))
    for label, wf in rows:
        parts = []
        for split in ("train", "tune"):
            sel = [e for e in exs if e["split"] == split and e["src"] == "detected"]
            got = [choose(e, wf(e)) for e in sel]
            m3 = [m == 3 for (m, _), e in zip(got, sel, strict=True) if e["meter"] == 3]
            parts.append(f"{split} F {np.mean([f for _, f in got]):.3f}, "
                         f"3/4 meter {sum(m3)}/{len(m3)}")
        print(f"{label}: " + "; ".join(parts) + " (detected beats)")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main())
