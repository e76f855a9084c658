"""Beat-matched choreography: the paper's section 5.4, made sound.

The song's beat intervals are grouped into **beat sets** of 1, 2 or 4 beats
(:func:`~dancegraph.synth.plan.plan_beat_sets` in :mod:`dancegraph.synth.plan`,
re-exported here with :class:`BeatSet` and :func:`set_intensity`); a dynamic
programme picks the sizes so that each set's length is close to ``set_seconds``
(default: 1.5 times the median length of the graph's regular segments), changes
size only between sections (a penalty per change), and starts sets of 4 on
downbeats when the beats carry any. So slow songs get sets of one beat and fast
songs sets of two or four, and σ stays near 1 for both.

For every set the search chains segments along the graph's edges
(:func:`search_path`). A set of length L filled by segments of natural lengths
sᵢ (seconds, every frame played, blends included) has the rescaling ratio
``σ = L / Σ sᵢ``, which must lie in ``[sigma_min, sigma_max]``, and the cost

    cost = w_sigma · (log σ / 0.1)²                       # the distortion, unscaled lengths
         + w_repeat · (segments used in the last ``repeat_window`` sets)
         + w_intensity · |z − big|                        # music vs motion intensity
         + w_transition · (blended transitions played)
         + w_beat · misalignment                          # kinematic beats vs music beats

where ``big`` is 1 when the chain holds a big action (at most one per set: a
chain adding a second is dropped) and ``z`` in [0, 1] is the set's music
intensity: the mean onset strength over the set (the onset envelope of
:func:`dancegraph.audio.beats.onset_envelope` when given, else ``Beats.strength``
at the set's beats), turned into its rank among the song's sets, so loud,
accented sets ask for big actions and quiet ones for tiny actions. The
misalignment counts, with a Gaussian of width ``beat_width``, the chain's
kinematic beats (speed minima of its clips, warped by σ) that miss the set's
beats and the set's inner beats that no kinematic beat meets.

The beam keeps the ``beam`` best partial paths by total cost (at most half of
them children of one path). Inside a set each partial chain extends by at most
``branch`` completions and ``branch`` continuations, chosen by **rank-biased
randomisation**: candidates are ranked by cost and the r-th best is drawn with
probability proportional to ``rank_bias ** r`` (0.5: the best is drawn about
half the time), without replacement; continuations are ranked by their cost so
far plus the intensity term they head for (on a loud set, a chain without a big
action pays ``w_intensity · z · min(1, hops/3)``, hops = edges to the nearest big
action); at most ``frontier`` partial chains per beam path survive each step. If
no beam path can fill a set, the search retries exhaustively and then
backtracks one set. All randomness comes from the ``numpy.random.Generator``
passed in.

For songs up to ``rerank_max_seconds`` the ``rerank`` cheapest complete paths
are all warped and the one whose warped motion has the best Beat Align Score
(FACT + Bailando, against the song's beats) is kept.

After the search, the warp (:mod:`dancegraph.synth.warp`) keeps every set's
ends on its beats and pins the motion's own kinematic beats inside a set onto
the set's inner beats when the local playback rate stays within
``[anchor_sigma_min, anchor_sigma_max]``.

Before the first beat the dancer does a calm start (tiny actions warped to the
lead-in, ``σ`` up to ``lead_sigma_max``) and after the last beat it settles the
same way; lead-ins and tails shorter than ``lead_min`` (or that no tiny action
fits) hold the pose. In the report those segments have ``"set": -1``.
"""

from __future__ import annotations

import math
import time
from bisect import bisect_left
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError, SearchError
from ..motion.skeleton import Motion
from .plan import BeatSet, plan_beat_sets, set_intensity

__all__ = [
    "Dance",
    "BeatSet",
    "DEFAULTS",
    "plan_beat_sets",
    "set_intensity",
    "search_path",
    "choreograph",
]

DEFAULTS: dict[str, Any] = {
    "sigma_min": 0.8,          # fastest allowed playback of a set (σ = played / natural)
    "sigma_max": 1.25,         # slowest allowed
    "beam": 16,                # partial paths kept after each set
    "branch": 3,               # successors drawn per partial chain (completions, continuations)
    "frontier": 6,             # partial chains per beam path kept inside a set
    "rank_bias": 0.5,          # P(rank r) ∝ rank_bias ** r
    "repeat_window": 8,        # sets within which a repeated segment is penalised
    "w_sigma": 2.0,
    "w_repeat": 1.0,
    "w_intensity": 2.0,
    "w_transition": 0.4,
    "w_beat": 1.0,             # per kinematic beat off the music beats, and vice versa
    "beat_width": 0.08,        # s, the Gaussian width of that alignment term
    "set_seconds": None,       # target set length; None: 1.5 x median regular segment
    "set_sizes": (1, 2, 4),
    "switch_penalty": 0.5,     # DP cost of changing the set size
    "max_chain": 16,           # segments per set at most
    "lead_min": 0.2,           # lead-ins and tails shorter than this (s) hold the pose
    "lead_sigma_max": 6.0,     # how slow a calm start / settle may play
    "snap": True,              # move inner segment boundaries onto inner beats
    "anchor_beats": True,      # pin the motion's kinematic beats inside sets onto beats
    "anchor_sigma_min": 0.85,  # local playback rates allowed around a pinned beat
    "anchor_sigma_max": 1.18,  # (the set as a whole keeps its σ in [sigma_min, sigma_max])
    "anchor_tolerance": 0.35,  # beat intervals a kinematic beat may move to meet a beat
    "smooth_warp": True,       # C1 (PCHIP) time map through the anchors
    "rerank": 8,               # warp the best N paths, keep the one with the best BAS
    "rerank_max_seconds": 90.0,  # ... for songs up to this long (longer: the best path only)
}


@dataclass(frozen=True)
class Dance:
    """A choreography: the motion and its report.

    Attributes
    ----------
    motion : Motion
        The foot-locked dance at the output fps, as long as the music.
    report : dict
        ``report.json``'s content (``schema``, ``music``, ``bpm``, ``beats``,
        ``downbeats``, ``segments``, ``metrics``).
    path : list of int
        Segment indices played, in order (lead-in and tail included).
    unlocked : Motion
        The motion before foot locking.
    timings : dict
        Seconds spent in ``search``, ``warp``, ``foot_lock``, ``metrics`` and
        ``baseline``.
    """

    motion: Motion
    report: dict
    path: list[int] = field(default_factory=list)
    unlocked: Motion | None = None
    timings: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- graph tables


class _Tables:
    """Plain-Python views of a graph for the inner loops (built once per graph)."""

    def __init__(self, graph) -> None:
        segs = graph.segments
        self.fps = float(graph.fps)
        self.n = len(segs)
        self.frames = [int(s.n_frames) for s in segs]
        self.big = [s.kind == "big" for s in segs]
        self.trans = [bool(s.transition) for s in segs]
        src = np.asarray(graph.edges.src)
        dst = np.asarray(graph.edges.dst)
        self.succ: list[list[tuple[int, int]]] = []
        for i in range(self.n):
            es = [int(e) for e in np.asarray(graph.successors(i))]
            self.succ.append([(int(dst[e]), e) for e in es])
        self.edge_of: dict[tuple[int, int], int] = {}
        self.pred: list[list[tuple[int, int]]] = [[] for _ in range(self.n)]
        for e in range(len(src)):
            self.edge_of.setdefault((int(src[e]), int(dst[e])), e)
            self.pred[int(dst[e])].append((int(src[e]), e))
        regular = [f for f, t in zip(self.frames, self.trans, strict=True) if not t] or self.frames
        self.median_regular = float(np.median(regular)) / self.fps
        self.min_frames = min(self.frames)
        self.max_frames = max(self.frames)
        self.tiny_starts = [(i, -1) for i in range(self.n)
                            if not self.big[i] and not self.trans[i] and self.succ[i]]
        self.all_starts = [(i, -1) for i in range(self.n) if not self.trans[i] and self.succ[i]]
        self.minima = _segment_minima(graph)
        self.hops_to_big = _hops_to_big(self.n, src, dst, self.big)


def _hops_to_big(n: int, src: np.ndarray, dst: np.ndarray, big: list[bool]) -> list[float]:
    """Per segment, the fewest edges to a big action (0 for a big action; inf if none)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    bigs = np.flatnonzero(np.asarray(big, dtype=bool))
    if not len(bigs) or not len(src):
        return [math.inf] * n
    # Distances *to* the big actions: search from them along the reversed edges.
    rev = csr_matrix((np.ones(len(src)), (dst, src)), shape=(n, n))
    d = dijkstra(rev, indices=bigs, min_only=True, unweighted=True)
    return [float(v) for v in d]


def _segment_minima(graph) -> list[tuple[float, ...]]:
    """Per segment, the frames (from its start) of its kinematic beats.

    The kinematic beats are the local minima of the smoothed mean joint speed of
    the clip (as :func:`dancegraph.metrics.motion.motion_beats` measures them), taken
    inside the segment's frame range; a segment boundary counts as a beat when a
    minimum lies within one frame of it. A transition uses its source clip's frames
    after the end node (its blend's first half follows them).
    """
    from scipy.ndimage import gaussian_filter1d

    from ..metrics.motion import mean_joint_speed
    from ..motion.kinematics import forward_kinematics

    keep = ~graph.skeleton.end_sites
    minima_by_clip = []
    for c in range(len(graph.clip_names)):
        m = graph.clip_motion(c)
        if m.n_frames < 3:
            minima_by_clip.append(np.zeros(0))
            continue
        speed = mean_joint_speed(forward_kinematics(m)[:, keep], graph.fps)
        speed = gaussian_filter1d(speed, sigma=5.0 / 60.0 * graph.fps, mode="nearest")
        idx = np.flatnonzero((speed[1:-1] < speed[:-2]) & (speed[1:-1] <= speed[2:])) + 1
        minima_by_clip.append(idx.astype(np.float64))
    out = []
    for s in graph.segments:
        mins = minima_by_clip[s.clip]
        a, b = s.start, s.start + s.n_frames
        inside = mins[(mins >= a - 1) & (mins < b - 1)] - a
        out.append(tuple(float(max(v, 0.0)) for v in inside))
    return out


_TABLES: dict[int, tuple[Any, _Tables]] = {}


def _tables(graph) -> _Tables:
    hit = _TABLES.get(id(graph))
    if hit is not None and hit[0] is graph:
        return hit[1]
    tab = _Tables(graph)
    if len(_TABLES) > 8:
        _TABLES.clear()
    _TABLES[id(graph)] = (graph, tab)
    return tab


# --------------------------------------------------------------------------- search


class _Uniforms:
    """Uniform draws from a Generator, fetched in blocks (deterministic per seed)."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self.rng = rng
        self.block = block
        self.buf = rng.random(block).tolist()
        self.i = 0

    def __call__(self) -> float:
        if self.i >= len(self.buf):
            self.buf = self.rng.random(self.block).tolist()
            self.i = 0
        u = self.buf[self.i]
        self.i += 1
        return u


def _rank_biased(items: list, k: int, bias: float, u: _Uniforms) -> list:
    """Draw up to ``k`` of the ranked ``items`` without replacement, P(rank r) ∝ bias**r."""
    if len(items) <= k:
        return items
    pool = list(items)
    out = []
    lb = math.log(bias)
    for _ in range(k):
        n = len(pool)
        # Inverse CDF of the geometric distribution truncated to n ranks.
        x = 1.0 - u() * (1.0 - bias ** n)
        r = min(n - 1, int(math.log(max(x, 1e-300)) / lb))
        out.append(pool.pop(r))
    return out


@dataclass
class _Beam:
    cost: float
    last: int                      # last segment played (-1: before the start)
    node: tuple | None             # linked list (parent node, chain) of filled sets
    recent: tuple                  # chains of the last few sets (tuples of segment ids)


def _fill(tab: _Tables, beams: list[_Beam], length: float, sig_lo: float, sig_hi: float,
          z: float, p: dict, u: _Uniforms, *, tiny_only: bool, starts: list | None,
          w_sigma: float, rel_beats: tuple[float, ...] = (),
          exhaustive: bool = False) -> list[tuple[float, int, tuple, int]]:
    """Candidate chains filling one set, from every beam path.

    ``rel_beats`` are the set's beat times relative to its start (both ends
    included), for the beat alignment term. Returns (total cost, beam index, chain
    of (segment, edge), frames) tuples.
    """
    fps = tab.fps
    target = length * fps
    lo = target / sig_hi
    hi = target / sig_lo
    branch = 10 ** 6 if exhaustive else p["branch"]
    cap = 64 if exhaustive else p["frontier"]
    frames, big, trans, succ = tab.frames, tab.big, tab.trans, tab.succ
    w_rep, w_int, w_tr = p["w_repeat"], p["w_intensity"], p["w_transition"]
    bias = p["rank_bias"]
    minf = tab.min_frames
    minima = tab.minima
    hops = tab.hops_to_big
    w_beat = p["w_beat"] if rel_beats else 0.0
    inv2w = 1.0 / (2.0 * p["beat_width"] ** 2)
    inner_beats = rel_beats[1:-1]
    shortlist = 10 ** 6 if exhaustive else 2 * branch
    exp = math.exp
    out: list[tuple[float, int, tuple, int]] = []
    for bi, beam in enumerate(beams):
        recent = set()
        for ch in beam.recent:
            recent.update(ch)
        frontier: list[tuple[float, int, bool, tuple]] = [(0.0, 0, False, ())]
        for _depth in range(p["max_chain"]):
            nxt = []
            for pc, cons, hb, chain in frontier:
                if chain:
                    options = succ[chain[-1][0]]
                elif beam.last >= 0:
                    options = succ[beam.last]
                else:
                    # The dance's first segment: a uniform draw of a few candidates, so
                    # that different seeds start (and so dance) differently.
                    pool = starts or []
                    picks = {int(u() * len(pool)) for _ in range(min(len(pool), 4 * p["beam"]))}
                    options = [pool[j] for j in sorted(picks)]
                used = {c[0] for c in chain}
                comp = []
                cont = []
                for d, e in options:
                    n = cons + frames[d]
                    if n > hi:
                        continue
                    bd = big[d]
                    if bd and (hb or tiny_only):
                        continue
                    c = pc
                    if d in recent or d in used:
                        c += w_rep
                    if trans[d]:
                        c += w_tr
                    nb = hb or bd
                    link = chain + ((d, e),)
                    if n >= lo:
                        dist = math.log(target / n) / 0.1
                        total = c + w_sigma * dist * dist + w_int * ((1.0 - z) if nb else z)
                        comp.append((total, n, link))
                    if n + minf <= hi and len(link) < p["max_chain"]:
                        # Rank continuations by their cost so far, the intensity term they
                        # are heading for (a loud set wants a big action within reach,
                        # a quiet one none), and a small jitter so that ties are fair.
                        if nb:
                            h = w_int * (1.0 - z)
                        else:
                            h = w_int * (z * min(1.0, hops[d] / 3.0) + (1.0 - z) * 0.0)
                        cont.append((c + h + 1e-3 * u(), n, nb, link))
                # From the virtual start every segment is a first option: draw more.
                k = branch if (chain or beam.last >= 0) else max(branch, 4 * p["beam"])
                if comp:
                    comp.sort(key=lambda x: x[0])
                    if w_beat:
                        # The alignment term, on a shortlist of the otherwise cheapest.
                        comp = [(t + w_beat * _misalignment(lk, frames, minima, length / n,
                                                            rel_beats, inner_beats, inv2w, exp),
                                 n, lk) for t, n, lk in comp[:shortlist]]
                        comp.sort(key=lambda x: x[0])
                    for total, n, link in _rank_biased(comp, k, bias, u):
                        out.append((beam.cost + total, bi, link, n))
                if cont:
                    cont.sort(key=lambda x: x[0])
                    nxt.extend(_rank_biased(cont, k, bias, u))
            if not nxt:
                break
            nxt.sort(key=lambda x: x[0])
            frontier = nxt[:cap]
    return out


def _misalignment(chain: tuple, frames: list, minima: list, sec_per_frame: float,
                  beats: tuple, inner: tuple, inv2w: float, exp) -> float:
    """Kinematic beats of a warped chain away from the set's beats, and vice versa.

    Each kinematic beat adds ``1 - exp(-d² / 2w²)`` for its distance d to the nearest
    beat of the set; each inner beat of the set adds the same for its nearest
    kinematic beat (1 when there is none). ``beats`` is sorted.
    """
    times: list[float] = []
    off = 0
    for d, _e in chain:
        mins = minima[d]
        if mins:
            times.extend((off + m) * sec_per_frame for m in mins)
        off += frames[d]
    pen = _miss_penalty(times, beats, inv2w)
    if inner:
        if not times:
            return pen + len(inner)
        pen += _miss_penalty(inner, times, inv2w)
    return pen


def _miss_penalty(points, refs, inv2w: float) -> float:
    """Sum over ``points`` of 1 - exp(-d²·inv2w), d the distance to the nearest of the
    sorted, non-empty ``refs`` (plain Python: called on short lists in the inner loop)."""
    exp = math.exp
    pen = 0.0
    n = len(refs)
    for x in points:
        i = bisect_left(refs, x)
        if i >= n:
            dm = x - refs[-1]
        elif i == 0:
            dm = refs[0] - x
        else:
            dm = min(refs[i] - x, x - refs[i - 1])
        pen += 1.0 - exp(-dm * dm * inv2w)
    return pen


def _lead_in(tab: _Tables, first: int, length: float, sigma_max: float, bias: float,
             u: _Uniforms) -> tuple | None:
    """The calm start: one or two tiny actions leading into segment ``first``.

    Searched backwards along the edges into ``first`` (its natural predecessor in
    its clip among them), so the start does not constrain the dance; the chain must
    play at σ in ``[1, sigma_max]`` over ``length`` seconds (never faster than
    captured). Chains are ranked by ``|log σ|`` and drawn rank-biased. None when
    nothing fits: the first pose is then held.
    """
    target = length * tab.fps
    lo, hi = target / sigma_max, target
    cands = []
    for p2, _e2 in tab.pred[first]:
        if tab.big[p2]:
            continue
        n2 = tab.frames[p2]
        if lo <= n2 <= hi:
            cands.append((abs(math.log(target / n2)), ((p2, -1),)))
        for p1, e1 in tab.pred[p2]:
            n = n2 + tab.frames[p1]
            if not tab.big[p1] and lo <= n <= hi:
                cands.append((abs(math.log(target / n)), ((p1, -1), (p2, e1))))
    if not cands:
        return None
    cands.sort(key=lambda c: (c[0], c[1]))
    return _rank_biased(cands, 1, bias, u)[0][1]


def _select(cands: list, beams: list[_Beam], n_keep: int, window: int) -> list[_Beam]:
    """The ``n_keep`` cheapest candidates, at most half of them from one parent."""
    cands.sort(key=lambda x: x[0])
    per_parent: dict[int, int] = {}
    limit = max(1, (n_keep + 1) // 2)
    kept: list[_Beam] = []
    spill = []
    for cost, bi, chain, _n in cands:
        if per_parent.get(bi, 0) >= limit:
            spill.append((cost, bi, chain))
            continue
        per_parent[bi] = per_parent.get(bi, 0) + 1
        kept.append(_make_beam(beams[bi], cost, chain, window))
        if len(kept) == n_keep:
            return kept
    for cost, bi, chain in spill[: n_keep - len(kept)]:
        kept.append(_make_beam(beams[bi], cost, chain, window))
    return kept


def _make_beam(parent: _Beam, cost: float, chain: tuple, window: int) -> _Beam:
    segs = tuple(c[0] for c in chain)
    recent = (parent.recent + (segs,))[-window:] if window > 0 else ()
    return _Beam(cost, chain[-1][0], (parent.node, chain), recent)


def search_path(graph, sets: list[BeatSet], *, rng: np.random.Generator,
                lead_in: float = 0.0, tail: float = 0.0, beat_times: np.ndarray | None = None,
                n_paths: int = 1, **params: Any) -> tuple[list[tuple], tuple | None, tuple | None]:
    """Beam search for the chains of segments that fill each beat set.

    Parameters
    ----------
    graph : MotionGraph
    sets : list of BeatSet
    rng : numpy.random.Generator
    lead_in, tail : float
        Seconds before the first beat and after the last beat.
    beat_times : ndarray, optional
        All beat times (s), for the alignment term (default: the sets' ends only).
    n_paths : int
        Return the ``n_paths`` cheapest complete paths (a list), not just the best.
    **params
        See :data:`DEFAULTS`.

    Returns
    -------
    chains : list of tuple
        Per set, the chain ``((segment, edge), ...)``; ``edge`` is the graph edge
        entering the segment (-1 for the very first segment).
    lead, settle : tuple or None
        The chains of the calm start and of the settle, when played.

    Raises
    ------
    SearchError
        If some set cannot be filled within ``[sigma_min, sigma_max]``; the message
        names the sets and why.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> chains, lead, settle = search_path(graph, sets, rng=rng)   # doctest: +SKIP
    """
    p = {**DEFAULTS, **params}
    tab = _tables(graph)
    u = _Uniforms(rng)
    if beat_times is None:
        beat_times = np.zeros(max((s.stop for s in sets), default=0) + 1)
        for s in sets:
            beat_times[s.start], beat_times[s.stop] = s.t0, s.t1
    smin, smax = float(p["sigma_min"]), float(p["sigma_max"])
    if not 0 < smin <= 1 <= smax:
        raise InputError(f"need 0 < sigma_min <= 1 <= sigma_max, got {smin}, {smax}")
    # Sets that no chain of any segments could fill, whatever the graph's edges.
    short = [i for i, s in enumerate(sets) if s.length * tab.fps / smin < tab.min_frames]
    if short:
        shown = ", ".join(f"{i} (beats {sets[i].start}-{sets[i].stop}, {sets[i].length:.2f} s)"
                          for i in short[:8])
        more = f" and {len(short) - 8} more" if len(short) > 8 else ""
        raise SearchError(
            f"beat sets {shown}{more} are too short for the library: even played at "
            f"sigma_min={smin} they need {min(s.length for s in sets) / smin:.2f} s of motion, "
            f"but the shortest segment lasts {tab.min_frames / tab.fps:.2f} s")
    beams = [_Beam(0.0, -1, None, ())]
    prev: tuple[list, list[_Beam]] | None = None
    for i, s in enumerate(sets):
        starts = tab.all_starts if beams[0].last < 0 else None
        rel = tuple(float(t) - s.t0 for t in beat_times[s.start:s.stop + 1])
        cands = _fill(tab, beams, s.length, smin, smax, s.intensity, p, u, tiny_only=False,
                      starts=starts, w_sigma=p["w_sigma"], rel_beats=rel)
        if not cands:
            cands = _fill(tab, beams, s.length, smin, smax, s.intensity, p, u, tiny_only=False,
                          starts=starts, w_sigma=p["w_sigma"], rel_beats=rel, exhaustive=True)
        if not cands and prev is not None:
            # Backtrack one set: re-choose the previous set's chains among those from
            # whose end this set can be filled.
            prev_cands, prev_beams = prev
            alive: list[_Beam] = []
            for cost, bi, chain, _n in sorted(prev_cands, key=lambda x: x[0]):
                b = _make_beam(prev_beams[bi], cost, chain, p["repeat_window"])
                if _fill(tab, [b], s.length, smin, smax, s.intensity, p, u, tiny_only=False,
                         starts=None, w_sigma=p["w_sigma"], rel_beats=rel, exhaustive=True):
                    alive.append(b)
                    if len(alive) >= p["beam"]:
                        break
            if alive:
                beams = alive
                cands = _fill(tab, beams, s.length, smin, smax, s.intensity, p, u,
                              tiny_only=False, starts=None, w_sigma=p["w_sigma"], rel_beats=rel,
                              exhaustive=True)
        if not cands:
            lo, hi = s.length / smax, s.length / smin
            raise SearchError(
                f"beat set {i} (beats {s.start}-{s.stop}, {s.length:.2f} s) cannot be filled: "
                f"no chain of segments along the graph's edges from the {len(beams)} paths "
                f"searched has a natural length within {lo:.2f}-{hi:.2f} s "
                f"(sigma in [{smin}, {smax}]) with at most one big action; segments last "
                f"{tab.min_frames / tab.fps:.2f}-{tab.max_frames / tab.fps:.2f} s")
        prev = (cands, beams)
        beams = _select(cands, beams, p["beam"], p["repeat_window"])
    settle = None
    if tail >= p["lead_min"]:
        cands = _fill(tab, beams, tail, 1.0, p["lead_sigma_max"], 0.0, p, u, tiny_only=True,
                      starts=None, w_sigma=0.02)
        if cands:
            beams = _select(cands, beams, p["beam"], p["repeat_window"])
            settle = True
    out = []
    for best in sorted(beams, key=lambda b: b.cost)[:max(1, int(n_paths))]:
        chains: list[tuple] = []
        node = best.node
        while node is not None:
            node, chain = node
            chains.append(chain)
        chains.reverse()
        lead = None
        if lead_in >= p["lead_min"] and chains:
            lead = _lead_in(tab, chains[0][0][0], lead_in, p["lead_sigma_max"], p["rank_bias"],
                            u)
            if lead:
                first = chains[0][0][0]
                chains[0] = ((first, tab.edge_of[(lead[-1][0], first)]),) + chains[0][1:]
        last = chains.pop() if settle else None
        out.append((chains, lead, last))
    return out if n_paths > 1 else out[0]


# --------------------------------------------------------------------------- the dance


def _snap_boundaries(tab: _Tables, chain: tuple, times: np.ndarray, s: BeatSet,
                     smin: float, smax: float) -> np.ndarray:
    """Boundary times of a set's segments: σ-uniform, inner ones moved onto inner beats.

    An inner boundary moves to the nearest inner beat within a third of the beat
    interval when the two segments it separates stay within ``[smin, smax]``.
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


def choreograph(beats, graph, *, rng: np.random.Generator, duration: float | None = None,
                fps: float = 30.0, music: str = "",
                envelope: tuple[np.ndarray, float] | None = None,
                lock_feet: bool = True, baseline: bool = True, **params: Any) -> Dance:
    """Choreograph a dance to ``beats`` from the motion ``graph``.

    Parameters
    ----------
    beats : Beats
        ``times`` (s), ``bpm``, ``downbeats`` (s, may be empty), ``strength`` ([0, 1]
        per beat, may be empty when ``envelope`` is given).
    graph : MotionGraph
    rng : numpy.random.Generator
        The only source of randomness (the search's draws and the baseline walk).
    duration : float, optional
        Length of the music in seconds (default: last beat plus one beat interval).
        The dance lasts ``round(duration * fps)`` frames.
    fps : float
        Output frame rate.
    music : str
        Name of the music, for the report.
    envelope : (ndarray, float), optional
        Onset envelope and its frames per second, to measure set intensity.
    lock_feet : bool
        Apply foot locking.
    baseline : bool
        Also evaluate a beat-blind random walk (``metrics.baseline_random_walk``).
    **params
        Search parameters, see :data:`DEFAULTS`.

    Returns
    -------
    Dance

    Raises
    ------
    InputError
        Fewer than two beats, or the music shorter than two beats.
    SearchError
        Beat sets the library cannot fill.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> dance = choreograph(beats, graph, rng=rng, duration=30.0)   # doctest: +SKIP
    >>> dance.report["metrics"]["mean_abs_sigma_minus_1"]          # doctest: +SKIP
    0.04
    """
    from ..metrics import motion as mm

    p = {**DEFAULTS, **params}
    times = np.asarray(beats.times, dtype=np.float64)
    if duration is None:
        duration = float(times[-1] + (np.median(np.diff(times)) if len(times) > 1 else 0.0))
    inside = (times >= 0) & (times <= duration)
    times = times[inside]
    strength = np.asarray(getattr(beats, "strength", ()), dtype=np.float64)
    strength = strength[inside] if len(strength) == len(inside) else np.zeros(0)
    if len(times) < 2:
        raise InputError(
            f"the music is shorter than two beats ({len(times)} beat(s) in {duration:.2f} s); "
            "nothing to dance to (give a longer song, --beats or --bpm)")
    if np.any(np.diff(times) <= 0):
        raise InputError("beat times must be strictly increasing")
    tab = _tables(graph)
    set_seconds = p["set_seconds"] or 1.5 * tab.median_regular
    downbeats = np.asarray(getattr(beats, "downbeats", ()), dtype=np.float64)
    spans = plan_beat_sets(times, set_seconds=set_seconds, downbeats=downbeats,
                           sizes=tuple(p["set_sizes"]), switch_penalty=p["switch_penalty"],
                           min_seconds=tab.min_frames / tab.fps / p["sigma_min"])
    z = set_intensity(spans, times, strength=strength if len(strength) == len(times) else None,
                      envelope=envelope)
    sets = [BeatSet(a, b, float(times[a]), float(times[b]), float(z[i]))
            for i, (a, b) in enumerate(spans)]
    baseline_seed = int(rng.integers(2 ** 63 - 1))
    clock = [time.perf_counter()]
    timings: dict[str, float] = {}

    def lap(name: str) -> None:
        now = time.perf_counter()
        timings[name] = now - clock[0]
        clock[0] = now
    lead_in, tail = float(times[0]), float(duration - times[-1])
    n_paths = max(1, int(p["rerank"])) if duration <= p["rerank_max_seconds"] else 1
    found = search_path(graph, sets, rng=rng, lead_in=lead_in, tail=tail, beat_times=times,
                        n_paths=n_paths, **p)
    candidates = found if n_paths > 1 else [found]
    lap("search")
    n_out = max(1, int(round(duration * fps)))
    best = None
    for cand in candidates:
        real = _realise(graph, tab, cand, sets, times, tail, n_out, fps, p)
        if len(candidates) > 1:
            from ..motion.kinematics import forward_kinematics as fk

            mb = mm.motion_beats(fk(real["unlocked"])[:, ~graph.skeleton.end_sites], fps)
            score = mm.bas_fact(mb, times) + mm.bas_bailando(mb, times, duration=duration)
        else:
            score = 0.0
        if best is None or score > best[0] + 1e-12:
            best = (score, real)
    real = best[1]
    played, rows, bounds, unlocked = real["played"], real["rows"], real["bounds"], real["unlocked"]
    motion = unlocked
    from ..motion.kinematics import forward_kinematics
    from .footlock import find_legs, foot_lock

    legs = find_legs(graph.skeleton)
    lap("warp")
    contacts = None
    pos_u, grot_u = forward_kinematics(unlocked, return_rotations=True)
    if lock_feet and legs:
        motion, contacts = foot_lock(unlocked, legs=legs, positions=pos_u, grotations=grot_u)

    lap("foot_lock")
    segments = []
    for r in rows:
        seg = graph.segments[r["seg"]]
        natural = seg.n_frames / graph.fps
        segments.append({
            "set": r["set"], "beat_start": r["beat_start"], "beat_end": r["beat_end"],
            "t_start": round(r["t_start"], 6), "t_end": round(r["t_end"], 6),
            "clip": seg.label if seg.transition else graph.clip_names[seg.clip],
            "frame_start": int(seg.src_start), "frame_end": int(seg.src_stop),
            "kind": seg.kind, "transition": bool(seg.transition),
            "sigma": round((r["t_end"] - r["t_start"]) / natural, 6),
        })
    in_sets = [i for i, r in enumerate(rows) if r["set"] >= 0]
    metrics = mm.dance_metrics(
        unlocked, motion, legs, contacts, times, graph,
        sigmas=np.array([segments[i]["sigma"] for i in in_sets]),
        durations=np.array([rows[i]["t_end"] - rows[i]["t_start"] for i in in_sets]),
        transition=np.array([segments[i]["transition"] for i in in_sets], dtype=bool),
        join_times=np.asarray(bounds[1:-1]), segment_ids=np.asarray(played),
        sets_filled=_sets_filled(sets, rows, segments, p["sigma_min"], p["sigma_max"]),
        positions_before=pos_u)
    lap("metrics")
    if baseline:
        metrics["baseline_random_walk"] = _baseline(
            graph, n_out, fps, times, sets, legs, lock_feet, np.random.default_rng(baseline_seed))
    report = {
        "schema": 1,
        "music": music,
        "bpm": float(beats.bpm),
        "beats": [round(float(t), 6) for t in times],
        "downbeats": [round(float(t), 6) for t in downbeats if 0 <= t <= duration],
        "segments": segments,
        "metrics": metrics,
    }
    lap("baseline")
    return Dance(motion=motion, report=report, path=played, unlocked=unlocked, timings=timings)


def _realise(graph, tab: _Tables, cand: tuple, sets: list[BeatSet], times: np.ndarray,
             tail: float, n_out: int, fps: float, p: dict) -> dict:
    """Boundary times, anchors and the warped (unlocked) motion of one searched path."""
    from . import warp

    chains, lead, settle = cand
    played: list[int] = []
    bounds: list[float] = []
    rows: list[dict] = []
    fixed: list[int] = [0]

    def _add(chain: tuple, b: np.ndarray, set_index: int, beat_a: int, beat_b: int) -> None:
        for k, (d, _e) in enumerate(chain):
            played.append(d)
            if not bounds:
                bounds.append(float(b[0]))
            bounds.append(float(b[k + 1]))
            rows.append({"set": set_index, "beat_start": beat_a, "beat_end": beat_b,
                         "t_start": float(b[k]), "t_end": float(b[k + 1]), "seg": d})
        fixed.append(len(bounds) - 1)

    if lead:
        nat = np.cumsum([0] + [tab.frames[d] for d, _ in lead]).astype(float)
        _add(lead, times[0] * nat / nat[-1], -1, 0, 0)
    for i, (s, chain) in enumerate(zip(sets, chains, strict=True)):
        if p["snap"]:
            b = _snap_boundaries(tab, chain, times, s, p["sigma_min"], p["sigma_max"])
        else:
            nat = np.cumsum([0] + [tab.frames[d] for d, _ in chain]).astype(float)
            b = s.t0 + s.length * nat / nat[-1]
        _add(chain, b, i, s.start, s.stop)
    if settle:
        nat = np.cumsum([0] + [tab.frames[d] for d, _ in settle]).astype(float)
        _add(settle, times[-1] + tail * nat / nat[-1], -1, len(times) - 1, len(times) - 1)

    source, offsets = warp.assemble_source(graph, played)
    if p["anchor_beats"]:
        a_frames, a_times = warp.beat_anchors(source, offsets, np.asarray(bounds),
                                              np.asarray(fixed), times,
                                              sigma_min=p["anchor_sigma_min"],
                                              sigma_max=p["anchor_sigma_max"],
                                              tolerance=p["anchor_tolerance"])
        bounds = [float(v) for v in np.interp(offsets, a_frames, a_times)]
        for k, r in enumerate(rows):
            r["t_start"], r["t_end"] = bounds[k], bounds[k + 1]
    else:
        a_frames, a_times = offsets, np.asarray(bounds)
    unlocked = warp.time_warp(source, a_frames, a_times, n_out, fps, smooth=p["smooth_warp"])
    return {"played": played, "rows": rows, "bounds": bounds, "unlocked": unlocked}


def _sets_filled(sets: list[BeatSet], rows: list[dict], segments: list[dict],
                 smin: float, smax: float) -> float:
    """Share of beat sets whose segments start and end on the set's beats, σ in bounds."""
    if not sets:
        return 0.0
    ok = 0
    for i, s in enumerate(sets):
        mine = [k for k, r in enumerate(rows) if r["set"] == i]
        if not mine:
            continue
        t0, t1 = rows[mine[0]]["t_start"], rows[mine[-1]]["t_end"]
        sig = [segments[k]["sigma"] for k in mine]
        if (abs(t0 - s.t0) < 1e-6 and abs(t1 - s.t1) < 1e-6
                and all(smin - 1e-6 <= g <= smax + 1e-6 for g in sig)):
            ok += 1
    return ok / len(sets)


def _baseline(graph, n_out: int, fps: float, times: np.ndarray, sets: list[BeatSet], legs,
              lock_feet: bool, rng: np.random.Generator) -> dict:
    """Metrics of a beat-blind random walk of the same length on the same song."""
    from ..graph.walk import random_walk
    from ..metrics import motion as mm
    from ..motion.kinematics import forward_kinematics
    from . import warp
    from .footlock import foot_lock

    tab = _tables(graph)
    n_graph = int(math.ceil(n_out / fps * graph.fps)) + 1
    path = [int(i) for i in random_walk(graph, n_graph, rng)]
    source, offsets = warp.assemble_source(graph, path)
    bounds = offsets / graph.fps
    unlocked = warp.time_warp(source, offsets, bounds, n_out, fps)
    pos_u, grot_u = forward_kinematics(unlocked, return_rotations=True)
    motion, contacts = (foot_lock(unlocked, legs=legs, positions=pos_u, grotations=grot_u)
                        if (lock_feet and legs) else (unlocked, None))
    duration = n_out / fps
    keep = bounds[:-1] < duration
    nat = np.diff(bounds)[keep]
    seg_ids = np.asarray(path)[keep]
    trans = np.array([tab.trans[i] for i in seg_ids], dtype=bool)
    # A beat set counts as filled when both its beats fall on segment boundaries.
    half = 0.5 / fps
    filled = 0
    for s in sets:
        near0 = np.min(np.abs(bounds - s.t0)) <= half
        near1 = np.min(np.abs(bounds - s.t1)) <= half
        filled += int(near0 and near1)
    return mm.dance_metrics(
        unlocked, motion, legs, contacts, times, graph,
        sigmas=np.ones(len(nat)), durations=nat, transition=trans,
        join_times=bounds[1:][bounds[1:] < duration], segment_ids=seg_ids,
        sets_filled=filled / len(sets) if sets else 0.0, positions_before=pos_u)
