"""Fit the downbeat weights of :mod:`dancegraph.audio.downbeats` on the training set.

Run (after ``python benchmarks/structure_train.py`` and ``python benchmarks/structure_set.py``)::

    python benchmarks/fit_downbeats.py [--train DIR [--train DIR2 ...]] [--set DIR]
                                       [--cache FILE] [--lam 1] [--loo]
                                       [--choose [--data ../shared/data]]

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

``--choose`` runs the model choice instead (the rule fixed before comparing: of every
cue set of :data:`CUE_SETS` and L2 penalty of :data:`LAMS`, the most regularised model —
largest ``lam``, then fewest features — whose leave-one-piece-out downbeat F over the
fitting pieces (detected beats) is within one paired standard error of the best one's).
Besides the estimator's cues it tries candidate cues computed here
(:func:`extra_features`): ``kick`` (40–120 Hz onset) and ``snare`` (1–4 kHz onset)
contrasts, ``hpre`` (the harmonic change of half-beat-early windows: an anticipated
chord), and the bar-position alternations ``backbeat`` and ``kickalt`` (snare-band resp.
kick-band onset at the bar's even beats minus its odd ones, 0 for 3-beat bars: snare on 2
and 4 marks the phase). With ``--data`` the shared MIDI renders and annotated recordings
are scored as a **check only** (never fitted or chosen on).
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
from scipy.ndimage import maximum_filter1d  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from dancegraph.audio.beats import detect_beats, read_beats_file  # noqa: E402
from dancegraph.audio.downbeats import (  # noqa: E402
    CUE_NAMES,
    _segment_means,
    _unit_rows,
    _z,
    bar_candidates,
    bar_weights,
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
#: The third (drum-kit, ``--pop``) training set's seed.
SEED3 = 720261217
#: Onset bands (Hz) kept per example for the probes of ``downbeat_probes.py``: kick,
#: low-mid, mid, snare, cymbals.
BANDS = ((40, 120), (120, 400), (400, 1000), (1000, 4000), (4000, 12000))
#: Candidate features of :func:`extra_features`, in their column order.
EXTRA_NAMES = ("kick", "snare", "hpre", "backbeat", "kickalt")
#: Cue sets compared by ``--choose`` (the estimator's cues plus these extras).
CUE_SETS = ((), ("hpre",), ("kick", "snare"), ("kick", "snare", "backbeat"),
            ("kick", "snare", "backbeat", "kickalt"), ("kick", "snare", "backbeat", "hpre"))
#: L2 penalties compared by ``--choose``.
LAMS = (1.0, 3.0, 10.0)


def _band_onset(flux: np.ndarray, centres: np.ndarray, bf: np.ndarray, lo: float,
                hi: float) -> np.ndarray:
    sel = (centres >= lo) & (centres < hi)
    if not sel.any():
        return np.zeros(len(bf))
    return maximum_filter1d(flux[:, sel].sum(axis=1), size=5, mode="nearest")[bf]


def snare_flatness(y: np.ndarray, sr: int, times: np.ndarray) -> np.ndarray:
    """Per beat, the spectral flatness of the 1–6 kHz onset (``downbeat_probes``' ``flat``).

    A fine STFT (2048 samples, 10 ms hop); the positive log-magnitude flux of each
    frame in 1–6 kHz; its geometric over its arithmetic mean (1 for white noise, near 0
    for a few partials), the maximum over ±1 frame of the beat. A snare's or clap's
    attack is noise-like across the band, a pitched instrument's attack is not: the cue
    tells a backbeat from an accent of a tonal instrument, which the band energy cannot.
    """
    from scipy.signal import stft

    mono = y.mean(axis=1) if y.ndim > 1 else y
    hop = max(1, int(round(sr / 100)))
    freqs, _, z = stft(mono, sr, nperseg=2048, noverlap=2048 - hop)
    mag = np.log1p(100.0 * np.abs(z.T[:, (freqs >= 1000) & (freqs < 6000)]))
    g = np.maximum(np.diff(mag, axis=0, prepend=mag[:1]), 0.0) + 1e-4
    flat = np.exp(np.log(g).mean(axis=1)) / g.mean(axis=1)
    bf = np.clip(np.round(np.asarray(times) * sr / hop).astype(int), 0, len(flat) - 1)
    return maximum_filter1d(flat, size=3, mode="nearest")[bf]


def _alternation(row: np.ndarray, m: int, k: int) -> float:
    """``row`` at the bar's odd positions minus its even ones (0 for odd ``m``)."""
    if m % 2:
        return 0.0
    pos = (np.arange(len(row)) - k) % m
    return float(row[pos % 2 == 1].mean() - row[pos % 2 == 0].mean())


def extra_features(f, times: np.ndarray, chroma: tuple[np.ndarray, float],
                   cands: list[tuple[int, int]]) -> np.ndarray:
    """The :data:`EXTRA_NAMES` columns of every candidate (see the module docstring)."""
    nf = f.flux.shape[0]
    bf = np.clip(np.round(times * f.fps).astype(int), 0, nf - 1)
    kick = _z(_band_onset(f.flux, f.centres, bf, 40.0, 120.0))
    snare = _z(_band_onset(f.flux, f.centres, bf, 1000.0, 4000.0))
    cg, cfps = chroma
    per = float(np.median(np.diff(times)))
    cb = np.clip(np.round((times - 0.5 * per) * cfps).astype(int), 0, len(cg) - 1)
    bc = _segment_means(cg, np.append(cb, len(cg)))
    cen = _unit_rows(bc - bc.mean(axis=1, keepdims=True))
    hpre = np.concatenate([[0.0], 1.0 - np.sum(cen[1:] * cen[:-1], axis=1)])
    hpre[0] = np.median(hpre[1:])
    hpre = _z(hpre)
    rows = []
    for m, k in cands:
        sel = np.zeros(len(times), dtype=bool)
        sel[k::m] = True
        con = [c[sel].mean() - c[~sel].mean() for c in (kick, snare, hpre)]
        rows.append(con + [_alternation(snare, m, k), _alternation(kick, m, k)])
    return np.array(rows, dtype=float).reshape(len(cands), len(EXTRA_NAMES))


def _piece_examples(name: str, split: str, y: np.ndarray, sr: int, ref_beats: np.ndarray,
                    ref_down: np.ndarray, meter: int, group: str | None = None
                    ) -> list[dict]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = onset_features(y, sr)
        det = detect_beats(y, sr, features=f).times
    chroma = chromagram(y, sr)
    out = []
    for src, times in (("detected", det), ("reference", ref_beats)):
        if len(times) < 8:
            continue
        cues, bc, tb = downbeat_cues(f.spec, f.flux, f.centres, f.fps, times, chroma)
        cands, x = bar_candidates(cues, lag_similarity(bc, tb))
        fs = np.array([mir_eval.beat.f_measure(ref_down, times[k::m]) for m, k in cands])
        bf = np.clip(np.round(times * f.fps).astype(int), 0, f.flux.shape[0] - 1)
        out.append({"name": name, "group": group or name, "split": split, "src": src,
                    "meter": meter,
                    "cands": cands, "x": x, "f": fs, "cues": cues,
                    "bands": np.array([_band_onset(f.flux, f.centres, bf, lo, hi)
                                       for lo, hi in BANDS]),
                    "flat": snare_flatness(y, sr, times),
                    "extra": extra_features(f, times, chroma, cands)})
    print(f"{name}: {len(det)} beats", file=sys.stderr, flush=True)
    return out


def examples(trains: list[Path], set_dir: Path) -> list[dict]:
    """Per piece and beat source: the candidates, their features and downbeat F."""
    out = []
    pieces = [(t, d) for t in trains for d in json.loads((t / "index.json").read_text())]
    pieces += [(set_dir, d) for d in json.loads((set_dir / "index.json").read_text())
               if d["split"] == "tune"]
    for root, d in pieces:
        truth = json.loads((root / f"{d['name']}.json").read_text())
        y, sr = load_audio(root / f"{d['name']}.wav")
        split = d["split"] if d["split"] != "train" else f"train:{root.name}"
        song = truth.get("song")      # excerpts of one song (midi_train.py) go together
        out += _piece_examples(f"{root.name}/{d['name']}", split, y, sr,
                               np.asarray(truth["beats"]), np.asarray(truth["downbeats"]),
                               truth["meter"], f"{root.name}/{song}" if song else None)
    return out


def check_examples(data: Path) -> list[dict]:
    """The shared MIDI renders and annotated recordings (a check: never fitted on)."""
    out = []
    for w in sorted((data / "music" / "midi").glob("*.wav")):
        y, sr = load_audio(w)
        out += _piece_examples(w.stem, "shared MIDI", y, sr,
                               read_beats_file(w.with_suffix(".beats")),
                               read_beats_file(w.with_suffix(".downbeats")), 0)
    for orig in sorted((data / "music" / "annotated").glob("*.beats.orig")):
        stem = orig.name[: -len(".beats.orig")]
        audio = [p for p in orig.parent.glob(stem + ".*") if p.suffix in (".wav", ".flac")]
        rows = np.loadtxt(orig, ndmin=2)
        if not audio or rows.shape[1] < 2:
            continue
        y, sr = load_audio(audio[0])
        out += _piece_examples(stem, "annotated", y, sr, rows[:, 0],
                               rows[rows[:, 1] == 1, 0], int(rows[:, 1].max()))
    return out


def with_extras(exs: list[dict], extras: tuple[str, ...]) -> list[dict]:
    """The examples with the ``extras`` columns appended to their features."""
    cols = [EXTRA_NAMES.index(n) for n in extras]
    return [{**e, "x": np.hstack([e["x"], e["extra"][:, cols]])} for e in exs]


def _pack(exs: list[dict]) -> tuple[np.ndarray, ...]:
    data = [e for e in exs if len(e["f"]) and e["f"].max() >= MIN_F]
    nc = max(len(e["f"]) for e in data)
    nx = data[0]["x"].shape[1]
    X, Q = np.zeros((len(data), nc, nx)), np.zeros((len(data), nc))
    M, W = np.zeros((len(data), nc), dtype=bool), np.zeros(len(data))
    for i, e in enumerate(data):
        c = len(e["f"])
        X[i, :c], M[i, :c] = e["x"], True
        q = np.exp((e["f"] - e["f"].max()) / TAU)
        Q[i, :c], W[i] = q / q.sum(), float(e["f"].max())
    return X, Q, M, W, np.array([e["name"] for e in data])


def _fit_packed(X: np.ndarray, Q: np.ndarray, M: np.ndarray, W: np.ndarray, lam: float,
                w0: np.ndarray) -> np.ndarray:
    def obj(w: np.ndarray) -> tuple[float, np.ndarray]:
        s = np.where(M, X @ w, -np.inf)
        s = s - s.max(axis=1, keepdims=True)
        p = np.exp(s)
        p /= p.sum(axis=1, keepdims=True)
        lp = np.where(M, np.log(p + 1e-300), 0.0)
        loss = 0.5 * lam * float((w - w0) @ (w - w0)) - float(np.sum(W[:, None] * Q * lp))
        grad = lam * (w - w0) - np.einsum("n,nc,ncx->x", W, Q - p, X)
        return loss, grad

    return minimize(obj, w0.copy(), jac=True, method="L-BFGS-B").x


def fit(exs: list[dict], lam: float = LAM, w0: np.ndarray = W0) -> np.ndarray:
    """The weights minimising the weighted cross-entropy + ``lam/2 |w - w0|²``."""
    X, Q, M, W, _ = _pack(exs)
    return _fit_packed(X, Q, M, W, lam, w0)


def _group(e: dict) -> str:
    return e.get("group", e["name"])


def loo_scores(exs: list[dict], lam: float, w0: np.ndarray) -> dict[str, float]:
    """Leave-one-piece-out downbeat F (detected beats) of every piece (the excerpts of one
    song, ``midi_train.py``, are left out together)."""
    X, Q, M, W, _names = _pack(exs)
    groups = np.array([_group(e) for e in exs if len(e["f"]) and e["f"].max() >= MIN_F])
    out = {}
    for g in sorted({_group(e) for e in exs}):
        keep = groups != g
        w = _fit_packed(X[keep], Q[keep], M[keep], W[keep], lam, w0)
        for e in exs:
            if _group(e) == g and e["src"] == "detected":
                out[e["name"]] = choose(e, w)[1]
    return out


def group_means(loo: dict[str, float], exs: list[dict]) -> dict[str, float]:
    """Per-piece scores averaged per group (the independent units of the paired SE)."""
    by: dict[str, list[float]] = {}
    for e in exs:
        if e["src"] == "detected" and e["name"] in loo:
            by.setdefault(_group(e), []).append(loo[e["name"]])
    return {g: float(np.mean(v)) for g, v in by.items()}


def model_choice(exs: list[dict], chk: list[dict]) -> None:
    """Print the ``--choose`` table (module docstring) and the chosen model."""
    models = []
    for extras in CUE_SETS:
        ex = with_extras(exs, extras)
        ck = with_extras(chk, extras)
        w0 = np.concatenate([W0, np.zeros(len(extras))])
        for lam in LAMS:
            w = fit(ex, lam, w0)
            models.append({"extras": extras, "lam": lam, "w": w, "loo": loo_scores(ex, lam, w0),
                           "exs": ex, "chk": ck})
            print(f"fitted {'+'.join(extras) or 'estimator cues'} lam {lam}", file=sys.stderr,
                  flush=True)
    names = sorted(models[0]["loo"])
    for m in models:
        m["by_group"] = group_means(m["loo"], m["exs"])
    groups = sorted(models[0]["by_group"])
    best = max(models, key=lambda m: np.mean([m["by_group"][g] for g in groups]))
    splits = sorted({e["split"] for e in exs})
    csplits = sorted({e["split"] for e in chk})
    print("| extra cues | L2 | LOO F | Δ to best (paired SE) | "
          + " | ".join(f"{s} (LOO)" for s in splits)
          + "".join(f" | {s} (check)" for s in csplits) + " |")
    print("|---|---:|---:|---:|" + "---:|" * (len(splits) + len(csplits)))
    ok = []
    for m in models:
        d = np.array([m["by_group"][g] - best["by_group"][g] for g in groups])
        se = float(d.std(ddof=1) / np.sqrt(len(d)))
        if d.mean() >= -se:
            ok.append(m)
        per = [np.mean([m["loo"][e["name"]] for e in m["exs"]
                        if e["split"] == s and e["src"] == "detected"]) for s in splits]
        ck = [np.mean([choose(e, m["w"])[1] for e in m["chk"]
                       if e["split"] == s and e["src"] == "detected"]) for s in csplits]
        print(f"| {'+'.join(m['extras']) or '—'} | {m['lam']:g} | "
              f"{np.mean([m['loo'][n] for n in names]):.3f} | {d.mean():+.3f} ({se:.3f}) | "
              + " | ".join(f"{v:.3f}" for v in per)
              + "".join(f" | {v:.3f}" for v in ck) + " |")
    pick = max(ok, key=lambda m: (m["lam"], -len(m["extras"])))
    print(f"chosen: extra cues {pick['extras'] or 'none'}, lam {pick['lam']:g}; weights "
          + ", ".join(f"{v:.3f}" for v in pick["w"]))
    w = bar_weights()
    for s in csplits:
        now = [choose(e, w)[1] for e in chk if e["split"] == s and e["src"] == "detected"]
        got = [choose(e, pick["w"])[1] for e in pick["chk"]
               if e["split"] == s and e["src"] == "detected"]
        print(f"check {s}: the code's weights {np.mean(now):.3f} -> chosen {np.mean(got):.3f}")
    for s in splits:
        now = [choose(e, w)[1] for e in exs if e["split"] == s and e["src"] == "detected"]
        print(f"{s}: the code's weights (in sample) {np.mean(now):.3f}")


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
    ap.add_argument("--choose", action="store_true",
                    help="the model choice over CUE_SETS x LAMS (module docstring)")
    ap.add_argument("--data", type=Path, default=None,
                    help="shared data folder: score its MIDI renders and annotated songs "
                         "as a check (with --choose)")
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
    if args.choose:
        chk = check_examples(args.data) if args.data is not None else []
        model_choice(exs, chk)
        return 0
    w = fit(exs, args.lam)
    nc = len(CUE_NAMES)
    print("CUE_WEIGHTS = (" + ", ".join(f"{v:.3f}" for v in w[:nc]) + ")  # "
          + ", ".join(CUE_NAMES))
    print(f"METER_BIAS = {{2: {w[nc]:.3f}, 3: {w[nc + 1]:.3f}, 4: 0.0}}")
    print(f"LAG_WEIGHTS = ({w[nc + 2]:.3f}, {w[nc + 3]:.3f})")
    rows = [("fitted (in sample)", lambda e: w), ("prior w0", lambda e: W0)]
    if args.loo:
        X, Q, M, W, _names = _pack(exs)
        groups = np.array([_group(e) for e in exs if len(e["f"]) and e["f"].max() >= MIN_F])
        loo = {g: _fit_packed(X[groups != g], Q[groups != g], M[groups != g],
                              W[groups != g], args.lam, W0)
               for g in sorted({_group(e) for e in exs})}
        rows.append(("leave one piece out", lambda e: loo[_group(e)]))
    for label, wf in rows:
        parts = []
        for split in sorted({e["split"] for e in exs}):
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
