"""Songs with known sections, synthesised in code (chords, timbre and drums per section)."""

from __future__ import annotations

import numpy as np

SR = 22050
NOTE = {"C": 0, "D": 2, "E": 4, "F": 5, "G": 7, "A": 9, "B": 11}


def chord_freqs(name):
    root = NOTE[name[0]]
    minor = name.endswith("m")
    iv = [0, 3 if minor else 4, 7]
    return [220.0 * 2 ** ((root + i - 9) / 12) for i in iv]


def tone(f, n, kind, sr=SR):
    t = np.arange(n) / sr
    if kind == "piano":
        y = sum(np.sin(2 * np.pi * f * k * t) / k**1.5 for k in range(1, 6)) * np.exp(-t / 0.6)
    elif kind == "saw":
        y = sum(np.sin(2 * np.pi * f * k * t) / k for k in range(1, 12)) * 0.5
    else:
        y = np.sin(2 * np.pi * f * t) * 0.8
    return y


def section(chords, kind, drums, bars, bpm=120.0, sr=SR, rng=None, gain=1.0, tempo=1.0):
    beat = 60.0 / (bpm * tempo)
    bar_n = int(round(4 * beat * sr))
    out = np.zeros(bars * bar_n)
    t = np.arange(int(0.2 * sr)) / sr
    kick = np.sin(2 * np.pi * (50 + 60 * np.exp(-t / 0.02)) * t) * np.exp(-t / 0.08)
    rng = rng or np.random.default_rng(0)
    snare = rng.standard_normal(len(t)) * np.exp(-t / 0.05) * 0.4
    hat = rng.standard_normal(len(t)) * np.exp(-t / 0.01) * 0.15
    for b in range(bars):
        ch = chords[b % len(chords)]
        seg = sum(tone(f, bar_n, kind) for f in chord_freqs(ch)) * 0.15
        out[b * bar_n : (b + 1) * bar_n] += seg
        for k in range(8):
            i = b * bar_n + int(round(k * beat / 2 * sr))
            c = drums[k]
            s = {"k": kick, "s": snare, "h": hat}.get(c)
            if s is not None:
                m = min(len(s), len(out) - i)
                out[i : i + m] += s[:m]
    return out * gain, bar_n


def song(plan, bpm=120.0):
    parts = {
        "A": (["C", "F", "G", "C"], "piano", "khshkhsh"),
        "B": (["Am", "Dm", "Em", "Am"], "saw", "hhkhhhsh"),
        "C": (["F", "G", "Em", "Am"], "sine", "k.s.k.s."),
        "D": (["D", "G", "A", "D"], "saw", "kkshkksh"),
    }
    ys, bounds, t = [], [], 0.0
    for lab, bars in plan:
        y, bar_n = section(*parts[lab], bars, bpm)
        bounds.append(t)
        ys.append(y)
        t += len(y) / SR
    y = np.concatenate(ys)
    y = 0.8 * y / np.abs(y).max()
    beat = 60 / bpm
    beats = np.arange(0, len(y) / SR - 1e-6, beat)
    return y.astype(np.float32), beats, np.array(bounds), [l for l, _ in plan]


class GridBeats:
    """Beats of a song on an exact grid, downbeats every ``meter`` beats."""

    def __init__(self, times, meter=4):
        self.times = np.asarray(times, float)
        self.downbeats = self.times[::meter]
        self.meter = meter
        self.bpm = 60 / np.median(np.diff(self.times))
