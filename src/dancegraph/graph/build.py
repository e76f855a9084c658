"""The motion graph: key-pose segments joined by natural succession and blended transitions.

Build, in stages (each a function of arrays and parameters)::

    clips ─ resample to fps ─ FK ─ segment (key poses, big/tiny)
          ─ node windows ─ all-pairs distance (blocks) ─ best targets below threshold
          ─ alignment (θ, x0, z0) ─ transition segments ─ largest strongly connected part

Transition semantics (Kovar et al. 2002): a transition leaves segment A at its end node
``e`` and enters segment B at its start node ``s``. Over ``k`` frames it blends A's
natural continuation (A's clip frames ``e .. e+k-1``) with B's lead-in (B's clip frames
``s-k .. s-1``, aligned by ``T(θ, x0, z0)`` into A's coordinates): joint rotations are
slerped and the root position interpolated with the ease-in/out weight
``β(i) = 3u² − 2u³``, ``u = (i+1)/k`` (β = 1 on the last frame, which is B's lead-in
frame ``s-1`` aligned). The played order is A, transition (k frames, a tiny action, in A's
coordinates), B. The node distance compares exactly those two windows.

Optional refinement (``refine=r``, as Kovar takes local minima of the frame distance):
the blend may start up to ``r`` frames after A's end node (those frames of A are played
first, unblended) and end up to ``r`` frames before B's start node (B's remaining lead-in
frames follow, aligned), at the shift with the smallest window distance; the transition
segment then has ``k + pre + post`` frames. Nodes and regular segments do not move.

A blend is rejected when its largest per-frame joint step exceeds twice the largest of
its two source windows plus 2 cm (slerping nearly opposite joint rotations can swing a
limb through the body in one frame although the joint positions matched).

Graph nodes are segments; edges are ``A → A+1`` (natural successor in the clip, always
present), ``A → T`` and ``T → B`` for each transition segment T. An edge's ``(θ, x0, z0)``
places the destination's coordinates into the source's (identity except ``T → B``).

Transitions kept: for each end node, its ``max_out`` nearest start nodes (excluding its
natural successor and start nodes of the same clip whose lead-in window begins less than
``max(k, min_seconds·fps)`` frames from the end node: mere time skips), of those only
the ones with distance at most the threshold: ``threshold`` m² if given, else the
``threshold_percentile``-th percentile of all valid (end, start) pair distances of the
library (estimated from at most 2 million evenly strided pairs). Distances are weighted
mean squared joint distances (weights sum to 1), so ``threshold=0.01`` means 10 cm RMS
after alignment.
"""

from __future__ import annotations

import hashlib
import json
import time
import tracemalloc
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util import atomic_path, cache_dir
from .._util import progress as progress_bar
from ..errors import InputError, LibraryError
from ..motion import quat
from ..motion.kinematics import forward_kinematics, resample, transform_floor
from ..motion.skeleton import Motion, Skeleton
from . import distance as dist
from . import segment as seg

__all__ = ["Segment", "Edges", "MotionGraph", "build_graph", "DEFAULT_PARAMS", "FORMAT_VERSION"]

FORMAT_VERSION = 3

DEFAULT_PARAMS: dict[str, Any] = {
    "min_seconds": 0.25,
    "max_seconds": 2.0,
    "smooth_seconds": 0.1,
    "blend_seconds": 1.0 / 3.0,
    "weights": None,
    "threshold": None,
    "threshold_percentile": 5.0,
    "max_out": 4,
    "big_percentile": 50.0,
    "block": 256,
    "refine": 0,
}


@dataclass(frozen=True)
class Segment:
    """One node of the motion graph.

    Attributes
    ----------
    index : int
        Position in ``graph.segments``.
    clip : int
        Index into ``graph.clip_names`` (for a transition: the source clip A).
    start, stop : int
        Half-open frame range at ``graph.fps`` in the clip's resampled motion; for a
        transition, the range of A's clip after its end node that the blend covers.
    src_start, src_stop : int
        The same range at the clip's native fps.
    kind : str
        ``"big"`` or ``"tiny"`` (transitions are tiny).
    transition : bool
    label : str
        Clip name, or ``"A->B"`` for a transition.
    n_frames : int
        Frames played at ``graph.fps``.
    energy : float
        Mean joint speed over the played frames, m/s (see :mod:`dancegraph.graph.segment`).
    source, target : int
        For a transition: the segment it leaves and the segment it enters; else -1.
    """

    index: int
    clip: int
    start: int
    stop: int
    src_start: int
    src_stop: int
    kind: str
    transition: bool
    label: str
    n_frames: int
    energy: float = 0.0
    source: int = -1
    target: int = -1

    @property
    def big(self) -> bool:
        """True for a big action."""
        return self.kind == "big"


@dataclass(frozen=True)
class Edges:
    """Edge arrays: ``src[e] → dst[e]`` with the transform ``(theta, x0, z0)``."""

    src: np.ndarray
    dst: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray

    def __len__(self) -> int:
        return int(len(self.src))


@dataclass(eq=False)
class MotionGraph:
    """A built motion graph (see the module docstring for the semantics).

    Use :func:`build_graph` to make one and :meth:`load` to read a saved one.

    ``stats`` holds, among others: ``jerk_p95`` / ``jerk_p50`` (percentiles of the
    library's joint jerk at graph fps, m/s³, end sites excluded), ``energy_threshold``
    (m/s, the big/tiny cut), ``segment_energy`` (array, per segment, m/s),
    ``distance_threshold`` (m², the transition cut), ``scc_fraction`` (regular-segment
    frames kept by the pruning / all segmented frames), ``library_fraction`` (kept /
    all clip frames at graph fps, the clips' ends and unsegmentable tails included),
    ``transitions_before_pruning``, ``transitions_rejected_jumpy``, ``build_seconds``
    and the per-stage times.
    """

    fps: float
    skeleton: Skeleton
    clip_names: list[str]
    clip_fps: np.ndarray
    clip_offsets: np.ndarray          # [C+1] into the frame arrays
    root_positions: np.ndarray        # [F, 3] all clips at graph fps, concatenated
    rotations: np.ndarray             # [F, J, 4]
    segments: list[Segment]
    edges: Edges
    blend: dict[str, np.ndarray]      # per transition segment: seg, a0, b0, theta, x0, z0
    stats: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    library: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        order = np.argsort(self.edges.src, kind="stable")
        self._out_order = order
        self._out_start = np.searchsorted(self.edges.src[order], np.arange(len(self.segments) + 1))
        self._edge_of = {(int(s), int(d)): i for i, (s, d)
                         in enumerate(zip(self.edges.src, self.edges.dst, strict=True))}
        self._blend_row = {int(s): i for i, s in enumerate(self.blend["seg"])}

    # -- structure ---------------------------------------------------------------------
    @property
    def blend_frames(self) -> int:
        """``k``: frames of a blended transition."""
        return int(self.params.get("k", 0))

    def successors(self, i: int) -> np.ndarray:
        """Indices into ``edges`` of the edges leaving segment ``i``."""
        return self._out_order[self._out_start[i]:self._out_start[i + 1]]

    def edge(self, src: int, dst: int) -> int:
        """Index of the edge ``src → dst`` (KeyError if there is none)."""
        return self._edge_of[(int(src), int(dst))]

    def edge_transform(self, e: int) -> tuple[float, float, float]:
        """``(θ, x0, z0)`` placing edge ``e``'s destination coordinates into its source's."""
        return (float(self.edges.theta[e]), float(self.edges.x0[e]), float(self.edges.z0[e]))

    def clip_motion(self, c: int) -> Motion:
        """Clip ``c`` resampled to the graph fps (retargeted onto the reference skeleton)."""
        a, b = int(self.clip_offsets[c]), int(self.clip_offsets[c + 1])
        return Motion(self.skeleton, self.fps, self.root_positions[a:b], self.rotations[a:b],
                      name=self.clip_names[c])

    def segment_motion(self, i: int) -> Motion:
        """The ``n_frames`` frames played for segment ``i``, at ``graph.fps``.

        Regular segments are in their clip's coordinates; a transition holds the ``k``
        blended frames following its source's last frame, in the source's coordinates
        (with ``refine``: first ``pre`` unblended frames of the source clip, then the
        blend, then ``post`` frames of the target's lead-in, aligned).
        """
        s = self.segments[i]
        if not s.transition:
            base = int(self.clip_offsets[s.clip])
            a, b = base + s.start, base + s.stop
            return Motion(self.skeleton, self.fps, self.root_positions[a:b],
                          self.rotations[a:b], name=s.label)
        r = self._blend_row[i]
        bl = self.blend
        k = self.blend_frames
        a0, b0 = int(bl["a0"][r]), int(bl["b0"][r])
        pre, post = int(bl["pre"][r]), int(bl["post"][r])
        th, x0, z0 = float(bl["theta"][r]), float(bl["x0"][r]), float(bl["z0"][r])
        rp, rot = _blend(self.root_positions, self.rotations, np.array([a0]), np.array([b0]),
                         np.array([th]), np.array([x0]), np.array([z0]), k)
        rp, rot = rp[0], rot[0]
        if pre or post:   # refined transition: A's own frames before, aligned B's after
            after = transform_floor(
                Motion(self.skeleton, self.fps, self.root_positions[b0 + k:b0 + k + post],
                       self.rotations[b0 + k:b0 + k + post]), th, x0, z0)
            rp = np.concatenate([self.root_positions[a0 - pre:a0], rp, after.root_positions])
            rot = np.concatenate([self.rotations[a0 - pre:a0], rot, after.rotations])
        return Motion(self.skeleton, self.fps, rp, rot, name=s.label)

    def segment_arrays(self) -> dict[str, np.ndarray]:
        """Per-segment arrays: ``clip``, ``n_frames``, ``big``, ``transition``, ``energy``."""
        return {
            "clip": np.array([s.clip for s in self.segments], dtype=np.int64),
            "n_frames": np.array([s.n_frames for s in self.segments], dtype=np.int64),
            "big": np.array([s.big for s in self.segments], dtype=bool),
            "transition": np.array([s.transition for s in self.segments], dtype=bool),
            "energy": np.array([s.energy for s in self.segments], dtype=np.float64),
        }

    def summary(self) -> dict[str, Any]:
        """The figures of ``dancegraph graph info``."""
        arr = self.segment_arrays()
        trans = [s for s in self.segments if s.transition]
        cross = sum(1 for s in trans if self.segments[s.target].clip != s.clip)
        return {
            "clips": len(self.clip_names),
            "clips_in_graph": int(len({s.clip for s in self.segments if not s.transition})),
            "segments": len(self.segments),
            "big": int(arr["big"].sum()),
            "tiny": int((~arr["big"]).sum()),
            "transitions": len(trans),
            "edges": len(self.edges),
            "cross_clip_transitions": int(cross),
            "scc_fraction": float(self.stats.get("scc_fraction", float("nan"))),
            "library_fraction": float(self.stats.get("library_fraction", float("nan"))),
            "fps": self.fps,
            "seconds": float(arr["n_frames"][~arr["transition"]].sum() / self.fps),
            "distance_threshold": float(self.stats.get("distance_threshold", float("nan"))),
            "energy_threshold": float(self.stats.get("energy_threshold", float("nan"))),
            "jerk_p95": float(self.stats.get("jerk_p95", float("nan"))),
            "build_seconds": float(self.stats.get("build_seconds", float("nan"))),
        }

    # -- persistence ---------------------------------------------------------------------
    def save(self, path: str | Path, *, force: bool = True) -> Path:
        """Write the graph to one file (an npz archive with a JSON metadata member).

        Examples
        --------
        >>> graph.save("lib.graph", force=True)        # doctest: +SKIP
        >>> MotionGraph.load("lib.graph").summary()     # doctest: +SKIP
        """
        sk = self.skeleton
        scalar_stats = {k: v for k, v in self.stats.items() if not isinstance(v, np.ndarray)}
        array_stats = {f"stat_{k}": v for k, v in self.stats.items() if isinstance(v, np.ndarray)}
        meta = {
            "format": "dancegraph.motiongraph",
            "format_version": FORMAT_VERSION,
            "fps": self.fps,
            "clip_names": self.clip_names,
            "skeleton": {"names": list(sk.names), "channels": [list(c) for c in sk.channels],
                         "unit": sk.unit, "up": sk.up},
            "params": self.params,
            "library": self.library,
            "stats": scalar_stats,
        }
        arrays = {
            "meta": np.frombuffer(json.dumps(meta, default=_json_default).encode(), np.uint8),
            "sk_parents": sk.parents, "sk_offsets": sk.offsets,
            "clip_fps": self.clip_fps, "clip_offsets": self.clip_offsets,
            "root_positions": self.root_positions, "rotations": self.rotations,
            **{f"seg_{k}": v for k, v in _segments_to_arrays(self.segments).items()},
            **{f"edge_{k}": getattr(self.edges, k) for k in ("src", "dst", "theta", "x0", "z0")},
            **{f"blend_{k}": v for k, v in self.blend.items()},
            **array_stats,
        }
        with atomic_path(path, force=force) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> MotionGraph:
        """Read a graph written by :meth:`save` (InputError if it is not one)."""
        p = Path(path)
        try:
            with open(p, "rb") as fh:
                magic = fh.read(4)
        except FileNotFoundError:
            raise InputError("no such file", path=p) from None
        except OSError as exc:
            raise InputError(f"cannot read: {exc.strerror or exc}", path=p) from None
        if magic != b"PK\x03\x04":      # an npz archive is a zip file
            raise InputError("not a dancegraph motion graph (not an npz archive)", path=p)
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise InputError(f"not a dancegraph motion graph ({exc})", path=p) from None
        try:
            meta = json.loads(bytes(data["meta"]).decode())
            if not isinstance(meta, dict) or meta.get("format") != "dancegraph.motiongraph":
                raise KeyError("format")
        except (KeyError, ValueError):
            raise InputError("not a dancegraph motion graph (no metadata)", path=p) from None
        if meta.get("format_version") != FORMAT_VERSION:
            raise InputError(f"motion graph format {meta.get('format_version')} is not "
                             f"supported (this version reads {FORMAT_VERSION}); rebuild it",
                             path=p)
        try:
            skm = meta["skeleton"]
            sk = Skeleton(tuple(skm["names"]), data["sk_parents"], data["sk_offsets"],
                          tuple(tuple(c) for c in skm["channels"]), unit=skm["unit"],
                          up=skm["up"])
            names = list(meta["clip_names"])
            segs = _segments_from_arrays(
                {k[4:]: v for k, v in data.items() if k.startswith("seg_")},
                names, data["clip_fps"], float(meta["fps"]))
            edges = Edges(*(data[f"edge_{k}"] for k in ("src", "dst", "theta", "x0", "z0")))
            blend = {k[6:]: v for k, v in data.items() if k.startswith("blend_")}
            stats = dict(meta["stats"])
            stats.update({k[5:]: v for k, v in data.items() if k.startswith("stat_")})
            return cls(float(meta["fps"]), sk, names, data["clip_fps"], data["clip_offsets"],
                       data["root_positions"], data["rotations"], segs, edges, blend, stats,
                       meta["params"], meta["library"])
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise InputError(f"damaged motion graph ({type(exc).__name__}: {exc}); rebuild it",
                             path=p) from None


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


_SEG_INT = ("index", "clip", "start", "stop", "src_start", "src_stop", "n_frames", "source",
            "target")


def _segments_to_arrays(segments: list[Segment]) -> dict[str, np.ndarray]:
    out = {k: np.array([getattr(s, k) for s in segments], dtype=np.int64) for k in _SEG_INT}
    out["big"] = np.array([s.big for s in segments], dtype=bool)
    out["transition"] = np.array([s.transition for s in segments], dtype=bool)
    out["energy"] = np.array([s.energy for s in segments], dtype=np.float64)
    return out


def _segments_from_arrays(a: dict[str, np.ndarray], names: list[str], clip_fps: np.ndarray,
                          fps: float) -> list[Segment]:
    segs = []
    for i in range(len(a["index"])):
        trans = bool(a["transition"][i])
        label = names[int(a["clip"][i])]
        if trans:
            label = f"{label}->{names[int(a['clip'][int(a['target'][i])])]}"
        segs.append(Segment(
            index=int(a["index"][i]), clip=int(a["clip"][i]), start=int(a["start"][i]),
            stop=int(a["stop"][i]), src_start=int(a["src_start"][i]),
            src_stop=int(a["src_stop"][i]), kind="big" if a["big"][i] else "tiny",
            transition=trans, label=label, n_frames=int(a["n_frames"][i]),
            energy=float(a["energy"][i]), source=int(a["source"][i]),
            target=int(a["target"][i])))
    return segs


# -- blending ----------------------------------------------------------------------------

def blend_weights(k: int) -> np.ndarray:
    """Ease-in/out weight of the target, ``β(i) = 3u² − 2u³`` with ``u = (i+1)/k``."""
    u = (np.arange(k) + 1.0) / k
    return 3 * u * u - 2 * u ** 3


def _blend(root: np.ndarray, rot: np.ndarray, a0: np.ndarray, b0: np.ndarray,
           theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, k: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """Blend ``T`` transitions at once: frames ``a0+i`` with aligned frames ``b0+i``.

    ``a0``/``b0`` index the concatenated frame arrays. Returns root ``[T, k, 3]`` and
    rotations ``[T, k, J, 4]``.
    """
    idx = np.arange(k)
    ia = np.asarray(a0)[:, None] + idx
    ib = np.asarray(b0)[:, None] + idx
    q = quat.yaw_quat(np.asarray(theta, dtype=np.float64))[:, None]       # [T, 1, 4]
    ra, rb = root[ia], quat.qrot(q, root[ib])
    rb[..., 0] += np.asarray(x0)[:, None]
    rb[..., 2] += np.asarray(z0)[:, None]
    qa, qb = rot[ia], rot[ib].copy()
    qb[:, :, 0] = quat.qmul(q, qb[:, :, 0])
    beta = blend_weights(k)
    rp = ra * (1 - beta)[None, :, None] + rb * beta[None, :, None]
    rq = quat.qslerp(qa, qb, np.broadcast_to(beta[None, :, None], qa.shape[:3]))
    return rp, rq


# -- inputs ------------------------------------------------------------------------------

def _library_inputs(library: Any) -> tuple[Skeleton, list[Motion], dict[str, Any]]:
    """Reference skeleton, clips and identity (file hashes) of a Library or motion list."""
    if hasattr(library, "clips"):
        clips = list(library.clips)
        skeleton = getattr(library, "skeleton", None) or (clips[0].skeleton if clips else None)
        ident = {"folder": str(getattr(library, "folder", "")),
                 "files": [Path(f).name for f in getattr(library, "files", [])],
                 "sha256": list(getattr(library, "sha256", [])),
                 "skeleton_files": _as_list(getattr(library, "skeleton_files", [])),
                 # the rates may come from library.json, which the file hashes miss
                 "fps": [float(m.fps) for m in clips]}
    else:
        clips = list(library)
        skeleton = clips[0].skeleton if clips else None
        ident = {"folder": "", "files": [m.name for m in clips],
                 "sha256": [_motion_hash(m) for m in clips], "skeleton_files": [],
                 "fps": [float(m.fps) for m in clips]}
    if not clips:
        raise LibraryError("the motion library is empty: no clips to build a graph from")
    assert skeleton is not None
    bad = [m.name or f"clip {i}" for i, m in enumerate(clips)
           if tuple(m.skeleton.names) != tuple(skeleton.names)]
    if bad:
        raise LibraryError(
            "clips whose skeleton does not share the reference skeleton's joint names "
            f"({len(skeleton.names)} joints, root {skeleton.names[0]!r}): " + ", ".join(bad))
    return skeleton, clips, ident


def _as_list(v: Any) -> list[Any]:
    if isinstance(v, dict):
        return sorted([str(a), str(b)] for a, b in v.items())
    return [str(x) for x in v]


def _motion_hash(m: Motion) -> str:
    h = hashlib.sha256()
    h.update(repr((m.name, m.fps, m.skeleton.names)).encode())
    for a in (m.skeleton.offsets, m.root_positions, m.rotations):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _joint_weights(weights: Any, skeleton: Skeleton) -> np.ndarray:
    if weights is None:
        w = (~skeleton.end_sites).astype(np.float64)
        return w if w.sum() > 0 else np.ones(skeleton.n_joints)
    if isinstance(weights, dict):
        unknown = [n for n in weights if n not in skeleton.names]
        if unknown:
            raise InputError(f"weights name unknown joints: {', '.join(unknown)}")
        return np.array([float(weights.get(n, 0.0)) for n in skeleton.names])
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (skeleton.n_joints,):
        raise InputError(f"weights: expected {skeleton.n_joints} values, got {w.shape}")
    return w


def _cache_key(ident: dict[str, Any], params: dict[str, Any], skeleton: Skeleton) -> str:
    from .. import __version__

    sk = hashlib.sha256(repr(skeleton.names).encode() + skeleton.offsets.tobytes()).hexdigest()
    blob = json.dumps({"format": FORMAT_VERSION, "version": __version__, "params": params,
                       "clips": ident["files"], "sha256": ident["sha256"],
                       "fps": ident.get("fps"),
                       "skeleton_files": ident["skeleton_files"], "skeleton": sk},
                      sort_keys=True, default=_json_default)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


# -- build -------------------------------------------------------------------------------

def build_graph(library: Any, *, fps: float = 30.0, cache: bool = True, progress: bool = False,
                **params: Any) -> MotionGraph:
    """Build (or fetch from the cache) the motion graph of a library.

    Parameters
    ----------
    library : Library or sequence of Motion
        A :class:`~dancegraph.motion.library.Library` (clips retargeted onto one
        skeleton), or motions sharing joint names.
    fps : float
        Graph frame rate; every clip is resampled to it.
    cache : bool
        Look up / store the graph in ``cache_dir("graphs")``, keyed by the format
        version, the package version, the build parameters, the library files' sha256,
        each clip's frame rate (``library.json`` can change it) and the reference
        skeleton.
    progress : bool
        Show progress bars on stderr.
    **params
        ``min_seconds`` (0.25), ``max_seconds`` (2.0): segment length; ``smooth_seconds``
        (0.1): speed smoothing; ``blend_seconds`` (1/3): transition window, ``k =
        round(blend_seconds · fps)`` frames; ``weights``: per-joint distance weights
        (array or ``{name: w}``, default 1 for every joint except end sites);
        ``threshold`` (m², absolute) or ``threshold_percentile`` (5): transition
        threshold; ``max_out`` (4): best targets per end node; ``big_percentile`` (50):
        big/tiny energy percentile; ``block`` (256): rows per distance block;
        ``refine`` (0): Kovar's refinement, each transition may move up to ``refine``
        frames off its nodes (see ``_refine``); 0 keeps transitions exactly at the nodes.

    Returns
    -------
    MotionGraph

    Raises
    ------
    LibraryError
        Empty library, clips on other skeletons, nothing long enough, no cycle.
    InputError
        ``fps`` not a positive finite number, bad ``weights`` or ``refine``.

    Examples
    --------
    >>> from dancegraph.motion.library import load_library     # doctest: +SKIP
    >>> g = build_graph(load_library("shared/data/mocap/cmu"))   # doctest: +SKIP
    >>> g.summary()["segments"]                                   # doctest: +SKIP
    1876
    """
    unknown = set(params) - set(DEFAULT_PARAMS)
    if unknown:
        raise TypeError(f"build_graph: unknown parameters {sorted(unknown)}")
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive frame rate, got {fps}")
    p = {**DEFAULT_PARAMS, **params, "fps": float(fps)}
    if isinstance(p["weights"], np.ndarray):
        p["weights"] = p["weights"].tolist()
    skeleton, clips, ident = _library_inputs(library)
    p["k"] = max(2, int(round(p["blend_seconds"] * fps)))
    key = _cache_key(ident, p, skeleton)
    cpath = cache_dir("graphs") / f"{key}.graph" if cache else None
    if cpath is not None and cpath.exists():
        try:
            return MotionGraph.load(cpath)
        except InputError:
            cpath.unlink(missing_ok=True)
    graph = _build(skeleton, clips, ident, p, progress)
    if cpath is not None:
        graph.save(cpath, force=True)
    return graph


def _build(skeleton: Skeleton, clips: list[Motion], ident: dict[str, Any], p: dict[str, Any],
           show: bool) -> MotionGraph:
    t0 = time.perf_counter()
    fps, k = p["fps"], p["k"]
    refine = int(p["refine"])
    if refine < 0:
        raise InputError(f"refine must be a non-negative number of frames, got {refine}")
    timings: dict[str, float] = {}
    jw = _joint_weights(p["weights"], skeleton)
    body = ~skeleton.end_sites if (~skeleton.end_sites).any() else np.ones(skeleton.n_joints,
                                                                           bool)
    # 1. resample, FK, segment
    names, cfps, roots, rots, pos_all = [], [], [], [], []
    seg_rows: list[tuple[int, int, int]] = []          # (clip, start, stop)
    energies: list[float] = []
    jerk_parts = []
    short = []
    for m in progress_bar(clips, total=len(clips), desc="segment", enable=None if show else False):
        label = m.name or f"clip {len(names)}"
        if not (np.isfinite(m.root_positions).all() and np.isfinite(m.rotations).all()):
            bad = np.flatnonzero(~(np.isfinite(m.root_positions).all(1)
                                   & np.isfinite(m.rotations).all((1, 2))))
            warnings.warn(f"{label}: {len(bad)} frames with NaN or infinite values "
                          f"(first at frame {bad[0]}); clip left out of the graph",
                          stacklevel=3)
            continue
        r = resample(m, fps)
        if r.skeleton is not skeleton:     # same joint names: play on the reference skeleton
            r = r.with_arrays(skeleton=skeleton)
        pos = forward_kinematics(r)
        speed = seg.body_speed(pos, fps, smooth_seconds=p["smooth_seconds"], joints=body)
        nodes = seg.find_nodes(speed, fps, min_seconds=p["min_seconds"],
                               max_seconds=p["max_seconds"], margin=k + refine)
        if len(nodes) < 2:
            short.append(f"{label} ({m.duration:.2f} s)")
            continue
        c = len(names)
        names.append(label)
        cfps.append(m.fps)
        roots.append(r.root_positions)
        rots.append(r.rotations)
        pos_all.append(pos)
        raw = seg.joint_speed(pos, fps)[:, body].mean(axis=1)
        energies.extend(seg.segment_energy(raw, nodes[:-1], nodes[1:]).tolist())
        seg_rows.extend((c, int(a), int(b)) for a, b in zip(nodes[:-1], nodes[1:], strict=True))
        jerk_parts.append(seg.joint_jerk(pos, fps)[:, body].ravel())
    if short:
        warnings.warn("clips too short for one segment, left out: " + ", ".join(short),
                      stacklevel=3)
    if not names:
        raise LibraryError("no clip of the library is long enough for one segment "
                           f"(need {p['min_seconds']} s plus {k} frames at each end)")
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in roots])]).astype(np.int64)
    root_all = np.concatenate(roots)
    rot_all = np.concatenate(rots)
    pos_cat = np.concatenate(pos_all)
    del roots, rots, pos_all          # the concatenated arrays are the only copies
    rows = np.array(seg_rows, dtype=np.int64)
    energy = np.array(energies)
    e_thr = seg.energy_threshold(energy, p["big_percentile"])
    timings["segment"] = time.perf_counter() - t0

    # 2. node windows and all-pairs distance
    t1 = time.perf_counter()
    tracing = tracemalloc.is_tracing()
    if tracing:                       # benchmarks: the distance stage's own peak memory
        tracemalloc.reset_peak()
        mem0 = tracemalloc.get_traced_memory()[0]
    n = len(rows)
    glob_start = offsets[rows[:, 0]] + rows[:, 1]
    glob_end = offsets[rows[:, 0]] + rows[:, 2]
    end_w = dist.prepare_windows(dist.node_windows(pos_cat, glob_end, k, "after"), jw)
    start_w = dist.prepare_windows(dist.node_windows(pos_cat, glob_start, k, "before"), jw)
    min_gap = max(k, int(round(p["min_seconds"] * fps)))
    max_out = int(p["max_out"])
    total_pairs = n * n
    stride = max(1, -(-total_pairs // 2_000_000))
    sample, best_idx, best_d = [], np.zeros((n, max_out), np.int64), np.full((n, max_out), np.inf)
    clip_of, s_frame, e_frame = rows[:, 0], rows[:, 1], rows[:, 2]
    pos_counter = 0
    blocks = dist.distance_blocks(end_w, start_w, block=p["block"])
    n_blocks = -(-n // max(1, int(p["block"])))
    for rs, d in progress_bar(blocks, total=n_blocks, desc="distance",
                              enable=None if show else False):
        same = clip_of[rs, None] == clip_of[None, :]
        # same clip: the natural successor, and start nodes whose lead-in window is
        # within min_gap frames of the end node's continuation window (a time skip)
        lead = s_frame[None, :] - k - e_frame[rs, None]
        near = same & ((np.abs(lead) < min_gap) | (lead == -k))
        d[near] = np.inf
        flat = d.ravel()
        first = (-pos_counter) % stride
        picked = flat[first::stride]
        sample.append(picked[np.isfinite(picked)].astype(np.float32))
        pos_counter += flat.size
        m_out = min(max_out, d.shape[1])
        part = np.argpartition(d, m_out - 1, axis=1)[:, :m_out]
        pd = np.take_along_axis(d, part, axis=1)
        best_idx[rs, :m_out], best_d[rs, :m_out] = part, pd
    sample_all = np.concatenate(sample) if sample else np.zeros(0, np.float32)
    if p["threshold"] is not None:
        d_thr = float(p["threshold"])
    elif sample_all.size:
        d_thr = float(np.percentile(sample_all.astype(np.float64), p["threshold_percentile"]))
    else:
        d_thr = 0.0
    timings["distance"] = time.perf_counter() - t1
    if tracing:
        timings["distance_peak_mb"] = (tracemalloc.get_traced_memory()[1] - mem0) / 1e6

    # 3. transitions
    t2 = time.perf_counter()
    ok = np.isfinite(best_d) & (best_d <= d_thr)
    src_seg = np.repeat(np.arange(n), max_out)[ok.ravel()]
    dst_seg = best_idx.ravel()[ok.ravel()]
    td, theta, x0, z0 = dist.align_pairs(end_w, start_w, src_seg, dst_seg)
    n_tr = len(src_seg)
    pre = np.zeros(n_tr, np.int64)
    post = np.zeros(n_tr, np.int64)
    if refine and n_tr:
        pre, post, td, theta, x0, z0 = _refine(pos_cat, glob_end[src_seg], glob_start[dst_seg],
                                               k, refine, jw, td, theta, x0, z0)
    a0 = glob_end[src_seg] + pre               # blend covers A frames e+pre .. e+pre+k-1
    b0 = glob_start[dst_seg] - post - k        # and B frames s-post-k .. s-post-1
    tr_energy = np.zeros(n_tr)
    n_rejected = 0
    if n_tr:
        brp, brot = _blend(root_all, rot_all, a0, b0, theta, x0, z0, k)
        bm = Motion(skeleton, fps, brp.reshape(-1, 3), brot.reshape(-1, *brot.shape[2:]))
        bpos = forward_kinematics(bm).reshape(n_tr, k, skeleton.n_joints, 3)
        bsp = np.linalg.norm(np.gradient(bpos, axis=1), axis=-1)[..., body] * fps
        tr_energy = bsp.mean(axis=(1, 2))
        smooth = _smooth_blends(pos_cat, bpos, a0, b0, theta, x0, z0, k)
        if not smooth.all():
            src_seg, dst_seg, td, theta, x0, z0, pre, post, a0, b0, tr_energy = (
                v[smooth] for v in (src_seg, dst_seg, td, theta, x0, z0, pre, post, a0, b0,
                                    tr_energy))
        n_rejected = int((~smooth).sum())
        n_tr = len(src_seg)

    # graph over n regular + n_tr transition nodes
    nat = np.flatnonzero((clip_of[:-1] == clip_of[1:]) & (e_frame[:-1] == s_frame[1:]))
    t_ids = n + np.arange(n_tr)
    e_src = np.concatenate([nat, src_seg, t_ids])
    e_dst = np.concatenate([nat + 1, t_ids, dst_seg])
    zeros = np.zeros(len(nat) + n_tr)
    e_th = np.concatenate([zeros, theta])
    e_x0 = np.concatenate([zeros, x0])
    e_z0 = np.concatenate([zeros, z0])

    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    total = n + n_tr
    adj = coo_matrix((np.ones(len(e_src)), (e_src, e_dst)), shape=(total, total)).tocsr()
    n_comp, lab = connected_components(adj, directed=True, connection="strong")
    sizes = np.bincount(lab[:n], minlength=n_comp)       # regular frames per component
    frames_per = np.bincount(lab[:n], weights=(e_frame - s_frame), minlength=n_comp)
    best = int(np.argmax(frames_per))
    keep = lab == best
    if sizes[best] < 2 or not keep[n:].any():
        raise LibraryError(
            "the motion graph has no cycle: no transition is close enough "
            f"(threshold {d_thr:.4g} m²); add clips or raise threshold/threshold_percentile")
    new_id = np.full(total, -1, np.int64)
    new_id[keep] = np.arange(int(keep.sum()))
    ekeep = keep[e_src] & keep[e_dst]

    segments: list[Segment] = []
    for i in np.flatnonzero(keep[:n]):
        c, a, b = (int(v) for v in rows[i])
        r_ = cfps[c] / fps
        segments.append(Segment(
            index=len(segments), clip=c, start=a, stop=b, src_start=int(round(a * r_)),
            src_stop=int(round(b * r_)), kind="big" if energy[i] >= e_thr else "tiny",
            transition=False, label=names[c], n_frames=b - a, energy=float(energy[i])))
    kept_tr = np.flatnonzero(keep[n:])
    for t in kept_tr:
        si, di = int(src_seg[t]), int(dst_seg[t])
        c, a = int(clip_of[si]), int(e_frame[si])
        r_ = cfps[c] / fps
        stop = a + int(pre[t]) + k
        segments.append(Segment(
            index=len(segments), clip=c, start=a, stop=stop, src_start=int(round(a * r_)),
            src_stop=int(round(stop * r_)), kind="tiny", transition=True,
            label=f"{names[c]}->{names[int(clip_of[di])]}",
            n_frames=k + int(pre[t]) + int(post[t]),
            energy=float(tr_energy[t]), source=int(new_id[si]), target=int(new_id[di])))
    edges = Edges(new_id[e_src[ekeep]], new_id[e_dst[ekeep]], e_th[ekeep], e_x0[ekeep],
                  e_z0[ekeep])
    blend = {"seg": new_id[n + kept_tr], "a0": a0[kept_tr], "b0": b0[kept_tr],
             "theta": theta[kept_tr], "x0": x0[kept_tr], "z0": z0[kept_tr],
             "distance": td[kept_tr], "pre": pre[kept_tr], "post": post[kept_tr]}
    timings["graph"] = time.perf_counter() - t2

    seg_frames = float((e_frame - s_frame).sum())
    kept_frames = float((e_frame - s_frame)[keep[:n]].sum())
    jerk = np.concatenate(jerk_parts) if jerk_parts else np.zeros(1)
    stats: dict[str, Any] = {
        "jerk_p95": float(np.percentile(jerk, 95)),
        "jerk_p50": float(np.percentile(jerk, 50)),
        "energy_threshold": e_thr,
        "distance_threshold": d_thr,
        "scc_fraction": kept_frames / seg_frames,
        "library_fraction": kept_frames / float(offsets[-1]),
        "segments_before_pruning": int(n),
        "transitions_before_pruning": int(n_tr),
        "transitions_rejected_jumpy": n_rejected,
        "nodes_compared": int(n),
        "pairs_compared": int(total_pairs),
        "distance_seconds": timings["distance"],
        "segment_seconds": timings["segment"],
        "graph_seconds": timings["graph"],
        "distance_block": int(p["block"]),
        "skipped_clips": short,
        "segment_energy": np.array([s.energy for s in segments]),
        "segment_seconds_hist": np.array([s.n_frames / fps for s in segments]),
    }
    if "distance_peak_mb" in timings:
        stats["distance_peak_mb"] = timings["distance_peak_mb"]
    stats["build_seconds"] = time.perf_counter() - t0
    return MotionGraph(fps, skeleton, names, np.asarray(cfps, dtype=np.float64), offsets,
                       root_all, rot_all, segments, edges, blend, stats, p, ident)


def _smooth_blends(pos: np.ndarray, bpos: np.ndarray, a0: np.ndarray, b0: np.ndarray,
                   theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, k: int,
                   factor: float = 2.0, slack: float = 0.02) -> np.ndarray:
    """Which blends move no faster than their sources (a rejection test).

    Slerping two poses whose joint rotations are nearly opposite can swing a limb
    through the body in one frame, although the joint positions of the two windows are
    close. A blend is kept when its largest per-frame joint step, including the steps
    in from A's previous frame and out to B's next frame, is at most ``factor`` times
    the largest step of A's continuation and B's lead-in plus ``slack`` metres.
    """
    n_tr = len(a0)
    idx = np.arange(-1, k)
    pa = pos[a0[:, None] + idx]                                 # A frames a0-1 .. a0+k-1
    pb = pos[b0[:, None] + np.arange(k + 1)]                    # B frames b0 .. b0+k
    natural = np.maximum(np.linalg.norm(np.diff(pa, axis=1), axis=-1).max(axis=(1, 2)),
                         np.linalg.norm(np.diff(pb, axis=1), axis=-1).max(axis=(1, 2)))
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    nxt = pos[b0 + k]                                           # B's next frame, aligned
    nxt_al = np.stack([c * nxt[..., 0] + s * nxt[..., 2] + x0[:, None], nxt[..., 1],
                       -s * nxt[..., 0] + c * nxt[..., 2] + z0[:, None]], axis=-1)
    seq = np.concatenate([pa[:, :1], bpos, nxt_al[:, None]], axis=1)
    blend_step = np.linalg.norm(np.diff(seq, axis=1), axis=-1).reshape(n_tr, -1).max(axis=1)
    return blend_step <= factor * natural + slack


def _refine(pos: np.ndarray, ends: np.ndarray, starts: np.ndarray, k: int, r: int,
            jw: np.ndarray, d: np.ndarray, theta: np.ndarray, x0: np.ndarray, z0: np.ndarray):
    """Kovar's refinement: move each transition up to ``r`` frames off its nodes.

    The blend may start ``pre`` ∈ [0, r] frames after A's end node (A plays those frames
    itself first) and end ``post`` ∈ [0, r] frames before B's start node (B's lead-in
    frames ``s-post .. s-1`` follow it, aligned), whichever of the ``(r+1)²`` shifts has
    the smallest window distance. Shifting only that way keeps every segment intact.
    """
    pre = np.zeros(len(ends), np.int64)
    post = np.zeros(len(ends), np.int64)
    d, theta, x0, z0 = d.copy(), theta.copy(), x0.copy(), z0.copy()
    for da in range(r + 1):
        wa = dist.prepare_windows(dist.node_windows(pos, ends + da, k, "after"), jw)
        for db in range(r + 1):
            if da == 0 and db == 0:
                continue
            wb = dist.prepare_windows(dist.node_windows(pos, starts - db, k, "before"), jw)
            idx = np.arange(len(ends))
            dd, th, xx, zz = dist.align_pairs(wa, wb, idx, idx)
            better = dd < d
            pre[better], post[better] = da, db
            d[better], theta[better], x0[better], z0[better] = (
                dd[better], th[better], xx[better], zz[better])
    return pre, post, d, theta, x0, z0


def graph_windows(graph: MotionGraph, weights: Any = None
                  ) -> tuple[dist.Windows, dist.Windows, list[int]]:
    """End and start windows of the graph's regular segments (for plots and checks).

    Returns ``(end_windows, start_windows, segment_indices)``.
    """
    k = graph.blend_frames
    regular = [s.index for s in graph.segments if not s.transition]
    pos = np.concatenate([forward_kinematics(graph.clip_motion(c))
                          for c in range(len(graph.clip_names))])
    off = graph.clip_offsets
    ends = np.array([off[graph.segments[i].clip] + graph.segments[i].stop for i in regular])
    starts = np.array([off[graph.segments[i].clip] + graph.segments[i].start for i in regular])
    jw = _joint_weights(graph.params.get("weights") if weights is None else weights,
                        graph.skeleton)
    return (dist.prepare_windows(dist.node_windows(pos, ends, k, "after"), jw),
            dist.prepare_windows(dist.node_windows(pos, starts, k, "before"), jw), regular)

