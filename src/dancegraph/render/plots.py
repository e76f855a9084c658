"""Plots (matplotlib, Agg backend): the shared home of every dancegraph figure.

A module of plain functions; each writes one image file atomically and returns its path.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._util import atomic_path, check_writable
from ..audio.beats import Beats
from ..audio.paper import paper_volume
from ..errors import InputError
from ..graph.build import graph_windows
from ..graph.distance import pairwise_distances
from ..graph.model import MotionGraph

__all__ = ["plot_graph", "plot_beats", "plot_structure", "check_plot_path"]


def check_plot_path(path: str | os.PathLike[str], force: bool = False) -> Path:
    """Refuse an image file matplotlib cannot write (by its extension) or must not
    overwrite, before any work (:func:`~dancegraph._util.check_writable`).

    Raises
    ------
    InputError
        The extension is not an image format of matplotlib's (``.png``, ``.pdf``, ``.svg``,
        ``.jpg`` ...), or the path cannot be written.
    OutputExistsError
        ``path`` exists and ``force`` is false.

    Examples
    --------
    >>> check_plot_path("beats.txt")
    Traceback (most recent call last):
    dancegraph.errors.InputError: beats.txt: cannot write a plot as '.txt' (use .png, .pdf or .svg)
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    p = Path(path)
    ext = p.suffix.lstrip(".").lower()
    if ext and ext not in FigureCanvasAgg(Figure()).get_supported_filetypes():
        raise InputError(f"cannot write a plot as {p.suffix!r} (use .png, .pdf or .svg)",
                         path=p, remedy="output_path")
    return check_writable(p, force)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_beats(samples: np.ndarray, sr: int, beats: Beats, path: str | os.PathLike[str], *,
               reference: np.ndarray | None = None, title: str | None = None,
               force: bool = False, cutoff_hz: float = 150.0, order: int = 4,
               size: tuple[float, float] = (12.0, 5.0), dpi: int = 110) -> Path:
    """Waveform, low-pass dB volume curve, detected beats/downbeats and reference beats.

    Top panel: the waveform with the detected beats (thin red lines) and downbeats
    (thick dark red). Bottom panel: the paper's low-pass frame volume in dB
    (:func:`dancegraph.audio.paper.paper_volume`), the same beats, and, when given, the
    reference beats as green ticks along the bottom.

    Parameters
    ----------
    samples : ndarray
        Audio ``[N]`` or ``[N, C]``.
    sr : int
        Sample rate (Hz).
    beats : Beats
        Detection result.
    path : path-like
        Output image (``.png``, ``.pdf``, ``.svg``: whatever matplotlib writes).
    reference : array-like, optional
        Reference beat times (s).
    title : str, optional
        Figure title; default names the method and tempo.
    force : bool
        Overwrite an existing file.
    cutoff_hz, order : float, int
        Low-pass filter of the volume curve.
    size, dpi
        Figure size (inches) and resolution.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is false.

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_song
    >>> y, sr = example_song()
    >>> plot_beats(y, sr, example_beats(), "beats.png").stat().st_size > 10_000
    True
    """
    y = np.asarray(samples, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=1)
    p = Path(path)
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=size, sharex=True,
                                   gridspec_kw={"height_ratios": [1, 1.3]})
    try:
        dur = len(y) / float(sr) if sr else 0.0
        step = max(1, len(y) // 20000)
        t = np.arange(0, len(y), step) / float(sr)
        if len(y):
            # min/max envelope per block keeps peaks visible after decimation
            n = (len(y) // step) * step
            blocks = y[:n].reshape(-1, step) if n else y[:0].reshape(0, 1)
            tb = t[:len(blocks)]
            ax1.fill_between(tb, blocks.min(axis=1), blocks.max(axis=1), color="0.55",
                             lw=0)
        ax1.set_ylabel("amplitude")
        times, vol = paper_volume(y, sr, cutoff_hz=cutoff_hz, order=order)
        if len(vol):
            ax2.plot(times, vol, color="tab:blue", lw=1.0,
                     label=f"low-pass volume (< {cutoff_hz:g} Hz), dB")
        bt = np.asarray(beats.times, dtype=float)
        db = np.asarray(beats.downbeats, dtype=float)
        for ax in (ax1, ax2):
            for k, x in enumerate(bt):
                ax.axvline(x, color="tab:red", lw=0.7, alpha=0.8,
                           label="beats" if (k == 0 and ax is ax2) else None)
            for k, x in enumerate(db):
                ax.axvline(x, color="darkred", lw=2.0, alpha=0.9,
                           label="downbeats" if (k == 0 and ax is ax2) else None)
        if reference is not None and len(reference):
            r = np.asarray(reference, dtype=float)
            lo = float(np.min(vol)) if len(vol) else 0.0
            ax2.plot(r, np.full(len(r), lo), "|", color="tab:green", ms=18, mew=2,
                     label="reference beats")
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("dB")
        ax2.set_xlim(0, max(dur, 1e-3))
        if ax2.get_legend_handles_labels()[0]:
            ax2.legend(loc="upper right", fontsize=8)
        ax1.set_title(title or f"{len(bt)} beats, {beats.bpm:.1f} bpm "
                      f"(method {beats.method})")
        _save(fig, p, force=force, dpi=dpi)
    finally:
        plt.close(fig)
    return p


def plot_graph(graph: MotionGraph, path: str | os.PathLike[str], *, force: bool = False,
               max_nodes: int = 1500, size: tuple[float, float] = (14.0, 6.0),
               dpi: int = 110) -> Path:
    """The motion graph's node distance matrix and its segment lengths by kind.

    Left: the distance (as RMS joint distance after alignment, cm, i.e. ``100·√D``)
    from every end node (rows) to every start node (columns) of the graph's regular
    segments, clips in order and separated by thin lines; the chosen transitions are
    marked with cyan dots. Right: histograms of segment lengths (s) for big actions, tiny
    actions and transitions.

    Parameters
    ----------
    graph : MotionGraph
    path : path-like
        Output image.
    force : bool
        Overwrite an existing file.
    max_nodes : int
        Larger graphs show every n-th node so the matrix stays readable.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> plot_graph(example_graph(), "graph.png").name
    'graph.png'
    >>> plot_graph(example_graph(), "graph.png")
    Traceback (most recent call last):
    dancegraph.errors.OutputExistsError: graph.png: already exists (use --force to overwrite)
    """
    p = check_writable(path, force)
    end_w, start_w, regular = graph_windows(graph)
    step = max(1, -(-len(regular) // max_nodes))
    keep = np.arange(0, len(regular), step)
    from dataclasses import replace

    def _sub(w):
        return replace(w, x=w.x[keep], z=w.z[keep], y=w.y[keep], centroid=w.centroid[keep],
                       norm2=w.norm2[keep])

    rms = 100.0 * np.sqrt(pairwise_distances(_sub(end_w), _sub(start_w)))
    pos_of = {int(regular[i]): n for n, i in enumerate(keep)}
    segs = graph.segments
    marks = [(pos_of[t.source], pos_of[t.target]) for t in segs
             if t.transition and t.source in pos_of and t.target in pos_of]
    clips = np.array([segs[int(regular[i])].clip for i in keep])
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=size, gridspec_kw={"width_ratios": [1.2, 1]})
    try:
        thr_cm = 100.0 * np.sqrt(graph.stats.get("distance_threshold", np.nan))
        vmax = 3 * thr_cm if np.isfinite(thr_cm) and thr_cm > 0 else None
        im = ax1.imshow(rms, cmap="magma", interpolation="nearest", origin="upper",
                        vmin=0.0, vmax=vmax)
        fig.colorbar(im, ax=ax1, fraction=0.046, pad=0.04, label="RMS joint distance (cm)")
        for b in np.flatnonzero(np.diff(clips)) + 0.5:
            ax1.axhline(b, color="w", lw=0.3)
            ax1.axvline(b, color="w", lw=0.3)
        if marks:
            r, c = np.array(marks).T
            ax1.plot(c, r, ".", color="cyan", ms=2.0, label=f"{len(marks)} transitions")
            ax1.legend(loc="upper right", fontsize=8)
        ax1.set_xlabel("start node (segment)")
        ax1.set_ylabel("end node (segment)")
        ax1.set_title(f"node distances, {len(keep)} nodes"
                      + (f" (every {step}th)" if step > 1 else "")
                      + f"; threshold {thr_cm:.1f} cm RMS")
        groups = {"big": [], "tiny": [], "transition": []}
        for s in segs:
            groups["transition" if s.transition else s.kind].append(s.n_frames / graph.fps)
        bins = np.linspace(0, max(2.0, max((max(v) for v in groups.values() if v),
                                           default=2.0)), 33)
        for (name, vals), color in zip(groups.items(), ("tab:red", "tab:blue", "0.4"),
                                       strict=True):
            if vals:
                ax2.hist(vals, bins=bins, alpha=0.6, color=color,
                         label=f"{name} ({len(vals)})")
        ax2.set_yscale("log")
        ax2.set_xlabel("segment length (s)")
        ax2.set_ylabel("segments (log scale)")
        ax2.legend(fontsize=8)
        ax2.set_title(f"{len(graph.clip_names)} clips at {graph.fps:g} fps, "
                      f"{len(graph.edges)} edges")
        _save(fig, p, force=force, dpi=dpi)
    finally:
        plt.close(fig)
    return p


def _save(fig, path: Path, *, force: bool, dpi: int) -> None:
    """Lay out ``fig`` and write it atomically, in the format of the file's extension."""
    check_plot_path(path, force)
    fig.tight_layout()
    with atomic_path(path, force=force) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".").lower() or "png")


def plot_structure(samples: np.ndarray, sr: int, structure, path: str | os.PathLike[str], *,
                   title: str | None = None, force: bool = False,
                   size: tuple[float, float] = (12.0, 8.0), dpi: int = 110) -> Path:
    """Waveform with beats, downbeats and section bands; the bars' self-similarity matrix.

    Parameters
    ----------
    samples : ndarray
        Audio ``[N]`` or ``[N, C]``.
    sr : int
        Sample rate (Hz).
    structure : Structure
        :func:`dancegraph.audio.structure.analyze_structure`'s result.
    path : path-like
        Output image.
    title : str, optional
    force : bool
        Overwrite an existing file.
    size, dpi
        Figure size (inches) and resolution.

    Returns
    -------
    Path
    """
    y = np.asarray(samples, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=1)
    p = Path(path)
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=size,
                                   gridspec_kw={"height_ratios": [1, 2.2]})
    try:
        step = max(1, len(y) // 20000)
        n = (len(y) // step) * step
        if n:
            blocks = y[:n].reshape(-1, step)
            tb = np.arange(len(blocks)) * step / float(sr)
            ax1.fill_between(tb, blocks.min(axis=1), blocks.max(axis=1), color="0.55", lw=0)
        colours = plt.get_cmap("tab10")
        labels = sorted({s.label for s in structure.sections})
        for s in structure.sections:
            c = colours(labels.index(s.label) % 10)
            ax1.axvspan(s.start, s.end, color=c, alpha=0.25, lw=0)
            ax1.text(s.start, 0.95, f" {s.label}", transform=ax1.get_xaxis_transform(),
                     va="top", fontsize=11, weight="bold")
        for x in structure.beats:
            ax1.axvline(x, color="tab:red", lw=0.4, alpha=0.6)
        for x in structure.downbeats:
            ax1.axvline(x, color="darkred", lw=1.4, alpha=0.9)
        for a, _ in structure.phrases:
            ax1.axvline(a, color="k", lw=1.0, ls="--", alpha=0.7)
        ax1.set_xlim(0, max(len(y) / float(sr), structure.end, 1e-3))
        ax1.set_xlabel("time (s)  (red: beats, dark red: downbeats, dashed: phrases)")
        ax1.set_title(title or f"{structure.bpm:.1f} bpm, {structure.meter} beats per bar, "
                      f"{len(structure.sections)} sections "
                      f"({' '.join(s.label for s in structure.sections)})")
        edges = np.append(structure.bars, structure.end)
        ax2.pcolormesh(edges, edges, structure.ssm, cmap="magma", shading="flat")
        for s in structure.sections[1:]:
            ax2.axvline(s.start, color="cyan", lw=1.0)
            ax2.axhline(s.start, color="cyan", lw=1.0)
        ax2.set_aspect("equal")
        ax2.invert_yaxis()
        ax2.set_xlabel("time (s): bar by bar self-similarity (section boundaries in cyan)")
        _save(fig, p, force=force, dpi=dpi)
    finally:
        plt.close(fig)
    return p
