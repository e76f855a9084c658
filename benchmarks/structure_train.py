"""A training set for the structure estimators, disjoint from the constructed set's sources.

Run::

    python benchmarks/structure_train.py [--out DIR] [--n 40] [--seed TRAIN_SEED] [--pop]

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

``--pop`` arranges every section for a band (:func:`pop_piece`, the pieces named
``pop<k>``): the score's parts as before, plus a General-MIDI drum track on channel 9 —
a groove drawn at random per section label from :data:`GROOVES` (rock backbeat,
four-on-the-floor, shuffle/boogie, half-time, reggae one-drop with the kick on 3; waltz
and a 3/4 ballad groove in 3/4), velocities humanised (±8, an accent on the bar's first
step), a fill in the last bar of every 4-bar phrase (60 %) and a crash on a section's
first downbeat (60 %) — and a pop accompaniment derived from the score's harmony (the
lowest sounding pitch and the three longest pitch classes of each half bar, or of each
bar in 3/4): an electric or acoustic bass and a comping keyboard or guitar, in rhythms
tied to the groove. With even odds per piece the accompaniment **anticipates**: its notes
of every downbeat but a section's first are moved half a beat earlier (the push of pop and
jazz), the bar's harmony sounding from the previous bar's last off-beat.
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


#: Drum grooves: meter, steps per beat and hits ``(GM note, steps of the bar, velocity)``.
GROOVES: dict[str, dict] = {
    "rock": {"meter": 4, "grid": 4, "comp": "eighths", "bass": "eighths",
             "hits": [(36, (0, 8, 10), 100), (38, (4, 12), 105),
                      (42, tuple(range(0, 16, 2)), 70)]},
    "four_on_floor": {"meter": 4, "grid": 4, "comp": "offbeats", "bass": "octaves",
                      "hits": [(36, (0, 4, 8, 12), 105), (39, (4, 12), 95),
                               (46, (2, 6, 10, 14), 75), (42, (0, 4, 8, 12), 55)]},
    "shuffle": {"meter": 4, "grid": 3, "comp": "backbeat", "bass": "boogie",
                "hits": [(36, (0, 6), 100), (38, (3, 9), 100),
                         (42, (0, 2, 3, 5, 6, 8, 9, 11), 70)]},
    "half_time": {"meter": 4, "grid": 4, "comp": "whole", "bass": "roots",
                  "hits": [(36, (0, 3, 10), 100), (38, (8,), 110),
                           (42, tuple(range(0, 16, 2)), 65)]},
    "one_drop": {"meter": 4, "grid": 4, "comp": "skank", "bass": "drop",
                 "hits": [(36, (8,), 105), (37, (8,), 95),
                          (42, (2, 6, 10, 14), 70), (44, (0, 4, 12), 50)]},
    "waltz": {"meter": 3, "grid": 4, "comp": "waltz", "bass": "roots",
              "hits": [(36, (0,), 100), (38, (4, 8), 70), (42, (0, 4, 8), 65)]},
    "ballad3": {"meter": 3, "grid": 4, "comp": "eighths", "bass": "roots",
                "hits": [(36, (0, 6), 95), (38, (8,), 95),
                         (42, tuple(range(0, 12, 2)), 60)]},
}
#: Bass and comping programs of the accompaniment.
BASS_PROGRAMS = (32, 33, 34, 38)
COMP_PROGRAMS = (0, 2, 4, 16, 24, 25, 27)
BASS_CH, COMP_CH, DRUM_CH = 14, 13, 9


def _harmony(notes: np.ndarray, lo: float, hi: float) -> tuple[int, list[int]] | None:
    """The lowest pitch sounding in ``[lo, hi)`` beats and its three longest pitch
    classes."""
    sel = (notes[:, 0] < hi) & (notes[:, 1] > lo) & (notes[:, 2] != DRUM_CH)
    if not sel.any():
        return None
    n = notes[sel]
    dur = np.minimum(n[:, 1], hi) - np.maximum(n[:, 0], lo)
    pcs = np.zeros(12)
    np.add.at(pcs, n[:, 3].astype(int) % 12, dur)
    return int(n[:, 3].min()), [int(c) for c in np.argsort(-pcs)[:3] if pcs[c] > 0]


def arrange(notes: np.ndarray, meter: int, n_bars: int, grooves: tuple[str, str],
            anticipate: bool, fill_bars: set[int], crash: bool,
            rng: np.random.Generator) -> np.ndarray:
    """``notes`` (one section occurrence, beats from 0) with drums and accompaniment.

    ``grooves`` names the drum groove and the accompaniment rhythm's groove (the same
    one); ``fill_bars`` are the bars that end with a fill; ``crash`` puts a crash cymbal
    on the first downbeat; ``anticipate`` moves the accompaniment's downbeat notes (all
    but bar 0's) half a beat earlier. Returns the notes with the added rows.
    """
    g = GROOVES[grooves[0]]
    grid, steps = g["grid"], g["grid"] * meter
    rows: list[tuple[float, float, int, int, int]] = []

    def vel(v: float, accent: bool) -> int:
        return int(np.clip(v + rng.normal(0, 8) + (10 if accent else 0), 20, 127))

    for b in range(n_bars):
        t0 = b * meter
        fill = b in fill_bars
        fill_from = steps - (grid * 2 if meter == 4 else grid)
        for note, where, v in g["hits"]:
            for st in where:
                if fill and st >= fill_from and note != 36:
                    continue
                t = t0 + st / grid
                rows.append((t, t + 0.2, DRUM_CH, note, vel(v, st == 0)))
        if fill:
            toms = (38, 38, 50, 50, 47, 47, 45, 45)
            for i, st in enumerate(range(fill_from, steps)):
                t = t0 + st / grid
                rows.append((t, t + 0.15, DRUM_CH, toms[i % len(toms)],
                             vel(80 + 3 * i, False)))
        if b == 0 and crash:
            rows.append((0.0, 1.0, DRUM_CH, 49, vel(105, True)))
    # accompaniment: harmony per half bar (4/4) or bar (3/4)
    span = 2 if meter == 4 else 3
    acc: list[list] = []                       # [start, end, ch, pitch, vel, downbeat?]
    bass_style, comp_style = GROOVES[grooves[1]]["bass"], GROOVES[grooves[1]]["comp"]
    for h in range(n_bars * meter // span):
        lo = h * span
        har = _harmony(notes, lo, lo + span)
        if har is None:
            continue
        low, pcs = har
        root = 28 + (low - 28) % 12                               # E1 .. D#2
        chord = sorted(48 + (c - 48) % 12 for c in pcs)           # C3 .. B3
        if bass_style == "eighths":
            bass = [(lo + i * 0.5, 0.45, root) for i in range(2 * span)]
        elif bass_style == "octaves":
            bass = [(lo + i * 0.5, 0.4, root + 12 * (i % 2)) for i in range(2 * span)]
        elif bass_style == "boogie":
            walk = (0, 4, 7, 9, 10, 9, 7, 4)
            bass = [(lo + i, 0.9, root + walk[(2 * (h % 2) + i) % 8]) for i in range(span)]
        elif bass_style == "drop":
            bass = [(lo + 1.0, 0.9, root)] if lo % meter else [(lo + 0.5, 0.4, root)]
        else:                                                     # roots
            bass = [(lo, span - 0.1, root)]
        if comp_style == "eighths":
            comp = [(lo + i * 0.5, 0.4) for i in range(2 * span)]
        elif comp_style == "offbeats":
            comp = [(lo + i + 0.5, 0.4) for i in range(span)]
        elif comp_style == "backbeat":
            comp = [(lo + 1.0, 0.6)]
        elif comp_style == "skank":
            comp = [(lo + i + 0.5, 0.25) for i in range(span)]
        elif comp_style == "waltz":
            comp = [(lo + 1.0, 0.8), (lo + 2.0, 0.8)]
        else:                                                     # whole
            comp = [(lo, span - 0.1)]
        for t, d, p in bass:
            acc.append([t, t + d, BASS_CH, p, vel(90, t % meter == 0), t % meter == 0])
        for t, d in comp:
            for p in chord:
                acc.append([t, t + d, COMP_CH, p, vel(70, t % meter == 0), t % meter == 0])
    if anticipate:
        for a in acc:
            if a[5] and a[0] > 0:
                a[0] -= 0.5
                a[1] -= 0.5
        # drop the notes the pushed chord now overlaps (the previous bar's last off-beat)
        pushed = {(round(a[0], 3), a[2]) for a in acc if a[5] and a[0] > 0}
        acc = [a for a in acc if a[5] or (round(a[0], 3), a[2]) not in pushed]
    rows += [tuple(a[:5]) for a in acc]
    extra = np.array(rows, dtype=float).reshape(-1, 5)
    out = np.vstack([notes, extra])
    return out[np.argsort(out[:, 0], kind="stable")]


def pop_piece(k: int, rng: np.random.Generator, scores: list[dict], tmp: Path) -> tuple:
    """One piece as :func:`structure_set.midi_piece` makes it, arranged for a band
    (:func:`arrange`; the module's docstring). Ground truth as the midi subset's, plus
    ``grooves`` (per label) and ``anticipation``."""
    meter = int(rng.choice([3, 4], p=[0.25, 0.75]))
    pool = [s for s in scores if s["meter"] == meter and s["n_bars"] >= 8]
    form = ss.FORMS[k % len(ss.FORMS)]
    labels = sorted(set(form))
    names = [n for n, g in GROOVES.items() if g["meter"] == meter]
    src, groove = {}, {}
    for lab in labels:
        sc = pool[int(rng.integers(len(pool)))]
        n_bars = int(rng.choice([4, 8]))
        top = max(1, (sc["n_bars"] - n_bars) // 4)
        src[lab] = (sc, 4 * int(rng.integers(top)), n_bars)
        groove[lab] = names[int(rng.integers(len(names)))]
    anticipate = bool(rng.random() < 0.5)
    bass_prog = int(rng.choice(BASS_PROGRAMS))
    comp_prog = int(rng.choice(COMP_PROGRAMS))
    bpm0 = float(rng.uniform(85, 135))
    audio = np.zeros(0, np.float32)
    t = 0.0
    beats, downs, phrases, sections = [], [], [], []
    for occ, lab in enumerate(form):
        sc, bar0, n_bars = src[lab]
        notes = ss.excerpt(sc, bar0, n_bars)
        notes = notes[notes[:, 2] != DRUM_CH]
        notes[:, 4] = np.clip(notes[:, 4] + rng.integers(-12, 13, len(notes)), 20, 127)
        progs = {c: p for c, p in sc["programs"].items() if c not in (BASS_CH, COMP_CH)}
        if occ and form.index(lab) != occ and rng.random() < 0.5:
            new = int(rng.choice(ss.PROGRAMS))
            progs = {c: new for c in progs} if progs else {0: new}
        progs.update({BASS_CH: bass_prog, COMP_CH: comp_prog})
        fills = {b for b in range(3, n_bars, 4) if rng.random() < 0.6}
        crash = bool(rng.random() < 0.6)
        notes = arrange(notes, meter, n_bars, (groove[lab], groove[lab]), anticipate,
                        fills, crash, rng)
        bpm = bpm0 * float(rng.uniform(0.97, 1.03))
        gain = 10 ** (float(rng.uniform(-6, 6)) / 20)
        mid, wav = tmp / f"p{k}_{occ}.mid", tmp / f"p{k}_{occ}.wav"
        ss.write_midi(notes, progs, bpm, mid)
        y = ss.render(mid, wav) * gain
        audio, t = ss.place_section(audio, y, t, bpm, n_bars, sc["bar_beats"], meter, lab,
                                    beats, downs, phrases, sections)
    audio = audio[: int(round((t + 1.0) * ss.SR))]
    return audio, {"beats": beats, "downbeats": downs, "meter": meter, "phrases": phrases,
                   "sections": sections, "form": form, "bpm": bpm0, "grooves": groove,
                   "anticipation": anticipate,
                   "sources": {lab: f"{src[lab][0]['name']} bars {src[lab][1]}-"
                               f"{src[lab][1] + src[lab][2] - 1}" for lab in labels}}


def build(out: Path, n: int, *, n_chorales: int = 40, n_others: int = 30,
          seed: int = TRAIN_SEED, pop: bool = False) -> list[dict]:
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
            if pop:
                y, truth = pop_piece(k, rng, scores, tmp)
                index.append(ss._save(out, f"pop{k:02d}", y, truth, "pop", "train", sf))
            else:
                y, truth = ss.midi_piece(k, rng, scores, tmp)
                index.append(ss._save(out, f"train{k:02d}", y, truth, "midi", "train", sf))
            print(f"structure_train: {index[-1]['name']}", file=sys.stderr, flush=True)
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
    ap.add_argument("--pop", action="store_true",
                    help="arrange for a band: drums, bass, comping, anticipations")
    args = ap.parse_args()
    out = args.out or default_dir()
    index = build(out, args.n, seed=args.seed, pop=args.pop)
    for row in index:
        print(f"{row['name']}: {row['form']:6s} {row['duration']:6.1f} s")
    print(f"wrote {len(index)} pieces to {out}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main())
