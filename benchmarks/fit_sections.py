"""Fit the section-boundary constants of ``audio/structure.py`` on the training pieces.

Run (after ``python benchmarks/structure_train.py`` and ``python benchmarks/structure_set.py``)::

    python benchmarks/fit_sections.py [--train DIR] [--set DIR] [--cache FILE]

Pieces: every piece of the training set (``structure_train.py``, disjoint from the
constructed set's sources) and the constructed set's *tuning* half (``split == "tune"``;
the held-out half is never read). Each piece is analysed twice: with its reference beats and
downbeats (from its JSON) and with the beats our default tracker detects, so the fit sees
both exact and estimated bars.

Per bar, :func:`dancegraph.audio.structure.boundary_cues` gives the cues of
``CUE_NAMES``, read beside the previous and the next bar's
(:func:`~dancegraph.audio.structure.neighbour_cues`); the label is 1 at the bar nearest each
reference section start (bar 0 excluded). A logistic regression (positives weighted to
balance the classes, L2 on the weights) gives ``CUE_WEIGHTS`` and ``CUE_BIAS``. Then the L2
weight and the boundary choice of :func:`~dancegraph.audio.structure.pick_boundaries`
(threshold, shortest section in bars and in beats, grid penalty) are chosen by grid search on
the mean of the two §1 targets, the boundary hit rate F at 3 s (``mir_eval.segment``, trim)
and the phrase-start F within one beat (the phrases ``analyze_structure`` makes from those
boundaries), averaged per group (beat source x split x subset: training MIDI, tuning MIDI,
tuning recordings, each with reference and detected beats) and then over the six groups, so
the 40 MIDI training pieces do not outweigh the four tuning recordings (the recordings
medleys have no training counterpart). The script prints the constants to
paste into ``audio/structure.py`` and the per-group figures of the best few settings.

The per-piece cues are cached in ``--cache`` (default: the dancegraph cache's
``fit-sections/cues.pkl``); delete it after changing the cues or the beat tracker.
"""

from __future__ import annotations

import argparse
import itertools
import json
import pickle
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

import mir_eval  # noqa: E402
from scipy.optimize import minimize  # noqa: E402
from structure import ReferenceBeats  # noqa: E402

from dancegraph._util import cache_dir  # noqa: E402
from dancegraph.audio import structure as S  # noqa: E402
from dancegraph.audio.beats import detect_beats  # noqa: E402
from dancegraph.audio.io import load_audio  # noqa: E402
from dancegraph.audio.onset import onset_features  # noqa: E402

L2_GRID = (1e-3, 3e-3, 1e-2)
#: A boundary needs at least even odds (logit >= 0 with the classes balanced): below that,
#: the grid penalty alone puts a section every 4 bars, which fits the sets' 4- and 8-bar
#: sections (the criterion then rises on the recordings) but would chop a song's 16-bar
#: verse into four.
THRESHOLDS = (0.0, 0.25, 0.5, 0.75)
MIN_BARS = (3, 4)
MIN_BEATS = (0, 12)
GRID_PENALTIES = (0.0, 0.5, 1.0, 1.5, 2.0)


def piece_cues(y: np.ndarray, sr: int, beats, feats, truth: dict) -> dict:
    """Bar cues, bar labels and what scoring needs, for one piece and one beat source."""
    times = np.asarray(beats.times, float)
    meter = int(beats.meter or 4)
    first, starts, end = S.bar_grid(times, np.asarray(beats.downbeats, float), meter)
    bf = S.bar_features(y, sr, times, first, end, meter, features=feats)
    X = S.boundary_cues(bf, S.self_similarity(bf["chroma"], bf["timbre"]))
    ref = np.array([s["start"] for s in truth["sections"]])
    lab = np.zeros(len(starts))
    bar = float(np.median(np.diff(starts))) if len(starts) > 1 else 1.0
    for rb in ref[1:]:
        k = int(np.argmin(np.abs(starts - rb)))
        if abs(starts[k] - rb) < 1.5 * bar:
            lab[k] = 1.0
    return {"X": X, "y": lab, "bar_t": np.append(starts, end), "ref": ref,
            "dur": float(truth["duration"]), "phrases": np.asarray(truth["phrases"], float),
            "beat": float(np.median(np.diff(truth["beats"]))), "meter": meter}


def collect(train: Path, cset: Path) -> list[dict]:
    """Cues of every training piece and every tuning-half piece, both beat sources."""
    out = []
    for folder, keep in ((train, None), (cset, "tune")):
        for item in json.loads((folder / "index.json").read_text()):
            if keep is not None and item["split"] != keep:
                continue                      # the held-out half is never read
            truth = json.loads((folder / f"{item['name']}.json").read_text())
            y, sr = load_audio(folder / f"{item['name']}.wav")
            feats = onset_features(y, sr, chroma=True)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                det = detect_beats(y, sr, features=feats)
            for src, b in (("ref", ReferenceBeats(truth)), ("det", det)):
                d = piece_cues(y, sr, b, feats, truth)
                d.update(name=item["name"], subset=item["subset"], split=item["split"],
                         source=src)
                out.append(d)
            print(f"{item['name']}: {len(det.times)} beats", flush=True)
    return out


def fit_logistic(X: np.ndarray, y: np.ndarray, l2: float) -> tuple[np.ndarray, float]:
    """Class-balanced logistic regression with an L2 penalty on the weights."""
    Xb = np.hstack([X, np.ones((len(X), 1))])
    sw = np.where(y > 0, (len(y) - y.sum()) / max(y.sum(), 1.0), 1.0)

    def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
        p = 1.0 / (1.0 + np.exp(-(Xb @ w)))
        ll = -np.sum(sw * (y * np.log(p + 1e-12) + (1 - y) * np.log(1 - p + 1e-12)))
        g = Xb.T @ (sw * (p - y)) / sw.sum()
        g[:-1] += 2 * l2 * w[:-1]
        return ll / sw.sum() + l2 * float(np.sum(w[:-1] ** 2)), g

    w = minimize(loss, np.zeros(Xb.shape[1]), jac=True, method="L-BFGS-B").x
    return w[:-1], float(w[-1])


def boundary_f(ref: np.ndarray, est: np.ndarray, dur: float, window: float = 3.0) -> float:
    """mir_eval's boundary hit rate F (trim) of section starts ``est`` against ``ref``."""
    def iv(b: np.ndarray) -> np.ndarray:
        b = np.sort(b)
        return np.array([[a, c] for a, c in zip(b, list(b[1:]) + [dur], strict=True)])

    ri, ei = iv(ref), iv(est)
    ri[0, 0] = ei[0, 0] = 0.0
    ri[-1, 1] = ei[-1, 1] = max(ri[-1, 1], ei[-1, 1], dur)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(mir_eval.segment.detection(ri, ei, window=window, trim=True)[2])


def phrase_f(ref: np.ndarray, est: np.ndarray, beat: float) -> float:
    """F of phrase starts within one beat interval (as ``benchmarks/structure.py``)."""
    if len(ref) == 0 or len(est) == 0:
        return 0.0
    hits = len(mir_eval.util.match_events(np.sort(ref), np.sort(est), beat))
    p, r = hits / len(est), hits / len(ref)
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def score_piece(p: dict, w: np.ndarray, b: float, thr: float, mb: int, mbeats: int,
                gb: float) -> tuple[float, float]:
    """Boundary F at 3 s and phrase F of one piece under one setting."""
    score = S.neighbour_cues(p["X"]) @ w + b
    bd = S.pick_boundaries(score, threshold=thr, grid_penalty=gb,
                           min_section_bars=max(mb, -(-mbeats // p["meter"])))
    n = len(score)
    pb = S._choose_phrase_bars(1.0 / (1.0 + np.exp(-score)), bd, n)   # as analyze_structure
    ph = p["bar_t"][[a for a, _ in S.phrase_grid(bd, n, pb)]]
    return boundary_f(p["ref"], p["bar_t"][bd], p["dur"]), phrase_f(p["phrases"], ph, p["beat"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", type=Path, default=None)
    ap.add_argument("--set", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None)
    args = ap.parse_args()
    train = args.train or cache_dir("structure-train")
    cset = args.set or cache_dir("structure-set")
    cache = args.cache or cache_dir("fit-sections") / "cues.pkl"
    if cache.exists():
        pieces = pickle.loads(cache.read_bytes())
    else:
        pieces = collect(train, cset)
        cache.write_bytes(pickle.dumps(pieces))
    X = np.vstack([S.neighbour_cues(p["X"]) for p in pieces])
    y = np.concatenate([p["y"] for p in pieces])
    print(f"{len(pieces)} piece analyses, {len(y)} bars, {int(y.sum())} boundaries")
    groups = {}
    for p in pieces:
        groups.setdefault((p["source"], p["split"], p["subset"]), []).append(p)
    results = []
    for l2 in L2_GRID:
        w, b = fit_logistic(X, y, l2)
        for thr, mb, mbeats, gb in itertools.product(THRESHOLDS, MIN_BARS, MIN_BEATS,
                                                     GRID_PENALTIES):
            per = {key: np.array([score_piece(p, w, b, thr, mb, mbeats, gb) for p in ps])
                   for key, ps in groups.items()}
            means = {k: v.mean(axis=0) for k, v in per.items()}
            both = np.mean(list(means.values()), axis=0)
            results.append((float(both.mean()), l2, thr, (mb, mbeats), gb, w, b, means, both))
    results.sort(key=lambda r: -r[0])
    for mean, l2, thr, mb, gb, _, _, per, both in results[:8]:
        print(f"mean {mean:.3f} (F@3 {both[0]:.3f}, phrase {both[1]:.3f})  l2 {l2:g} "
              f"threshold {thr:g} min_bars/beats {mb} grid_penalty {gb:g}\n    "
              + " ".join(f"{'/'.join(k)} {v[0]:.3f}/{v[1]:.3f}" for k, v in sorted(per.items())))
    mean, l2, thr, mb, gb, w, b, _, _ = results[0]
    print("\n# best (paste into src/dancegraph/audio/structure.py):")
    print("CUE_NAMES =", S.CUE_NAMES)
    rows = w.reshape(3, -1)
    print("CUE_WEIGHTS = np.array([\n" + "".join(
        "    [" + ", ".join(f"{v:.3f}" for v in r) + "],\n" for r in rows) + "])")
    print(f"# L2 {l2:g}")
    print(f"CUE_BIAS = {b:.3f}")
    print(f"SECTION_THRESHOLD = {thr}\nSECTION_MIN_BARS = {mb[0]}\n"
          f"SECTION_MIN_BEATS = {mb[1]}\nGRID_PENALTY = {gb}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
