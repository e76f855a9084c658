"""TimeMap: monotone piecewise-linear original <-> edited time, and its use by edit_tempo."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dancegraph.audio.timemap import TimeMap
from dancegraph.audio.tsm import edit_tempo
from dancegraph.errors import InputError


def test_constant_map_both_ways():
    m = TimeMap.constant(1.25, 10.0)
    assert m.duration_original == 10.0
    assert m.duration_edited == pytest.approx(8.0)
    assert m.to_edited(5.0) == pytest.approx(4.0)
    assert m.to_original(4.0) == pytest.approx(5.0)
    assert isinstance(m.to_edited(1.0), float)
    assert m.rate_at(3.0) == pytest.approx(1.25)


def test_vectorised_keeps_shape():
    m = TimeMap.constant(0.5, 4.0)
    t = np.array([[0.0, 1.0], [2.0, 4.0]])
    out = m.to_edited(t)
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, t * 2.0)
    np.testing.assert_allclose(m.to_original(out), t)


def test_from_segments_breakpoints_and_rates():
    m = TimeMap.from_segments(10.0, [(2.0, 4.0, 2.0), (6.0, 8.0, 0.5)])
    np.testing.assert_allclose(m.original, [0, 2, 4, 6, 8, 10])
    np.testing.assert_allclose(m.edited, [0, 2, 3, 5, 9, 11])
    np.testing.assert_allclose(m.rate_at(np.array([1.0, 3.0, 5.0, 7.0, 9.0])),
                               [1, 2, 1, 0.5, 1])
    # touching segments and segments at the song's ends
    m2 = TimeMap.from_segments(6.0, [(0.0, 2.0, 2.0), (2.0, 6.0, 0.5)])
    np.testing.assert_allclose(m2.original, [0, 2, 6])
    np.testing.assert_allclose(m2.edited, [0, 1, 9])


@pytest.mark.parametrize("segs", [
    [(2.0, 4.0, 2.0), (3.0, 5.0, 0.5)],      # overlap
    [(2.0, 2.0, 2.0)],                        # empty
    [(2.0, 3.0, 0.0)],                        # rate 0
])
def test_from_segments_rejects(segs):
    with pytest.raises(InputError, match="segment"):
        TimeMap.from_segments(10.0, segs)


def test_from_segments_merges_nanosecond_gaps():
    m = TimeMap.from_segments(10.0, [(1.0, 2.0, 2.0), (2.0 + 1e-15, 3.0, 0.5)])
    np.testing.assert_allclose(m.original, [0, 1, 2, 3, 10])


def test_extrapolates_past_the_ends():
    m = TimeMap.constant(2.0, 10.0)
    assert m.to_edited(12.0) == pytest.approx(6.0)
    assert m.to_edited(-1.0) == pytest.approx(-0.5)


@pytest.mark.parametrize("orig,edit", [
    ([0.0], [0.0]),
    ([0.0, 1.0], [0.0, 1.0, 2.0]),
    ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0]),
    ([0.0, 2.0, 1.0], [0.0, 1.0, 2.0]),
    ([0.0, 1.0], [1.0, 0.5]),
    ([0.0, np.nan], [0.0, 1.0]),
])
def test_rejects_bad_breakpoints(orig, edit):
    with pytest.raises(InputError):
        TimeMap(np.array(orig), np.array(edit))


segments_strategy = st.lists(
    st.tuples(st.floats(0.0, 0.9), st.floats(0.02, 0.1), st.floats(0.25, 4.0)),
    min_size=0, max_size=5)


@settings(max_examples=60, deadline=None)
@given(segments_strategy, st.lists(st.floats(-1.0, 12.0), min_size=1, max_size=20))
def test_round_trip_and_monotone(raw, times):
    # Build non-overlapping segments inside a 10 s song from fractions.
    segs, cursor = [], 0.0
    for frac, length, rate in raw:
        start = cursor + frac
        end = start + length * 10
        if end > 10.0:
            break
        segs.append((start, end, rate))
        cursor = end
    m = TimeMap.from_segments(10.0, segs)
    t = np.sort(np.array(times))
    e = m.to_edited(t)
    assert np.all(np.diff(e) >= -1e-12)
    np.testing.assert_allclose(m.to_original(e), t, atol=1e-9)
    expected = 10.0 - sum(b - a for a, b, _ in segs) + sum((b - a) / r for a, b, r in segs)
    assert m.duration_edited == pytest.approx(expected)


def _clicks_on_tone(sr: int, seconds: float, every: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(int(seconds * sr)) / sr
    y = 0.2 * np.sin(2 * np.pi * 220 * t) + 0.1 * np.sin(2 * np.pi * 331 * t)
    clicks = np.arange(0.3, seconds - 0.3, every)
    for c in clicks:
        i = int(round(c * sr))
        y[i:i + 3] += (0.9, -0.9, 0.5)
    return y.astype(np.float32), clicks


def _click_positions(y: np.ndarray, sr: int) -> np.ndarray:
    from scipy.signal import find_peaks

    jump = np.abs(np.diff(y, prepend=y[:1]))
    peaks, _ = find_peaks(jump, height=0.5, distance=int(0.05 * sr))
    return peaks / sr


@pytest.mark.parametrize("edits", [
    ["1-3:1.25", "4-6.5:0.8"],
    ["0-10:0.5"],
    ["1-4:0.5", "5-9:1.6"],
])
def test_click_lands_where_the_map_says(edits):
    """A click at original time t is heard at to_edited(t) in the edited audio."""
    sr = 22050
    y, clicks = _clicks_on_tone(sr, 10.0, 0.37)
    out, tmap = edit_tempo(y, sr, edits)
    assert out.size == round(tmap.duration_edited * sr)
    found = _click_positions(out, sr)
    expected = np.asarray(tmap.to_edited(clicks))
    err = np.array([np.min(np.abs(found - e)) for e in expected])
    # WSOLA's tolerance (11.6 ms) + 3 ms: when slowing down, a click is repeated in
    # overlapping frames (copies a few ms apart), which blurs where it "is".
    tol = 512 / 44100 + 0.003
    faster = np.asarray(tmap.rate_at(clicks)) > 1.0
    # Slowed-down and untouched parts keep every click, each within the tolerance.
    assert np.all(err[~faster] < tol)
    # Speeding up drops material; a click that falls in a skipped stretch can be
    # lost (a known WSOLA limit), but most survive and all survivors are in place.
    if faster.any():
        kept = err[faster] < tol
        assert kept.mean() >= 0.7
        assert np.all(err[faster][kept] < tol)
    assert np.median(err) < 0.005


def test_click_at_extreme_slow_down_is_kept_near_its_time():
    """At rate 0.25 each click is repeated in ~4 overlapping frames over ~3 frame
    lengths; the loudest copy still lies within 25 ms of the mapped time."""
    sr = 22050
    y, clicks = _clicks_on_tone(sr, 6.0, 0.37)
    out, tmap = edit_tempo(y, sr, ["1-4:0.25"])
    found = _click_positions(out, sr)
    err = np.array([np.min(np.abs(found - e)) for e in np.asarray(tmap.to_edited(clicks))])
    assert np.all(err < 0.025)
