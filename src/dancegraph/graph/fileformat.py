"""The graph file: what a saved motion graph holds.

An npz archive (``np.savez``, no pickles) with a ``meta`` member of UTF-8 JSON (format
name and version, fps, clip names, skeleton names/channels/unit/up, build parameters,
library identity, scalar stats) beside the arrays: skeleton parents and offsets, clip
fps and offsets, the concatenated frames (``root_positions``, ``rotations``, and the
translation tracks: ``track_joints`` ``[K]`` and ``translations`` ``[F, K, 3]``, K = 0
without tracks), ``seg_*`` (one array per
:class:`~dancegraph.graph.elements.Segment` field), ``edge_*``, ``blend_*`` (the
:class:`~dancegraph.graph.elements.Blends` fields) and ``stat_*`` (array stats).
:data:`FORMAT_VERSION` changes whenever that layout does; a file of another version is
refused with a "rebuild it" message (4: the translation tracks).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util import atomic_path
from ..errors import InputError
from ..motion.skeleton import Skeleton
from .elements import Blends, Edges, Segment

if TYPE_CHECKING:                      # the model imports this module
    from .model import MotionGraph

__all__ = ["FORMAT_VERSION", "write_graph", "read_graph"]

FORMAT_VERSION = 4


def write_graph(graph: MotionGraph, path: str | Path, *, force: bool = True) -> Path:
    """Write ``graph`` to one file (an npz archive with a JSON metadata member).

    Parameters
    ----------
    graph : MotionGraph
    path : str or Path
        Where to write (atomically).
    force : bool
        Overwrite an existing file.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import os, tempfile
    >>> from dancegraph.examples import example_graph
    >>> tmp = tempfile.TemporaryDirectory()
    >>> write_graph(example_graph(), os.path.join(tmp.name, "lib.graph")).suffix
    '.graph'
    >>> tmp.cleanup()
    """
    sk = graph.skeleton
    scalar_stats = {k: v for k, v in graph.stats.items() if not isinstance(v, np.ndarray)}
    array_stats = {f"stat_{k}": v for k, v in graph.stats.items() if isinstance(v, np.ndarray)}
    meta = {
        "format": "dancegraph.motiongraph",
        "format_version": FORMAT_VERSION,
        "fps": graph.fps,
        "clip_names": graph.clip_names,
        "skeleton": {"names": list(sk.names), "channels": [list(c) for c in sk.channels],
                     "unit": sk.unit, "up": sk.up},
        "params": graph.params,
        "library": graph.library,
        "stats": scalar_stats,
    }
    arrays = {
        "meta": np.frombuffer(json.dumps(meta, default=json_default).encode(), np.uint8),
        "sk_parents": sk.parents, "sk_offsets": sk.offsets,
        "clip_fps": graph.clip_fps, "clip_offsets": graph.clip_offsets,
        "root_positions": graph.root_positions, "rotations": graph.rotations,
        "track_joints": np.asarray(graph.translation_joints, dtype=np.int64),
        "translations": (graph.translations if graph.translations is not None
                         else np.zeros((len(graph.root_positions), 0, 3))),
        **{f"seg_{k}": v for k, v in _segments_to_arrays(graph.segments).items()},
        **{f"edge_{k}": getattr(graph.edges, k) for k in ("src", "dst", "theta", "x0", "z0")},
        **{f"blend_{k}": v for k, v in graph.blend.as_dict().items()},
        **array_stats,
    }
    with atomic_path(path, force=force) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    return Path(path)


def read_graph(path: str | Path, cls: type[MotionGraph]) -> MotionGraph:
    """Read a graph written by :func:`write_graph` (InputError if it is not one).

    Parameters
    ----------
    path : str or Path
    cls : type
        The class to make (:class:`~dancegraph.graph.model.MotionGraph` or a subclass;
        :meth:`MotionGraph.load <dancegraph.graph.model.MotionGraph.load>` passes it).

    Returns
    -------
    MotionGraph

    Examples
    --------
    >>> import os, tempfile
    >>> from dancegraph.examples import example_graph
    >>> from dancegraph.graph.model import MotionGraph
    >>> tmp = tempfile.TemporaryDirectory()
    >>> path = example_graph().save(os.path.join(tmp.name, "lib.graph"))
    >>> read_graph(path, MotionGraph).summary()["segments"]
    151
    >>> tmp.cleanup()
    """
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
        blend = Blends.from_mapping({k[6:]: v for k, v in data.items()
                                     if k.startswith("blend_")})
        stats = dict(meta["stats"])
        stats.update({k[5:]: v for k, v in data.items() if k.startswith("stat_")})
        tj = tuple(int(j) for j in data["track_joints"])
        tr = data["translations"]
        if tr.shape != (len(data["root_positions"]), len(tj), 3):
            raise ValueError(f"translations {tr.shape} do not fit {len(tj)} track joints")
        params = dict(meta["params"])
        params.setdefault("plant_feet", False)     # written before plant_feet: plain blends
        return cls(float(meta["fps"]), sk, names, data["clip_fps"], data["clip_offsets"],
                   data["root_positions"], data["rotations"], segs, edges, blend, stats,
                   params, meta["library"], tj, tr if tj else None)
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InputError(f"damaged motion graph ({type(exc).__name__}: {exc}); rebuild it",
                         path=p) from None


def json_default(o: Any) -> Any:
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
