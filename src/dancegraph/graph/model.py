"""The motion graph's data model: :class:`MotionGraph`, over the parts of
:mod:`dancegraph.graph.elements` (:class:`Segment`, :class:`Edges`, :class:`Blends`).

Structure: the graph holds one CSR adjacency (``scipy.sparse.csr_array``: row = source,
column = destination, value = edge index, each row in edge order; see
:func:`~dancegraph.graph.elements.adjacency`); :meth:`MotionGraph.successors`,
:meth:`~MotionGraph.predecessors`, :meth:`~MotionGraph.edge` and
:meth:`~MotionGraph.csgraph` (the matrix handed to ``scipy.sparse.csgraph``) all read it.

:func:`dancegraph.graph.build.build_graph` makes a graph, :mod:`dancegraph.graph.blend`
says what a transition segment plays, and :mod:`dancegraph.graph.fileformat` is the file
behind :meth:`MotionGraph.save` / :meth:`MotionGraph.load`.

References
----------
.. [1] K.-M. Chen, S.-T. Shen, S. D. Prior, "Using music and motion analysis to
   construct 3D animations and visualizations", Digital Creativity 19(2), 2008.
.. [2] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse import csr_array

from ..motion.contacts import find_legs, foot_contacts
from ..motion.kinematics import forward_kinematics, transform_floor
from ..motion.skeleton import Motion, Skeleton
from . import fileformat
from .blend import _blend, _blend_tracks, foot_points, hold_frames, plant_shift
from .elements import Blends, Edges, Segment, adjacency, csgraph
from .params import BuildParams

__all__ = ["Segment", "Edges", "Blends", "MotionGraph"]


@dataclass(eq=False)
class MotionGraph:
    """A built motion graph (see :mod:`dancegraph.graph.build` and
    :mod:`dancegraph.graph.blend` for the semantics).

    Use :func:`build_graph` to make one and :meth:`load` to read a saved one.

    ``stats`` holds, among others: ``jerk_p95`` / ``jerk_p50`` (percentiles of the
    library's joint jerk at graph fps, m/s³, end sites excluded), ``energy_threshold``
    (m/s, the big/tiny cut), ``segment_energy`` (array, per segment, m/s),
    ``distance_threshold`` (m², the transition cut), ``scc_fraction`` (regular-segment
    frames kept by the pruning / all segmented frames), ``library_fraction`` (kept /
    all clip frames at graph fps, the clips' ends and unsegmentable tails included),
    ``transitions_before_pruning``, ``transitions_rejected_jumpy``, ``plant_shifted``
    (the share of the transitions whose planted feet the blend keeps still),
    ``plant_shift_p50`` / ``plant_shift_p95`` (m, those shifts), ``build_seconds``
    and the per-stage times.

    ``translation_joints`` / ``translations`` are the clips' per-joint translation tracks
    (:class:`~dancegraph.motion.skeleton.Motion`), concatenated like ``rotations``:
    ``[F, K, 3]`` for the joints any clip has a track for (a clip without one for a
    joint holds the skeleton's constant offset there); ``()`` and None when no clip has
    a track. Every motion the graph hands out (:meth:`clip_motion`,
    :meth:`segment_motion`) carries them, blended linearly in transitions.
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
    blend: Blends                     # per transition segment (a mapping is converted)
    stats: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    library: dict[str, Any] = field(default_factory=dict)
    translation_joints: tuple[int, ...] = ()
    translations: np.ndarray | None = None    # [F, K, 3], None without tracks

    def __post_init__(self) -> None:
        self.translation_joints = tuple(int(j) for j in self.translation_joints)
        if not self.translation_joints:
            self.translations = None
        if not isinstance(self.blend, Blends):
            self.blend = Blends.from_mapping(self.blend)
        self.adjacency: csr_array = adjacency(self.edges.src, self.edges.dst,
                                              len(self.segments))

    # -- structure ---------------------------------------------------------------------
    @property
    def build_params(self) -> BuildParams:
        """The :class:`BuildParams` the graph was built with (from ``params``)."""
        return BuildParams.from_graph(self.params)

    @property
    def blend_frames(self) -> int:
        """``k``: frames of a blended transition."""
        return int(self.params.get("k", 0))

    def successors(self, i: int) -> np.ndarray:
        """Indices into ``edges`` of the edges leaving segment ``i``, in edge order."""
        a = self.adjacency
        return a.data[a.indptr[i]:a.indptr[i + 1]]

    def predecessors(self, i: int) -> np.ndarray:
        """Indices into ``edges`` of the edges entering segment ``i``, in edge order."""
        ptr, ids = self._reverse
        return ids[ptr[i]:ptr[i + 1]]

    @cached_property
    def _reverse(self) -> tuple[np.ndarray, np.ndarray]:
        a = self.adjacency
        order = np.lexsort((a.data, a.indices))      # by destination, then edge index
        ptr = np.searchsorted(a.indices[order], np.arange(a.shape[0] + 1))
        return ptr, a.data[order]

    def edge(self, src: int, dst: int) -> int:
        """Index of the edge ``src → dst``, the first if several (KeyError if none)."""
        a = self.adjacency
        lo, hi = a.indptr[int(src)], a.indptr[int(src) + 1]
        hit = np.flatnonzero(a.indices[lo:hi] == int(dst))
        if not len(hit):
            raise KeyError((int(src), int(dst)))
        return int(a.data[lo + hit[0]])

    def csgraph(self, weights: np.ndarray | None = None, *, reverse: bool = False
                ) -> csr_array:
        """The adjacency as ``scipy.sparse.csgraph`` input (see :func:`csgraph`).

        Examples
        --------
        >>> from scipy.sparse.csgraph import connected_components
        >>> from dancegraph.examples import example_graph
        >>> connected_components(example_graph().csgraph(), connection="strong")[0]
        1
        """
        return csgraph(self.adjacency, weights, reverse=reverse)

    def edge_transform(self, e: int) -> tuple[float, float, float]:
        """``(θ, x0, z0)`` placing edge ``e``'s destination coordinates into its source's."""
        return (float(self.edges.theta[e]), float(self.edges.x0[e]), float(self.edges.z0[e]))

    def frames(self, index: slice | np.ndarray, name: str = "") -> Motion:
        """Frames ``index`` of the concatenated frame arrays as a :class:`Motion` (with
        the translation tracks, if any)."""
        tr = None if self.translations is None else self.translations[index]
        return Motion(self.skeleton, self.fps, self.root_positions[index],
                      self.rotations[index], name=name,
                      translation_joints=self.translation_joints, translations=tr)

    def clip_motion(self, c: int) -> Motion:
        """Clip ``c`` resampled to the graph fps (retargeted onto the reference skeleton)."""
        a, b = int(self.clip_offsets[c]), int(self.clip_offsets[c + 1])
        return self.frames(slice(a, b), self.clip_names[c])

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
            return self.frames(slice(base + s.start, base + s.stop), s.label)
        bl = self.blend
        r = bl.row(i)
        k = self.blend_frames
        a0, b0 = int(bl.a0[r]), int(bl.b0[r])
        pre, post = int(bl.pre[r]), int(bl.post[r])
        th, x0, z0 = float(bl.theta[r]), float(bl.x0[r]), float(bl.z0[r])
        rp, rot = _blend(self.root_positions, self.rotations, np.array([a0]), np.array([b0]),
                         np.array([th]), np.array([x0]), np.array([z0]), k)
        rp, rot = rp[0], rot[0]
        tr = (None if self.translations is None else
              _blend_tracks(self.translations, np.array([a0]), np.array([b0]), k)[0])
        if pre or post:   # refined transition: A's own frames before, aligned B's after
            after = transform_floor(self.frames(slice(b0 + k, b0 + k + post)), th, x0, z0)
            rp = np.concatenate([self.root_positions[a0 - pre:a0], rp, after.root_positions])
            rot = np.concatenate([self.rotations[a0 - pre:a0], rot, after.rotations])
            if tr is not None:
                tr = np.concatenate([self.translations[a0 - pre:a0], tr,  # type: ignore[index]
                                     after.translations])
        return Motion(self.skeleton, self.fps, rp, rot, name=s.label,
                      translation_joints=self.translation_joints, translations=tr)

    @cached_property
    def _plant_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The foot points' positions ``[F, P, 3]`` and contacts ``[F, L, 2]`` of every
        clip frame (each clip's own :func:`~dancegraph.motion.contacts.foot_contacts`, as
        the build finds them), and the legs' point columns ``[L, 2]`` (-1: none)."""
        legs = find_legs(self.skeleton)
        if not legs:
            return None
        feet = foot_points(legs)
        cols = feet[feet >= 0]
        local = np.full(feet.shape, -1, dtype=np.int64)
        local[feet >= 0] = np.arange(len(cols))
        pos, con = [], []
        for c in range(len(self.clip_names)):
            p = forward_kinematics(self.clip_motion(c))
            con.append(foot_contacts(p, self.fps, legs))
            pos.append(p[:, cols])
        return np.concatenate(pos), np.concatenate(con), local

    def plant_alignment(self, a0: np.ndarray, b0: np.ndarray, theta: np.ndarray,
                        x0: np.ndarray, z0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x0, z0)`` of blends of this graph's frames (A from ``a0``, B from ``b0``,
        ``k`` frames, best-fit alignment ``T(θ, x0, z0)``) moved as the build moves its
        transitions' so the feet planted through the blend stay put
        (:func:`~dancegraph.graph.blend.plant_shift`); unchanged when the graph was
        built without ``plant_feet``. For the blends made after the build (fresh joins).
        """
        x0 = np.asarray(x0, dtype=np.float64)
        z0 = np.asarray(z0, dtype=np.float64)
        data = self._plant_data if self.params.get("plant_feet", False) else None
        if data is None or not len(x0):
            return x0, z0
        pos, con, feet = data
        off = np.asarray(self.clip_offsets, dtype=np.int64)
        d = plant_shift(pos, con, feet, np.asarray(a0, dtype=np.int64),
                        np.asarray(b0, dtype=np.int64), np.asarray(theta, dtype=np.float64),
                        x0, z0, self.blend_frames,
                        clips=np.repeat(np.arange(len(off) - 1), np.diff(off)),
                        hold=hold_frames(self.fps))
        return x0 - d[:, 0], z0 - d[:, 1]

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

    # -- persistence (dancegraph.graph.fileformat) ---------------------------------------
    def save(self, path: str | Path, *, force: bool = True) -> Path:
        """Write the graph to one file (an npz archive with a JSON metadata member).

        See :func:`dancegraph.graph.fileformat.write_graph`.

        Examples
        --------
        >>> import os, tempfile
        >>> from dancegraph.examples import example_graph
        >>> tmp = tempfile.TemporaryDirectory()
        >>> path = os.path.join(tmp.name, "lib.graph")
        >>> example_graph().save(path).name
        'lib.graph'
        >>> g = MotionGraph.load(path)
        >>> g.summary()["segments"] == example_graph().summary()["segments"]
        True
        >>> bool((g.edges.dst == example_graph().edges.dst).all())
        True
        >>> tmp.cleanup()
        """
        return fileformat.write_graph(self, path, force=force)

    @classmethod
    def load(cls, path: str | Path) -> MotionGraph:
        """Read a graph written by :meth:`save` (InputError if it is not one).

        Examples
        --------
        >>> MotionGraph.load("no/such.graph")
        Traceback (most recent call last):
            ...
        dancegraph.errors.InputError: no/such.graph: no such file
        """
        return fileformat.read_graph(path, cls)
