"""The constructed structure set: songs with exact beats, bars, phrases and labelled sections.

Run::

    python benchmarks/structure_set.py [--out DIR] [--data ../shared/data]

Writes ``DIR/<piece>.wav`` and ``DIR/<piece>.json`` (ground truth: ``beats``, ``downbeats``,
``meter``, ``phrases`` (starts, s), ``sections`` ``[{start, end, label}]``, ``subset``,
``split``) and ``DIR/index.json``. Nothing here is committed: the audio is made on the
machine that runs the benchmark (default ``DIR``: the dancegraph cache's
``structure-set``). Needs ``fluidsynth`` with ``fluid-soundfont-gm`` (Debian), ``mido``
and ``music21`` (the bench extra).

Two subsets:

* **midi** (16 pieces): sections are excerpts of whole bars (4 or 8) from MIDI scores — the
  shared ``music/midi/*.mid`` and Bach chorales of music21's corpus in 4/4 and 3/4 — arranged
  in a form drawn from ``FORMS``. A repeat is *not* sample-identical: each occurrence is
  rendered anew with humanised velocities (±12), tempo ±3%, gain ±6 dB, and with even odds
  another General-MIDI program for its melodic channels. Every section of a piece keeps the
  piece's meter. Phrases are the 4-bar groups of each section (excerpts start on a phrase
  start of their score). Rendering: FluidSynth with FluidR3_GM at 22050 Hz; a section's
  release tail overlaps the next section's start.
* **recordings** (8 pieces): medleys of the shared annotated recordings (``music/annotated``
  with a ``.beats.orig`` giving beat-in-bar): each section is 4 bars of one recording, cut on
  its annotated downbeats; a repeat is *another* 4 bars of the same recording; sections are
  joined by a 0.3 s equal-power crossfade centred on the boundary, not spliced. Beats and
  downbeats come from the annotations, mapped into the medley's time.

The split into a tuning half and a held-out half is fixed by ``SPLIT_SEED`` and was written in
BENCHMARKS.md before any result was looked at.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

SR = 22050
SPLIT_SEED = 20261215
SOUNDFONT = Path("/usr/share/sounds/sf2/FluidR3_GM.sf2")
#: Section forms (labels in order of appearance).
FORMS = ("ABAB", "ABAC", "AABA", "ABCA", "ABACA", "ABCBA", "ABBA", "AABB")
#: General-MIDI programs a repeat may switch its melodic channels to.
PROGRAMS = (0, 4, 11, 19, 24, 26, 33, 40, 48, 56, 61, 65, 71, 73, 80, 88)
N_MIDI = 16
N_RECORDINGS = 8


# ------------------------------------------------------------------ MIDI scores

def midi_notes(path: Path, shift: float = 0.0) -> dict:
    """Notes (start/end in beats, channel, pitch, velocity), programs and meter of a MIDI.

    ``shift`` is where the first bar line falls (beats): a score with a pickup starts
    before its first bar."""
    import mido

    mf = mido.MidiFile(str(path))
    tpb = mf.ticks_per_beat
    notes, programs, meter = [], {}, None
    for tr in mf.tracks:
        t = 0
        on: dict[tuple[int, int], tuple[int, int]] = {}
        for msg in tr:
            t += msg.time
            if msg.type == "time_signature" and meter is None:
                meter = (msg.numerator, msg.denominator)
            elif msg.type == "program_change":
                programs.setdefault(msg.channel, msg.program)
            elif msg.type == "note_on" and msg.velocity > 0:
                on[(msg.channel, msg.note)] = (t, msg.velocity)
            elif msg.type in ("note_off", "note_on"):
                k = (msg.channel, msg.note)
                if k in on:
                    t0, v = on.pop(k)
                    notes.append((t0 / tpb, max(t, t0 + 1) / tpb, msg.channel, msg.note, v))
    num, den = meter or (4, 4)
    notes.sort()
    arr = np.array(notes, dtype=float) if notes else np.zeros((0, 5))
    bar = num * 4.0 / den
    return {"notes": arr, "programs": programs, "meter": num, "bar_beats": bar,
            "shift": float(shift),
            "n_bars": int((arr[:, 1].max() - shift) // bar) if len(arr) else 0,
            "name": path.stem}


def chorale_midis(tmp: Path, meter: int, count: int) -> list[tuple[Path, float]]:
    """The first ``count`` Bach chorales of music21's corpus in ``meter``/4 (path order),
    as MIDI files with the offset (beats) of their first full bar (after any pickup)."""
    from music21 import corpus
    from music21 import meter as m21meter

    out = []
    for p in sorted(corpus.getComposer("bach")):
        if p.suffix != ".mxl":
            continue
        s = corpus.parse(p)
        ts = s.recurse().getElementsByClass(m21meter.TimeSignature)
        ts = list(ts)
        if not ts or ts[0].numerator != meter or ts[0].denominator != 4:
            continue
        if len(s.parts[0].getElementsByClass("Measure")) < 12:
            continue
        f = tmp / f"{p.stem}.mid"
        s.write("midi", fp=str(f))
        full = [m for m in s.parts[0].getElementsByClass("Measure")
                if m.number >= 1 and not m.paddingLeft]
        out.append((f, float(full[0].offset) % (ts[0].numerator * 4.0 / ts[0].denominator)))
        if len(out) == count:
            break
    return out


def excerpt(score: dict, bar0: int, n_bars: int) -> np.ndarray:
    """Notes of bars ``bar0 … bar0+n_bars-1``, shifted to start at beat 0 (clipped)."""
    b = score["bar_beats"]
    lo, hi = score["shift"] + bar0 * b, score["shift"] + (bar0 + n_bars) * b
    n = score["notes"]
    sel = n[(n[:, 0] >= lo) & (n[:, 0] < hi)].copy()
    sel[:, 0] -= lo
    sel[:, 1] = np.minimum(sel[:, 1], hi) - lo
    return sel


def write_midi(notes: np.ndarray, programs: dict, bpm: float, path: Path) -> None:
    """A type-1 MIDI file of ``notes`` at a steady ``bpm``, with the given programs."""
    import mido

    tpb = 480
    mf = mido.MidiFile(ticks_per_beat=tpb)
    meta = mido.MidiTrack()
    meta.append(mido.MetaMessage("set_tempo", tempo=int(round(6e7 / bpm)), time=0))
    mf.tracks.append(meta)
    tr = mido.MidiTrack()
    events = []
    for ch, prog in programs.items():
        if ch != 9:
            events.append((0, 0, mido.Message("program_change", channel=int(ch),
                                               program=int(prog))))
    for s, e, ch, note, vel in notes:
        events.append((int(round(s * tpb)), 2, mido.Message(
            "note_on", channel=int(ch), note=int(note), velocity=int(vel))))
        events.append((int(round(e * tpb)), 1, mido.Message(
            "note_off", channel=int(ch), note=int(note), velocity=0)))
    events.sort(key=lambda x: (x[0], x[1]))
    last = 0
    for t, _, msg in events:
        tr.append(msg.copy(time=t - last))
        last = t
    mf.tracks.append(tr)
    mf.save(str(path))


def render(midi: Path, wav: Path) -> np.ndarray:
    """FluidSynth's mono rendering of ``midi`` at :data:`SR`."""
    import soundfile as sf

    subprocess.run(["fluidsynth", "-ni", "-g", "0.6", "-r", str(SR), "-F", str(wav),
                    str(SOUNDFONT), str(midi)], check=True, capture_output=True)
    y, _ = sf.read(str(wav), dtype="float32", always_2d=True)
    return y.mean(axis=1)


def place_section(audio: np.ndarray, y: np.ndarray, t: float, bpm: float, n_bars: int,
                  bar_beats: float, meter: int, label: str, beats: list, downs: list,
                  phrases: list, sections: list) -> tuple[np.ndarray, float]:
    """Mix a rendered section ``y`` into ``audio`` at ``t`` s (its release tail overlaps
    what follows) and append its beats, downbeats, 4-bar phrase starts and span to the
    ground-truth lists; return the audio and the section's end (s)."""
    sec = n_bars * bar_beats * 60.0 / bpm
    n0 = int(round(t * SR))
    need = n0 + len(y)
    if need > len(audio):
        audio = np.concatenate([audio, np.zeros(need - len(audio), np.float32)])
    audio[n0:n0 + len(y)] += y
    beat = 60.0 / bpm
    for i in range(int(round(n_bars * bar_beats))):
        beats.append(t + i * beat)
        if i % meter == 0:
            downs.append(t + i * beat)
    for p in range(0, n_bars, 4):
        phrases.append(t + p * meter * beat)
    sections.append({"start": t, "end": t + sec, "label": label})
    return audio, t + sec


def midi_piece(k: int, rng: np.random.Generator, scores: list[dict], tmp: Path) -> tuple:
    """One piece of the midi subset: audio and ground truth."""
    meter = int(rng.choice([3, 4], p=[0.25, 0.75]))
    pool = [s for s in scores if s["meter"] == meter and s["n_bars"] >= 8]
    form = FORMS[k % len(FORMS)]
    labels = sorted(set(form))
    src = {}
    for lab in labels:
        sc = pool[int(rng.integers(len(pool)))]
        n_bars = int(rng.choice([4, 8]))
        top = max(1, (sc["n_bars"] - n_bars) // 4)
        src[lab] = (sc, 4 * int(rng.integers(top)), n_bars)
    bpm0 = float(rng.uniform(85, 135))
    audio = np.zeros(0, np.float32)
    t = 0.0
    beats, downs, phrases, sections = [], [], [], []
    for occ, lab in enumerate(form):
        sc, bar0, n_bars = src[lab]
        notes = excerpt(sc, bar0, n_bars)
        notes[:, 4] = np.clip(notes[:, 4] + rng.integers(-12, 13, len(notes)), 20, 127)
        progs = dict(sc["programs"])
        if occ and form.index(lab) != occ and rng.random() < 0.5:
            new = int(rng.choice(PROGRAMS))
            progs = {c: new for c in progs} if progs else {0: new}
        bpm = bpm0 * float(rng.uniform(0.97, 1.03))
        gain = 10 ** (float(rng.uniform(-6, 6)) / 20)
        mid, wav = tmp / f"p{k}_{occ}.mid", tmp / f"p{k}_{occ}.wav"
        write_midi(notes, progs, bpm, mid)
        y = render(mid, wav) * gain
        audio, t = place_section(audio, y, t, bpm, n_bars, sc["bar_beats"], meter, lab,
                                 beats, downs, phrases, sections)
    audio = audio[: int(round((t + 1.0) * SR))]
    return audio, {"beats": beats, "downbeats": downs, "meter": meter, "phrases": phrases,
                   "sections": sections, "form": form, "bpm": bpm0,
                   "sources": {lab: f"{src[lab][0]['name']} bars {src[lab][1]}-"
                               f"{src[lab][1] + src[lab][2] - 1}" for lab in labels}}


# ------------------------------------------------------------------ recordings

def annotated(data: Path) -> list[dict]:
    """Annotated recordings with beat-in-bar, as (audio path, beats, downbeats, meter)."""
    out = []
    for orig in sorted((data / "music" / "annotated").glob("*.beats.orig")):
        base = orig.name[: -len(".beats.orig")]
        audio = [p for p in orig.parent.glob(base + ".*") if p.suffix in (".wav", ".flac")]
        if not audio:
            continue
        rows = [ln.split() for ln in orig.read_text().splitlines()
                if ln.strip() and not ln.lstrip().startswith("#")]
        if not rows or len(rows[0]) < 2:
            continue
        t = np.array([float(r[0]) for r in rows])
        pos = np.array([int(float(r[1])) for r in rows])
        meter = int(pos.max())
        down = t[pos == 1]
        if len(down) >= 9 and meter in (3, 4):
            out.append({"path": audio[0], "beats": t, "downbeats": down, "meter": meter,
                        "name": base})
    return out


def recording_piece(k: int, rng: np.random.Generator, recs: list[dict]) -> tuple:
    """One medley of the recordings subset."""
    from dancegraph.audio.io import load_audio

    form = FORMS[(k * 3 + 1) % len(FORMS)]
    labels = sorted(set(form))
    meter = int(rng.choice(sorted({r["meter"] for r in recs})))
    pool = [r for r in recs if r["meter"] == meter]
    picks = rng.choice(len(pool), size=min(len(labels), len(pool)), replace=False)
    src = {lab: pool[int(picks[i % len(picks)])] for i, lab in enumerate(labels)}
    used: dict[str, int] = {}
    half = 0.15                      # half the crossfade (s)
    placed, truth_sections, beats, downs, phrases = [], [], [], [], []
    t = 0.0
    for i, lab in enumerate(form):
        r = src[lab]
        y, _ = load_audio(r["path"], sr=SR)
        y = y.mean(axis=1) if y.ndim == 2 else y
        d = r["downbeats"]
        n_start = max(1, len(d) - 5)
        occ = used.get(lab, -1) + 1
        used[lab] = occ
        first = (int(rng.integers(0, n_start)) + 4 * occ) % n_start
        a, b = float(d[first]), float(d[first + 4])
        lo = max(0.0, a - half) if i > 0 else a
        hi = b + half if i < len(form) - 1 else b
        seg = y[int(round(lo * SR)):int(round(hi * SR))].astype(np.float32)
        placed.append((seg, t - (a - lo), i > 0, i < len(form) - 1))
        off = t - a
        bt = r["beats"][(r["beats"] >= a - 1e-6) & (r["beats"] < b - 1e-6)]
        beats += list(bt + off)
        downs += list(d[first:first + 4] + off)
        phrases.append(t)
        truth_sections.append({"start": t, "end": t + (b - a), "label": lab})
        t += b - a
    n = int(round((t + half) * SR))
    audio = np.zeros(n, np.float32)
    nf = int(round(2 * half * SR))
    ramp = np.sin(0.5 * np.pi * np.linspace(0, 1, nf)).astype(np.float32)
    for seg, start, fade_in, fade_out in placed:
        s = seg.copy()
        if fade_in and len(s) > nf:
            s[:nf] *= ramp
        if fade_out and len(s) > nf:
            s[-nf:] *= ramp[::-1]
        n0 = max(0, int(round(start * SR)))
        m = min(len(s), n - n0)
        audio[n0:n0 + m] += s[:m]
    audio = 0.9 * audio / max(float(np.abs(audio).max()), 1e-9)
    return audio, {"beats": beats, "downbeats": downs, "meter": meter, "phrases": phrases,
                   "sections": truth_sections, "form": form,
                   "sources": {lab: src[lab]["name"] for lab in labels}}


# ------------------------------------------------------------------ the set

def split(names: list[str]) -> dict[str, str]:
    """``tune`` or ``heldout`` for every piece, by :data:`SPLIT_SEED` (half each, per subset)."""
    out = {}
    for subset in ("midi", "rec"):
        sub = sorted(n for n in names if n.startswith(subset))
        perm = np.random.default_rng(SPLIT_SEED).permutation(len(sub))
        for rank, i in enumerate(perm):
            out[sub[i]] = "heldout" if rank < len(sub) // 2 else "tune"
    return out


def build(out: Path, data: Path) -> list[dict]:
    """Make the whole set in ``out``; return its index."""
    import soundfile as sf

    if shutil.which("fluidsynth") is None or not SOUNDFONT.exists():
        raise SystemExit("structure_set: needs fluidsynth and fluid-soundfont-gm "
                         "(apt-get install fluidsynth fluid-soundfont-gm)")
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SPLIT_SEED + 1)
    index = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        scores = [midi_notes(p) for p in sorted((data / "music" / "midi").glob("*.mid"))]
        scores += [midi_notes(p, shift) for p, shift in
                   chorale_midis(tmp, 4, 6) + chorale_midis(tmp, 3, 6)]
        names = [f"midi{k:02d}" for k in range(N_MIDI)] + [f"rec{k:02d}"
                                                            for k in range(N_RECORDINGS)]
        which = split(names)
        for k in range(N_MIDI):
            y, truth = midi_piece(k, rng, scores, tmp)
            index.append(_save(out, names[k], y, truth, "midi", which[names[k]], sf))
        recs = annotated(data)
        for k in range(N_RECORDINGS):
            y, truth = recording_piece(k, rng, recs)
            name = names[N_MIDI + k]
            index.append(_save(out, name, y, truth, "recordings", which[name], sf))
    (out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return index


def _save(out: Path, name: str, y: np.ndarray, truth: dict, subset: str, split_: str,
          sf) -> dict:
    sf.write(str(out / f"{name}.wav"), y.astype(np.float32), SR, subtype="PCM_16")
    truth = {**truth, "subset": subset, "split": split_, "duration": len(y) / SR}
    (out / f"{name}.json").write_text(json.dumps(truth, indent=1, default=float) + "\n")
    return {"name": name, "subset": subset, "split": split_, "form": truth["form"],
            "duration": round(len(y) / SR, 2)}


def default_dir() -> Path:
    from dancegraph._util import cache_dir

    return cache_dir("structure-set")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    args = ap.parse_args()
    out = args.out or default_dir()
    index = build(out, args.data)
    for row in index:
        print(f"{row['name']}: {row['subset']:10s} {row['split']:8s} {row['form']:6s} "
              f"{row['duration']:6.1f} s")
    print(f"wrote {len(index)} pieces to {out}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main())
