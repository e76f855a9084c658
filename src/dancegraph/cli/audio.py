"""Subcommands of the ``audio`` part of dancegraph: ``beats`` and ``eval-beats``."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ._common import add_force, add_tempo_octave, add_tracker, print_json, tracker_choice, warn


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser("beats", help="detect the beats of a song",
                       description="Detect beats (and downbeats) of an audio file. Without "
                       "-o or --json the beat times are printed, one per line.")
    p.add_argument("audio", metavar="AUDIO", help="wav, flac, ogg or mp3 file")
    add_tracker(p, preset_default=False)
    p.add_argument("--method", dest="tracker", choices=("default", "paper"),
                   help=argparse.SUPPRESS)         # the old name of --tracker
    p.add_argument("-o", "--output", metavar="BEATS_TXT",
                   help="write beat times to this text file, one per line (seconds)")
    p.add_argument("--json", action="store_true",
                   help="print JSON with bpm, beats, downbeats, tempo curve")
    p.add_argument("--plot", metavar="PNG", help="save a plot of waveform, volume and beats")
    p.add_argument("--ref", metavar="REF_BEATS",
                   help="reference beats file: plot it and print scores")
    p.add_argument("--click", metavar="WAV",
                   help="write the music with a click on every beat (higher on downbeats)")
    add_tempo_octave(p)
    add_force(p)
    p.set_defaults(func=cmd_beats)

    e = sub.add_parser("eval-beats", help="score the beat tracker on annotated folders",
                       description="Track and score every NAME.{wav,flac,ogg,mp3} that has "
                       "NAME.beats beside it (and NAME.downbeats, if present). Beats "
                       "before 5 s are trimmed (mir_eval standard).")
    e.add_argument("dirs", metavar="DIR", nargs="+", help="folders to scan")
    e.add_argument("--tracker", "--method", dest="method", choices=("default", "paper"),
                   default="default", help="beat tracker (default: %(default)s; --method is "
                   "its old name)")
    e.add_argument("--json", action="store_true", help="print the results as JSON")
    e.add_argument("--csv", metavar="FILE", help="also write one row per file as CSV")
    add_force(e)
    e.set_defaults(func=cmd_eval_beats)


def _track(path: Path, method: str, params: dict | None = None,
           tempo_octave: str | None = None):
    """Load and track one file, relaying warnings; returns (samples, sr, beats, seconds).

    On a terminal a bar line per stage (reading, finding the beats) shows the work."""
    import time
    import warnings

    from .._util import StageProgress
    from ..audio.beats import detect_beats
    from ..audio.io import load_audio

    t0 = time.perf_counter()
    with StageProgress() as bars:
        bars(0.0, "reading the song")
        y, sr = load_audio(path)
        bars(0.3, "finding the beats")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            beats = detect_beats(y, sr, method=method, tempo_octave=tempo_octave,
                                 **(params or {}))
    seconds = time.perf_counter() - t0
    for w in caught:
        warn(f"{path}: {w.message}")
    return y, sr, beats, seconds


def click_track(samples, sr: int, beats, *, gain: float = 0.5):
    """The music (mono) with a short click on every beat, a higher one on downbeats."""
    import numpy as np

    y = np.asarray(samples, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=1)
    out = 0.7 * y.astype(np.float32).copy()
    n = int(0.03 * sr)
    t = np.arange(n) / float(sr)
    env = np.exp(-t / 0.006).astype(np.float32)
    low = gain * env * np.sin(2 * np.pi * 1000.0 * t).astype(np.float32)
    high = gain * env * np.sin(2 * np.pi * 1800.0 * t).astype(np.float32)
    down = {round(float(d), 4) for d in beats.downbeats}
    for b in beats.times:
        i = int(round(float(b) * sr))
        if i >= len(out) or i < 0:
            continue
        c = high if round(float(b), 4) in down else low
        m = min(n, len(out) - i)
        out[i:i + m] += c[:m]
    return np.clip(out, -1.0, 1.0)


def _check_click_rate(song: Path, click: str) -> None:
    """Refuse a click track its format cannot hold at the song's rate (a 96 kHz song to
    ``.mp3``) from the file's header, before the song is tracked; a song whose header
    cannot be read is left to the loading, which says why."""
    import soundfile as sf

    from ..audio.io import check_audio_output

    try:
        rate = sf.info(str(song)).samplerate
    except Exception:  # noqa: BLE001 - load_audio reports the file's problem
        return
    check_audio_output(click, int(rate))


def cmd_beats(args: argparse.Namespace) -> int:
    """``dancegraph beats``."""
    from .._util import StageProgress, check_distinct, check_writable
    from ..audio.beats import read_beats_file, write_beats_file
    from ..audio.io import check_audio_extension, check_audio_output
    from ..metrics.beats import TRIM_NOTE, beat_scores

    path = Path(args.audio)
    check_distinct({"-o": args.output, "--plot": args.plot, "--click": args.click},
                   {"AUDIO": args.audio, "--ref": args.ref})
    if args.click:
        check_audio_extension(args.click)
    for out in (args.output, args.click):
        if out:
            check_writable(out, force=args.force)
    if args.plot:
        from ..render.plots import check_plot_path

        check_plot_path(args.plot, force=args.force)
    tracker, tracker_params = tracker_choice(args)
    ref = read_beats_file(args.ref) if args.ref else None
    if args.click:
        _check_click_rate(path, args.click)        # before the tracking's work
    y, sr, beats, seconds = _track(path, tracker or "default", tracker_params,
                                   args.tempo_octave)
    if args.click:
        check_audio_output(args.click, sr)          # before -o is written
    scores = beat_scores(ref, beats.times) if ref is not None else None
    if args.output:
        write_beats_file(args.output, beats.times, force=args.force)
    with StageProgress() as bars:   # 15 s each for a 30-minute song: shown on a terminal
        if args.plot:
            from ..render.plots import plot_beats

            bars(0.8, "plotting")
            plot_beats(y, sr, beats, args.plot, reference=ref, force=args.force,
                       title=f"{path.name}: {len(beats.times)} beats, {beats.bpm:.1f} bpm "
                       f"({beats.method})")
        if args.click:
            from ..audio.io import save_audio

            bars(0.9, "writing the click track")
            save_audio(args.click, click_track(y, sr, beats), sr, force=args.force)
    if args.json:
        obj = {"file": str(path), "method": beats.method, "bpm": round(beats.bpm, 3),
               "meter": beats.meter, "tempo_octave": beats.octave,
               "n_beats": len(beats.times),
               "beats": [round(float(t), 4) for t in beats.times],
               "downbeats": [round(float(t), 4) for t in beats.downbeats],
               "tempo_curve": [round(float(t), 2) for t in beats.tempo_curve],
               "strength": [round(float(s), 4) for s in beats.strength],
               "seconds": round(seconds, 4)}
        if scores is not None:
            obj["scores"] = scores
            obj["trim"] = TRIM_NOTE
        print_json(obj)
    else:
        if not args.output:
            for t in beats.times:
                print(f"{float(t):.4f}")
        else:
            print(f"{path.name}: {len(beats.times)} beats, {beats.bpm:.1f} bpm, "
                  f"meter {beats.meter or '-'} -> {args.output}")
        if scores is not None:
            print(_score_line(scores) + f"  ({TRIM_NOTE})")
    return 0


def _score_line(s: dict) -> str:
    return (f"F {s['f_measure']:.3f}  CMLt {s['cmlt']:.3f}  AMLt {s['amlt']:.3f}  "
            f"P {s['p_score']:.3f}  redundant {s['redundant_rate']:.3f}  "
            f"missing {s['missing_rate']:.3f}")


def cmd_eval_beats(args: argparse.Namespace) -> int:
    """``dancegraph eval-beats``: :func:`~dancegraph.metrics.beats.evaluate_beats`."""
    import warnings

    from .._util import atomic_path, check_writable
    from ..errors import InputError
    from ..metrics.beats import SCORE_KEYS, TRIM_NOTE, annotated_files, evaluate_beats

    if args.csv:
        check_writable(args.csv, force=args.force)
    files = annotated_files(args.dirs)
    if not files:
        raise InputError("no audio file with a NAME.beats file beside it in "
                         + ", ".join(args.dirs))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows, mean = evaluate_beats(files, args.method)
    for w in caught:
        warn(str(w.message))
    skipped = [r["file"] for r in rows if r["skipped"]]
    if args.csv:
        import csv

        cols = ["file", *SCORE_KEYS, "downbeat_f_measure", "bpm", "n_reference", "n_estimated",
                "seconds", "skipped"]
        with atomic_path(args.csv, force=args.force) as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
                w.writeheader()
                for r in rows:
                    w.writerow({c: ("" if r.get(c) is None else r.get(c, "")) for c in cols})
                w.writerow({"file": "MEAN", **{k: mean.get(k, "") for k in SCORE_KEYS},
                            "downbeat_f_measure": mean.get("downbeat_f_measure", ""),
                            "seconds": mean["seconds_per_file"]})
    if args.json:
        print_json({"method": args.method, "trim": TRIM_NOTE, "files": rows, "mean": mean,
                    "skipped": skipped})
        return 0
    name_w = max([len(Path(r["file"]).name) for r in rows] + [4])
    head = (f"{'file':<{name_w}}  {'F':>6} {'CMLt':>6} {'AMLt':>6} {'P':>6} {'redund':>6} "
            f"{'miss':>6} {'downF':>6} {'bpm':>7} {'sec':>6}")
    print(head)
    for r in rows:
        name = Path(r["file"]).name
        if r["skipped"]:
            print(f"{name:<{name_w}}  skipped: {r['skipped']}")
            continue
        d = r.get("downbeat_f_measure")
        ds = f"{d:6.3f}" if d is not None and not math.isnan(d) else f"{'-':>6}"
        print(f"{name:<{name_w}}  " + " ".join(f"{r[k]:6.3f}" for k in SCORE_KEYS)
              + f" {ds} {r['bpm']:7.1f} {r['seconds']:6.3f}")
    d = mean.get("downbeat_f_measure")
    ds = f"{d:6.3f}" if d is not None else f"{'-':>6}"
    print(f"{'MEAN':<{name_w}}  " + " ".join(f"{mean[k]:6.3f}" for k in SCORE_KEYS)
          + f" {ds} {'':>7} {mean['seconds_per_file']:6.3f}")
    print(f"method {args.method}; {mean['n_files']} files scored, {len(skipped)} skipped; "
          f"{TRIM_NOTE}; sec = median seconds to load and track one file (MEAN row)")
    return 0
