"""A training set for the structure estimators, disjoint from the constructed set's sources.

Run::

    python benchmarks/structure_train.py [--out DIR] [--n 40] [--seed TRAIN_SEED]

The constructed set of :mod:`structure_set` (its tuning and held-out halves) is the
evaluation; this set is what the downbeat, meter, phrase and section estimators may be
fitted on without touching the held-out half's sources. It is made exactly as the
constructed set's *midi* subset (:func:`structure_set.midi_piece`: 4- or 8-bar excerpts in
a form of ``FORMS``, repeats re-rendered with humanised velocities, tempo ±3 %, gain ±6 dB
and, half the time, another program; FluidSynth with FluidR3_GM), but from other scores:

* Bach chorales of music21's corpus in 4/4 and 3/4 *after* the first six of each meter
  (those six are the constructed set's), and
* the other multi-part scores music21 ships in 4/4, 3/4 or 2/4 (Mozart, Haydn and
  Beethoven quartets and pieces, Joplin, Handel, Corelli, Schubert, Monteverdi madrigals),
  2/4 kept as 4/4 bars of two 2/4 bars only where a 4/4 piece is drawn.

No shared file (MIDI or recording) is used. The seed (:data:`TRAIN_SEED`) differs from the
constructed set's. Writes ``DIR/<piece>.wav``, ``DIR/<piece>.json`` (the same ground-truth
keys as the constructed set, ``split`` = ``"train"``) and ``DIR/index.json``; default
``DIR``: the dancegraph cache's ``structure-train``. ``--seed`` draws another set from the
same scores (e.g. a second training set for model selection; the pieces' names are the
same, so write it to another ``DIR``). Needs what :mod:`structure_set` needs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import structure_set as ss  # noqa: E402

TRAIN_SEED = 7_2026_1215
#: Composers whose multi-part scores (besides the chorales) may be drawn.
OTHERS = ("mozart", "haydn", "beethoven", "joplin", "handel", "corelli", "schubert",
          "monteverdi")
#: Chorales per meter the constructed set takes first (:func:`structure_set.build`).
HELD = 6


def corpus_scores(tmp: Path, *, n_chorales: int, n_others: int) -> list[dict]:
    """Scores (as :func:`structure_set.midi_notes` gives them) from music21's corpus,
    none of them a source of the constructed set."""
    from music21 import corpus
    from music21 import meter as m21meter

    def load(p: Path) -> dict | None:
        try:
            s = corpus.parse(p)
        except Exception:  # noqa: BLE001 - a corpus file music21 cannot read is skipped
            return None
        ts = list(s.recurse().getElementsByClass(m21meter.TimeSignature))
        if not ts or ts[0].denominator != 4 or ts[0].numerator not in (3, 4):
            return None
        if any(t.ratioString != ts[0].ratioString for t in ts):
            return None                                   # one meter per score
        measures = s.parts[0].getElementsByClass("Measure")
        if len(measures) < 12:
            return None
        f = tmp / f"{p.parent.name}_{p.stem}.mid"
        try:
            s.write("midi", fp=str(f))
        except Exception:  # noqa: BLE001
            return None
        full = [m for m in measures if m.number >= 1 and not m.paddingLeft]
        if not full:
            return None
        bar = ts[0].numerator * 4.0 / ts[0].denominator
        sc = ss.midi_notes(f, float(full[0].offset) % bar)
        sc["name"] = f"{p.parent.name}/{p.stem}"
        return sc if sc["n_bars"] >= 8 else None

    out: list[dict] = []
    seen = {3: 0, 4: 0}
    for p in sorted(corpus.getComposer("bach")):
        if p.suffix != ".mxl" or len([s for s in out if "bach" in s["name"]]) >= n_chorales:
            continue
        sc = load(p)
        if sc is None:
            continue
        seen[sc["meter"]] += 1
        if seen[sc["meter"]] <= HELD:               # the constructed set's chorales
            continue
        out.append(sc)
    others = 0
    for comp in OTHERS:
        for p in sorted(corpus.getComposer(comp)):
            if others >= n_others:
                break
            if p.suffix not in (".mxl", ".xml", ".krn"):
                continue
            sc = load(p)
            if sc is not None:
                out.append(sc)
                others += 1
    return out


def build(out: Path, n: int, *, n_chorales: int = 40, n_others: int = 30,
          seed: int = TRAIN_SEED) -> list[dict]:
    """Make ``n`` training pieces in ``out``; return the index."""
    import soundfile as sf

    if shutil.which("fluidsynth") is None or not ss.SOUNDFONT.exists():
        raise SystemExit("structure_train: needs fluidsynth and fluid-soundfont-gm "
                         "(apt-get install fluidsynth fluid-soundfont-gm)")
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    index = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        scores = corpus_scores(tmp, n_chorales=n_chorales, n_others=n_others)
        meters = sorted({s["meter"] for s in scores})
        print(f"structure_train: {len(scores)} scores, meters {meters}", file=sys.stderr)
        for k in range(n):
            y, truth = ss.midi_piece(k, rng, scores, tmp)
            index.append(ss._save(out, f"train{k:02d}", y, truth, "midi", "train", sf))
    (out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return index


def default_dir() -> Path:
    from dancegraph._util import cache_dir

    return cache_dir("structure-train")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=TRAIN_SEED)
    args = ap.parse_args()
    out = args.out or default_dir()
    index = build(out, args.n, seed=args.seed)
    for row in index:
        print(f"{row['name']}: {row['form']:6s} {row['duration']:6.1f} s")
    print(f"wrote {len(index)} pieces to {out}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main())
