"""The paper's beat tracker (audio/paper.py): the correction step and the causal filter."""

from __future__ import annotations

import numpy as np
import pytest

from dancegraph.audio.paper import paper_beats, paper_volume

SR = 22050


def kicks_and_bass(bpm: float = 120.0, seconds: float = 20.0, sr: int = SR):
    """Quarter-note kicks with sixteenth-note bass between them; the kick times."""
    n = int(seconds * sr)
    y = np.zeros(n)
    period = 60.0 / bpm
    t = np.arange(int(0.12 * sr)) / sr
    kick = np.sin(2 * np.pi * 55 * t) * np.exp(-t / 0.03)
    tb = np.arange(int(0.1 * sr)) / sr
    bass = 0.35 * np.sin(2 * np.pi * 90 * tb) * np.exp(-tb / 0.04)
    kicks = []
    k = 0
    while k * period / 4 < seconds - 0.2:
        i = int(k * period / 4 * sr)
        seg = kick if k % 4 == 0 else bass
        y[i:i + len(seg)] += seg[: n - i]
        if k % 4 == 0:
            kicks.append(i / sr)
        k += 1
    return (0.8 * y / np.abs(y).max()).astype(np.float32), np.array(kicks)


@pytest.mark.parametrize("zero_phase", [True, False])
def test_a_run_of_close_maxima_gives_one_beat_per_period(zero_phase):
    """Sixteenth-note bass under 120 bpm kicks: one beat per kick, not one in all.

    Before the cluster was bounded by the period, the correction step merged every
    maximum closer than 0.4 periods to the previous one, so the whole run became a few
    beats (12 beats at 40 bpm on this signal).
    """
    y, kicks = kicks_and_bass()
    times = paper_beats(y, SR, zero_phase=zero_phase)[0]
    assert len(kicks) - 2 <= len(times) <= len(kicks)
    assert np.median(np.diff(times)) == pytest.approx(0.5, rel=0.05)
    # the beats sit on kicks (the causal filter's group delay stays well inside 70 ms)
    near = np.abs(times[:, None] - kicks[None, :]).min(axis=1)
    assert np.mean(near < 0.07) >= 0.95


def test_causal_filter_delays_the_volume_and_zero_phase_does_not():
    y, kicks = kicks_and_bass(seconds=8.0)
    t, v_zero = paper_volume(y, SR, zero_phase=True)
    _, v_causal = paper_volume(y, SR, zero_phase=False)
    assert v_zero.shape == v_causal.shape and not np.allclose(v_zero, v_causal)
    # the causal curve rises later: its first frame above the half-way level comes later
    # or at the same frame, never earlier, for each kick
    def rise(v):
        lvl = v.min() + 0.5 * (v.max() - v.min())
        return t[np.argmax(v > lvl)]
    assert rise(v_causal) >= rise(v_zero)


def test_paper_tracker_regression_guard_on_the_kick_signal():
    """F-measure against the kick times (a fixed input), as a guard on the fix."""
    mir_eval = pytest.importorskip("mir_eval")
    y, kicks = kicks_and_bass()
    for zp in (True, False):
        times = paper_beats(y, SR, zero_phase=zp)[0]
        f = mir_eval.beat.f_measure(kicks, times, f_measure_threshold=0.07)
        assert f >= 0.92, (zp, f)   # 0.95-0.97 after the fix, 0.46 before
