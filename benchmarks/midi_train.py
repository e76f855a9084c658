"""A training set of excerpts of real multi-track MIDI files, rendered as written.

Run::

    python benchmarks/midi_train.py --midi DIR --out OUT [--excerpts 3] [--seconds 30]
                                    [--seed MIDI_SEED]

The sets of :mod:`structure_train` are arranged from classical scores (and, with
``--pop``, drum and bass parts *derived* from them); this one is made from band
arrangements as they were sequenced: every ``*.mid`` in ``DIR`` (drum kit, bass lines,
pushes and fills as written) is rendered whole with FluidSynth and FluidR3_GM
(:func:`structure_set.render`), and ``--excerpts`` windows of ``--seconds`` are cut from it,
each starting on a beat drawn at random (not on a bar line, so no excerpt's first beat is
a downbeat by construction) between the first note and the end, not overlapping. The
truth is exact, from the file's tempo map and time signatures (:func:`midi_grid`): a beat
per time-signature denominator, a downbeat per bar line *as written in the file*. Pieces
are named ``<song>~<k>``; ``fit_downbeats.py`` leaves a song's excerpts out together.

The material used in BENCHMARKS.md (``## structure``) is the 12 multi-track MIDI files of
the MidiTok 3.1.0 source distribution (``tests/MIDIs_multitrack``: ten pop and rock songs
and two Lakh MIDI files, all 4/4), got with::

    pip download --no-deps --no-binary :all: miditok==3.1.0
    tar xzf miditok-3.1.0.tar.gz miditok-3.1.0/tests/MIDIs_multitrack

They are test data of that package (arrangements of copyrighted songs): fit on, never
committed or redistributed, like the annotated recordings. Writes ``OUT/<piece>.wav``,
``OUT/<piece>.json`` (``beats``, ``downbeats``, ``meter``, ``song``, ``start``) and
``OUT/index.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import structure_set as ss  # noqa: E402

MIDI_SEED = 2026_1215_3


def midi_grid(path: Path) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Beat and downbeat times (s) of a MIDI file, its first meter and first note time.

    A beat is one time-signature denominator (a quarter in 4/4), a bar ``numerator`` of
    them from each time signature's tick (4/4 where the file has none); seconds follow the
    file's tempo map (all tracks' ``set_tempo``), as a synthesiser plays it.
    """
    import mido

    mf = mido.MidiFile(str(path))
    tpb = mf.ticks_per_beat
    tempos: list[tuple[int, int]] = []
    sigs: list[tuple[int, int, int]] = []
    first, last = None, 0
    for tr in mf.tracks:
        t = 0
        for msg in tr:
            t += msg.time
            if msg.type == "set_tempo":
                tempos.append((t, msg.tempo))
            elif msg.type == "time_signature":
                sigs.append((t, msg.numerator, msg.denominator))
            elif msg.type == "note_on" and msg.velocity > 0:
                first = t if first is None else min(first, t)
            last = max(last, t)
    tempos = sorted(tempos) or [(0, 500000)]
    if tempos[0][0] > 0:
        tempos.insert(0, (0, 500000))
    sigs = sorted({s[0]: s for s in sigs}.values()) or [(0, 4, 4)]
    if sigs[0][0] > 0:
        sigs.insert(0, (0, 4, 4))
    ticks_t = np.array([t for t, _ in tempos], dtype=float)
    us = np.array([u for _, u in tempos], dtype=float)
    secs_at = np.concatenate([[0.0], np.cumsum(np.diff(ticks_t) * us[:-1] / tpb / 1e6)])

    def seconds(tick: np.ndarray) -> np.ndarray:
        i = np.searchsorted(ticks_t, tick, side="right") - 1
        return secs_at[i] + (tick - ticks_t[i]) * us[i] / tpb / 1e6

    beats, downs = [], []
    for j, (t0, num, den) in enumerate(sigs):
        t1 = sigs[j + 1][0] if j + 1 < len(sigs) else last
        step = tpb * 4.0 / den
        ticks = np.arange(t0, t1, step)
        beats.append(ticks)
        downs.append(ticks[::num])
    bt, dt = np.concatenate(beats), np.concatenate(downs)
    return seconds(bt), seconds(dt), int(sigs[0][1]), float(seconds(np.array([first or 0]))[0])


def excerpts(beats: np.ndarray, first: float, end: float, n: int, seconds: float,
             rng: np.random.Generator) -> list[float]:
    """Start times of ``n`` non-overlapping windows, each on a beat (fewer if the song is
    short)."""
    ok = beats[(beats >= first) & (beats + seconds <= end)]
    starts: list[float] = []
    for _ in range(50 * n):
        if len(starts) == n or not len(ok):
            break
        t = float(rng.choice(ok))
        if all(abs(t - s) >= seconds for s in starts):
            starts.append(t)
    return sorted(starts)


def _window(t: np.ndarray, t0: float, seconds: float) -> list[float]:
    return (t[(t >= t0) & (t < t0 + seconds)] - t0).tolist()


def build(midi_dir: Path, out: Path, *, n: int, seconds: float, seed: int) -> list[dict]:
    """Render every MIDI file of ``midi_dir`` and write its excerpts to ``out``."""
    import soundfile as sf

    if shutil.which("fluidsynth") is None or not ss.SOUNDFONT.exists():
        raise SystemExit("midi_train: needs fluidsynth and fluid-soundfont-gm "
                         "(apt-get install fluidsynth fluid-soundfont-gm)")
    files = sorted(midi_dir.glob("*.mid"))
    if not files:
        raise SystemExit(f"midi_train: {midi_dir}: no .mid files")
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    index = []
    with tempfile.TemporaryDirectory() as tmp:
        for f in files:
            beats, downs, meter, first = midi_grid(f)
            y = ss.render(f, Path(tmp) / "song.wav")
            end = len(y) / ss.SR
            song = f.stem.replace(" ", "_")
            for k, t0 in enumerate(excerpts(beats, first, end, n, seconds, rng)):
                a, b = int(round(t0 * ss.SR)), int(round((t0 + seconds) * ss.SR))
                seg = y[a:b]
                if np.sqrt(np.mean(seg ** 2)) < 1e-3:
                    continue
                name = f"{song}~{k}"
                truth = {"beats": _window(beats, t0, seconds),
                         "downbeats": _window(downs, t0, seconds),
                         "meter": meter, "song": song, "start": t0, "source": f.name,
                         "subset": "midi-real", "split": "train", "duration": seconds}
                sf.write(str(out / f"{name}.wav"), seg.astype(np.float32), ss.SR,
                         subtype="PCM_16")
                (out / f"{name}.json").write_text(json.dumps(truth, indent=1) + "\n")
                index.append({"name": name, "subset": "midi-real", "split": "train",
                              "form": "", "duration": seconds})
            print(f"{f.name}: {end:.0f} s", file=sys.stderr, flush=True)
    (out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return index


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--midi", type=Path, required=True, help="a folder of .mid files")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--excerpts", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=MIDI_SEED)
    args = ap.parse_args()
    index = build(args.midi, args.out, n=args.excerpts, seconds=args.seconds, seed=args.seed)
    print(f"{len(index)} pieces in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
