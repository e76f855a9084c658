"""The graph build's block tasks on Dask workers (``graph build --workers N | --scheduler``).

The candidate stage and the blends run over blocks of clips
(:func:`~dancegraph.graph.candidates.clip_blocks`). In this process a block is a
closure over the build's arrays; on a Dask worker it is :func:`candidate_task` or
:func:`blend_task`, a module-level function of the block and one small
:class:`BlockContext`: what travels is the node table, the parameters, the skeleton and
the descriptor tree (once per worker, ``Backend.share``), and the *paths* of the large
arrays in the build's scratch folder, which each worker memory-maps itself (the folder
must be one every worker sees: on one machine it is; on several, a network file system).
The task functions call the same block functions as the in-process build on the same
blocks and the same scratch files, so the graph's arrays are identical.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..distributed import Backend
from ..motion.skeleton import Skeleton
from . import distance as dist
from . import stages
from .candidates import BlockCandidates, NodeTable, block_candidates, block_neighbours
from .descriptor import NeighbourSearch
from .params import BuildParams
from .scratch import open_array, open_windows, save_windows

__all__ = ["BlockContext", "share_library", "candidate_task", "blend_task", "block_mapper"]


@dataclass(frozen=True)
class BlockContext:
    """What a block task needs besides its block (small: no per-frame array).

    Attributes
    ----------
    folder : str
        The build's scratch folder (windows ``end.*``/``start.*``, positions, root,
        rotations, translation tracks and foot contacts when present).
    specs : dict
        ``name -> (path, dtype, shape)`` of the raw per-frame arrays.
    params : BuildParams
    skeleton : Skeleton
    nodes : NodeTable
    offsets : ndarray
        First frame of each clip.
    joint_weights : ndarray (J,)
    search : NeighbourSearch or None
        The descriptor index (default path).
    translation_joints : tuple of int
        The joints of the ``translations`` array (translation tracks), if any.
    """

    folder: str
    specs: dict[str, tuple[str, str, tuple[int, ...]]]
    params: BuildParams
    skeleton: Skeleton
    nodes: NodeTable
    offsets: np.ndarray
    joint_weights: np.ndarray
    search: NeighbourSearch | None
    translation_joints: tuple[int, ...] = ()


_OPEN: dict[str, Any] = {}
"""Per worker process: the memory maps of the scratch folder in use (one build)."""


def _opened(ctx: BlockContext) -> dict[str, Any]:
    if _OPEN.get("folder") != ctx.folder:
        _OPEN.clear()
        _OPEN.update({name: open_array(spec) for name, spec in ctx.specs.items()})
        _OPEN["end"] = open_windows(ctx.folder, "end")
        _OPEN["start"] = open_windows(ctx.folder, "start")
        _OPEN["folder"] = ctx.folder
    return _OPEN


def _save_raw(a: np.ndarray, folder: Path, name: str) -> tuple[str, str, tuple[int, ...]]:
    """The array as a raw file of ``folder`` (itself, when it is one already)."""
    if isinstance(a, np.memmap) and a.filename and Path(a.filename).parent == folder:
        return str(a.filename), a.dtype.str, tuple(a.shape)
    path = folder / f"{name}.raw"
    np.ascontiguousarray(a).tofile(path)
    return str(path), a.dtype.str, tuple(a.shape)


def share_library(lib: Any, windows: tuple[dist.Windows, dist.Windows], folder: Path,
                  skeleton: Skeleton, params: BuildParams, joint_weights: np.ndarray,
                  search: NeighbourSearch | None
                  ) -> tuple[BlockContext, tuple[dist.Windows, dist.Windows], Any]:
    """Write what the workers read into ``folder``; return the context and the views.

    Returns the context, the windows as the workers see them (memory maps of
    ``folder``; the in-process caller uses these too, so both compute on the same
    arrays) and a :class:`~dancegraph.graph.stages.Segmented` whose positions, root,
    rotations (tracks, contacts) are those memory maps.
    """
    specs = {name: _save_raw(getattr(lib, name), Path(folder), name)
             for name in ("positions", "root", "rotations", "translations", "contacts")
             if getattr(lib, name) is not None}
    views = tuple(save_windows(w, folder, side) for w, side in zip(windows, ("end", "start"),
                                                                   strict=True))
    ctx = BlockContext(str(folder), specs, params, skeleton, lib.nodes, lib.offsets,
                       np.asarray(joint_weights, np.float64), search, lib.translation_joints)
    lib2 = replace(lib, **{name: open_array(spec) for name, spec in specs.items()})
    return ctx, views, lib2


def candidate_task(rows: slice, ctx: BlockContext) -> BlockCandidates:
    """One block of the candidate stage on a worker (the in-process build's block)."""
    a = _opened(ctx)
    p = ctx.params
    if p.exact:
        return block_candidates(a["end"], a["start"], ctx.nodes, rows, k=p.k,
                                min_gap=p.min_gap, max_out=p.max_out)
    assert ctx.search is not None
    return block_neighbours(a["end"], a["start"], ctx.nodes, rows, ctx.search, k=p.k,
                            min_gap=p.min_gap, max_out=p.max_out)


def blend_task(item: tuple[np.ndarray, np.ndarray], ctx: BlockContext) -> Any:
    """One block of blends on a worker: :func:`dancegraph.graph.stages.blend_block`."""
    a = _opened(ctx)
    view = stages.Segmented([], [], ctx.offsets, a["root"], a["rotations"], a["positions"],
                            ctx.nodes, np.zeros(0), 0.0, np.zeros(0), [],
                            ctx.translation_joints, a.get("translations"), a.get("contacts"))
    src, dst = item
    return stages.blend_block(view, (a["end"], a["start"]), src, dst, ctx.skeleton,
                              ctx.params, ctx.joint_weights)


def block_mapper(backend: Backend, task: Any, ctx_handle: Any, progress: bool = False,
                 desc: str = "") -> Any:
    """A ``map_blocks(fn, blocks)`` that runs ``task(block, ctx)`` on the backend instead."""
    def run(_fn: Any, blocks: Any) -> list[Any]:
        return backend.map(task, blocks, shared={"ctx": ctx_handle}, progress=progress,
                           desc=desc, unit="block")
    return run
