"""Probes of downbeat cues that were tried and not adopted (BENCHMARKS.md ``## structure``).

Run (after ``structure_train.py`` x3 and ``structure_set.py``, as for ``fit_downbeats.py``)::

    python benchmarks/downbeat_probes.py --train /tmp/strain --train /tmp/strain2 \\
        --train /tmp/strain3 --set /tmp/sset --data ../shared/data [--cache FILE] \\
        [--only base,flat] [--no-rule]

Material and scoring as in :mod:`fit_downbeats` (the conditional logit over the (bar
length, phase) candidates, each piece with its detected and its reference beats, soft
targets, L2 towards the prior; downbeat F with mir_eval, detected beats): fitted on the
training sets and the constructed set's tuning half, leave-one-piece-out; the shared MIDI
renders and annotated recordings are a **check** (never fitted or chosen on). Probes:

* ``rule``: Goto's [1]_ division of labour — with drums, the snare on beats 2 and 4 fixes
  which beat pair is strong — as a fixed term added to the estimator's scores:
  ``B x`` the backbeat alternation (1–4 kHz onset at the bar's 2nd and 4th beats minus its
  1st and 3rd, z-scored) for songs whose drum gate (4–12 kHz over 400–1000 Hz onset,
  ``log2(r / 1.5)`` clipped to [0, 1]) is at least ``gate``; no fit.
* ``period``: a per-bar-length periodicity feature (the share of each cue's variance that
  its bar-position means explain, beyond the divisor lengths' and chance), refitted.
* ``profile``: per bar length, per bar position, the mean of each cue (the estimator's six
  and five band onsets): a learnt template per meter (snare on 2 and 4, oom-pah-pah, a
  push on the bar's last beat), refitted.
* ``gated``: the band alternations times the drum gate, refitted.
* ``flat`` / ``flat1``: a snare cue meant to tell a backbeat from a tonal accent, the
  spectral flatness of the 1–6 kHz onset at each beat (``fit_downbeats.snare_flatness``):
  its contrast at the downbeats and its backbeat alternation (``flat1``: the contrast
  only), refitted.

The refits run twice: on every training set and the tuning half, and on the material of
the code's fit (``--external``, the drum-kit set, left out and scored as an external set).
``base`` is the estimator's own features refitted, the row each probe must beat.

References
----------
.. [1] M. Goto, "An audio-based real-time beat tracking system for music with or
   without drum-sounds", Journal of New Music Research 30(2), 2001.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from fit_downbeats import (  # noqa: E402
    W0,
    check_examples,
    choose,
    examples,
    fit,
    group_means,
    loo_scores,
)

from dancegraph.audio.downbeats import _z, bar_weights  # noqa: E402


def collect(trains: list[Path], set_dir: Path, data: Path | None) -> list[dict]:
    """Every piece's candidates, features, cue rows and band onsets (``fit_downbeats``'
    examples; the shared pieces' names get their split as a prefix)."""
    out = examples(trains, set_dir)
    for e in check_examples(data) if data is not None else []:
        out.append({**e, "name": f"{e['split']}/{e['name']}"})
    return out


def drum_gate(e: dict) -> float:
    """1 for drum-kit-like onsets (cymbal band strong against the mid band), 0 for none."""
    r = e["bands"][4].mean() / (e["bands"][2].mean() + 1e-9)
    return float(np.clip(np.log2(r / 1.5), 0.0, 1.0))


def _alternation(row: np.ndarray, m: int, k: int) -> float:
    if m % 2:
        return 0.0
    pos = (np.arange(len(row)) - k) % m
    return float(row[pos % 2 == 1].mean() - row[pos % 2 == 0].mean())


def alternations(e: dict) -> np.ndarray:
    """Per candidate, each band's backbeat alternation (0 for 3-beat bars)."""
    z = [_z(b) for b in e["bands"]]
    return np.array([[_alternation(r, m, k) for r in z] for m, k in e["cands"]])


def periodicity(e: dict) -> np.ndarray:
    """Per candidate, the periodicity of its bar length over every cue row (scaled)."""
    rows = np.vstack([e["cues"], [_z(b) for b in e["bands"]]])
    n = rows.shape[1]

    def r2(m: int) -> float:
        pos = np.arange(n) % m
        tot = ((rows - rows.mean(1, keepdims=True)) ** 2).sum(1) + 1e-9
        btw = sum(((rows[:, pos == p].mean(1) - rows.mean(1)) ** 2) * (pos == p).sum()
                  for p in range(m))
        return float(np.mean(btw / tot))

    ex = {2: r2(2) - 1 / n, 3: r2(3) - 2 / n, 4: r2(4) - r2(2) - 2 / n}
    return np.array([[ex[m] * np.sqrt(n)] for m, _k in e["cands"]])


def profile(e: dict) -> np.ndarray:
    """Per candidate, the bar-position means of every cue row, one block per bar length."""
    rows = np.vstack([e["cues"], [_z(b) for b in e["bands"]]])
    nr, off = rows.shape[0], {2: 0, 3: 2, 4: 5}
    out = np.zeros((len(e["cands"]), nr * 9))
    for i, (m, k) in enumerate(e["cands"]):
        pos = (np.arange(rows.shape[1]) - k) % m
        for p in range(m):
            out[i, np.arange(nr) * 9 + off[m] + p] = rows[:, pos == p].mean(1)
    return out


def flat(e: dict) -> np.ndarray:
    """Per candidate, the contrast of the snare-flatness cue (``fit_downbeats.snare_flatness``,
    z-scored) at its downbeats, and its backbeat alternation (0 for 3-beat bars)."""
    row = _z(e["flat"])
    out = []
    for m, k in e["cands"]:
        sel = np.zeros(len(row), dtype=bool)
        sel[k::m] = True
        out.append([row[sel].mean() - row[~sel].mean(), _alternation(row, m, k)])
    return np.array(out, dtype=float).reshape(len(e["cands"]), 2)


def _mean_f(exs: list[dict], split: str, w) -> float:
    sel = [e for e in exs if e["split"] == split and e["src"] == "detected"]
    return float(np.mean([choose(e, w(e))[1] for e in sel])) if sel else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", type=Path, action="append", required=True)
    ap.add_argument("--set", type=Path, required=True)
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--external", default="train:strain3",
                    help="a split left out of the second round of refits and scored as "
                         "external (default: the drum-kit set, which the code's fit leaves out)")
    ap.add_argument("--only", default="",
                    help="comma-separated probes to refit (default: all)")
    ap.add_argument("--no-rule", action="store_true", help="skip the rule table")
    args = ap.parse_args()
    if args.cache is not None and args.cache.exists():
        exs = pickle.loads(args.cache.read_bytes())
    else:
        exs = collect(args.train, args.set, args.data)
        if args.cache is not None:
            args.cache.write_bytes(pickle.dumps(exs))
    checks = ("shared MIDI", "annotated")
    fitting = [e for e in exs if e["split"] not in checks]
    splits = sorted({e["split"] for e in fitting})
    cols = [s for s in checks if any(e["split"] == s for e in exs)]
    print("| probe | L2 | " + " | ".join(f"{s} (LOO)" for s in splits)
          + " | LOO F | " + " | ".join(f"{s} (check)" for s in cols) + " |")
    print("|---|---:|" + "---:|" * (len(splits) + 1 + len(cols)))
    w = bar_weights()
    for gate in () if args.no_rule else (0.0, 0.5):
        for b in (0.0, 2.0, 5.0, 10.0):
            def rule(e, b=b, gate=gate):
                on = b if drum_gate(e) >= gate else 0.0
                return {**e, "x": np.hstack([e["x"], alternations(e)[:, 3:4]])}, on
            parts = []
            for s in splits + ["LOO"] + cols:
                if s == "LOO":
                    parts.append("—")
                    continue
                sel = [rule(e) for e in exs if e["split"] == s and e["src"] == "detected"]
                parts.append(f"{np.mean([choose(x, np.append(w, on))[1] for x, on in sel]):.3f}")
            print(f"| rule: backbeat B={b:g}, gate ≥ {gate:g} (no fit, in sample) | — | "
                  + " | ".join(parts) + " |", flush=True)
    probes = {"base": None, "period": periodicity,
              "gated": lambda e: alternations(e) * drum_gate(e), "profile": profile,
              "flat": flat, "flat1": lambda e: flat(e)[:, :1]}
    if args.only:
        probes = {k: v for k, v in probes.items() if k in args.only.split(",")}
    for held in (None, args.external):
        fit_splits = [x for x in splits if x != held]
        print(f"\nRefits on {', '.join(fit_splits)}" + (f"; {held} external" if held else "")
              + " (LOO F over the fitting pieces; Δ to the best with its paired SE)\n")
        print("| probe | L2 | " + " | ".join(f"{x} (LOO)" for x in fit_splits) + " | LOO F | "
              "Δ (SE) | " + " | ".join([f"{x} (external)" for x in [held] if x]
                                       + [f"{x} (check)" for x in cols]) + " |")
        print("|---|---:|" + "---:|" * (len(fit_splits) + 2 + bool(held) + len(cols)))
        rows = []
        for name, feat in probes.items():
            ext = exs if feat is None else [{**e, "x": np.hstack([e["x"], feat(e)])}
                                            for e in exs]
            fit_ext = [e for e in ext if e["split"] in fit_splits]
            w0 = np.concatenate([W0, np.zeros(ext[0]["x"].shape[1] - len(W0))])
            for lam in (1.0, 3.0, 10.0):
                loo = loo_scores(fit_ext, lam, w0)
                wf = fit(fit_ext, lam, w0)
                per = [np.mean([loo[e["name"]] for e in fit_ext
                                if e["split"] == x and e["src"] == "detected"])
                       for x in fit_splits]
                out = [_mean_f(ext, x, lambda e, wf=wf: wf) for x in [held] + cols if x]
                rows.append((name, lam, per, loo, out))
                print(f"{name} L2 {lam:g} done", file=sys.stderr, flush=True)
        fit_all = [e for e in exs if e["split"] in fit_splits]
        by = [group_means(r[3], fit_all) for r in rows]      # a song's excerpts: one unit
        groups = sorted(by[0])
        bi = max(range(len(rows)), key=lambda i: np.mean([by[i][g] for g in groups]))
        for i, (name, lam, per, loo, out) in enumerate(rows):
            d = np.array([by[i][g] - by[bi][g] for g in groups])
            se = float(d.std(ddof=1) / np.sqrt(len(d)))
            print(f"| {name} | {lam:g} | " + " | ".join(f"{v:.3f}" for v in per)
                  + f" | {np.mean(list(loo.values())):.3f} | {d.mean():+.3f} ({se:.3f}) | "
                  + " | ".join(f"{v:.3f}" for v in out) + " |", flush=True)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main())
