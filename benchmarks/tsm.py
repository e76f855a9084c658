"""Benchmark: dancegraph WSOLA against audiotsm, libtsm, librosa and rubberband.

Run as ``/work/venv/bin/python benchmarks/tsm.py`` (one run, a few minutes on 2 cores).
Prints markdown tables for the ``## tsm`` section of BENCHMARKS.md. With ``--params``
it prints instead the study of our own parameters that picked the defaults.

Material
--------
(a) A synthetic harmonic + percussive signal (44.1 kHz, 120 bpm: held harmonic
    chords, a kick on every beat, a noise hi-hat on every off-beat). Its *ideal*
    version at tempo factor r is synthesised directly: the same events at times t/r,
    notes held 1/r as long, drum hits unchanged. Log-spectral distance (LSD, dB) and
    spectral convergence (SC) compare each method's output with that ideal
    (STFT 2048/512, Hann, magnitudes; over the common length).
(b) Real songs from ../shared/data/music (annotated): each is stretched, the default
    beat tracker runs on the result, and its beats are scored (mir_eval F-measure,
    70 ms window, beats before 5 s trimmed as mir_eval does by default) against the
    human annotations mapped through the TimeMap (t -> t / r).
Pitch: a steady 440 Hz tone (3 harmonics) is stretched; f0 is the interpolated
spectral peak of the middle of the output. Length error: |len(out) - round(len / r)|.
Speed: median seconds of 5 in-process runs on the same mono 44.1 kHz song.

Peers: audiotsm ``wsola`` (speed=r, its defaults: frame 1024, tolerance 512),
libtsm ``wsola_tsm`` (alpha = 1/r, its defaults), ``librosa.effects.time_stretch``
(phase vocoder), and the ``rubberband`` command-line tool (``-T r``, subprocess,
timed including file I/O) when installed.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MUSIC = ROOT.parent / "shared" / "data" / "music"
RATES = (0.8, 0.9, 1.1, 1.25)
SR = 44100
SONGS = (
    "annotated/tutorial_easy_pop_Shampoo.flac",
    "annotated/bayesbeat_guitar_duple.flac",
    "annotated/gtzan_disco.00000.wav",
    "annotated/gtzan_rock.00002.wav",
    "annotated/gtzan_reggae.00003.wav",
    "midi/openmsx_city_blues_redfarn_0s-30s.wav",
)
SPEED_SONG = "annotated/tutorial_easy_pop_Shampoo.flac"


# ---------------------------------------------------------------------------------------
# methods: f(samples[N] float32, sr, rate) -> samples
# ---------------------------------------------------------------------------------------
def ours(y: np.ndarray, sr: int, rate: float) -> np.ndarray:
    from dancegraph.audio.tsm import stretch

    return stretch(y, sr, rate)


def audiotsm_wsola(y: np.ndarray, sr: int, rate: float) -> np.ndarray:
    from audiotsm import wsola
    from audiotsm.io.array import ArrayReader, ArrayWriter

    reader = ArrayReader(y[None, :].astype(np.float64))
    writer = ArrayWriter(1)
    wsola(1, speed=rate).run(reader, writer)
    return writer.data[0]


def libtsm_wsola(y: np.ndarray, sr: int, rate: float) -> np.ndarray:
    import libtsm

    return np.asarray(libtsm.wsola_tsm(y.astype(np.float64), 1.0 / rate))[:, 0]


def librosa_pv(y: np.ndarray, sr: int, rate: float) -> np.ndarray:
    import librosa

    return librosa.effects.time_stretch(y, rate=rate)


def rubberband_cli(y: np.ndarray, sr: int, rate: float) -> np.ndarray:
    import soundfile as sf

    with tempfile.TemporaryDirectory() as d:
        src, dst = Path(d) / "in.wav", Path(d) / "out.wav"
        sf.write(src, y, sr, subtype="FLOAT")
        subprocess.run(["rubberband", "-q", "-T", f"{rate}", str(src), str(dst)],
                       check=True, capture_output=True)
        out, _ = sf.read(dst, dtype="float32")
    return out if out.ndim == 1 else out[:, 0]


METHODS: dict[str, Callable[[np.ndarray, int, float], np.ndarray]] = {
    "dancegraph": ours,
    "audiotsm WSOLA": audiotsm_wsola,
    "libtsm WSOLA": libtsm_wsola,
    "librosa PV": librosa_pv,
}
if shutil.which("rubberband"):
    METHODS["rubberband CLI"] = rubberband_cli


# ---------------------------------------------------------------------------------------
# the synthetic signal and its ideal at another tempo
# ---------------------------------------------------------------------------------------
def synth(rate: float, *, sr: int = SR, bars: int = 6, bpm: float = 120.0) -> np.ndarray:
    """Harmonic + percussive test music, rendered directly at tempo factor ``rate``."""
    rng = np.random.default_rng(7)
    beat = 60.0 / bpm / rate
    n_beats = bars * 4
    total = int(round((n_beats * 60.0 / bpm + 0.5) / rate * sr))
    out = np.zeros(total)
    hat = rng.standard_normal(int(0.03 * sr)) * np.exp(-np.arange(int(0.03 * sr)) / (0.006 * sr))
    kt = np.arange(int(0.15 * sr)) / sr
    kick = np.sin(2 * np.pi * (45 * kt + 40 * 0.03 * (1 - np.exp(-kt / 0.03)))) * np.exp(-kt / 0.05)
    chords = ((220.0, 277.18, 329.63), (196.0, 246.94, 293.66),
              (174.61, 220.0, 261.63), (164.81, 207.65, 246.94))
    t0 = 0.25 / rate
    for bar in range(bars):
        start = t0 + bar * 4 * beat
        n = int(round(4 * beat * sr))
        t = np.arange(n) / sr
        env = np.minimum(1.0, t / 0.01) * np.minimum(1.0, (4 * beat - t) / 0.03)
        tone = sum(sum(np.sin(2 * np.pi * f * h * t) / h for h in (1, 2, 3, 4))
                   for f in chords[bar % 4])
        a = int(round(start * sr))
        out[a:a + n] += 0.08 * env * tone
    for b in range(n_beats):
        a = int(round((t0 + b * beat) * sr))
        out[a:a + kick.size] += 0.5 * kick
        h = int(round((t0 + (b + 0.5) * beat) * sr))
        out[h:h + hat.size] += 0.15 * hat
    return out.astype(np.float32)


def tone(sr: int = SR, seconds: float = 3.0, f0: float = 440.0) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    return (0.3 * sum(np.sin(2 * np.pi * f0 * h * t) / h for h in (1, 2, 3))).astype(np.float32)


def f0_of(y: np.ndarray, sr: int, lo: float = 300.0, hi: float = 600.0) -> float:
    n = y.size
    seg = y[n // 4: 3 * n // 4].astype(np.float64)
    nfft = 1 << int(np.ceil(np.log2(seg.size * 8)))
    spec = np.abs(np.fft.rfft(seg * np.hanning(seg.size), nfft))
    freqs = np.fft.rfftfreq(nfft, 1 / sr)
    band = np.where((freqs >= lo) & (freqs <= hi))[0]
    i = band[np.argmax(spec[band])]
    a, b, c = np.log(spec[i - 1:i + 2] + 1e-12)
    return float(freqs[i] + 0.5 * (a - c) / (a - 2 * b + c) * (freqs[1] - freqs[0]))


def spectra(y: np.ndarray) -> np.ndarray:
    from scipy.signal import stft

    return np.abs(stft(y, nperseg=2048, noverlap=2048 - 512, window="hann")[2])


def lsd_sc(y: np.ndarray, ideal: np.ndarray) -> tuple[float, float]:
    n = min(y.size, ideal.size)
    X, Y = spectra(np.asarray(y[:n], dtype=np.float64)), spectra(ideal[:n].astype(np.float64))
    eps = 1e-10
    d = 10 * np.log10(X ** 2 + eps) - 10 * np.log10(Y ** 2 + eps)
    lsd = float(np.mean(np.sqrt(np.mean(d ** 2, axis=0))))
    sc = float(np.linalg.norm(X - Y) / np.linalg.norm(Y))
    return lsd, sc


def beat_f(y: np.ndarray, sr: int, ref: np.ndarray) -> float:
    import mir_eval

    from dancegraph.audio.beats import detect_beats

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = detect_beats(np.asarray(y, dtype=np.float32), sr).times
        return float(mir_eval.beat.f_measure(mir_eval.beat.trim_beats(ref),
                                             mir_eval.beat.trim_beats(est)))


def clicks_on_tone(sr: int = SR, seconds: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Clicks every 0.37 s over a two-tone background (the time-map consistency check)."""
    t = np.arange(int(seconds * sr)) / sr
    y = 0.2 * np.sin(2 * np.pi * 220 * t) + 0.1 * np.sin(2 * np.pi * 331 * t)
    clicks = np.arange(0.3, seconds - 0.3, 0.37)
    for c in clicks:
        i = int(round(c * sr))
        y[i:i + 3] += (0.9, -0.9, 0.5)
    return y.astype(np.float32), clicks


def click_errors(out: np.ndarray, sr: int, expected: np.ndarray) -> tuple[float, float]:
    """(median timing error in ms of the clicks found, fraction of clicks found)."""
    from scipy.signal import find_peaks

    jump = np.abs(np.diff(out, prepend=out[:1]))
    peaks, _ = find_peaks(jump, height=0.5, distance=int(0.05 * sr))
    found = peaks / sr
    if found.size == 0:
        return float("nan"), 0.0
    err = np.array([np.min(np.abs(found - e)) for e in expected])
    ok = err < 0.025
    return float(np.median(err[ok]) * 1000) if ok.any() else float("nan"), float(ok.mean())


def _fmt_ms(values: list[float]) -> str:
    v = np.asarray(values, dtype=float)
    return f"{np.nanmean(v):.1f}" if np.isfinite(v).any() else "n/a"


def timed(f: Callable[[], object], runs: int = 5) -> tuple[float, float]:
    """Median wall seconds and median CPU seconds (this process + children) of ``runs``."""
    import os

    walls, cpus = [], []
    for _ in range(runs):
        t = os.times()
        t0 = time.perf_counter()
        f()
        walls.append(time.perf_counter() - t0)
        u = os.times()
        cpus.append((u.user - t.user) + (u.system - t.system)
                    + (u.children_user - t.children_user)
                    + (u.children_system - t.children_system))
    return statistics.median(walls), statistics.median(cpus)


VARIANTS = (  # (label, stretch keyword arguments, module constants)
    ("default: frame 2048, tol 512, bias 0.2, keep 0.5", {}, {}),
    ("frame 1024", {"frame_length": 1024}, {}),
    ("frame 1536", {"frame_length": 1536}, {}),
    ("tolerance 256", {"tolerance": 256}, {}),
    ("tolerance 768", {"tolerance": 768}, {}),
    ("no nominal preference (bias 0)", {}, {"NEAR_BIAS": 0.0}),
    ("keep continuation in the whole window (keep 1)", {}, {"KEEP": 1.0}),
    ("search every frame (keep 0)", {}, {"KEEP": 0.0}),
    ("coarse search at 5.5 kHz", {}, {"COARSE_SR": 5512.5}),
)


def params_table() -> None:
    """Our own parameter study on the synthetic signal (how the defaults were picked)."""
    from dancegraph.audio import tsm as T

    x, steady = synth(1.0), tone()
    cx, cl = clicks_on_tone()
    ideals = {r: synth(r) for r in RATES}
    print("| variant | LSD dB | LSD at r=1.25 | SC | f0 error % (max) | click ms | "
          "clicks kept |")
    print("|---|---|---|---|---|---|---|")
    for label, kwargs, consts in VARIANTS:
        saved = {k: getattr(T, k) for k in consts}
        for k, v in consts.items():
            setattr(T, k, v)
        try:
            ls, ss, fe, ce, kp = [], [], [], [], []
            for r in RATES:
                lsd, sc = lsd_sc(T.stretch(x, SR, r, **kwargs), ideals[r])
                ls.append(lsd)
                ss.append(sc)
                fe.append(abs(f0_of(T.stretch(steady, SR, r, **kwargs), SR) / 440 - 1) * 100)
                c, k = click_errors(T.stretch(cx, SR, r, **kwargs), SR, cl / r)
                ce.append(c)
                kp.append(k)
        finally:
            for k, v in saved.items():
                setattr(T, k, v)
        print(f"| {label} | {np.mean(ls):.2f} | {ls[-1]:.2f} | {np.mean(ss):.3f} | "
              f"{max(fe):.3f} | {np.nanmean(ce):.1f} | {np.mean(kp):.2f} |")


def main() -> int:
    if "--params" in sys.argv[1:]:
        params_table()
        return 0
    from dancegraph.audio.beats import read_beats_file
    from dancegraph.audio.io import load_audio
    from dancegraph.audio.tsm import TimeMap

    names = list(METHODS)
    rows: dict[str, dict[str, list[float]]] = {m: {} for m in names}

    def add(m: str, key: str, v: float) -> None:
        rows[m].setdefault(key, []).append(v)

    print(f"methods: {', '.join(names)}", file=sys.stderr)
    # (a) synthetic: quality against the ideal, pitch, length.
    x = synth(1.0)
    steady = tone()
    cx, cl = clicks_on_tone()
    per_rate: dict[float, dict[str, tuple[float, float]]] = {}
    for r in RATES:
        ideal = synth(r)
        per_rate[r] = {}
        for m in names:
            y = METHODS[m](x, SR, r)
            add(m, "len_err", abs(y.size - round(x.size / r)))
            lsd, sc = lsd_sc(y, ideal)
            add(m, "lsd", lsd)
            add(m, "sc", sc)
            per_rate[r][m] = (lsd, sc)
            f = f0_of(METHODS[m](steady, SR, r), SR)
            add(m, "f0_err", abs(f / 440.0 - 1) * 100)
            ce, kept = click_errors(METHODS[m](cx, SR, r), SR, cl / r)
            add(m, "click_ms", ce)
            add(m, "click_kept", kept)
        print(f"synthetic rate {r} done", file=sys.stderr)

    # (b) real songs: beat F-measure against annotations mapped through the TimeMap.
    songs = [s for s in SONGS if (MUSIC / s).exists()]
    for s in songs:
        y, sr = load_audio(MUSIC / s)
        ref = read_beats_file((MUSIC / s).with_suffix(".beats"))
        for r in RATES:
            tmap = TimeMap.constant(r, y.size / sr)
            ref_r = np.asarray(tmap.to_edited(ref))
            for m in names:
                out = METHODS[m](y, sr, r)
                add(m, "beat_f", beat_f(out, sr, ref_r))
                add(m, "len_err_song", abs(out.size - round(y.size / r)))
        print(f"{s} done", file=sys.stderr)
    unedited = []
    for s in songs:
        y, sr = load_audio(MUSIC / s)
        unedited.append(beat_f(y, sr, read_beats_file((MUSIC / s).with_suffix(".beats"))))

    # speed: same mono 44.1 kHz song, in-process, median of 5.
    ys, srs = load_audio(MUSIC / SPEED_SONG)
    assert srs == 44100
    speed: dict[str, dict[float, float]] = {m: {} for m in names}
    cpu: dict[str, dict[float, float]] = {m: {} for m in names}
    for r in RATES:
        for m in names:  # interleaved, so every method sees the same machine load
            speed[m][r], cpu[m][r] = timed(lambda m=m, r=r: METHODS[m](ys, srs, r))
        print(f"speed rate {r} done", file=sys.stderr)

    ref_m = "audiotsm WSOLA"
    print(f"Synthetic signal ({x.size / SR:.1f} s, 44.1 kHz) and {len(songs)} songs; "
          f"rates {', '.join(map(str, RATES))}; means over rates (and songs).\n")
    print("| method | length error (samples, max) | f0 error % (max) | LSD dB | SC | "
          "beat F | click error ms (median) | clicks kept | median s wall (CPU), " +
          f"{ys.size / srs:.1f} s song, mean over rates | speed vs audiotsm, wall (CPU) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    t_ref = float(np.mean(list(speed[ref_m].values())))
    c_ref = float(np.mean(list(cpu[ref_m].values())))
    for m in names:
        d = rows[m]
        t = float(np.mean(list(speed[m].values())))
        c = float(np.mean(list(cpu[m].values())))
        lens = d["len_err"] + d.get("len_err_song", [])
        print(f"| {m} | {max(lens):.0f} | {max(d['f0_err']):.3f} | {np.mean(d['lsd']):.2f} | "
              f"{np.mean(d['sc']):.3f} | {np.mean(d['beat_f']):.3f} | "
              f"{_fmt_ms(d['click_ms'])} | "
              f"{np.mean(d['click_kept']):.2f} | {t:.3f} ({c:.3f}) | "
              f"{t_ref / t:.2f}x ({c_ref / c:.2f}x) |")
    print(f"\nBeat F of the unedited songs (tracker ceiling): {np.mean(unedited):.3f}\n")
    print("Per rate (synthetic LSD dB / SC; seconds on the song):\n")
    print("| method | " + " | ".join(f"r={r}" for r in RATES) + " |")
    print("|---|" + "---|" * len(RATES))
    for m in names:
        cells = [f"{per_rate[r][m][0]:.2f} / {per_rate[r][m][1]:.3f} / {speed[m][r]:.3f}s"
                 for r in RATES]
        print(f"| {m} | " + " | ".join(cells) + " |")
    print("\nSpeed-up of dancegraph over audiotsm WSOLA per rate, wall (CPU): " + ", ".join(
        f"{r}: {speed[ref_m][r] / speed['dancegraph'][r]:.1f}x "
        f"({cpu[ref_m][r] / cpu['dancegraph'][r]:.1f}x)" for r in RATES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
