"""A dance's plan, ``plan.json``: read, validated and written; the plan API in one place.

A :class:`Choreography` holds the choices that make a dance -- the song, the beats and
their beat sets, the graph's identity, the search parameters and seed, and the played
segments (:class:`Entry`) -- and what is needed to play them again exactly: each entry's
floor placement, its source-frame numbering (``origin``) and the time map's anchors that
fall inside it. It is frozen; every edit (:mod:`dancegraph.synth.edit`) returns a new one.

* :func:`load_plan` / :func:`plan_from_json` / :func:`save_plan`: ``plan.json``
  (``"format": "dancegraph-plan"``, ``"version": 1``), validated on load with a one-line
  :class:`~dancegraph.errors.InputError` naming the bad field.

Re-exported here, so that the plan's API is one import: the data and
:func:`plan_from_dance` (:mod:`~dancegraph.synth.plandata`), :func:`fill_anchors`
(:mod:`~dancegraph.synth.anchors`), :func:`realise_plan` (``previous=`` recomputes only
the frames an edit changed, the same bytes as from scratch) and :func:`plan_report`
(:mod:`~dancegraph.synth.player`, which also says how a plan is played).
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from pathlib import Path
from typing import Any

from .._util import atomic_write_text
from ..audio.beats import END_TOLERANCE
from ..audio.tsm import parse_edit
from ..errors import InputError
from .anchors import fill_anchors
from .params import SearchParams
from .plandata import (
    PLAN_FORMAT,
    PLAN_VERSION,
    Blend,
    Choreography,
    Entry,
    check_graph,
    check_song,
    chunks,
    entry_frames,
    entry_labels,
    graph_identity,
    plan_from_dance,
    plan_json,
)
from .player import (
    FLOOR_WINDOW,
    LOCK_BLEND,
    Realised,
    chunk_maps,
    entry_bounds,
    locality_margin,
    plan_report,
    realise_plan,
    with_derived,
)

__all__ = ["PLAN_FORMAT", "PLAN_VERSION", "FLOOR_WINDOW", "LOCK_BLEND", "Blend", "Entry",
           "Choreography", "Realised", "graph_identity", "check_graph", "check_song",
           "plan_from_dance", "realise_plan", "plan_report", "locality_margin", "fill_anchors",
           "plan_json", "plan_from_json", "load_plan", "save_plan", "entry_frames", "chunks"]


def save_plan(plan: Choreography, graph, path: str | Path, *, force: bool = False) -> Path:
    """Write ``plan.json`` atomically (OutputExistsError without ``force``)."""
    text = json.dumps(plan_json(plan, graph), indent=1, allow_nan=False) + "\n"
    atomic_write_text(path, text, force=force)
    return Path(path)


def _need(d: Any, key: str, kind, where: str):
    if not isinstance(d, dict) or key not in d:
        raise InputError(f"{where}: missing field {key!r}")
    v = d[key]
    if kind is float:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    elif kind is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
    else:
        ok = isinstance(v, kind)
    if not ok:
        raise InputError(f"{where}: field {key!r} has the wrong type ({type(v).__name__})")
    return v


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def plan_from_json(data: Any, *, where: str = "plan.json") -> Choreography:
    """Validate and read ``plan.json``'s content (one-line InputError naming the field)."""
    if not isinstance(data, dict):
        raise InputError(f"{where}: not a JSON object")
    if data.get("format") != PLAN_FORMAT:
        raise InputError(f"{where}: field 'format' is {data.get('format')!r}, "
                         f"not {PLAN_FORMAT!r}")
    if data.get("version") != PLAN_VERSION:
        raise InputError(f"{where}: field 'version' is {data.get('version')!r}; this "
                         f"dancegraph reads version {PLAN_VERSION}")
    song = _need(data, "song", dict, where)
    for k, kind in (("path", str), ("sha256", str), ("duration", float)):
        _need(song, k, kind, f"{where}: song")
    if not song["duration"] > 0:
        raise InputError(f"{where}: field 'song.duration' must be positive (seconds), "
                         f"got {song['duration']!r}")
    beats = _need(data, "beats", dict, where)
    times = _need(beats, "times", list, f"{where}: beats")
    if len(times) < 2 or not all(isinstance(t, (int, float)) for t in times) or \
            any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise InputError(f"{where}: field 'beats.times' must be at least two increasing times")
    if any(isinstance(t, bool) or not math.isfinite(t) for t in times) or times[0] < 0 or \
            times[-1] > song["duration"] + END_TOLERANCE:
        raise InputError(f"{where}: field 'beats.times' must lie in the song "
                         f"(0-{song['duration']:.3f} s)")
    downbeats = beats.get("downbeats", [])
    if not isinstance(downbeats, list) or not all(_finite(t) for t in downbeats):
        raise InputError(f"{where}: field 'beats.downbeats' must be a list of times")
    if not _finite(beats.get("bpm", 0.0)):
        raise InputError(f"{where}: field 'beats.bpm' must be a number")
    edits = data.get("tempo_edits", [])
    if not isinstance(edits, list):
        raise InputError(f"{where}: field 'tempo_edits' must be a list of START-END:RATE")
    for k, text in enumerate(edits):
        try:
            parse_edit(text if isinstance(text, str) else repr(text))
        except InputError as exc:
            raise InputError(f"{where}: field 'tempo_edits[{k}]': {exc}") from None
    graph = _need(data, "graph", dict, where)
    _need(graph, "key", str, f"{where}: graph")
    _need(graph, "format", int, f"{where}: graph")
    search = _need(data, "search", dict, where)
    params = _need(search, "params", dict, f"{where}: search")
    try:
        p = SearchParams.from_kwargs(params)
    except InputError as exc:
        raise InputError(f"{where}: field 'search.params': {exc}") from None
    seed = _need(search, "seed", int, f"{where}: search")
    fps = _need(data, "fps", float, where)
    if fps <= 0:
        raise InputError(f"{where}: field 'fps' must be positive")
    sets_raw = _need(data, "sets", list, where)
    sets = []
    prev = 0
    for i, s in enumerate(sets_raw):
        if (not isinstance(s, list) or len(s) != 3 or not all(isinstance(v, int) for v in s[:2])
                or not _finite(s[2]) or s[0] != prev or not s[0] < s[1] <= len(times) - 1):
            raise InputError(f"{where}: field 'sets[{i}]' must be [start, stop, intensity] "
                             f"continuing the previous set (start {prev})")
        sets.append((int(s[0]), int(s[1]), float(s[2])))
        prev = s[1]
    if sets and prev != len(times) - 1:
        raise InputError(f"{where}: field 'sets' must cover every beat interval "
                         f"(they end at beat {prev} of {len(times) - 1})")
    segs = _need(data, "segments", list, where)
    if not segs:
        raise InputError(f"{where}: field 'segments' is empty")
    entries = []
    for i, d in enumerate(segs):
        w = f"{where}: segments[{i}]"
        seg = _need(d, "segment", int, w)
        st = _need(d, "set", int, w)
        if not -1 <= st < len(sets):
            raise InputError(f"{w}: field 'set' is {st}, not a beat set (-1..{len(sets) - 1})")
        pl = _need(d, "place", list, w)
        if len(pl) != 3 or not all(map(_finite, pl)):
            raise InputError(f"{w}: field 'place' must be [theta, x, z]")
        anchors = d.get("anchors")
        if anchors is not None:
            if not isinstance(anchors, list) or not all(
                    isinstance(a, list) and len(a) == 2 and all(map(_finite, a))
                    for a in anchors):
                raise InputError(f"{w}: field 'anchors' must be a list of [frame, time]")
            anchors = tuple((float(a[0]), float(a[1])) for a in anchors)
        blend = d.get("blend")
        if seg < 0:
            if not isinstance(blend, dict):
                raise InputError(f"{w}: field 'blend' is needed for a fresh blend (segment -1)")
            try:
                blend = Blend(**{k: (int(blend[k]) if k in ("source", "target", "k", "a0", "b0")
                                     else float(blend[k]))
                                 for k in ("source", "target", "theta", "x0", "z0", "k",
                                           "a0", "b0")})
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{w}: field 'blend' must hold source, target, theta, x0, z0, "
                                 "k, a0, b0") from None
        else:
            blend = None
        drift = d.get("drift")
        if drift is not None:
            if not isinstance(drift, list) or len(drift) != 7 or not all(map(_finite, drift)):
                raise InputError(f"{w}: field 'drift' must be 7 numbers")
            drift = tuple(float(v) for v in drift)
        slopes = []
        for key in ("start_slope", "end_slope"):
            v = d.get(key)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                      and math.isfinite(v) and v > 0):
                raise InputError(f"{w}: field {key!r} must be a positive number or null")
            slopes.append(None if v is None else float(v))
        style = d.get("style")
        if style is not None and not isinstance(style, str):
            raise InputError(f"{w}: field 'style' must be a string or null")
        pinned = d.get("pinned", False)
        if not isinstance(pinned, bool):
            raise InputError(f"{w}: field 'pinned' must be true or false")
        entries.append(Entry(
            segment=seg, set=st, beat_start=_need(d, "beat_start", int, w),
            beat_end=_need(d, "beat_end", int, w), place=tuple(float(v) for v in pl),
            origin=_need(d, "origin", int, w), anchors=anchors, pinned=pinned, style=style,
            drift=drift, blend=blend, start_slope=slopes[0], end_slope=slopes[1],
            t_start=float(_need(d, "t_start", float, w)),
            t_end=float(_need(d, "t_end", float, w)), sigma=float(_need(d, "sigma", float, w))))
    for i, e in enumerate(entries):
        if e.set >= 0 and (e.beat_start, e.beat_end) != sets[e.set][:2]:
            raise InputError(f"{where}: segments[{i}]: field 'beat_start'/'beat_end' "
                             f"({e.beat_start}-{e.beat_end}) disagree with set {e.set}")
    # the sets' segments in order, each set filled; the calm start and settle (set -1)
    # only before the first set and after the last
    placed = [i for i, e in enumerate(entries) if e.set >= 0]
    for i in range(placed[0] if placed else 0, placed[-1] + 1 if placed else 0):
        prev_set = entries[i - 1].set if i > 0 else 0
        if entries[i].set < 0 or not prev_set <= entries[i].set <= prev_set + 1 or \
                (i == placed[0] and entries[i].set != 0):
            raise InputError(f"{where}: segments[{i}]: field 'set' is {entries[i].set}: the "
                             "segments must fill the beat sets in order, each set at least once")
    if sets and (not placed or entries[placed[-1]].set != len(sets) - 1):
        raise InputError(f"{where}: field 'segments' does not fill every beat set (the last "
                         f"filled is {entries[placed[-1]].set if placed else 'none'} of "
                         f"0..{len(sets) - 1})")
    return Choreography(
        song={"path": song["path"], "sha256": song["sha256"],
              "duration": float(song["duration"])},
        beats=tuple(float(t) for t in times), beats_source=str(beats.get("source", "")),
        downbeats=tuple(float(t) for t in downbeats),
        bpm=float(beats.get("bpm", 0.0)), tempo_edits=tuple(edits),
        graph={"key": graph["key"], "format": graph["format"]}, params=p.as_dict(),
        seed=int(seed), fps=float(fps), sets=tuple(sets), entries=tuple(entries),
        music=str(data.get("music", "")), notes=tuple(data.get("notes", [])))


def load_plan(path: str | Path, graph=None) -> Choreography:
    """Read and validate ``plan.json``.

    With ``graph`` the plan is checked against it (another graph is refused), each
    segment id must exist, and the derived fields (times, σ) are recomputed from the
    anchors: a mismatch is a warning (the recomputed values are used).

    Raises
    ------
    InputError
        A missing file, bad JSON, or a bad field (the message names it).
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text("utf-8-sig"))        # a byte-order mark is no error
    except FileNotFoundError:
        raise InputError("no such file", path=p) from None
    except IsADirectoryError:  # `dancegraph plan OUT/`
        inside = p / "plan.json"
        raise InputError("is a folder, not a plan"
                         + (f"; give {inside}" if inside.is_file() else ""), path=p) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a plan (bad JSON: {exc})", path=p) from None
    plan = plan_from_json(data, where=str(p))
    if graph is not None:
        try:
            check_graph(plan, graph)
        except InputError as exc:  # name the plan, and the option that gives the library
            raise InputError(f"{exc.reason} (--library)", path=p) from None
        for i, e in enumerate(plan.entries):
            if e.blend is None and not 0 <= e.segment < len(graph.segments):
                raise InputError(f"{p}: segments[{i}]: field 'segment' is {e.segment}, not a "
                                 f"segment of the graph (0..{len(graph.segments) - 1})")
            b, n = e.blend, len(graph.root_positions)
            if b is not None and not (
                    b.k >= 1 and 0 <= b.a0 <= n - b.k and 0 <= b.b0 <= n - b.k
                    and 0 <= b.source < len(graph.segments)
                    and 0 <= b.target < len(graph.segments)):
                raise InputError(f"{p}: segments[{i}]: field 'blend' does not fit the graph "
                                 f"(source and target in 0..{len(graph.segments) - 1}, k >= 1, "
                                 f"a0 and b0 + k within its {n} frames)")
            clip = data["segments"][i].get("clip")
            if clip is not None and clip != entry_labels(graph, e)["clip"]:
                raise InputError(f"{p}: segments[{i}]: field 'clip' is {clip!r}, but segment "
                                 f"{e.segment} plays {entry_labels(graph, e)['clip']!r} (the "
                                 "segment number decides: see `dancegraph plan --candidates`)")
        if all(e.anchors is not None for e in plan.entries):
            for idx in chunks(plan, graph):  # a time map's anchors: times must increase
                last = -math.inf
                for i in idx:
                    for _, t in plan.entries[i].anchors:
                        if not t > last:
                            raise InputError(f"{p}: segments[{i}]: field 'anchors': the "
                                             "times must increase through the plan")
                        last = t
            bounds = entry_bounds(plan, graph, chunk_maps(plan, graph))
            fresh = with_derived(plan, graph, bounds)
            bad = [i for i, (a, b) in enumerate(zip(plan.entries, fresh.entries, strict=True))
                   if abs(a.t_start - b.t_start) > 2e-6 or abs(a.sigma - b.sigma) > 2e-6]
            if bad:
                warnings.warn(f"{p}: the times or sigma of segments {bad[:5]} do not match "
                              "what the plan plays; using the recomputed values", stacklevel=2)
            plan = fresh
    return plan


def _digest(plan: Choreography) -> str:
    """A short hash of the plan's JSON (for logs and tests)."""
    return hashlib.sha256(json.dumps(plan.to_json(), sort_keys=True).encode()).hexdigest()[:16]
