"""The demo song: a short song synthesised in code, with its exact beats.

* :func:`demo_song` — drums, bass and chords, 6 bars at 100 bpm then 8 at 128 bpm.
* :func:`demo_song_beats` — its exact beat and downbeat times.
* :data:`DEMO_SECTIONS` — its sections, ``(bars, bpm)``.

It needs no data file, so examples, tests and ``dancegraph demo`` can always run.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["demo_song", "demo_song_beats", "DEMO_SECTIONS"]

#: The demo song's sections: (bars, beats per minute); 4/4 with a 0.5 s lead-in.
DEMO_SECTIONS: tuple[tuple[int, float], ...] = ((6, 100.0), (8, 128.0))
_DEMO_LEAD = 0.5
_DEMO_TAIL = 0.6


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
