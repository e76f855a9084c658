"""The paper's section 6 re-run on material anyone can get: ``dancegraph reproduce-paper``.

Map of the module:

- :func:`choose_songs` picks the stand-ins for the paper's songs A, B and C by a rule fixed
  before any result was seen (README, "Reproducing the paper"), or synthesises three songs
  in code when ``../shared`` is absent (:func:`synthetic_songs`);
- :func:`table2` (beat-detection error rates), :func:`table3` (beat intervals in seconds
  and frames) and :func:`table4` (rescaling ratios of the synthesised dances) compute the
  tables, each a list of rows beside the paper's own figures;
- :func:`reproduce_paper` writes them as Markdown and CSV with the σ histograms.

References
----------
Chen, Shen et al., "Music-driven motion synthesis with a prior motion graph" (the paper in
``../shared/paper/``), section 6 and Tables 1-4.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._util import atomic_write_bytes, atomic_write_text, check_writable
from .audio.beats import detect_beats, read_beats_file
from .audio.io import load_audio
from .audio.onset import onset_envelope
from .errors import InputError
from .metrics.beats import paper_rates
from .synth.params import SearchParams
from .synth.params import preset as preset_named
from .synth.search import choreograph

__all__ = ["PaperSong", "choose_songs", "synthetic_songs", "onset_density", "table2",
           "table3", "table4", "reproduce_paper", "PAPER_LENGTHS", "TABLE_FILES", "check_tables"]

#: Length (s) of the paper's recordings (Table 1).
PAPER_LENGTHS = {"A": 31.266, "B": 11.716, "C": 5.561}
#: The paper's Table 2: (redundant rate, missing rate).
PAPER_TABLE2 = {"A": (0.05, 0.09), "B": (0.00, 0.00), "C": (0.33, 0.00)}
#: The paper's Table 3: (mean, variance) of the beat intervals, "frames".
PAPER_TABLE3 = {"A": (1684.0, 97973.0), "B": (267.158, 1683.0), "C": (769.646, 15000.0)}
#: The paper's Table 4: (transition segments, other segments, average) rescaling ratio.
PAPER_TABLE4 = {"A": (1.74, 1.50, 1.62), "B": (0.73, 0.50, 0.62), "C": (1.10, 1.40, 1.25)}
_KINDS = {"A": "pop", "B": "sparse ceremonial", "C": "mixed dance"}
_AUDIO = (".wav", ".flac", ".ogg", ".mp3")


@dataclass(frozen=True)
class PaperSong:
    """A stand-in for one of the paper's songs.

    Attributes
    ----------
    key : str
        ``"A"``, ``"B"`` or ``"C"``.
    name : str
        The file (or synthetic song) it comes from.
    samples : ndarray
        Mono or multi-channel audio, cut to the stand-in's length.
    sr : int
        Sample rate (Hz).
    beats : ndarray
        Reference beat times (s) inside the cut.
    note : str
        How it was chosen and how it differs from the paper's recording.
    """

    key: str
    name: str
    samples: np.ndarray = field(repr=False)
    sr: int
    beats: np.ndarray = field(repr=False)
    note: str

    @property
    def duration(self) -> float:
        """Length in seconds."""
        return len(self.samples) / float(self.sr)


def onset_density(samples: np.ndarray, sr: int) -> float:
    """Onsets per second: peaks of the onset envelope above its median plus 2 MADs.

    Parameters
    ----------
    samples : ndarray
        Audio.
    sr : int
        Sample rate (Hz).

    Returns
    -------
    float
        Onsets per second (peaks at least 50 ms apart).

    Examples
    --------
    >>> sr = 22050
    >>> y = np.zeros(sr * 4, dtype=np.float32)
    >>> for k in range(8):
    ...     y[int(k * 0.5 * sr):int(k * 0.5 * sr) + 300] = 0.5
    >>> 1.0 <= onset_density(y, sr) <= 3.0
    True
    """
    from scipy.signal import find_peaks

    env, fps = onset_envelope(samples, sr)
    if len(env) == 0:
        return 0.0
    med = float(np.median(env))
    mad = float(np.median(np.abs(env - med))) or float(env.std()) or 1e-12
    peaks, _ = find_peaks(env, height=med + 2.0 * mad, distance=max(1, int(0.05 * fps)))
    return len(peaks) / (len(env) / fps)


def _cut(samples: np.ndarray, sr: int, beats: np.ndarray, seconds: float):
    n = min(len(samples), int(round(seconds * sr)))
    return samples[:n], beats[beats < n / sr]


def choose_songs(music_dir: str | os.PathLike[str] | None) -> list[PaperSong]:
    """The stand-ins for the paper's songs A, B and C, by the rule fixed in the README.

    A (pop, the paper's 31.3 s) is the tutorial pop song of ``annotated/``; B (sparse
    ceremonial music, 11.7 s) is the annotated recording with the lowest
    :func:`onset_density`, cut to 11.716 s; C (mixed dance, 5.6 s) is the first 5.561 s
    of the GTZAN disco excerpt. Without ``music_dir`` (or when it lacks these files) the
    three songs are synthesised (:func:`synthetic_songs`).

    Parameters
    ----------
    music_dir : path or None
        ``../shared/data/music``.

    Returns
    -------
    list of PaperSong
    """
    root = Path(music_dir) if music_dir is not None else None
    ann = root / "annotated" if root is not None else None
    if ann is None or not ann.is_dir():
        return synthetic_songs()
    pop = sorted(ann.glob("tutorial_easy_pop*"))
    pop = [p for p in pop if p.suffix in _AUDIO]
    disco = [p for p in sorted(ann.glob("gtzan_disco*")) if p.suffix in _AUDIO]
    if not pop or not disco:
        return synthetic_songs()
    songs = []
    y, sr = load_audio(pop[0])
    ref = read_beats_file(pop[0].with_suffix(".beats"))
    songs.append(PaperSong("A", pop[0].name, y, sr, ref,
                           f"the tutorial pop song, {len(y) / sr:.1f} s (the paper's A is "
                           f"{PAPER_LENGTHS['A']:.1f} s: shorter)"))
    dens = []
    for f in sorted(ann.iterdir()):
        if f.suffix in _AUDIO and f.with_suffix(".beats").exists():
            yf, srf = load_audio(f)
            dens.append((onset_density(yf, srf), f.name, f, yf, srf))
    d, name, f, yb, srb = min(dens, key=lambda r: (r[0], r[1]))
    yb, rb = _cut(yb, srb, read_beats_file(f.with_suffix(".beats")), PAPER_LENGTHS["B"])
    songs.append(PaperSong("B", name, yb, srb, rb,
                           f"lowest onset density of {len(dens)} annotated recordings "
                           f"({d:.2f} onsets/s), cut to {PAPER_LENGTHS['B']} s"))
    yc, src = load_audio(disco[0])
    yc, rc = _cut(yc, src, read_beats_file(disco[0].with_suffix(".beats")), PAPER_LENGTHS["C"])
    songs.append(PaperSong("C", disco[0].name, yc, src, rc,
                           f"the first {PAPER_LENGTHS['C']} s of the GTZAN disco excerpt"))
    return songs


def _drum_song(bpm: float, seconds: float, pattern: str, sr: int = 22050,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A drum loop synthesised in code: ``pattern`` per eighth note (k kick, s snare,
    h hat, . rest); the beats are the quarter notes."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds * sr))
    y = np.zeros(n)
    t = np.arange(int(0.2 * sr)) / sr
    sounds = {
        "k": np.sin(2 * np.pi * (50 + 60 * np.exp(-t / 0.02)) * t) * np.exp(-t / 0.08),
        "s": rng.standard_normal(len(t)) * np.exp(-t / 0.05) * 0.5,
        "h": rng.standard_normal(len(t)) * np.exp(-t / 0.01) * 0.2,
    }
    eighth = 30.0 / bpm
    k = 0
    while k * eighth < seconds:
        ch = pattern[k % len(pattern)]
        if ch in sounds:
            i = int(round(k * eighth * sr))
            s = sounds[ch][: n - i]
            y[i:i + len(s)] += s
        k += 1
    beats = np.arange(0.0, seconds, 2 * eighth)
    y = 0.8 * y / max(np.abs(y).max(), 1e-9)
    return y.astype(np.float32), beats


def synthetic_songs() -> list[PaperSong]:
    """Three songs synthesised in code, of the paper's lengths, when no shared music exists.

    A: a pop drum loop at 112 bpm, 31.266 s; B: a sparse drum at 64 bpm (a kick per beat,
    nothing else), 11.716 s; C: a busy dance loop at 126 bpm, 5.561 s.

    Returns
    -------
    list of PaperSong

    Examples
    --------
    >>> [round(s.duration, 3) for s in synthetic_songs()]
    [31.266, 11.716, 5.561]
    """
    specs = {"A": (112.0, "khshkhsh"), "B": (64.0, "k.k.k.k."), "C": (126.0, "khskkhsh")}
    out = []
    for key, (bpm, pat) in specs.items():
        y, b = _drum_song(bpm, PAPER_LENGTHS[key], pat, seed=ord(key))
        out.append(PaperSong(key, f"synthetic {_KINDS[key]} ({bpm:g} bpm)", y, 22050, b,
                             "synthesised in code: ../shared/data/music was not found"))
    return out


# --------------------------------------------------------------------------- tables

#: Beat trackers of Table 2: name -> detect_beats keyword arguments.
TRACKERS: dict[str, dict[str, Any]] = {
    "paper, causal (as published)": {"method": "paper", "zero_phase": False},
    "paper, zero-phase": {"method": "paper", "zero_phase": True},
    "dancegraph default": {"method": "default"},
}


def _detect(song: PaperSong, kwargs: dict[str, Any]) -> np.ndarray:
    return np.asarray(detect_beats(song.samples, song.sr, **kwargs).times, dtype=float)


def table2(songs: Sequence[PaperSong]) -> list[dict[str, Any]]:
    """Beat-detection error rates (the paper's Table 2) of each tracker on each song.

    One-to-one matching within ±70 ms, no trimming (the songs are short: mir_eval's 5 s
    trim would leave song C almost no beats).

    Returns
    -------
    list of dict
        ``song``, ``tracker``, ``redundant_rate``, ``missing_rate``, ``n_reference``,
        ``n_estimated``, and the paper's ``paper_redundant``, ``paper_missing``.
    """
    rows = []
    for s in songs:
        for name, kw in TRACKERS.items():
            r = paper_rates(s.beats, _detect(s, kw), trim=False)
            pr, pm = PAPER_TABLE2[s.key]
            rows.append({"song": s.key, "tracker": name,
                         "redundant_rate": r["redundant_rate"], "missing_rate": r["missing_rate"],
                         "n_reference": r["n_reference"], "n_estimated": r["n_estimated"],
                         "paper_redundant": pr, "paper_missing": pm})
    return rows


def table3(songs: Sequence[PaperSong]) -> list[dict[str, Any]]:
    """Mean and variance of the beat intervals (the paper's Table 3).

    For the reference beats and the paper tracker's (causal) beats of each song, in
    seconds and in frames at 30 and 120 fps (variance in frames², seconds²).

    Returns
    -------
    list of dict
    """
    rows = []
    for s in songs:
        for beats_name, beats in (("reference", s.beats),
                                  ("paper tracker", _detect(s, TRACKERS[
                                      "paper, causal (as published)"]))):
            ibi = np.diff(np.asarray(beats, dtype=float))
            mean = float(ibi.mean()) if len(ibi) else math.nan
            var = float(ibi.var()) if len(ibi) else math.nan
            pm, pv = PAPER_TABLE3[s.key]
            rows.append({"song": s.key, "beats": beats_name, "n_intervals": int(len(ibi)),
                         "mean_s": mean, "var_s2": var,
                         "mean_frames_30": mean * 30, "var_frames2_30": var * 900,
                         "mean_frames_120": mean * 120, "var_frames2_120": var * 14400,
                         "paper_mean": pm, "paper_var": pv})
    return rows


def sigma_stats(reports: Sequence[dict]) -> dict[str, Any]:
    """Rescaling ratios of the transition and the other segments of some dances.

    Parameters
    ----------
    reports : sequence of dict
        ``report.json`` contents (their ``segments`` with ``transition`` and ``sigma``;
        the lead-in and tail, ``set < 0``, are left out).

    Returns
    -------
    dict
        ``transition``, ``other`` (mean σ), ``average`` (the paper's count-weighted
        average, which equals the mean over all segments), the counts, and the σ values.
    """
    tr, ot = [], []
    for rep in reports:
        for seg in rep["segments"]:
            if seg.get("set", 0) < 0:      # lead-in and tail hold or ease: not rescaled
                continue
            sig = seg.get("sigma")
            if sig is None or not math.isfinite(float(sig)):
                continue
            (tr if seg.get("transition") else ot).append(float(sig))
    n_t, n_o = len(tr), len(ot)
    m_t = float(np.mean(tr)) if n_t else math.nan
    m_o = float(np.mean(ot)) if n_o else math.nan
    avg = (sum(tr) + sum(ot)) / (n_t + n_o) if n_t + n_o else math.nan
    return {"transition": m_t, "other": m_o, "average": avg, "n_transition": n_t,
            "n_other": n_o, "sigmas_transition": tr, "sigmas_other": ot}


def _presets() -> dict[str, tuple[dict[str, Any], dict[str, Any]]]:
    """Table 4's presets: name -> (detect_beats keywords, choreograph keywords)."""
    out: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {}
    for name in ("paper", "default"):
        conf = preset_named(name)
        out[name] = ({"method": conf.tracker, **conf.tracker_params},
                     {"params": conf.search, "lock_feet": conf.foot_lock})
    return out


def _tolerance(search_kw: dict[str, Any]) -> float:
    """τ of a preset's search: the eq5 threshold, NaN for the default's log distortion."""
    p = search_kw.get("params") or SearchParams()
    return float(p.tolerance) if p.distortion == "eq5" else math.nan


def table4(songs: Sequence[PaperSong], graph: Any, *, sequences: int = 30,
           progress: Callable[[float, str], None] | None = None
           ) -> tuple[list[dict[str, Any]], dict[tuple[str, str], dict[str, Any]]]:
    """Rescaling ratios (the paper's Table 4) over ``sequences`` dances per song and preset.

    Each preset detects the song's beats with its own tracker, then dances with seeds
    ``0 … sequences-1``.

    Returns
    -------
    rows : list of dict
    stats : dict
        ``(song, preset) -> sigma_stats(...)`` with the σ values, for the histograms.
    """
    rows, stats = [], {}
    presets = _presets()
    total = len(songs) * len(presets) * sequences
    done = 0
    for s in songs:
        for pname, (track_kw, search_kw) in presets.items():
            beats = detect_beats(s.samples, s.sr, **track_kw)
            env = onset_envelope(s.samples, s.sr)
            reports = []
            for seed in range(sequences):
                d = choreograph(beats, graph, rng=np.random.default_rng(seed),
                                duration=s.duration, music=s.name, envelope=env,
                                baseline=False, **search_kw)
                reports.append(d.report)
                done += 1
                if progress is not None:
                    progress(done / total, f"table 4: song {s.key}, {pname}, seed {seed}")
            st = sigma_stats(reports)
            stats[(s.key, pname)] = st
            pt, po, pa = PAPER_TABLE4[s.key]
            sp = search_kw.get("params") or SearchParams()
            rows.append({"song": s.key, "preset": pname, "sequences": sequences,
                         "tau": _tolerance(search_kw), "sigma_window":
                         f"{sp.sigma_min:g}-{sp.sigma_max:g}",
                         "transition": st["transition"], "other": st["other"],
                         "average": st["average"], "n_transition": st["n_transition"],
                         "n_other": st["n_other"], "paper_transition": pt, "paper_other": po,
                         "paper_average": pa})
    return rows, stats


# --------------------------------------------------------------------------- writing

def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "—" if math.isnan(v) else f"{v:.3f}"
    return str(v)


def format_markdown(title: str, rows: Sequence[dict[str, Any]], notes: Sequence[str]) -> str:
    """A Markdown table of ``rows`` (one column per key) under ``title``, notes below."""
    keys = list(rows[0]) if rows else []
    out = [f"# {title}", "", "| " + " | ".join(keys) + " |",
           "|" + "---|" * len(keys)]
    out += ["| " + " | ".join(_fmt(r[k]) for k in keys) + " |" for r in rows]
    out += [""] + [f"- {n}" for n in notes]
    return "\n".join(out) + "\n"


def format_csv(rows: Sequence[dict[str, Any]]) -> str:
    """The CSV text of ``rows`` (header from the first row's keys)."""
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()


def _histograms(stats: dict[tuple[str, str], dict[str, Any]], out: Path, force: bool
                ) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for (song, preset), st in stats.items():
        fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
        bins = np.linspace(0.4, 2.2, 37)
        ax.hist([st["sigmas_transition"], st["sigmas_other"]], bins=bins, stacked=True,
                label=["transition segments", "other segments"], color=["#d62728", "#1f77b4"])
        ax.axvline(1.0, color="k", lw=0.8)
        ax.set_xlabel("rescaling ratio σ (played / natural length)")
        ax.set_ylabel("segments")
        ax.set_title(f"song {song}, {preset} preset")
        ax.legend(fontsize=8)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        p = out / f"sigma_{song}_{preset}.png"
        atomic_write_bytes(p, buf.getvalue(), force=force)
        paths.append(p)
    return paths


TABLE_FILES = tuple(f"table{k}.{ext}" for k in (2, 3, 4) for ext in ("md", "csv"))
"""The table files :func:`reproduce_paper` writes into its output folder."""


def check_tables(out_dir: str | os.PathLike[str], *, force: bool = False) -> None:
    """Refuse before any work when a table file of ``out_dir`` exists (unless ``force``).

    Raises
    ------
    OutputExistsError
        A file of :data:`TABLE_FILES` exists in ``out_dir`` and ``force`` is false.
    InputError
        One of them is a folder, or ``out_dir`` cannot be written.
    """
    for n in TABLE_FILES:
        check_writable(Path(out_dir) / n, force)


def reproduce_paper(out_dir: str | os.PathLike[str], graph: Any, *,
                    music_dir: str | os.PathLike[str] | None = None, sequences: int = 30,
                    force: bool = False,
                    progress: Callable[[float, str], None] | None = None) -> dict[str, Any]:
    """Re-run the paper's section 6 and write its Tables 2-4 beside the paper's figures.

    Parameters
    ----------
    out_dir : path
        Output folder: ``table2.md/.csv``, ``table3.md/.csv``, ``table4.md/.csv``,
        ``sigma_<song>_<preset>.png``.
    graph : MotionGraph
        The motion graph the dances are made from.
    music_dir : path, optional
        ``../shared/data/music`` (default: synthesised songs).
    sequences : int
        Dances per song and preset for Table 4 (seeds 0 … N-1).
    force : bool
        Overwrite existing outputs.
    progress : callable(fraction, message), optional

    Returns
    -------
    dict
        ``songs`` (the stand-ins), ``table2``, ``table3``, ``table4`` (rows), ``files``.
    """
    if sequences < 1:
        raise InputError(f"--sequences must be at least 1, got {sequences}")
    out = Path(out_dir)
    check_tables(out, force=force)
    songs = choose_songs(music_dir)
    synthetic = any(s.name.startswith("synthetic") for s in songs)
    src_note = [f"song {s.key} ({_KINDS[s.key]}): {s.name}, {s.duration:.2f} s — {s.note}"
                for s in songs]
    if synthetic:
        src_note.insert(0, "SYNTHETIC SONGS: ../shared/data/music was not found, so the three "
                        "songs were synthesised in code; these figures say nothing about real "
                        "music")
    t2 = table2(songs)
    t3 = table3(songs)
    t4, stats = table4(songs, graph, sequences=sequences, progress=progress)
    tables = {
        2: ("Table 2 — beat-detection error rates", t2, src_note + [
            "one-to-one matching within ±70 ms against the reference beats, no 5 s trim",
            "paper_* columns: the paper's Table 2 for its own recordings"]),
        3: ("Table 3 — beat intervals", t3, src_note + [
            "mean and variance of the intervals between consecutive beats, in seconds and "
            "in frames at 30 and 120 fps",
            "the paper's own Table 3 (paper_mean, paper_var, in 'frames') cannot be "
            "reconciled with its song lengths: A's mean interval of 1684 frames is 14 s at "
            "120 fps (56 s at 30 fps), so its 31.3 s song would hold about two beats, and "
            "as audio samples (38 ms at 44.1 kHz) it is far shorter than any beat; we "
            "report seconds and frames at 30 and 120 fps instead"]),
        4: ("Table 4 — rescaling ratios", t4, src_note + [
            f"{sequences} dances per song and preset (seeds 0…{sequences - 1}); each preset "
            "detects the beats with its own tracker",
            "average = (σ̄_transition·n_transition + σ̄_other·n_other) / (n_transition + "
            "n_other), the paper's formula",
            "paper preset: the paper's tracker (causal filter), one beat per set, equation 5 "
            "with threshold |σ*·Σs − L| <= τ·L (tau column; σ* in the sigma_window), linear "
            "warp, no foot locking; default preset: ours (tau —: its distortion is "
            "(log σ / 0.1)² inside the window, no threshold)"]),
    }
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for k, (title, rows, notes) in tables.items():
        files.append(atomic_write_text(out / f"table{k}.md", format_markdown(title, rows, notes),
                                       force=force))
        files.append(atomic_write_text(out / f"table{k}.csv", format_csv(rows), force=force))
    files += _histograms(stats, out, force)
    return {"songs": songs, "table2": t2, "table3": t3, "table4": t4, "files": files}
