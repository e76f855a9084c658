"""Beat sets: the song's beat intervals grouped into runs of 1, 2, 3 or 4 beats.

:func:`plan_beat_sets` chooses the set sizes by dynamic programming so that each
set lasts about ``set_seconds`` (so slow songs get sets of one beat and fast songs
sets of two or four, and the rescaling ratio σ of the segments that fill them stays
near 1), changes size only between sections, and starts the largest sets on
downbeats when the beats carry any. :func:`set_intensity` gives each set its music
intensity z in [0, 1] (the rank of its mean onset strength), which the search in
:mod:`dancegraph.synth.search` matches with big and tiny actions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, SearchError

__all__ = ["BeatSet", "RARE_COST", "plan_beat_sets", "set_intensity", "on_downbeats"]


@dataclass(frozen=True)
class BeatSet:
    """A run of beat intervals filled by one chain of segments.

    ``start``/``stop`` are beat indices (the set spans ``times[start]..times[stop]``),
    ``t0``/``t1`` the times (s), ``intensity`` the music intensity z in [0, 1].
    """

    start: int
    stop: int
    t0: float
    t1: float
    intensity: float = 0.5

    @property
    def length(self) -> float:
        """Duration in seconds."""
        return self.t1 - self.t0


#: Cost of one 3-beat set: so large that a plan holds a 3-beat set only where no plan
#: with fewer of them fills every set (with sizes {1, 2, 4} an odd number of intervals
#: needs a 1-beat set, which a fast song cannot fill).
RARE_COST = 1.0e6


def on_downbeats(times: np.ndarray, downbeats: np.ndarray | None) -> np.ndarray:
    """Which beats fall on a downbeat: within a quarter of the local beat interval
    (the interval to the next beat; the last beat's is its previous one's).

    Examples
    --------
    >>> t = np.arange(8) * 0.5
    >>> on_downbeats(t, t[1::4]).astype(int).tolist()
    [0, 1, 0, 0, 0, 1, 0, 0]
    """
    t = np.asarray(times, dtype=np.float64)
    db = np.asarray(downbeats if downbeats is not None else [], dtype=np.float64)
    if len(db) == 0 or len(t) < 2:
        return np.zeros(len(t), dtype=bool)
    ibi = np.diff(t)
    local = np.concatenate([ibi, ibi[-1:]])
    return np.abs(t[:, None] - db[None, :]).min(axis=1) <= 0.25 * local


def plan_beat_sets(times: np.ndarray, *, set_seconds: float, downbeats: np.ndarray | None = None,
                   sizes: tuple[int, ...] = (1, 2, 3, 4), switch_penalty: float = 0.5,
                   min_seconds: float = 0.0) -> list[tuple[int, int]]:
    """Group the beat intervals into sets of ``sizes`` beats.

    Dynamic programming over (beat, last size) minimising, per set,
    ``log(L / set_seconds)²`` plus ``switch_penalty`` when the size changes. Every
    interval from the first beat to the last lies in exactly one set. Feasibility is
    hard: no set is shorter than ``min_seconds`` (the shortest fill). A 3-beat set
    (when 3 is one of several sizes) costs :data:`RARE_COST`, so it appears only where
    it is needed to stay feasible. When ``downbeats`` are given, the largest size
    starts only on a downbeat beat (within a quarter of the local beat interval) inside
    the span they cover, unless no feasible plan keeps that rule.

    Parameters
    ----------
    times : ndarray
        Beat times in seconds, increasing, at least two.
    set_seconds : float
        Target set length in seconds.
    downbeats : ndarray, optional
    sizes : tuple of int
        Beats per set allowed.
    switch_penalty : float
    min_seconds : float
        The shortest set that can be filled (s).

    Returns
    -------
    list of (start, stop)
        Beat indices; consecutive sets share their boundary beat; they cover
        ``0 .. len(times) - 1``.

    Raises
    ------
    SearchError
        No plan fills every set: the message names the set that cannot be filled, its
        length and the shortest fill.
    InputError
        Fewer than two beats, or sizes that cannot cover the intervals.

    Examples
    --------
    >>> plan_beat_sets(np.arange(9) * 0.5, set_seconds=1.0, sizes=(1, 2, 4))
    [(0, 2), (2, 4), (4, 6), (6, 8)]
    >>> plan_beat_sets(np.arange(8) * 0.2, set_seconds=0.4, min_seconds=0.25)
    [(0, 3), (3, 5), (5, 7)]
    """
    t = np.asarray(times, dtype=np.float64)
    n = len(t) - 1
    if n < 1:
        raise InputError("need at least two beats to plan beat sets")
    sizes = tuple(sorted(set(int(k) for k in sizes)))
    big = max(sizes)
    allowed_big = np.ones(n + 1, dtype=bool)
    if downbeats is not None and len(downbeats) and big > 1:
        db = np.asarray(downbeats, dtype=np.float64)
        ibi = np.diff(t)
        local = np.concatenate([ibi, ibi[-1:]])
        near = on_downbeats(t, db)
        inside = (t >= db.min() - 0.25 * local) & (t <= db.max() + local * big)
        allowed_big = near | ~inside
    found = _plan(t, set_seconds, sizes, allowed_big, switch_penalty, min_seconds)
    if not isinstance(found, list) and not allowed_big.all():
        found = _plan(t, set_seconds, sizes, np.ones(n + 1, dtype=bool), switch_penalty,
                      min_seconds)
    if isinstance(found, list):
        return found
    reach = int(found)
    fits = [k for k in sizes if reach + k <= n]
    if not fits:
        raise InputError(f"cannot group {n} beat interval(s) into sets of "
                         f"{', '.join(map(str, sizes))} beats (set_sizes)")
    k = max(fits)
    length = float(t[reach + k] - t[reach])
    raise SearchError(
        f"beat set at beats {reach}-{reach + k} ({t[reach]:.3f}-{t[reach + k]:.3f} s) cannot "
        f"be filled: it lasts {length:.3f} s, the longest set of {k} beat(s) that the set "
        f"sizes {', '.join(map(str, sizes))} allow there, and the shortest fill is "
        f"{min_seconds:.3f} s (sigma_min x the shortest segment)")


def _plan(t: np.ndarray, set_seconds: float, sizes: tuple[int, ...], allowed_big: np.ndarray,
          switch_penalty: float, min_seconds: float) -> list[tuple[int, int]] | int:
    """The DP of :func:`plan_beat_sets`: the plan, or the furthest beat a feasible
    prefix reaches when none covers every interval."""
    n = len(t) - 1
    big = max(sizes)
    rare = 3 if (3 in sizes and len(sizes) > 1) else None
    inf = math.inf
    # cost[j][ki]: best cost covering intervals 0..j-1 with the last set of size sizes[ki]
    cost = [[inf] * len(sizes) for _ in range(n + 1)]
    back: list[list[tuple[int, int] | None]] = [[None] * len(sizes) for _ in range(n + 1)]
    start_cost = [0.0] * len(sizes)
    reach = 0
    for j in range(n):
        prev = start_cost if j == 0 else cost[j]
        if all(c == inf for c in prev):
            continue
        reach = j
        for ki, k in enumerate(sizes):
            if j + k > n or (k == big and big > 1 and not allowed_big[j]):
                continue
            length = t[j + k] - t[j]
            if length < min_seconds - 1e-9:
                continue
            c = math.log(max(length, 1e-9) / set_seconds) ** 2
            if k == rare:
                c += RARE_COST
            for pi, pc in enumerate(prev):
                if pc == inf:
                    continue
                total = pc + c + (switch_penalty if (j > 0 and pi != ki) else 0.0)
                if total < cost[j + k][ki] - 1e-12:
                    cost[j + k][ki] = total
                    back[j + k][ki] = (j, pi if j > 0 else -1)
    ki = int(np.argmin(cost[n]))
    if cost[n][ki] == inf:
        return reach
    out = []
    j = n
    while j > 0:
        prev_j, prev_ki = back[j][ki]  # type: ignore[misc]
        out.append((prev_j, j))
        j, ki = prev_j, prev_ki
    return out[::-1]


def set_intensity(sets: list[tuple[int, int]], times: np.ndarray, *,
                  strength: np.ndarray | None = None,
                  envelope: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Music intensity z in [0, 1] per beat set: the rank of its mean onset strength.

    With ``envelope`` (onset envelope, frames per second) the mean is taken over
    the set's time span; otherwise over ``strength`` at the set's beats
    (``start .. stop - 1``). Ties share their mean rank; one set gives 0.5.

    Examples
    --------
    >>> set_intensity([(0, 1), (1, 2), (2, 3)], np.arange(4.0),
    ...               strength=np.array([0.2, 0.9, 0.2, 0.5]))
    array([0.25, 1.  , 0.25])
    """
    vals = np.zeros(len(sets))
    for i, (a, b) in enumerate(sets):
        if envelope is not None:
            env, efps = envelope
            lo = int(np.floor(times[a] * efps))
            hi = max(lo + 1, int(np.ceil(times[b] * efps)))
            seg = np.asarray(env)[lo:hi]
            vals[i] = float(seg.mean()) if len(seg) else 0.0
        elif strength is not None and len(strength):
            vals[i] = float(np.mean(np.asarray(strength)[a:b]))
    if len(vals) < 2 or np.ptp(vals) == 0:
        return np.full(len(vals), 0.5)
    order = np.argsort(vals, kind="stable")
    ranks = np.empty(len(vals))
    ranks[order] = np.arange(len(vals))
    # Average the ranks of ties so equal music gets equal intensity.
    for v in np.unique(vals):
        m = vals == v
        if m.sum() > 1:
            ranks[m] = ranks[m].mean()
    return ranks / (len(vals) - 1)
