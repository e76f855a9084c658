"""Directing a finished dance from the page: its plan, edits, and motion deltas.

A :class:`DanceSession` is made for each finished dance (the server keeps the last ones,
:class:`Sessions`). It holds the plan versions the page has made (``0`` is the dance
itself), the :class:`~dancegraph.synth.choreography.Realised` of the most recent ones,
and the graph. An edit (:meth:`DanceSession.edit`: regenerate a range, with a style or
not, pin, unpin, replace a segment, retime after a tempo edit) starts from a version the
page names (``base``: after an undo the page is at an older version, and the server
realises from there) and answers only the frames it changed
(:meth:`~dancegraph.synth.choreography.realise_plan` with ``previous=``), as float32
BVH channel values (:func:`bvh_channels`, the very numbers ``dance.bvh`` holds before
they are printed): the page writes them into its copy in place. Undo and redo happen in
the page alone.

Wire format of a motion answer (:func:`pack`): a little-endian uint32 header length,
the JSON header, zero padding to a multiple of 4 bytes, then ``frames × channels``
float32 values in row order.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._util import to_jsonable
from ..errors import InputError
from ..motion.bvh_write import channel_values, file_channels, file_offsets, hierarchy_order
from ..motion.skeleton import Motion
from ..synth import edit as ed
from ..synth.choreography import Choreography, Realised, realise_plan
from ..synth.plandata import entry_labels
from .handler import HTTPError

__all__ = ["DanceSession", "Sessions", "bvh_channels", "channel_layout", "pack", "OPS"]

#: The edits the page may ask for.
OPS = ("regenerate", "pin", "unpin", "replace", "retime")
#: Realisations kept per session (the newest; an older base is realised again).
KEEP_REALISED = 3


# --------------------------------------------------------------------------- channels


def channel_layout(motion: Motion) -> list[dict[str, Any]]:
    """The joints with channels, in the BVH's column order: name, channels, offset
    (file units, the file's up axis), as ``dance.bvh`` writes them."""
    sk = motion.skeleton
    offsets = file_offsets(sk)
    chans = file_channels(motion)
    return [{"name": sk.names[j], "channels": list(chans[j]),
             "offset": [float(v) for v in offsets[j]]}
            for j in hierarchy_order(sk) if chans[j]]


def bvh_channels(motion: Motion, start: int = 0, stop: int | None = None) -> np.ndarray:
    """The BVH frame values of frames ``[start, stop)``: float32 ``[frames, channels]``.

    The same numbers :func:`dancegraph.motion.bvh.format_bvh` prints (degrees, file
    units, the file's up axis, the columns of :func:`channel_layout`), before printing.
    """
    return np.ascontiguousarray(channel_values(motion, start, stop), dtype=np.float32)


def _differing(a: Motion, b: Motion) -> tuple[int, int]:
    """The frames where two motions of one length differ: ``[first, last + 1)``.

    (Foot locking re-solves whole contact runs around an edit, so the frames that differ
    reach beyond the realisation's ``changed`` range: compare the played motions.)
    """
    d = np.any(a.rotations != b.rotations, axis=(1, 2)) | \
        np.any(a.root_positions != b.root_positions, axis=1)
    idx = np.flatnonzero(d)
    return (int(idx[0]), int(idx[-1]) + 1) if len(idx) else (0, 0)


def frames_hash(data: np.ndarray) -> str:
    """SHA-256 (hex) of float32 channel values, as the page hashes its copy."""
    return hashlib.sha256(np.ascontiguousarray(data, dtype="<f4").tobytes()).hexdigest()


def pack(header: dict[str, Any], data: np.ndarray) -> bytes:
    """A motion answer: uint32 header length, JSON header, padding, float32 values."""
    try:  # the headers made here hold plain Python values: no walk over the plan
        head = json.dumps(header, allow_nan=False).encode("utf-8")
    except (TypeError, ValueError):  # numpy scalars, NaN: the general conversion
        head = json.dumps(to_jsonable(header), allow_nan=False).encode("utf-8")
    pad = (-(4 + len(head))) % 4
    return (struct.pack("<I", len(head) + pad) + head + b" " * pad
            + np.ascontiguousarray(data, dtype="<f4").tobytes())


# --------------------------------------------------------------------------- sessions


@dataclass
class DanceSession:
    """The editable state of one finished dance (see the module docstring).

    Parameters
    ----------
    dance_id : str
        The dance job's id.
    song_id : str
        The song danced to.
    graph : MotionGraph
    plan : Choreography
        The dance's plan (``plan.json``).
    lock_feet : bool
        Whether the dance locks its feet (edits realise the same way).
    """

    dance_id: str
    song_id: str
    graph: Any
    plan: Choreography
    lock_feet: bool = True
    plans: dict[int, Choreography] = field(default_factory=dict)
    songs: dict[int, str] = field(default_factory=dict)
    real: OrderedDict[int, tuple[Realised, np.ndarray]] = field(default_factory=OrderedDict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    layout: list[dict[str, Any]] = field(default_factory=list)
    styles: list[str] = field(default_factory=list)
    _summaries: dict[int, dict[str, Any]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        real = realise_plan(self.plan, self.graph, lock_feet=self.lock_feet)
        self.plans[0] = real.plan
        self.songs[0] = self.song_id
        self._keep(0, real, bvh_channels(real.motion))
        self.layout = channel_layout(real.motion)
        self.styles = sorted({s for s in ed.segment_styles(self.graph) if s})

    # -- versions -----------------------------------------------------------------------
    def _check(self, v: int) -> Choreography:
        plan = self.plans.get(int(v))
        if plan is None:
            raise HTTPError(404, f"dance {self.dance_id} has no plan version {v}")
        return plan

    def realised(self, v: int) -> tuple[Realised, np.ndarray]:
        """The realisation of version ``v`` and its channels (kept, or realised again
        from its plan)."""
        plan = self._check(v)
        item = self.real.get(v)
        if item is None:
            real = realise_plan(plan, self.graph, lock_feet=self.lock_feet)
            item = (real, bvh_channels(real.motion))
            self._keep(v, *item)
        self.real.move_to_end(v)
        return item

    def _keep(self, v: int, real: Realised, chan: np.ndarray) -> None:
        self.real[v] = (real, chan)
        self.real.move_to_end(v)
        while len(self.real) > KEEP_REALISED:
            self.real.popitem(last=False)

    def summary(self, v: int) -> dict[str, Any]:
        """What the page's timeline shows of version ``v`` (made once per version: plans
        are immutable)."""
        plan = self._check(v)
        got = self._summaries.get(int(v))
        if got is None:
            got = self._summaries[int(v)] = self._summary(int(v), plan)
        return got

    def _summary(self, v: int, plan: Choreography) -> dict[str, Any]:
        segs = []
        for i, e in enumerate(plan.entries):
            lab = entry_labels(self.graph, e)
            segs.append({"i": i, "t_start": round(e.t_start, 4), "t_end": round(e.t_end, 4),
                         "clip": lab["clip"], "kind": lab["kind"],
                         "transition": lab["transition"], "segment": e.segment,
                         "fresh": e.blend is not None, "style": e.style, "pinned": e.pinned,
                         "sigma": round(e.sigma, 4), "set": e.set,
                         "beat_start": e.beat_start, "beat_end": e.beat_end})
        return {"dance": self.dance_id, "version": int(v), "song": self.songs[v],
                "seed": plan.seed, "fps": plan.fps, "n_frames": plan.n_frames,
                "duration": plan.duration, "beats": [round(t, 4) for t in plan.beats],
                "downbeats": [round(t, 4) for t in plan.downbeats], "bpm": plan.bpm,
                "tempo_edits": list(plan.tempo_edits), "segments": segs,
                "styles": self.styles}

    def motion(self, v: int) -> bytes:
        """The whole motion of version ``v`` as a packed answer (with the layout)."""
        real, data = self.realised(v)
        header = {"version": int(v), "changed": [0, len(data)], "n_frames": len(data),
                  "full": True, "layout": self.layout, "fps": real.plan.fps,
                  "hash": frames_hash(data), "plan": self.summary(v)}
        return pack(header, data)

    def candidates(self, v: int, i: int) -> tuple[list[dict[str, Any]], int]:
        """What fits at entry ``i`` of version ``v`` (:func:`dancegraph.synth.edit.candidates`),
        the best ones listed, and how many fit in all."""
        plan = self._check(v)
        out = ed.candidates(plan, i, graph=self.graph)
        g = self.graph
        listed = []
        for c in out:
            item = {k: c[k] for k in ("segment", "clip", "kind", "sigma", "join")}
            seg = g.segments[int(c["segment"])]      # where in its clip it plays from
            item["clip_time"] = [round(seg.start / g.fps, 2), round(seg.stop / g.fps, 2)]
            listed.append(item)
        return listed, int(out.total)

    # -- edits --------------------------------------------------------------------------
    def edit(self, base: int, op: str, args: dict[str, Any], *,
             retimed: tuple[Choreography, str] | None = None) -> bytes:
        """Apply ``op`` to version ``base``; the packed answer (changed frames only).

        ``retimed`` is the new plan and song of a ``retime`` (made by the app, which owns
        the songs). An edit that cannot be satisfied raises (SearchError, InputError)
        and adds no version.
        """
        t0, c0 = time.perf_counter(), time.thread_time()
        plan = self._check(base)
        song = self.songs[base]
        if op == "regenerate":
            a, b = float(args["t0"]), float(args["t1"])
            if not (math.isfinite(a) and math.isfinite(b)) or not 0 <= a < b:
                raise HTTPError(400, "a regenerate needs 0 <= t0 < t1 (seconds)")
            style = args.get("style") or None
            if style is not None and style not in self.styles:
                raise InputError(f"unknown style {style!r}; the library has "
                                 + (", ".join(self.styles) or "no style tags"))
            new = ed.regenerate(plan, a, b, seed=int(args["seed"]), graph=self.graph,
                                style=style)
        elif op in ("pin", "unpin"):
            idx = [int(i) for i in args["i"]]
            new = (ed.pin if op == "pin" else ed.unpin)(plan, *idx)
        elif op == "replace":
            new = ed.replace(plan, int(args["i"]), int(args["segment"]), graph=self.graph)
        elif op == "retime" and retimed is not None:
            new, song = retimed
        else:
            raise HTTPError(400, f"unknown edit {op!r} (use {', '.join(OPS)})")
        t_plan, c_plan = time.perf_counter(), time.thread_time()
        prev, prev_chan = self.realised(base)
        real = realise_plan(new, self.graph, lock_feet=self.lock_feet, previous=prev)
        t_real, c_real = time.perf_counter(), time.thread_time()
        n = real.motion.n_frames
        full = n != prev.motion.n_frames
        f0, f1 = (0, n) if full else _differing(prev.motion, real.motion)
        data = bvh_channels(real.motion, f0, f1)
        if full:
            whole = data
        else:  # the frames outside the changed range are the base's, byte for byte
            whole = prev_chan.copy()
            whole[f0:f1] = data
        v = max(self.plans) + 1
        self.plans[v] = real.plan
        self.songs[v] = song
        self._keep(v, real, whole)
        header = {"version": v, "base": int(base), "op": op, "changed": [int(f0), int(f1)],
                  "n_frames": n, "full": full, "plan": self.summary(v),
                  "hash": frames_hash(whole),
                  "server_ms": {"plan": round(1000 * (t_plan - t0), 1),
                                "realise": round(1000 * (t_real - t_plan), 1),
                                "total": round(1000 * (time.perf_counter() - t0), 1)},
                  "server_cpu_ms": {"plan": round(1000 * (c_plan - c0), 1),
                                    "realise": round(1000 * (c_real - c_plan), 1),
                                    "total": round(1000 * (time.thread_time() - c0), 1)}}
        return pack(header, data)


class Sessions:
    """The dance sessions of a server: the newest ``limit`` finished dances."""

    def __init__(self, limit: int = 8) -> None:
        self.limit = int(limit)
        self._items: OrderedDict[str, DanceSession] = OrderedDict()
        self._lock = threading.Lock()

    def add(self, session: DanceSession) -> None:
        with self._lock:
            self._items[session.dance_id] = session
            while len(self._items) > self.limit:
                self._items.popitem(last=False)

    def get(self, dance_id: str) -> DanceSession:
        """The session of ``dance_id`` (HTTP 404 when unknown or dropped)."""
        with self._lock:
            s = self._items.get(dance_id)
            if s is not None:
                self._items.move_to_end(dance_id)
        if s is None:
            raise HTTPError(404, f"no editable dance {dance_id} (dance again to edit it)")
        return s
