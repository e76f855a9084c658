"""The end-to-end jobs: a song and a library in, a dance out.

The command line (``dancegraph dance``, ``dancegraph demo``) and the web app both
call these functions, so neither holds orchestration of its own::

    song ──► beats (detected, --beats FILE, or a --bpm grid) ──► (tempo edits)
    library ──► motion graph (cached) ──────────────────────────────┤
                                              choreograph (search, warp, foot locking)
                                                                     ▼
                                      OUTDIR/dance.bvh, OUTDIR/report.json (, dance.mp4)

Every output is written atomically and none is overwritten without ``force``.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._util import atomic_write_text, cache_dir, check_writable
from .errors import InputError, ToolMissingError

__all__ = [
    "run_dance",
    "run_demo",
    "demo_song",
    "demo_song_beats",
    "load_graph",
    "song_beats",
    "DEMO_SECTIONS",
]

Progress = Callable[[float, str], None] | None

#: The demo song's sections: (bars, beats per minute); 4/4 with a 0.5 s lead-in.
DEMO_SECTIONS: tuple[tuple[int, float], ...] = ((6, 100.0), (8, 128.0))
_DEMO_LEAD = 0.5
_DEMO_TAIL = 0.6


# --------------------------------------------------------------------------- demo song


def demo_song_beats() -> tuple[np.ndarray, np.ndarray]:
    """Exact beat and downbeat times (s) of :func:`demo_song`.

    Examples
    --------
    >>> beats, downbeats = demo_song_beats()
    >>> len(beats), len(downbeats)
    (56, 14)
    """
    times = []
    t = _DEMO_LEAD
    for bars, bpm in DEMO_SECTIONS:
        for _ in range(bars * 4):
            times.append(t)
            t += 60.0 / bpm
    beats = np.array(times)
    return beats, beats[::4].copy()


def _demo_duration() -> float:
    return _DEMO_LEAD + sum(bars * 4 * 60.0 / bpm for bars, bpm in DEMO_SECTIONS) + _DEMO_TAIL


def demo_song(sr: int = 22050) -> tuple[np.ndarray, int]:
    """A short song synthesised in code: drums, bass and chords, with a tempo change.

    Six bars at 100 bpm, then eight bars at 128 bpm (4/4, about 30 s, first beat at
    0.5 s): a kick on every beat (stronger on 1 and 3, plus a pickup before each bar
    in the fast part), snare on 2 and 4, closed hi-hats on the off-beats, a bass
    line on the chord roots, and pad chords (C, G, Am, F, one per bar).
    Deterministic: the noise comes from a fixed seed.

    Parameters
    ----------
    sr : int
        Sample rate in Hz.

    Returns
    -------
    samples : ndarray of float32
        Mono audio, peak 0.8.
    sr : int

    Examples
    --------
    >>> y, sr = demo_song()
    >>> round(len(y) / sr, 1)
    30.5
    """
    if int(sr) < 4000:
        raise InputError(f"demo song: sample rate {sr} is too low (need >= 4000 Hz)")
    sr = int(sr)
    n = int(round(_demo_duration() * sr))
    y = np.zeros(n)
    rng = np.random.default_rng(12345)
    beats, downbeats = demo_song_beats()
    ibis = np.diff(np.concatenate([beats, [beats[-1] + 60.0 / DEMO_SECTIONS[-1][1]]]))
    chords = [(48, 52, 55), (43, 47, 50), (45, 48, 52), (41, 45, 48)]   # C G Am F (MIDI)

    def hz(note: float) -> float:
        return 440.0 * 2.0 ** ((note - 69) / 12.0)

    def add(at: float, sig: np.ndarray) -> None:
        i = int(round(at * sr))
        if i >= n:
            return
        m = min(len(sig), n - i)
        y[i:i + m] += sig[:m]

    def kick(gain: float) -> np.ndarray:
        t = np.arange(int(0.35 * sr)) / sr
        f = 50 + 90 * np.exp(-t / 0.04)
        return gain * np.sin(2 * np.pi * np.cumsum(f) / sr) * np.exp(-t / 0.12)

    def snare(gain: float) -> np.ndarray:
        t = np.arange(int(0.22 * sr)) / sr
        noise = rng.standard_normal(len(t))
        noise = np.diff(noise, prepend=0.0)               # brighter
        tone = np.sin(2 * np.pi * 185 * t)
        return gain * (0.6 * noise + 0.5 * tone) * np.exp(-t / 0.06)

    def hat(gain: float) -> np.ndarray:
        t = np.arange(int(0.06 * sr)) / sr
        noise = np.diff(rng.standard_normal(len(t) + 1), n=1)
        return gain * noise * np.exp(-t / 0.015)

    def bass(note: int, length: float, gain: float) -> np.ndarray:
        t = np.arange(int(length * sr)) / sr
        f = hz(note)
        wave = sum(np.sin(2 * np.pi * f * k * t) / k for k in (1, 2, 3))
        env = np.minimum(1.0, t / 0.01) * np.exp(-t / 0.35)
        return gain * wave * env

    def pad(notes: tuple[int, ...], length: float, gain: float) -> np.ndarray:
        t = np.arange(int(length * sr)) / sr
        wave = sum(np.sin(2 * np.pi * hz(m + 12) * t) + 0.3 * np.sin(2 * np.pi * hz(m + 24) * t)
                   for m in notes)
        env = np.minimum(1.0, t / 0.25) * np.minimum(1.0, (length - t) / 0.2).clip(0, 1)
        return gain * wave * env

    fast_from = DEMO_SECTIONS[0][0] * 4
    for i, (t, ibi) in enumerate(zip(beats, ibis, strict=True)):
        pos = i % 4
        fast = i >= fast_from
        bar = i // 4
        chord = chords[bar % 4]
        add(t, kick(0.9 if pos in (0, 2) else 0.7))
        if pos in (1, 3):
            add(t, snare(0.45))
        if fast and pos == 3:
            add(t + ibi / 2, kick(0.4))
        add(t + ibi / 2, hat(0.1))
        if fast:
            add(t, bass(chord[0] - 12, ibi / 2, 0.35))
            add(t + ibi / 2, bass(chord[0] - 12 + (7 if pos % 2 else 0), ibi / 2, 0.3))
        else:
            add(t, bass(chord[0] - 12, ibi, 0.4))
        if pos == 0:
            add(t, pad(chord, 4 * ibi, 0.05))
    peak = float(np.max(np.abs(y))) or 1.0
    return (0.8 * y / peak).astype(np.float32), sr


# --------------------------------------------------------------------------- inputs


def _beats_obj(times: np.ndarray, downbeats: np.ndarray, strength: np.ndarray, method: str):
    from .audio.beats import Beats

    times = np.asarray(times, dtype=np.float64)
    ibi = np.diff(times)
    if len(ibi):
        curve = 60.0 / np.concatenate([ibi, ibi[-1:]])
        bpm = float(60.0 / np.median(ibi))
    else:
        curve, bpm = np.zeros(len(times)), 0.0
    return Beats(times=times, bpm=bpm, tempo_curve=curve,
                 downbeats=np.asarray(downbeats, dtype=np.float64), strength=strength,
                 method=method)


def _strength_at(times: np.ndarray, envelope: tuple[np.ndarray, float]) -> np.ndarray:
    """Onset strength at each time (the envelope's maximum within ±50 ms), scaled to [0, 1]."""
    env, efps = envelope
    env = np.asarray(env, dtype=np.float64)
    if not len(times) or not len(env):
        return np.zeros(len(times))
    w = max(1, int(round(0.05 * efps)))
    idx = np.clip(np.round(np.asarray(times) * efps).astype(int), 0, len(env) - 1)
    vals = np.array([env[max(0, i - w):i + w + 1].max() for i in idx])
    top = vals.max()
    return vals / top if top > 0 else vals


def song_beats(samples: np.ndarray, sr: int, *, beats_file: str | os.PathLike | None = None,
               bpm: float | None = None, audio_name: str = "the song",
               envelope: tuple[np.ndarray, float] | None = None):
    """The beats of a song: from ``beats_file``, a steady ``bpm`` grid, or detection.

    * ``beats_file``: one time per line (:func:`~dancegraph.audio.beats.read_beats_file`);
      a sibling file with the suffix ``.downbeats`` (``song.beats`` → ``song.downbeats``)
      supplies downbeats when present.
    * ``bpm``: a steady grid from the first strong onset (the first onset-envelope
      peak reaching half the song's maximum) to the end of the song, downbeats every
      four beats.
    * otherwise :func:`~dancegraph.audio.beats.detect_beats`.

    Strength at each beat is the onset envelope's maximum within ±50 ms, scaled to
    [0, 1], when the beats do not come from the tracker.

    Raises
    ------
    InputError
        No beats (the message suggests ``--bpm``), or a bad ``bpm``.
    """
    from .audio.beats import detect_beats, onset_envelope, read_beats_file

    duration = len(samples) / float(sr)
    if envelope is None:
        envelope = onset_envelope(samples, sr)
    if beats_file is not None:
        times = read_beats_file(beats_file)
        path = Path(beats_file)
        sib = path.with_suffix(".downbeats")
        down = read_beats_file(sib) if (sib != path and sib.is_file()) else np.zeros(0)
        return _beats_obj(times, down, _strength_at(times, envelope), "file")
    if bpm is not None:
        if not (np.isfinite(bpm) and 20.0 <= float(bpm) <= 400.0):
            raise InputError(f"--bpm must be between 20 and 400, got {bpm}")
        env, efps = envelope
        env = np.asarray(env, dtype=np.float64)
        if not len(env) or env.max() <= 0:
            raise InputError(f"{audio_name}: no onsets to start a --bpm grid from (silent?)")
        peaks = np.flatnonzero((env[1:-1] >= env[:-2]) & (env[1:-1] >= env[2:])) + 1
        strong = peaks[env[peaks] >= 0.5 * env.max()] if len(peaks) else np.zeros(0, int)
        t0 = float(strong[0] / efps) if len(strong) else float(np.argmax(env) / efps)
        period = 60.0 / float(bpm)
        times = t0 + period * np.arange(int(np.floor((duration - t0) / period)) + 1)
        times = times[times <= duration]
        return _beats_obj(times, times[::4], _strength_at(times, envelope), "grid")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        beats = detect_beats(samples, sr)
    if len(beats.times) < 2:
        raise InputError(
            f"{audio_name}: no beats detected (silent, too short, or no steady pulse); "
            "give the tempo with --bpm B (or beat times with --beats FILE)")
    return beats


def _library_key(folder: Path) -> str:
    """A key of a library folder's contents, the graph build defaults and the version."""
    from . import __version__
    from .data import sha256_file
    from .graph.build import DEFAULT_PARAMS, FORMAT_VERSION

    h = hashlib.sha256()
    h.update(json.dumps({"format": FORMAT_VERSION, "params": DEFAULT_PARAMS,
                         "version": __version__}, sort_keys=True, default=str).encode())
    for f in sorted(p for p in folder.iterdir() if p.is_file()):
        h.update(f.name.encode() + b"\0" + sha256_file(f).encode() + b"\n")
    return h.hexdigest()[:24]


def load_graph(library: str | os.PathLike | None = None, *, fps: float = 30.0,
               progress: bool = False, fetch_missing: bool = False,
               notify: Callable[[str], None] | None = None):
    """The motion graph of a library folder (cached) or a saved graph file.

    ``library`` is a graph file written by ``dancegraph graph build``, a library
    folder, or None (then :func:`dancegraph.data.find_library` chooses the folder; with
    ``fetch_missing`` the CMU library is downloaded into the cache when none is set up,
    see :func:`dancegraph.data.find_or_fetch_library`, and ``notify`` hears of it).
    A folder's graph is cached under the sha256 of its files, so a second run reads
    the graph without parsing the clips again.

    Examples
    --------
    >>> graph = load_graph("../shared/data/mocap/cmu")   # doctest: +SKIP
    """
    from .data import find_library, find_or_fetch_library
    from .graph.build import MotionGraph, build_graph

    if library is not None and Path(library).is_file():
        return MotionGraph.load(library)
    if fetch_missing:
        folder = find_or_fetch_library(library, show_progress=progress, notify=notify)
    else:
        folder = find_library(library)
    key = _library_key(folder)
    cached = cache_dir("dance-graphs") / f"{key}-{fps:g}.graph"
    if cached.is_file():
        try:
            return MotionGraph.load(cached)
        except InputError:
            cached.unlink(missing_ok=True)
    from .motion.embedded import load as load_library

    lib = load_library(folder, progress=progress)   # the embedded library, or a folder
    # This cache (keyed on the folder's files) replaces build_graph's own, which would
    # keep a second copy of the same graph.
    graph = build_graph(lib, fps=fps, cache=False, progress=progress)
    graph.save(cached, force=True)
    return graph


def library_report(graph: Any) -> dict[str, Any]:
    """Which library a graph was built from, for ``report.json``: ``name`` (one line, see
    :func:`dancegraph.data.describe_library`), ``folder``, ``embedded`` and ``clips``."""
    from .data import EMBEDDED_FILE, describe_library

    ident = getattr(graph, "library", None) or {}
    folder = str(ident.get("folder", ""))
    embedded = any(EMBEDDED_FILE in str(entry) for entry in ident.get("skeleton_files", []))
    if embedded:
        from .data import embedded_library_path

        name = describe_library(embedded_library_path())
    else:
        name = describe_library(folder) if folder else "motions given in code"
    return {"name": name, "folder": folder, "embedded": embedded,
            "clips": len(getattr(graph, "clip_names", []))}


# --------------------------------------------------------------------------- jobs


def run_dance(audio_path: str | os.PathLike, out_dir: str | os.PathLike, *,
              library: str | os.PathLike | None = None, graph: Any = None, seed: int = 0,
              beats_file: str | os.PathLike | None = None, bpm: float | None = None,
              edits: Sequence[str] = (), video: bool = False, force: bool = False,
              on_progress: Progress = None, fps: float = 30.0, **params: Any) -> dict[str, Any]:
    """Choreograph a dance to a song and write it.

    Parameters
    ----------
    audio_path : path
        The song (any format :func:`~dancegraph.audio.io.load_audio` reads).
    out_dir : path
        Output folder (created); gets ``dance.bvh`` and ``report.json``, with
        ``edits`` also ``<song>-edited.wav`` (the stretched song the dance follows),
        with ``video`` also ``dance.mp4``.
    library : path, optional
        Library folder or graph file (default: :func:`dancegraph.data.find_library`).
    graph : MotionGraph, optional
        An already loaded graph (overrides ``library``).
    seed : int
        Seed of the ``numpy.random.Generator``: the same inputs and seed give a
        byte-identical ``dance.bvh``.
    beats_file : path, optional
        Beat times instead of detection.
    bpm : float, optional
        A steady grid at this tempo instead of detection.
    edits : sequence of str
        Tempo edits ``START-END:RATE`` or ``START-END@BPM`` (seconds of the original).
        The song is stretched first; the beats (found on the original) go through the
        time map.
    video : bool
        Also render ``dance.mp4`` (needs ffmpeg).
    force : bool
        Overwrite existing outputs.
    on_progress : callable(fraction, message), optional
        Called as stages complete.
    fps : float
        Output frame rate (and the graph's, when building one).
    **params
        Search parameters for :func:`dancegraph.synth.search.choreograph`.

    Returns
    -------
    dict
        ``out_dir``, ``bvh``, ``report_json`` (paths), ``audio`` (the edited song, when
        edited), ``video`` (when rendered), and ``report`` (the report dict).

    Raises
    ------
    InputError, SearchError, LibraryError, OutputExistsError, ToolMissingError

    Examples
    --------
    >>> out = run_dance("song.wav", "out", seed=1)        # doctest: +SKIP
    >>> out["report"]["metrics"]["bas_fact"]              # doctest: +SKIP
    """
    from .audio.beats import onset_envelope
    from .audio.io import load_audio, save_audio
    from .motion.bvh import save_bvh
    from .synth.search import choreograph

    def step(f: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(float(f), msg)

    audio_path = Path(audio_path)
    out = Path(out_dir)
    bvh_path = out / "dance.bvh"
    report_path = out / "report.json"
    edited_path = out / f"{audio_path.stem}-edited.wav"
    video_path = out / "dance.mp4"
    targets = [bvh_path, report_path] + ([edited_path] if edits else []) + (
        [video_path] if video else [])
    for t in targets:
        check_writable(t, force)
    if video:
        from .render.video import find_ffmpeg

        find_ffmpeg()     # fail early, before the work
    step(0.02, "reading the song")
    samples, sr = load_audio(audio_path)
    name = audio_path.name
    envelope = onset_envelope(samples, sr)
    step(0.1, "finding the beats")
    beats = song_beats(samples, sr, beats_file=beats_file, bpm=bpm, audio_name=str(audio_path),
                       envelope=envelope)
    music_path = audio_path
    if edits:
        from .audio.tsm import edit_tempo

        step(0.2, "stretching the song")
        samples, tmap = edit_tempo(samples, sr, list(edits))
        times = np.atleast_1d(np.asarray(tmap.to_edited(beats.times), dtype=np.float64))
        down = np.atleast_1d(np.asarray(tmap.to_edited(beats.downbeats), dtype=np.float64)) \
            if len(beats.downbeats) else np.zeros(0)
        envelope = onset_envelope(samples, sr)
        beats = _beats_obj(times, down, np.asarray(beats.strength), beats.method)
        out.mkdir(parents=True, exist_ok=True)
        save_audio(edited_path, samples, sr, force=force)
        music_path = edited_path
        name = edited_path.name
    duration = len(samples) / float(sr)
    step(0.3, "loading the motion graph")
    if graph is None:
        graph = load_graph(library, fps=fps)
    step(0.5, "choreographing")
    dance = choreograph(beats, graph, rng=np.random.default_rng(int(seed)), duration=duration,
                        fps=fps, music=name, envelope=envelope, **params)
    step(0.8, "writing the dance")
    out.mkdir(parents=True, exist_ok=True)
    save_bvh(dance.motion, bvh_path, force=force)
    dance.report["library"] = library_report(graph)
    atomic_write_text(report_path, json.dumps(dance.report, indent=1, allow_nan=False) + "\n",
                      force=force)
    result: dict[str, Any] = {"out_dir": out, "bvh": bvh_path, "report_json": report_path,
                              "report": dance.report, "path": list(dance.path)}
    if edits:
        result["audio"] = edited_path
    if video:
        from .render.video import render

        step(0.85, "rendering the video")
        render(dance.motion, music_path, video_path, beats=np.asarray(dance.report["beats"]),
               fps=fps, force=force,
               on_progress=(lambda f, m="": step(0.85 + 0.15 * float(f), m)))
        result["video"] = video_path
    step(1.0, "done")
    return result


def run_demo(music: str | os.PathLike | None = None, *, library: str | os.PathLike | None = None,
             out_dir: str | os.PathLike = "dancegraph-demo", force: bool = False,
             video: bool | None = None, seed: int = 0, on_progress: Progress = None,
             notify: Callable[[str], None] | None = None, **params: Any) -> dict[str, Any]:
    """The README's main job: a dance to the demo song (or ``music``).

    Without ``music`` the synthesised :func:`demo_song` is written to
    ``OUT_DIR/demo-song.wav`` and danced to. The library comes from
    :func:`dancegraph.data.find_library`: ``library``, ``DANCEGRAPH_LIBRARY``,
    the fetched copy, or else the embedded library (no network needed; ``report.json``
    records which; ``notify`` is kept for callers and no longer called). ``video=None``
    renders ``dance.mp4`` when ffmpeg is available and skips it otherwise
    (``result["video_skipped"]`` says why). ``params`` are search parameters, as for
    :func:`run_dance`.

    Returns
    -------
    dict
        As :func:`run_dance`, plus ``music`` (the song danced to).

    Examples
    --------
    >>> out = run_demo(out_dir="demo")   # doctest: +SKIP
    """
    from .audio.io import save_audio

    out = Path(out_dir)
    skipped = None
    if video is None:
        try:
            from .render.video import find_ffmpeg

            find_ffmpeg()
            video = True
        except (ToolMissingError, ImportError) as exc:
            video, skipped = False, str(exc)
    for t in (out / "dance.bvh", out / "report.json"):
        check_writable(t, force)
    if on_progress is not None:
        on_progress(0.01, "loading the motion graph")
    graph = load_graph(library, progress=on_progress is not None)
    if music is None:
        song = out / "demo-song.wav"
        check_writable(song, force)
        y, sr = demo_song()
        out.mkdir(parents=True, exist_ok=True)
        save_audio(song, y, sr, force=force)
        music = song
    result = run_dance(music, out, graph=graph, seed=seed, video=bool(video), force=force,
                       on_progress=on_progress, **params)
    result["music"] = Path(music)
    if skipped:
        result["video_skipped"] = skipped
    return result
