"""The plan of a dance as data: :class:`Choreography` and its entries.

* :class:`Blend`, :class:`Entry`, :class:`Choreography`: the choices that make a dance
  and what is needed to play them again exactly (frozen: every edit returns a new plan).
* :func:`graph_identity`, :func:`check_graph`, :func:`check_song`: a plan belongs to one
  graph and one song file.
* :func:`plan_from_dance`: the plan of a dance :func:`~dancegraph.synth.search.choreograph`
  made; :func:`plan_json`: its ``plan.json`` content with the graph's labels.
* :func:`entry_frames`, :func:`entry_motion`, :func:`chunks`, :func:`entry_spans`,
  :func:`start_transform`, :func:`path_places`: what an entry plays, and how entries
  group into chunks (one source-frame numbering) and spans (what they fill).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..graph.blend import _blend, _blend_tracks
from ..graph.fileformat import FORMAT_VERSION
from ..graph.store import graph_key
from ..graph.walk import compose, place
from ..motion.kinematics import root_yaw
from ..motion.skeleton import Motion
from .params import SearchParams
from .plan import BeatSet
from .warp import segment_motion

__all__ = ["PLAN_FORMAT", "PLAN_VERSION", "Blend", "Entry", "Choreography", "graph_identity",
           "check_graph", "check_song", "plan_from_dance", "plan_json", "entry_labels",
           "entry_frames", "entry_motion", "chunks", "entry_spans", "start_transform",
           "path_places"]


PLAN_FORMAT = "dancegraph-plan"


PLAN_VERSION = 1


@dataclass(frozen=True)
class Blend:
    """A fresh blend: a join that is not a graph edge, with what rebuilds it.

    The blend plays ``k`` frames: the source segment's clip frames ``a0 .. a0+k-1``
    (graph frame arrays) blended with the target's ``b0 .. b0+k-1`` aligned by
    ``T(theta, x0, z0)``, in the source's coordinates (as a graph transition).
    """

    source: int
    target: int
    theta: float
    x0: float
    z0: float
    k: int
    a0: int
    b0: int


@dataclass(frozen=True)
class Entry:
    """One played segment of a plan (or a fresh blend, ``segment == -1``).

    Choice fields: ``segment``, ``set``, ``beat_start``/``beat_end``, ``pinned``,
    ``style``, ``blend``. Realisation fields: ``place`` (its floor transform θ, x, z),
    ``origin`` (its first frame in its chunk's source numbering), ``anchors`` (the time
    map's anchors ``(source frame, seconds)`` inside it; None: computed when realised),
    ``drift`` (a floor correction eased over it, see :func:`apply_drift`),
    ``start_slope``/``end_slope`` (the smooth time map's slope, source frames per second,
    held at its first/last frame: an edit next to a kept entry keeps the slope the map had
    there, so the kept entry's frames do not depend on the new ones; None: PCHIP's).
    Derived (recomputed when realised): ``t_start``, ``t_end``, ``sigma``.
    """

    segment: int
    set: int
    beat_start: int
    beat_end: int
    place: tuple[float, float, float]
    origin: int
    anchors: tuple[tuple[float, float], ...] | None = None
    pinned: bool = False
    style: str | None = None
    drift: tuple[float, ...] | None = None
    blend: Blend | None = None
    start_slope: float | None = None
    end_slope: float | None = None
    t_start: float = 0.0
    t_end: float = 0.0
    sigma: float = 1.0


@dataclass(frozen=True)
class Choreography:
    """The plan of a dance: every choice that makes it, as data.

    Attributes
    ----------
    song : dict
        ``path``, ``sha256``, ``duration`` (s) of the music danced to (the edited song
        when tempo edits were applied).
    beats : tuple of float
        The beat times in use (s); ``beats_source`` says where they came from.
    downbeats : tuple of float
    bpm : float
    tempo_edits : tuple of str
        ``START-END:RATE`` edits applied to the original song (already in ``song``).
    graph : dict
        ``key`` (:func:`~dancegraph.graph.store.graph_key`) and ``format``
        (the graph file-format version).
    params : dict
        :class:`SearchParams` as a dict.
    seed : int
    fps : float
        Output frame rate.
    sets : tuple of (int, int, float)
        Beat sets: start beat, stop beat, music intensity.
    entries : tuple of Entry
        The played segments, in order (calm start and settle included, ``set == -1``).
    music : str
        The name in the report.
    """

    song: dict
    beats: tuple[float, ...]
    beats_source: str
    downbeats: tuple[float, ...]
    bpm: float
    tempo_edits: tuple[str, ...]
    graph: dict
    params: dict
    seed: int
    fps: float
    sets: tuple[tuple[int, int, float], ...]
    entries: tuple[Entry, ...]
    music: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)

    # -- views -------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Seconds of music."""
        return float(self.song["duration"])

    @property
    def n_frames(self) -> int:
        """Output frames: ``round(duration * fps)`` (at least 1)."""
        return max(1, int(round(self.duration * self.fps)))

    @property
    def search_params(self) -> SearchParams:
        """The :class:`SearchParams` of the plan."""
        return SearchParams.from_kwargs(self.params)

    def beat_sets(self) -> list[BeatSet]:
        """The beat sets as :class:`BeatSet` (times from :attr:`beats`)."""
        t = self.beats
        return [BeatSet(a, b, float(t[a]), float(t[b]), float(z)) for a, b, z in self.sets]

    def replace(self, **changes: Any) -> Choreography:
        """A copy with ``changes`` (plans are immutable)."""
        return dataclasses.replace(self, **changes)

    # -- JSON ---------------------------------------------------------------------------
    def to_json(self) -> dict:
        """The ``plan.json`` content (see :func:`load_plan` for the schema)."""
        segs = []
        for e in self.entries:
            d: dict[str, Any] = {
                "set": e.set, "t_start": round(e.t_start, 6), "t_end": round(e.t_end, 6),
                "beat_start": e.beat_start, "beat_end": e.beat_end,
            }
            d.update({"sigma": round(e.sigma, 6), "segment": e.segment, "style": e.style,
                      "pinned": e.pinned, "place": list(e.place), "origin": e.origin,
                      "anchors": None if e.anchors is None else [list(a) for a in e.anchors]})
            if e.drift is not None:
                d["drift"] = list(e.drift)
            for key in ("start_slope", "end_slope"):
                if getattr(e, key) is not None:
                    d[key] = getattr(e, key)
            if e.blend is not None:
                d["blend"] = dataclasses.asdict(e.blend)
            segs.append(d)
        return {
            "format": PLAN_FORMAT, "version": PLAN_VERSION,
            "song": dict(self.song), "music": self.music,
            "beats": {"times": list(self.beats), "source": self.beats_source,
                      "downbeats": list(self.downbeats), "bpm": self.bpm},
            "tempo_edits": list(self.tempo_edits),
            "graph": dict(self.graph),
            "search": {"params": _jsonable(self.params), "seed": self.seed},
            "fps": self.fps,
            "sets": [[a, b, z] for a, b, z in self.sets],
            "segments": segs,
            "notes": list(self.notes),
        }


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def entry_labels(graph, e: Entry) -> dict:
    """The report keys of an entry that come from the graph: clip, frames, kind."""
    if e.blend is not None:
        src, dst = graph.segments[e.blend.source], graph.segments[e.blend.target]
        return {"clip": f"{graph.clip_names[src.clip]}->{graph.clip_names[dst.clip]} (fresh)",
                "frame_start": int(src.src_stop), "frame_end": int(dst.src_start),
                "kind": "tiny", "transition": True}
    seg = graph.segments[e.segment]
    return {"clip": seg.label if seg.transition else graph.clip_names[seg.clip],
            "frame_start": int(seg.src_start), "frame_end": int(seg.src_stop),
            "kind": seg.kind, "transition": bool(seg.transition)}


def plan_json(plan: Choreography, graph) -> dict:
    """:meth:`Choreography.to_json` with each segment's clip, frames and kind filled in."""
    out = plan.to_json()
    order = ["set", "t_start", "t_end", "beat_start", "beat_end", "clip", "frame_start",
             "frame_end", "kind", "transition", "sigma"]
    segs = []
    for d0, e in zip(out["segments"], plan.entries, strict=True):
        lab = entry_labels(graph, e)
        d = {k: (lab[k] if k in lab else d0[k]) for k in order}
        d.update({k: v for k, v in d0.items() if k not in order})
        segs.append(d)
    out["segments"] = segs
    return out


def graph_identity(graph) -> dict:
    """``{"key": graph_key, "format": FORMAT_VERSION}`` of a graph."""
    return {"key": graph_key(graph.library, graph.build_params), "format": FORMAT_VERSION}


def check_graph(plan: Choreography, graph) -> None:
    """Refuse a plan made with another graph (a one-line InputError)."""
    have = graph_identity(graph)
    want = plan.graph
    if want.get("format") != have["format"] or want.get("key") != have["key"]:
        raise InputError(
            f"the plan was made with another motion graph (key {want.get('key')}, format "
            f"{want.get('format')}); this library's graph is {have['key']} (format "
            f"{have['format']}): another library, other build options or another "
            "dancegraph version made it; use the library (or graph file) the plan was made "
            "with")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_song(plan: Choreography, path: str | Path | None = None) -> Path:
    """The plan's song file, refusing one whose content changed (one-line InputError)."""
    p = Path(path if path is not None else plan.song["path"])
    if not p.is_file():
        raise InputError("the plan's song is missing (moved? put it back, or set the "
                         "plan.json's song.path to where it is now)", path=p)
    if _sha256(p) != plan.song.get("sha256"):
        raise InputError("the song changed since the plan was made (sha256 differs); "
                         "make a new dance", path=p)
    return p


def entry_frames(graph, e: Entry) -> int:
    """Frames (at graph fps) an entry plays."""
    return int(e.blend.k) if e.blend is not None else int(graph.segments[e.segment].n_frames)


def entry_motion(graph, e: Entry) -> Motion:
    """The entry's frames in its own coordinates (a fresh blend rebuilt)."""
    if e.blend is None:
        return segment_motion(graph, e.segment)
    b = e.blend
    rp, rot = _blend(graph.root_positions, graph.rotations, np.array([b.a0]), np.array([b.b0]),
                     np.array([b.theta]), np.array([b.x0]), np.array([b.z0]), int(b.k))
    tr = (None if graph.translations is None else
          _blend_tracks(graph.translations, np.array([b.a0]), np.array([b.b0]), int(b.k))[0])
    return Motion(graph.skeleton, graph.fps, rp[0], rot[0], name="fresh blend",
                  translation_joints=graph.translation_joints if tr is not None else (),
                  translations=tr)


def start_transform(graph, first: int) -> tuple[float, float, float]:
    """The transform :func:`~dancegraph.synth.warp.assemble_source` starts a path with:
    its first segment's first frame at the floor origin, facing +Z."""
    m = segment_motion(graph, first)
    yaw0 = float(root_yaw(m[0:1])[0])
    theta0 = -yaw0
    c, s = math.cos(theta0), math.sin(theta0)
    x, z = m.root_positions[0, 0], m.root_positions[0, 2]
    return (theta0, -(c * x + s * z), -(-s * x + c * z))


def path_places(graph, path: list[int]) -> list[tuple[float, float, float]]:
    """Per segment of ``path`` the floor transform ``assemble_source`` gives it."""
    start = start_transform(graph, path[0])
    return [compose(start, w) for w in place(graph, path)]


def plan_from_dance(dance, graph, *, beats, sets: list[BeatSet], seed: int, params: SearchParams,
                    fps: float, duration: float, song: dict, beats_source: str = "",
                    tempo_edits: tuple[str, ...] = (), music: str = "",
                    times: np.ndarray | None = None) -> Choreography:
    """The plan of a dance :func:`~dancegraph.synth.search.choreograph` made.

    Parameters
    ----------
    dance : Dance
        Its ``path`` and ``report["segments"]`` (each segment's set and beats).
    graph : MotionGraph
    beats : Beats
        The beats danced to (``times`` inside the song, ``downbeats``, ``bpm``).
    sets : list of BeatSet
        The beat sets the dance filled.
    seed : int
    params : SearchParams
    fps, duration : float
    song : dict
        ``path``, ``sha256``, ``duration``.
    beats_source, tempo_edits, music
        As recorded in the plan.
    times : ndarray, optional
        The beat times danced to, unrounded (default: the report's, rounded to 1 µs;
        give them to play the plan exactly as the dance).

    Returns
    -------
    Choreography
        With the anchors of its one chunk left to the realisation, which computes them
        exactly as :func:`~dancegraph.synth.warp.realise` does.
    """
    rows = dance.report["segments"]
    path = [int(i) for i in dance.path]
    if len(rows) != len(path):
        raise InputError("the dance's report and path disagree")
    # fresh blends the search played (--repeats vary) are transitions of the graph the
    # dance was played on, numbered after this graph's segments: they become blend entries
    played = getattr(dance, "played_graph", None) or graph
    places = path_places(played, path)
    n0 = len(graph.segments)
    entries = []
    origin = 0
    for seg, row, pl in zip(path, rows, places, strict=True):
        blend = None
        if seg >= n0:
            s = played.segments[seg]
            r = played.blend.row(seg)
            bl = played.blend
            blend = Blend(int(s.source), int(s.target), float(bl.theta[r]), float(bl.x0[r]),
                          float(bl.z0[r]), int(s.n_frames), int(bl.a0[r]), int(bl.b0[r]))
        entries.append(Entry(segment=-1 if blend is not None else seg, set=int(row["set"]),
                             beat_start=int(row["beat_start"]), beat_end=int(row["beat_end"]),
                             place=tuple(pl), origin=origin, blend=blend,
                             t_start=float(row["t_start"]), t_end=float(row["t_end"]),
                             sigma=float(row["sigma"])))
        origin += int(played.segments[seg].n_frames)
    if times is None:
        times = np.asarray(dance.report["beats"], dtype=np.float64)
    return Choreography(
        song=dict(song), beats=tuple(float(t) for t in times), beats_source=beats_source,
        downbeats=tuple(float(t) for t in getattr(beats, "downbeats", ()) if 0 <= t <= duration),
        bpm=float(beats.bpm), tempo_edits=tuple(tempo_edits), graph=graph_identity(graph),
        params=params.as_dict(), seed=int(seed), fps=float(fps),
        sets=tuple((s.start, s.stop, float(s.intensity)) for s in sets), entries=tuple(entries),
        music=music)


def chunks(plan: Choreography, graph) -> list[list[int]]:
    """Entry indices grouped into chunks (one source-frame numbering each)."""
    out: list[list[int]] = []
    end = None
    for i, e in enumerate(plan.entries):
        if end is None or e.origin != end:
            out.append([])
        out[-1].append(i)
        end = e.origin + entry_frames(graph, e)
    return out


def entry_spans(plan: Choreography, idx: list[int]) -> list[list[int]]:
    """Entry indices grouped by what they fill (a set, the calm start, the settle)."""
    out: list[list[int]] = []
    prev = None
    for i in idx:
        e = plan.entries[i]
        key = (e.set, e.beat_start) if e.set < 0 else e.set
        if prev is None or key != prev:
            out.append([])
        out[-1].append(i)
        prev = key
    return out
