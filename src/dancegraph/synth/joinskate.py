"""The foot skating of an edit's joins, against the library's own (issue 13's locality).

An edit keeps the root path of the kept segments byte for byte by absorbing the
placement offset inside the new segments (an eased floor correction,
:func:`~dancegraph.synth.anchors.apply_drift`). The price is paid where it is absorbed:
the new segments' root slides a little more than the clips did. The issue bounds it: the
join's foot skating must lie within the library's 95th percentile.

* :func:`absorbing_spans`: the runs of entries holding one floor correction (the joins).
* :func:`library_skate`: the library's per-frame skating, as its clips play natively.
* :func:`library_percentile`: the q-th percentile of the library's foot skating over
  windows of a given length.
* :func:`join_skating`: per join, its foot skating and the library's 95th percentile.

The measure is :func:`~dancegraph.metrics.motion.foot_skate`'s (its sums, per frame): the
mean horizontal speed (m/s) of the foot points (ankle and ball of each foot) over the
frames where they are in contact. The library's distribution: that mean over every
window of ``n`` frames (stepping one frame, never crossing a clip's end) of each graph
clip played at the graph's frame rate, contacts detected on the clip (``foot_contacts``,
its ±1 s floor window); windows without a contact frame are left out. ``n`` is the
join's own length, so a long join is compared with long windows (whose means vary less).
The join's: the same mean over the output frames of the edited dance (foot-locked, contacts as the
dance's report detects them on the unlocked motion) that the absorbing entries play.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from ..motion.contacts import find_legs, foot_contacts
from ..motion.kinematics import forward_kinematics
from .plandata import Choreography

__all__ = ["JOIN_PERCENTILE", "JOIN_RULE", "join_note", "LibrarySkate", "absorbing_spans",
           "library_skate", "library_percentile", "join_skating"]

#: The percentile of the library's skating a join must stay within (issue 13).
JOIN_PERCENTILE = 95.0

#: The window (s) of a join's worst stretch, ``peak_1s``.
PEAK_WINDOW = 1.0

#: report.json's ``locality.join_rule``: what ``locality.joins`` measures.
JOIN_RULE = ("each join absorbs the placement offset of the kept segments after an edit "
             "inside the new ones; its foot skating (mean horizontal speed, m/s, of the "
             "foot points in contact, over the output frames of the absorbing entries) "
             "should lie within the library's 95th percentile of the same measure over "
             "windows of the join's length, its clips played natively; and so should its "
             "worst 1 s window (peak_1s) against the library's 1 s windows")


def join_note(j: dict) -> str:
    """The report's note for a join whose skating exceeds the library's percentile."""
    what = []
    if j["skate"] > j["library_p95"]:
        what.append(f"its foot skating {j['skate']:.3f} m/s exceeds the library's 95th "
                    f"percentile {j['library_p95']:.3f} m/s over windows of its length "
                    f"(median {j['library_median']:.3f})")
    if j["peak_1s"] > j["library_p95_1s"]:
        what.append(f"its worst 1 s skates {j['peak_1s']:.3f} m/s, over the library's 95th "
                    f"percentile of 1 s windows {j['library_p95_1s']:.3f} m/s")
    return (f"the join at {j['t_start']:.2f}-{j['t_end']:.2f} s (entries {j['entries'][0]}-"
            f"{j['entries'][1]}) absorbs a placement offset of {j['offset_m']:.2f} m and "
            f"{j['offset_deg']:.0f} deg: " + "; ".join(what)
            + "; regenerate a longer range around it to spread the offset")


@dataclass(frozen=True)
class LibrarySkate:
    """Per clip of the graph, the per-frame sums :func:`foot_skate` averages.

    ``speed[c]`` holds per frame the summed horizontal speed (m/s) of the foot points in
    contact, ``count[c]`` how many foot points are in contact; cumulative sums (a leading
    zero) so that any window's mean is two look-ups.
    """

    speed: tuple[np.ndarray, ...]
    count: tuple[np.ndarray, ...]
    fps: float

    def windows(self, n: int) -> np.ndarray:
        """Foot skating of every window of ``n`` frames (with a contact), all clips."""
        out = []
        for s, c in zip(self.speed, self.count, strict=True):
            if len(s) - 1 < n:
                continue
            cnt = c[n:] - c[:-n]
            ok = cnt > 0
            out.append((s[n:] - s[:-n])[ok] / cnt[ok])
        return np.concatenate(out) if out else np.zeros(0)


_LIBRARY: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _per_frame(positions: np.ndarray, fps: float, legs, contacts: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: summed speed of the foot points in contact and their count (the
    terms of :func:`foot_skate`)."""
    total = np.zeros(len(positions))
    count = np.zeros(len(positions))
    for li, leg in enumerate(legs):
        for k, j in enumerate((leg.ankle, leg.toe)):
            if j < 0:
                continue
            mask = contacts[:, li, k]
            if len(positions) > 1:
                v = np.linalg.norm(np.gradient(positions[:, j, :][:, [0, 2]], axis=0),
                                   axis=-1) * fps
            else:
                v = np.zeros(len(positions))
            total += np.where(mask, v, 0.0)
            count += mask
    return total, count


def library_skate(graph) -> LibrarySkate:
    """The library's per-frame foot skating, its clips played natively (memoised per
    graph: one forward kinematics pass over the graph's frames, ~0.2 s of CPU for the
    shared CMU library's 19 945 frames at 30 fps)."""
    try:
        memo = _LIBRARY.get(graph)
    except TypeError:
        memo = None
    if memo is not None:
        return memo
    legs = find_legs(graph.skeleton)
    fps = float(graph.fps)
    speed, count = [], []
    offs = np.asarray(graph.clip_offsets, dtype=np.int64)
    for c in range(len(offs) - 1):
        m = graph.frames(np.arange(offs[c], offs[c + 1]))
        pos = forward_kinematics(m)
        s, n = _per_frame(pos, fps, legs, foot_contacts(pos, fps, legs))
        speed.append(np.concatenate([[0.0], np.cumsum(s)]))
        count.append(np.concatenate([[0.0], np.cumsum(n)]))
    out = LibrarySkate(tuple(speed), tuple(count), fps)
    try:
        _LIBRARY[graph] = out
    except TypeError:
        pass
    return out


def library_percentile(graph, seconds: float, q: float = JOIN_PERCENTILE) -> float:
    """The ``q``-th percentile of the library's foot skating (m/s) over windows of
    ``seconds`` (at least 2 frames; capped at the longest clip). NaN when no window
    has a contact."""
    w = _library_windows(graph, seconds)
    return float(np.percentile(w, q)) if len(w) else math.nan


def _library_windows(graph, seconds: float) -> np.ndarray:
    lib = library_skate(graph)
    longest = max(len(s) - 1 for s in lib.speed)
    return lib.windows(int(min(max(2, round(seconds * lib.fps)), longest)))


def absorbing_spans(plan: Choreography) -> list[tuple[int, int]]:
    """Entry ranges ``[lo, hi)`` that absorb one placement offset (consecutive entries
    with the same floor correction, :attr:`~dancegraph.synth.plandata.Entry.drift`)."""
    spans: list[tuple[int, int]] = []
    key = None
    for i, e in enumerate(plan.entries):
        k = None if e.drift is None else tuple(e.drift[:5])
        if k is not None and k == key and spans and spans[-1][1] == i:
            spans[-1] = (spans[-1][0], i + 1)
        elif k is not None:
            spans.append((i, i + 1))
        key = k
    return spans


def join_skating(plan: Choreography, graph, motion, contacts: np.ndarray | None,
                 positions: np.ndarray | None = None, *, q: float = JOIN_PERCENTILE
                 ) -> list[dict]:
    """Per absorbing span of ``plan``: its foot skating on the output and the library's.

    Parameters
    ----------
    plan : Choreography
        With times filled in (a realised plan).
    graph : MotionGraph
    motion : Motion
        The dance's output (foot-locked).
    contacts : ndarray of bool or None
        The dance's contacts (detected on the unlocked motion); None: detected on
        ``motion``.
    positions : ndarray, optional
        ``forward_kinematics(motion)``, if at hand (else only the spans' frames are
        computed).
    q : float
        The library's percentile.

    Returns
    -------
    list of dict
        ``entries`` ([first, last]), ``t_start``, ``t_end`` (s), ``offset_m`` (the
        absorbed shift), ``offset_deg`` (the absorbed turn), ``skate`` (m/s),
        ``library_p{q}`` (m/s, windows of the span's length), ``library_median``,
        ``peak_1s`` (the worst 1 s window inside the span), ``library_p{q}_1s``,
        ``within`` (both at most the library's percentile).
    """
    legs = find_legs(graph.skeleton)
    fps = float(motion.fps)
    out = []
    for lo, hi in absorbing_spans(plan):
        t0, t1 = float(plan.entries[lo].t_start), float(plan.entries[hi - 1].t_end)
        f0 = max(0, int(round(t0 * fps)))
        f1 = min(motion.n_frames, max(f0 + 2, int(round(t1 * fps))))
        # Two frames either side so that the speed at the span's ends is central.
        a, b = max(0, f0 - 2), min(motion.n_frames, f1 + 2)
        pos = positions[a:b] if positions is not None else forward_kinematics(motion[a:b])
        con = contacts[a:b] if contacts is not None else foot_contacts(pos, fps, legs)
        s, n = _per_frame(pos, fps, legs, con)
        inner = slice(f0 - a, f1 - a)
        skate = float(s[inner].sum() / n[inner].sum()) if n[inner].sum() else 0.0
        lib_w = _library_windows(graph, (f1 - f0) / fps)
        p = float(np.percentile(lib_w, q)) if len(lib_w) else math.nan
        # The worst 1 s inside the span (a local break is diluted by a long span's mean).
        w1 = int(round(PEAK_WINDOW * fps))
        cs, cn = np.cumsum(s[inner]), np.cumsum(n[inner])
        cs, cn = np.concatenate([[0.0], cs]), np.concatenate([[0.0], cn])
        if len(cs) - 1 >= w1:
            dn = cn[w1:] - cn[:-w1]
            peak = float(np.max(np.where(dn > 0, (cs[w1:] - cs[:-w1]) / np.maximum(dn, 1), 0)))
        else:
            peak = skate
        p1 = library_percentile(graph, PEAK_WINDOW, q)
        d = plan.entries[lo].drift
        out.append({
            "entries": [lo, hi - 1], "t_start": round(t0, 4), "t_end": round(t1, 4),
            "offset_m": round(math.hypot(d[1], d[2]), 4),
            "offset_deg": round(math.degrees(d[0]), 3),
            "skate": round(skate, 5),
            f"library_p{q:g}": round(p, 5),
            "library_median": round(float(np.median(lib_w)), 5) if len(lib_w) else math.nan,
            "peak_1s": round(peak, 5),
            f"library_p{q:g}_1s": round(p1, 5),
            "within": bool(skate <= p and peak <= p1),
        })
    return out

