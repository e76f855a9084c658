"""The graph cache and loading a library's graph.

A map:

- :func:`library_inputs`, :func:`graph_key`, :func:`cache_path`: the one graph cache,
  ``cache_dir("graphs")``, keyed by the format and package versions, the
  :class:`~dancegraph.graph.params.BuildParams`, the library's file names and sha256,
  each clip's frame rate and the reference skeleton.
- :func:`build_cached`: the graph of a library from that cache, else built by
  :func:`dancegraph.graph.stages.build_stages` and stored
  (:func:`dancegraph.graph.build.build_graph` is its public face).
- :func:`load_graph`: a graph file, or a library folder's graph from that cache (a
  folder whose files are unchanged is recognised without parsing its clips).
- :func:`write_graph` / :func:`read_graph` and :data:`FORMAT_VERSION`: the graph file,
  from :mod:`dancegraph.graph.fileformat`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._util import atomic_write_text, cache_dir
from ..data import (
    EMBEDDED_FILE,
    describe_library,
    embedded_library_path,
    find_library,
    find_or_fetch_library,
    sha256_file,
)
from ..distributed import Backend
from ..errors import InputError, LibraryError
from ..motion.embedded import load as load_library  # a library folder, or the embedded one
from ..motion.library import LOADER_VERSION, library_listing, report_skipped
from ..motion.skeleton import Motion, Skeleton
from . import stages
from .fileformat import FORMAT_VERSION, json_default, write_graph
from .fileformat import read_graph as _read_graph
from .model import MotionGraph
from .params import BuildParams

__all__ = ["FORMAT_VERSION", "write_graph", "read_graph", "library_inputs", "graph_key",
           "cache_path", "build_cached", "load_graph", "library_report"]


def read_graph(path: str | Path, cls: type[MotionGraph] = MotionGraph) -> MotionGraph:
    """Read a graph file (:func:`dancegraph.graph.fileformat.read_graph`)."""
    return _read_graph(path, cls)


# -- the graph cache ---------------------------------------------------------------------

def library_inputs(library: Any) -> tuple[Skeleton, list[Motion], dict[str, Any]]:
    """Reference skeleton, clips and identity of a Library or a list of motions.

    The identity (stored in the graph file as ``graph.library``) holds the clip files'
    names and sha256 (a list of motions: a hash of each motion's arrays), the skeleton
    files' hashes, each clip's frame rate (``library.json`` can change it, which the
    clip hashes miss) and a hash of the reference skeleton.

    Raises
    ------
    LibraryError
        No clips, or clips whose joint names differ from the reference skeleton's.
    """
    if hasattr(library, "clips"):
        clips = list(library.clips)
        skeleton = getattr(library, "skeleton", None) or (clips[0].skeleton if clips else None)
        folder = str(getattr(library, "folder", "") or "")
        ident = {"folder": str(Path(folder).resolve()) if folder else "",  # not the cwd's
                 "files": list(getattr(library, "file_keys", None)
                               or [Path(f).name for f in getattr(library, "files", [])]),
                 "sha256": list(getattr(library, "sha256", [])),
                 "skeleton_files": _as_list(getattr(library, "skeleton_files", [])),
                 "fps": [float(m.fps) for m in clips]}
        if getattr(library, "skipped", None):   # unreadable clips left out (not keyed)
            ident["skipped"] = [str(why) for _, why in library.skipped]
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
    ident["skeleton"] = hashlib.sha256(repr(skeleton.names).encode()
                                       + np.ascontiguousarray(skeleton.offsets).tobytes()
                                       ).hexdigest()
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
    if m.translation_joints:         # (a motion without tracks keeps its hash)
        h.update(repr(m.translation_joints).encode())
        h.update(np.ascontiguousarray(m.translations).tobytes())
    return h.hexdigest()


_KEYED = ("files", "sha256", "fps", "skeleton_files", "skeleton")


@functools.cache
def code_fingerprint() -> str:
    """sha256 (16 hex digits) of the source of the code that reads libraries and builds
    graphs (``dancegraph/motion/*.py``, ``dancegraph/graph/*.py``, ``data.py``).

    Part of every graph cache key, so a cached graph built by other code (another
    checkout, an edited file, a development version) is never taken for this code's.
    """
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted([*root.glob("motion/*.py"), *root.glob("graph/*.py"), root / "data.py"]):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def graph_key(ident: Mapping[str, Any], params: BuildParams) -> str:
    """The cache key of a library's graph: 32 hex digits.

    It hashes :data:`FORMAT_VERSION`, the package version, the library loader's version
    (:data:`dancegraph.motion.library.LOADER_VERSION`), the :func:`code_fingerprint`,
    ``params`` and the keyed parts of the library identity of :func:`library_inputs`
    (not its folder: a moved library keeps its graph).

    Examples
    --------
    >>> ident = {"files": ["a.bvh"], "sha256": ["0" * 64], "fps": [30.0],
    ...          "skeleton_files": [], "skeleton": "1" * 64}
    >>> graph_key(ident, BuildParams()) == graph_key(ident, BuildParams(max_out=4))
    True
    >>> graph_key(ident, BuildParams()) == graph_key(ident, BuildParams(max_out=5))
    False
    """
    blob = json.dumps({"format": FORMAT_VERSION, "version": __version__,
                       "loader": LOADER_VERSION, "code": code_fingerprint(),
                       "params": params.as_dict(),
                       "library": {k: ident.get(k) for k in _KEYED}},
                      sort_keys=True, default=json_default)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def cache_path(key: str) -> Path:
    """Where the graph of cache key ``key`` is kept: ``cache_dir("graphs")/KEY.graph``."""
    return cache_dir("graphs") / f"{key}.graph"


def build_cached(library: Any, params: BuildParams, *, cache: bool = True,
                 progress: bool = False, backend: Backend | None = None) -> MotionGraph:
    """The graph of ``library`` from the cache, else built and stored there.

    Parameters
    ----------
    library : Library or sequence of Motion
    params : BuildParams
    cache : bool
        False: build, neither reading nor writing the cache.
    progress : bool
        Progress bars while building.
    backend : Backend, optional
        Where the candidate and blend blocks run (:mod:`dancegraph.distributed`; the
        graph does not depend on it).

    Returns
    -------
    MotionGraph
    """
    skeleton, clips, ident = library_inputs(library)
    path = cache_path(graph_key(ident, params)) if cache else None
    if path is not None and path.exists():
        try:
            graph = MotionGraph.load(path)
        except InputError:            # damaged or of another format: build it again
            path.unlink(missing_ok=True)
        else:   # the folder not keyed: this library's, not the one that first built it
            graph.library = {**graph.library, "folder": ident.get("folder", "")}
            return graph
    graph = stages.build_stages(skeleton, clips, ident, params, progress=progress,
                                backend=backend)
    if path is not None:
        graph.save(path, force=True)
    return graph


def _folder_index(folder: Path) -> Path:
    """The cache's note of a library folder's identity, named by its files' contents.

    Hashes the package version and every file of the folder that the loader reads
    (non-hidden; those of its subfolders too when its ``library.json`` says
    ``"recursive": true``: :func:`dancegraph.motion.library.library_listing`) by relative
    path and sha256, so a note is found again only while those files are unchanged.
    """
    h = hashlib.sha256(f"dancegraph {__version__} loader {LOADER_VERSION} code "
                       f"{code_fingerprint()}\n".encode())
    for rel, f in library_listing(folder):
        h.update(rel.encode() + b"\0" + sha256_file(f).encode() + b"\n")
    return cache_dir("graphs") / f"{h.hexdigest()[:32]}.library.json"


def load_graph(library: str | os.PathLike[str] | None = None, *, fps: float | None = None,
               params: BuildParams | Mapping[str, Any] | None = None, progress: bool = False,
               fetch_missing: bool = False, notify: Callable[[str], None] | None = None
               ) -> MotionGraph:
    """The motion graph of a library folder (cached) or a saved graph file.

    Parameters
    ----------
    library : path-like, optional
        A graph file written by ``dancegraph graph build``, a library folder, or None
        (then :func:`dancegraph.data.find_library` chooses the folder).
    fps : float, optional
        Graph frame rate (overrides ``params.fps``; default 30).
    params : BuildParams or mapping, optional
        The build parameters of a folder's graph (default: the defaults).
    progress : bool
        Progress bars while a graph is built.
    fetch_missing : bool
        Download the CMU library into the cache when none is set up
        (:func:`dancegraph.data.find_or_fetch_library`); ``notify`` hears of it.

    Returns
    -------
    MotionGraph

    Notes
    -----
    A folder's graph lives in the one graph cache under :func:`graph_key`, the same
    entry ``build_graph(load_library(folder))`` uses. Beside it the cache notes the
    folder's identity under a hash of its files, so while they are unchanged a second
    call reads the graph without parsing the clips again.

    Examples
    --------
    A saved graph file is read as it is (a folder: ``load_graph("shared/data/mocap/cmu")``):

    >>> import os, tempfile
    >>> from dancegraph.examples import example_graph
    >>> tmp = tempfile.TemporaryDirectory()
    >>> path = example_graph().save(os.path.join(tmp.name, "lib.graph"))
    >>> load_graph(path).summary()["segments"]
    151
    >>> tmp.cleanup()
    """
    if library is not None and Path(library).is_file():
        return MotionGraph.load(library)
    if fetch_missing:
        folder = find_or_fetch_library(library, show_progress=progress, notify=notify)
    else:
        folder = find_library(library)
    p = BuildParams.from_kwargs(params, **({} if fps is None else {"fps": fps}))
    note = _folder_index(folder)
    if note.is_file():
        try:
            cached = cache_path(graph_key(json.loads(note.read_text("utf-8")), p))
        except (OSError, ValueError, AttributeError):
            note.unlink(missing_ok=True)
        else:
            if cached.is_file():
                try:
                    graph = MotionGraph.load(cached)
                except InputError:
                    cached.unlink(missing_ok=True)
                else:   # the clips left out are said again (or refused, when strict)
                    report_skipped(graph.library.get("skipped", ()), folder)
                    # the folder asked for, not the one that built the cached graph (a
                    # copy, or a relative path): its library.json gives the styles
                    graph.library = {**graph.library, "folder": str(Path(folder).resolve())}
                    return graph
    graph = build_cached(load_library(folder, progress=progress), p, progress=progress)
    atomic_write_text(note, json.dumps(graph.library, sort_keys=True, default=json_default),
                      force=True)
    return graph


def library_report(graph: Any) -> dict[str, Any]:
    """Which library a graph was built from, for ``report.json``.

    Returns
    -------
    dict
        ``name`` (one line, see :func:`dancegraph.data.describe_library`), ``folder``,
        ``embedded`` (the library shipped in the package), ``clips`` and ``skipped``: the
        one-line reasons of the clips left out as unreadable
        (:attr:`dancegraph.motion.library.Library.skipped`; empty when none were).

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> rep = library_report(example_graph())
    >>> rep["embedded"], rep["skipped"]
    (False, [])
    """
    ident = getattr(graph, "library", None) or {}
    folder = str(ident.get("folder", ""))
    embedded = any(EMBEDDED_FILE in str(entry) for entry in ident.get("skeleton_files", []))
    if embedded:
        name = describe_library(embedded_library_path())
    else:
        name = describe_library(folder) if folder else "motions given in code"
    return {"name": name, "folder": folder, "embedded": embedded,
            "clips": len(getattr(graph, "clip_names", [])),
            "skipped": [str(why) for why in ident.get("skipped", ())]}
