"""Time warping and assembly of a path of graph segments: a searched path becomes motion.

* :func:`realise`: a :class:`~dancegraph.synth.beam.SearchedPath` played on its beats,
  the whole stage (boundary times, anchors, warp) returning a :class:`Realisation`.
* :func:`snap_boundaries`: a set's segment boundaries, inner ones moved onto beats.
* :func:`assemble_source`, :func:`time_warp`, :func:`beat_anchors`,
  :func:`kinematic_beat_frames`: the steps.

:func:`assemble_source` places every played segment in the world with the graph's
edge transforms, composed along the path (so each segment's first frame continues
the previous segment's last frame, and blended transitions are played as the
graph built them), and joins the frames into one source motion at the graph's fps.

:func:`time_warp` then plays that source at the output fps with a monotone,
piecewise-linear time map that sends segment boundary k to time ``bounds[k]``
(seconds): each segment is resampled (slerp of rotations, linear root and translation
tracks) to fill exactly its slot, so segment boundaries land on the beats. Before ``bounds[0]``
and after ``bounds[-1]`` the pose is held. :func:`beat_anchors` adds anchors that pin
the motion's own kinematic beats (speed minima, after Kim et al. 2003) onto the music's
beats, and ``smooth=True`` interpolates the map with a monotone cubic (PCHIP) (:func:`realise`
makes every segment boundary one of its knots, so the smoothing stays inside segments).

References
----------
.. [1] T. Kim, S. I. Park, S. Y. Shin, "Rhythmic-motion synthesis based on motion-beat
   analysis", ACM Trans. Graphics (SIGGRAPH) 22(3), 2003.
.. [2] F. N. Fritsch, R. E. Carlson, "Monotone piecewise cubic interpolation",
   SIAM J. Numer. Anal. 17(2), 1980.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from ..graph.walk import compose, place
from ..metrics.motion import motion_beats
from ..motion import quat
from ..motion.kinematics import forward_kinematics, root_yaw, sample
from ..motion.skeleton import Motion
from .beam import SearchedPath
from .params import SearchParams
from .plan import BeatSet
from .tables import GraphTables, graph_tables

__all__ = ["PlayedSegment", "Realisation", "realise", "snap_boundaries", "assemble_source",
           "time_warp", "played_times", "beat_anchors", "kinematic_beat_frames",
           "segment_motion", "uniform_bounds", "with_knots", "set_bounds", "join_bounds",
           "map_anchors", "warp_frames"]


_BLENDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def segment_motion(graph, i: int) -> Motion:
    """``graph.segment_motion(i)``, with blended transitions memoised per graph."""
    seg = graph.segments[i]
    if not seg.transition:
        return graph.segment_motion(i)
    try:
        memo = _BLENDS.setdefault(graph, {})
    except TypeError:          # a graph object that cannot be weakly referenced
        return graph.segment_motion(i)
    m = memo.get(i)
    if m is None:
        m = memo[i] = graph.segment_motion(i)
    return m


def assemble_source(graph, path: list[int]) -> tuple[Motion, np.ndarray]:
    """The played segments joined in world coordinates, unwarped, at ``graph.fps``.

    Segments are placed by :func:`dancegraph.graph.walk.place` (the graph's edge
    transforms composed along the path), then the whole dance is moved so that it
    starts at the floor origin facing +Z.

    Returns
    -------
    motion : Motion
        All frames of all segments, placed.
    offsets : ndarray of float, shape (len(path) + 1,)
        Frame index where each segment starts in ``motion`` (last: total frames).

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> graph = example_graph()
    >>> path = [0, int(graph.edges.dst[graph.successors(0)[0]])]
    >>> src, offsets = assemble_source(graph, path)
    >>> offsets[-1] == src.n_frames == sum(graph.segments[i].n_frames for i in path)
    True
    """
    if not path:
        raise ValueError("empty path")
    motions = [segment_motion(graph, int(i)) for i in path]
    first = motions[0]
    yaw0 = float(root_yaw(first[0:1])[0])
    theta0 = -yaw0
    c, s = math.cos(theta0), math.sin(theta0)
    x, z = first.root_positions[0, 0], first.root_positions[0, 2]
    start = (theta0, -(c * x + s * z), -(-s * x + c * z))
    transforms = [compose(start, w) for w in place(graph, path)]
    n = np.array([m.n_frames for m in motions])
    # One batched transform of all frames: each frame gets its segment's (θ, x0, z0).
    tr = np.repeat(np.asarray(transforms, dtype=np.float64), n, axis=0)
    q = quat.yaw_quat(tr[:, 0])
    rp = quat.qrot(q, np.concatenate([m.root_positions for m in motions]))
    rp[:, 0] += tr[:, 1]
    rp[:, 2] += tr[:, 2]
    rot = np.concatenate([m.rotations for m in motions])
    rot[:, 0] = quat.qmul(q, rot[:, 0])
    offsets = np.concatenate([[0], np.cumsum(n)]).astype(np.float64)
    # translation tracks are local offsets (parent frame): the floor transform leaves them
    tr = (np.concatenate([m.translations for m in motions])  # type: ignore[misc]
          if first.translation_joints else None)
    return first.with_arrays(rp, rot, fps=float(graph.fps), name="dance",
                             translations=tr), offsets


def _smooth_map(xb: np.ndarray, yf: np.ndarray) -> PchipInterpolator:
    return PchipInterpolator(xb, yf)


def played_times(frames: np.ndarray, anchor_frames: np.ndarray, anchor_times: np.ndarray, *,
                 smooth: bool = False) -> np.ndarray:
    """Output times (s) at which the time map of :func:`time_warp` plays source ``frames``.

    The inverse of the map that :func:`time_warp` samples: piecewise linear through
    the anchors, or with ``smooth`` the monotone cubic (PCHIP) through them, whose
    inverse is solved per frame. Frames outside the anchors take the first or last
    anchor's time.

    Parameters
    ----------
    frames : ndarray
        Source frames (fractional).
    anchor_frames, anchor_times : ndarray
        The map's anchors (increasing).
    smooth : bool
        As for :func:`time_warp`.

    Returns
    -------
    ndarray of float

    Examples
    --------
    >>> f, t = np.array([0.0, 10.0, 40.0]), np.array([0.0, 0.5, 1.0])
    >>> played_times(np.array([5.0, 10.0]), f, t).round(6).tolist()
    [0.25, 0.5]
    >>> played_times(np.array([10.0]), f, t, smooth=True).round(6).tolist()
    [0.5]
    """
    xb = np.asarray(anchor_times, dtype=np.float64)
    yf = np.asarray(anchor_frames, dtype=np.float64)
    frames = np.asarray(frames, dtype=np.float64)
    lin = np.interp(frames, yf, xb)
    if not smooth or len(xb) <= 2:
        return lin
    pp = _smooth_map(xb, yf)
    out = lin.copy()
    for i, y in enumerate(frames):
        k = int(np.searchsorted(yf, y))
        if k < len(yf) and abs(yf[k] - y) < 1e-9:
            out[i] = xb[k]          # an anchor: the map passes through it exactly
            continue
        if k == 0 or k >= len(yf):
            continue
        roots = pp.solve(y, extrapolate=False)
        roots = roots[(roots >= xb[k - 1] - 1e-9) & (roots <= xb[k] + 1e-9)]
        if len(roots):
            out[i] = float(roots[0])
    return out


def warp_frames(t: np.ndarray, anchor_times: np.ndarray, anchor_frames: np.ndarray, *,
                smooth: bool = False) -> np.ndarray:
    """Source frames the time map plays at output times ``t`` (the inverse of
    :func:`played_times`): piecewise linear through the anchors, or with ``smooth`` the
    monotone cubic (PCHIP) through them (more than two anchors); held outside them.

    Examples
    --------
    >>> warp_frames(np.array([0.25, 2.0]), np.array([0.0, 0.5, 1.0]), np.array([0, 10, 40]))
    array([ 5., 40.])
    """
    t = np.asarray(t, dtype=np.float64)
    xb = np.asarray(anchor_times, dtype=np.float64)
    yf = np.asarray(anchor_frames, dtype=np.float64)
    frames = np.interp(t, xb, yf)
    if smooth and len(xb) > 2:
        inside = (t >= xb[0]) & (t <= xb[-1])
        frames[inside] = _smooth_map(xb, yf)(t[inside])
    return frames


def time_warp(source: Motion, offsets: np.ndarray, bounds: np.ndarray, n_frames: int,
              fps: float, *, smooth: bool = False) -> Motion:
    """Play ``source`` so that source frame ``offsets[k]`` is shown at ``bounds[k]`` s.

    Parameters
    ----------
    source : Motion
        From :func:`assemble_source`.
    offsets : ndarray, shape (n + 1,)
        Anchor frames in ``source`` (segment starts, or :func:`beat_anchors`).
    bounds : ndarray, shape (n + 1,)
        Output times of the anchors, strictly increasing (seconds).
    n_frames : int
        Output length; frame i is at time ``i / fps``.
    fps : float
        Output frame rate.
    smooth : bool
        Interpolate the time map with a monotone cubic (PCHIP) instead of straight
        lines: it still passes through every anchor, but the playback rate changes
        smoothly, so a rate change at a boundary does not shift the motion's own
        speed minimum off the boundary.

    Returns
    -------
    Motion
        ``n_frames`` frames at ``fps``.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> graph = example_graph()
    >>> src, offsets = assemble_source(graph, [0, int(graph.edges.dst[graph.successors(0)[0]])])
    >>> out = time_warp(src, offsets, np.array([0.0, 0.5, 1.0]), 45, 30.0)
    >>> out.n_frames, out.fps
    (45, 30.0)
    """
    t = np.arange(int(n_frames)) / float(fps)
    out = sample(source, warp_frames(t, bounds, offsets, smooth=smooth))
    return out.with_arrays(fps=float(fps))


def kinematic_beat_frames(source: Motion, *, smooth: float = 5.0 / 60.0) -> np.ndarray:
    """Frames of ``source`` at its kinematic beats (see ``metrics.motion.motion_beats``).

    Parameters
    ----------
    source : Motion
    smooth : float
        Seconds, the Gaussian smoothing of the mean joint speed.

    Returns
    -------
    ndarray of float
        Source frames (fractional) of the speed minima, increasing.
    """
    keep = ~source.skeleton.end_sites
    return motion_beats(forward_kinematics(source)[:, keep], source.fps, smooth=smooth) * source.fps


def beat_anchors(source: Motion, offsets: np.ndarray, bounds: np.ndarray, fixed: np.ndarray,
                 beats: np.ndarray, *, sigma_min: float, sigma_max: float,
                 tolerance: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    """The time map's anchors: fixed boundaries plus kinematic beats moved onto beats.

    Between two fixed boundaries (the beat sets' ends, where segments start and end
    exactly on beats), each kinematic beat of the source that the current map
    (``offsets`` → ``bounds``) places within ``tolerance`` beat intervals of a music
    beat inside that span is pinned to that beat, when the playback rate on both
    sides stays within ``[sigma_min, sigma_max]``; the inner segment boundaries then
    follow the piecewise-linear map. This is what makes the motion's own accents,
    not just the segment cuts, fall on the beats.

    Parameters
    ----------
    source : Motion
    offsets, bounds : ndarray
        Segment start frames in ``source`` and their output times (s).
    fixed : ndarray of int
        Indices into ``offsets`` that must keep their time (set boundaries).
    beats : ndarray
        Music beat times (s).

    Returns
    -------
    frames, times : ndarray
        Increasing anchor frames of ``source`` and their output times.
    """
    fps = source.fps
    kb = kinematic_beat_frames(source)
    offsets = np.asarray(offsets, dtype=np.float64)
    bounds = np.asarray(bounds, dtype=np.float64)
    fixed = np.unique(np.asarray(fixed, dtype=np.int64))
    beats = np.asarray(beats, dtype=np.float64)
    frames_out = [offsets[fixed[0]]]
    times_out = [bounds[fixed[0]]]
    for a, b in zip(fixed[:-1], fixed[1:], strict=True):
        fa, fb, ta, tb = offsets[a], offsets[b], bounds[a], bounds[b]
        inner = beats[(beats > ta + 0.5 / fps) & (beats < tb - 0.5 / fps)]
        ks = kb[(kb > fa + 1) & (kb < fb - 1)]
        if len(inner) and len(ks):
            span = beats[(beats >= ta - 1e-9) & (beats <= tb + 1e-9)]
            ibi = float(np.median(np.diff(span))) if len(span) > 1 else tb - ta
            tau = np.interp(ks, offsets, bounds)
            claimed: set[int] = set()
            pf, pt = fa, ta
            for f, t in zip(ks, tau, strict=True):
                j = int(np.argmin(np.abs(inner - t)))
                if j in claimed or abs(inner[j] - t) > tolerance * ibi:
                    continue
                bt = inner[j]
                r1 = (bt - pt) * fps / (f - pf)
                r2 = (tb - bt) * fps / (fb - f)
                if sigma_min <= r1 <= sigma_max and sigma_min <= r2 <= sigma_max:
                    frames_out.append(f)
                    times_out.append(bt)
                    claimed.add(j)
                    pf, pt = f, bt
        frames_out.append(fb)
        times_out.append(tb)
    return np.asarray(frames_out), np.asarray(times_out)


# --------------------------------------------------------------------------- realisation


@dataclass(frozen=True)
class PlayedSegment:
    """One segment as the dance plays it.

    Attributes
    ----------
    segment : int
        Index into ``graph.segments``.
    set : int
        The beat set it fills (-1: the calm start or the settle).
    beat_start, beat_end : int
        The set's beat indices.
    t_start, t_end : float
        When it plays (s), on the time map the motion is sampled with.
    """

    segment: int
    set: int
    beat_start: int
    beat_end: int
    t_start: float
    t_end: float


@dataclass(frozen=True)
class Realisation:
    """A searched path played on its beats.

    Attributes
    ----------
    path : list of int
        Segment indices played, in order (lead-in and settle included).
    segments : list of PlayedSegment
        The same, with their sets and times.
    bounds : list of float
        Segment boundary times (s): ``len(path) + 1`` of them, on the played time map.
    motion : Motion
        The warped motion at the output fps (before foot locking).
    anchor_frames, anchor_times : ndarray
        The time map's anchors (source frames, output seconds).
    smooth : bool
        Whether the map is the PCHIP one through the anchors (else linear).
    """

    path: list[int]
    segments: list[PlayedSegment]
    bounds: list[float]
    motion: Motion
    anchor_frames: np.ndarray | None = None
    anchor_times: np.ndarray | None = None
    smooth: bool = False


def snap_boundaries(tab: GraphTables, chain: tuple, times: np.ndarray, s: BeatSet,
                    smin: float, smax: float) -> np.ndarray:
    """Boundary times of a set's segments: σ-uniform, inner ones moved onto inner beats.

    An inner boundary moves to the nearest inner beat within a third of the beat
    interval when the two segments it separates stay within ``[smin, smax]``.

    Parameters
    ----------
    tab : GraphTables
    chain : tuple of (int, int)
        The set's segments.
    times : ndarray
        All beat times (s).
    s : BeatSet
    smin, smax : float
        The σ window.

    Returns
    -------
    ndarray, shape (len(chain) + 1,)
    """
    nat = np.array([tab.frames[d] for d, _ in chain], dtype=np.float64)
    cum = np.concatenate([[0.0], np.cumsum(nat)])
    bounds = s.t0 + s.length * cum / cum[-1]
    inner = times[s.start + 1:s.stop]
    if len(chain) < 2 or len(inner) == 0:
        return bounds
    ibi = s.length / (s.stop - s.start)
    taken: set[int] = set()
    for m in range(1, len(chain)):
        j = int(np.argmin(np.abs(inner - bounds[m])))
        if j in taken or abs(inner[j] - bounds[m]) > ibi / 3:
            continue
        cand = inner[j]
        if not bounds[m - 1] < cand < bounds[m + 1]:
            continue
        s_left = (cand - bounds[m - 1]) * tab.fps / nat[m - 1]
        s_right = (bounds[m + 1] - cand) * tab.fps / nat[m]
        if smin <= s_left <= smax and smin <= s_right <= smax:
            bounds[m] = cand
            taken.add(j)
    return bounds


def uniform_bounds(tab: GraphTables, chain: tuple, t0: float, length: float) -> np.ndarray:
    """Boundary times spreading ``chain`` over ``length`` s from ``t0`` at one σ."""
    nat = np.cumsum([0] + [tab.frames[d] for d, _ in chain]).astype(float)
    return t0 + length * nat / nat[-1]


def with_knots(frames: np.ndarray, times: np.ndarray, knots: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """The anchors ``(frames, times)`` plus ``knots`` (source frames) at their times on the
    straight lines through the anchors; an anchor within 1e-6 frame or 1e-9 s of a knot
    gives way to it, so the map stays strictly increasing."""
    kt = np.interp(knots, frames, times)
    pts = sorted([(float(f), float(t), 1) for f, t in zip(knots, kt, strict=True)]
                 + [(float(f), float(t), 0) for f, t in zip(frames, times, strict=True)],
                 key=lambda r: (r[0], -r[2]))
    out: list[tuple[float, float, int]] = []
    for f, t, is_knot in pts:
        if out and (f - out[-1][0] <= 1e-6 or t - out[-1][1] <= 1e-9):
            if is_knot and not out[-1][2]:
                out[-1] = (f, t, 1)          # the knot replaces a nearby anchor
            continue
        out.append((f, t, is_knot))
    arr = np.asarray(out, dtype=np.float64)
    return arr[:, 0], arr[:, 1]


def set_bounds(tab: GraphTables, chain: tuple, times: np.ndarray, s: BeatSet,
               params: SearchParams) -> tuple[np.ndarray, np.ndarray | None]:
    """Boundary times of the chain filling set ``s``, and which are fixed on a beat.

    With ``params.snap`` the inner boundaries are snapped onto inner beats
    (:func:`snap_boundaries`) and the flags say which landed on one (those are fixed in
    the time map); else the chain fills the set at one σ and the flags are None.
    """
    if params.snap:
        b = snap_boundaries(tab, chain, times, s, params.sigma_min, params.sigma_max)
        inner = times[s.start + 1:s.stop]
        return b, np.array([len(inner) > 0 and bool(np.any(np.abs(inner - v) < 1e-12))
                            for v in b])
    return uniform_bounds(tab, chain, s.t0, s.length), None


def join_bounds(spans: list[tuple[np.ndarray, np.ndarray | None]],
                first_time: float | None = None) -> tuple[list[float], list[int]]:
    """Consecutive spans' boundary times as one list, with the indices fixed in the map.

    Each span is ``(bounds, on_beat)`` of one set (or the calm start, or the settle):
    its ends are fixed, and so are its inner boundaries flagged ``on_beat``. The first
    boundary is ``first_time`` when given (a run continuing an earlier one).
    """
    bounds: list[float] = []
    fixed = [0]
    for b, on_beat in spans:
        if not bounds:
            bounds.append(float(b[0]) if first_time is None else float(first_time))
        for k in range(1, len(b)):
            bounds.append(float(b[k]))
            if on_beat is not None and k < len(b) - 1 and on_beat[k]:
                fixed.append(len(bounds) - 1)
        fixed.append(len(bounds) - 1)
    return bounds, fixed


def map_anchors(source: Motion, offsets: np.ndarray, bounds: list[float], fixed: list[int],
                times: np.ndarray, params: SearchParams) -> tuple[np.ndarray, np.ndarray, bool]:
    """The time map's anchors of an assembled source, and whether the map is smooth.

    With ``params.anchor_beats`` the motion's kinematic beats are pinned onto the music's
    (:func:`beat_anchors`), else the segment boundaries are the anchors. With
    ``params.smooth_warp`` every segment boundary is also a knot (:func:`with_knots`), at
    its time on the straight lines through the anchors: the PCHIP then only smooths the
    rate inside segments, so each segment keeps the σ it was chosen with.

    Returns
    -------
    frames, times : ndarray
        Anchor source frames and output times (s), increasing.
    smooth : bool
        Whether the map through them is the PCHIP one.
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    if params.anchor_beats:
        a_frames, a_times = beat_anchors(source, offsets, np.asarray(bounds), np.asarray(fixed),
                                         times, sigma_min=params.anchor_sigma_min,
                                         sigma_max=params.anchor_sigma_max,
                                         tolerance=params.anchor_tolerance)
    else:
        a_frames, a_times = offsets, np.asarray(bounds)
    smooth = bool(params.smooth_warp) and len(a_times) > 2
    if smooth:
        a_frames, a_times = with_knots(a_frames, a_times, offsets)
    return a_frames, a_times, smooth


def realise(graph, found: SearchedPath, sets: list[BeatSet], times: np.ndarray, tail: float,
            n_frames: int, fps: float, params: SearchParams) -> Realisation:
    """Play a searched path on its beats: boundary times, anchors and the warped motion.

    Every set's segments fill the set at one σ (inner boundaries snapped onto inner
    beats and pinned there when ``params.snap``); the calm start fills the lead-in and
    the settle the tail. The boundary times returned are those of the time map the
    motion is sampled with (:func:`played_times`), the smooth one included. The
    segments are assembled (:func:`assemble_source`); with
    ``params.anchor_beats`` the motion's kinematic beats are pinned onto the beats
    (:func:`beat_anchors`); then :func:`time_warp` plays it at ``fps``.

    Parameters
    ----------
    graph : MotionGraph
    found : SearchedPath
    sets : list of BeatSet
        The sets ``found.chains`` fill.
    times : ndarray
        Beat times (s).
    tail : float
        Seconds after the last beat.
    n_frames : int
        Output length.
    fps : float
        Output frame rate.
    params : SearchParams

    Returns
    -------
    Realisation

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> from dancegraph.synth.search import search_path
    >>> graph, times = example_graph(), 0.5 + 0.5 * np.arange(5)
    >>> sets = [BeatSet(0, 2, 0.5, 1.5), BeatSet(2, 4, 1.5, 2.5)]
    >>> found = search_path(graph, sets, rng=np.random.default_rng(0), beat_times=times)
    >>> real = realise(graph, found[0], sets, times, 0.0, 90, 30.0, SearchParams())
    >>> real.motion.n_frames, [round(real.bounds[i], 6) for i in (0, -1)]
    (90, [0.5, 2.5])
    """
    tab = graph_tables(graph)
    played: list[int] = []
    rows: list[list] = []              # [segment, set, beat_start, beat_end]
    spans: list[tuple[np.ndarray, np.ndarray | None]] = []

    def add(chain: tuple, b: np.ndarray, on_beat: np.ndarray | None, set_index: int,
            beat_a: int, beat_b: int) -> None:
        played.extend(d for d, _e in chain)
        rows.extend([d, set_index, beat_a, beat_b] for d, _e in chain)
        spans.append((b, on_beat))

    if found.lead:
        add(found.lead, uniform_bounds(tab, found.lead, 0.0, float(times[0])), None, -1, 0, 0)
    for i, (s, chain) in enumerate(zip(sets, found.chains, strict=True)):
        add(chain, *set_bounds(tab, chain, times, s, params), i, s.start, s.stop)
    if found.settle:
        last = len(times) - 1
        add(found.settle, uniform_bounds(tab, found.settle, float(times[-1]), tail), None,
            -1, last, last)
    bounds, fixed = join_bounds(spans)
    source, offsets = assemble_source(graph, played)
    a_frames, a_times, smooth = map_anchors(source, offsets, bounds, fixed, times, params)
    motion = time_warp(source, a_frames, a_times, n_frames, fps, smooth=smooth)
    # The report's times: where the map the motion was sampled with plays each boundary.
    bounds = [float(v) for v in played_times(offsets, a_frames, a_times, smooth=smooth)]
    for k, r in enumerate(rows):
        r.extend((bounds[k], bounds[k + 1]))
    return Realisation(path=played, segments=[PlayedSegment(*r) for r in rows], bounds=bounds,
                       motion=motion, anchor_frames=np.asarray(a_frames, dtype=np.float64),
                       anchor_times=np.asarray(a_times, dtype=np.float64), smooth=smooth)
