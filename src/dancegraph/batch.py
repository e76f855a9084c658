"""A catalogue of songs danced in one run: one task per song, on one process or many.

``dancegraph batch SONG_OR_DIR ... -o OUTDIR`` calls :func:`run_batch`::

    songs (files, folders) ──► find_songs: one Song each (folder name, NAME.beats beside it)
    library ──► the motion graph, loaded once ──► shared with every worker (sent once)
    each song ──► run_dance(...) in OUTDIR/<name>/ ──► OUTDIR/<name>/done.json (written last)
                                                   ──► OUTDIR/summary.csv (one row per song)

- Every song gets the same seed and options (search parameters, and whatever
  :func:`dancegraph.pipeline.run_dance` accepts: the CLI lists them in one table).
- A song's folder name is its file name without the suffix; a second song of the same
  name gets ``-2`` (``-3``, ...), in the order the songs were given.
- A ``NAME.beats`` file beside ``NAME.wav`` gives the song's beats (no detection).
- Resumable: a song whose folder holds ``done.json`` is finished and is skipped (its row
  comes from the marker) unless ``force``; the marker is written after every other output.
- One song's failure is a ``failed`` row of ``summary.csv`` with its error; the other
  songs go on.
- Where the tasks run is :mod:`dancegraph.distributed`'s business (``workers``,
  ``scheduler``); the dances are byte-identical on every backend.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ._util import atomic_write_text
from .audio.io import AUDIO_EXTENSIONS
from .distributed import Backend, open_backend
from .errors import DanceGraphError, InputError, OutputExistsError
from .pipeline import load_graph, run_dance

__all__ = [
    "Song",
    "BatchResult",
    "find_songs",
    "run_batch",
    "dance_song",
    "SUMMARY_COLUMNS",
    "DONE_MARKER",
]

#: The completion marker of a song's folder, written last (a JSON copy of its row).
DONE_MARKER = "done.json"
#: Written into a song's folder before its outputs: the folder belongs to the batch, so
#: a rerun may replace an unfinished song's partial outputs.
STARTED_MARKER = ".dancegraph-batch"
#: The columns of ``OUTDIR/summary.csv``.
SUMMARY_COLUMNS = ("song", "folder", "status", "seconds", "bpm", "mean_abs_sigma_minus_1",
                   "bas", "error")


@dataclass(frozen=True)
class Song:
    """One song of a batch.

    Parameters
    ----------
    path : Path
        The audio file.
    name : str
        Its folder below the batch's output folder (unique within the batch).
    beats : Path, optional
        A beat-times file used instead of detection (``NAME.beats`` beside the song).
    seed : int, optional
        A seed of its own (default: the batch's seed).
    """

    path: Path
    name: str
    beats: Path | None = None
    seed: int | None = None


@dataclass(frozen=True)
class _Task:
    """What a worker needs to dance one song (small: the graph is shared separately)."""

    song: Song
    folder: Path
    seed: int
    video: bool
    force: bool
    fps: float
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class BatchResult:
    """The outcome of :func:`run_batch`.

    Attributes
    ----------
    rows : list of dict
        One row per song (keys :data:`SUMMARY_COLUMNS`), in the order of the songs.
    summary : Path
        ``OUTDIR/summary.csv``.
    task_workers : list of str
        The worker of each song danced in this run (``"in-process"`` without Dask).
    task_cpu : list of float
        The CPU time of each of those songs' tasks (the task thread's), s.
    """

    rows: list[dict[str, Any]]
    summary: Path
    task_workers: list[str] = field(default_factory=list)
    task_cpu: list[float] = field(default_factory=list)

    def count(self, status: str) -> int:
        """Number of songs with ``status`` (``done``, ``skipped``, ``failed``)."""
        return sum(1 for r in self.rows if r["status"] == status)


# --------------------------------------------------------------------------- songs


def _is_audio(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in AUDIO_EXTENSIONS


def find_songs(inputs: Iterable[str | os.PathLike[str]]) -> list[Song]:
    """The songs of the files and folders ``inputs`` (a folder: its audio files, sorted).

    Folder names are the file names without suffix, made unique in the order given
    (``song``, ``song-2``, ...; compared without case, for case-insensitive file
    systems; never ``.``, ``..`` or ``summary.csv``). ``NAME.beats`` beside ``NAME.ext``
    becomes the song's ``beats``. A file given more than once (by name and in its folder,
    say) is one song.

    Raises
    ------
    InputError
        A path that does not exist, a file that is not audio, or no songs at all.

    Examples
    --------
    >>> songs = find_songs(["../shared/data/music/annotated"])   # doctest: +SKIP
    >>> songs[0].name, songs[0].beats.name                       # doctest: +SKIP
    ('bayesbeat_guitar_duple', 'bayesbeat_guitar_duple.beats')
    """
    files: list[Path] = []
    for given in inputs:
        p = Path(given)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if _is_audio(q))
            if not found:
                raise InputError(f"no audio files ({', '.join(AUDIO_EXTENSIONS)}) in this "
                                 "folder", path=p)
            files.extend(found)
        elif p.is_file():
            if p.suffix.lower() not in AUDIO_EXTENSIONS:
                raise InputError(f"not an audio file (expected one of "
                                 f"{', '.join(AUDIO_EXTENSIONS)})", path=p)
            files.append(p)
        else:
            raise InputError("no such file or folder", path=p)
    if not files:
        raise InputError("batch: no songs given")
    used: set[str] = {".", "..", "summary.csv"}   # OUTDIR itself, its parent, the summary
    seen: set[Path] = set()
    songs = []
    for f in files:
        if f.resolve() in seen:        # the same file given twice (as a file and in its
            continue                   # folder): one song, danced once
        seen.add(f.resolve())
        name, k = f.stem, 1
        while name.lower() in used:
            k += 1
            name = f"{f.stem}-{k}"
        used.add(name.lower())
        beats = f.with_suffix(".beats")
        songs.append(Song(path=f, name=name, beats=beats if beats.is_file() else None))
    return songs


# --------------------------------------------------------------------------- one song


def _finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _row(song: Song, status: str, seconds: float, report: Mapping[str, Any] | None = None,
         error: str = "") -> dict[str, Any]:
    metrics = (report or {}).get("metrics", {})
    return {"song": str(song.path), "folder": song.name, "status": status,
            "seconds": round(float(seconds), 3), "bpm": _finite((report or {}).get("bpm")),
            "mean_abs_sigma_minus_1": _finite(metrics.get("mean_abs_sigma_minus_1")),
            "bas": _finite(metrics.get("bas_fact")), "error": error}


def dance_song(task: _Task, graph: Any) -> dict[str, Any]:
    """Dance one song of a batch into its folder; a failure becomes a ``failed`` row.

    The folder must be new, empty, or one this batch started (its earlier partial
    outputs are replaced); any other existing folder is refused unless ``force``.
    ``done.json`` (the row) is written after every other output.

    Parameters
    ----------
    task : _Task
        The song, its folder, the seed and the options.
    graph : MotionGraph
        The shared motion graph.

    Returns
    -------
    dict
        The song's row (keys :data:`SUMMARY_COLUMNS`).
    """
    t0 = time.perf_counter()
    folder = task.folder
    try:
        fresh = not folder.exists() or (folder.is_dir() and not any(folder.iterdir()))
        ours = (folder / STARTED_MARKER).is_file()
        if not (fresh or ours or task.force):
            raise OutputExistsError(f"{folder}: exists and was not written by a batch; "
                                    "use --force to replace its files")
        (folder / DONE_MARKER).unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / STARTED_MARKER).write_text("dancegraph batch: this song is not finished\n")
        result = run_dance(task.song.path, folder, graph=graph, seed=task.seed,
                           beats_file=task.song.beats, video=task.video, force=True,
                           fps=task.fps, **dict(task.options))
        row = _row(task.song, "done", time.perf_counter() - t0, result["report"])
    except (DanceGraphError, OSError) as exc:
        return _row(task.song, "failed", time.perf_counter() - t0,
                    error=_batch_remedy(_one_line(exc), task.song))
    except Exception as exc:   # a bug in one song must not stop the others; keep its type
        return _row(task.song, "failed", time.perf_counter() - t0,
                    error=_one_line(exc, internal=True))
    atomic_write_text(folder / DONE_MARKER, json.dumps(row, indent=1) + "\n", force=True)
    (folder / STARTED_MARKER).unlink(missing_ok=True)
    return row


_DANCE_REMEDY = "; give the tempo with --bpm B (or beat times with --beats FILE)"
"""The end of song_beats' no-beats message: options of ``dance``, not of ``batch``."""


def _batch_remedy(text: str, song: Song) -> str:
    """``text`` with dance's remedy for a song without beats made batch's: a beats file
    beside the song (batch has no --bpm or --beats)."""
    if not text.endswith(_DANCE_REMEDY):
        return text
    return (text[:-len(_DANCE_REMEDY)] + f"; put its beat times in "
            f"{song.path.with_suffix('.beats').name} beside it (one time in seconds per line)")


def _one_line(exc: BaseException, internal: bool = False) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"internal error ({type(exc).__name__}): {text}" if internal else text


def _finished_row(song: Song, folder: Path) -> dict[str, Any] | None:
    """The row stored in a finished song's marker (None when it is not finished)."""
    marker = folder / DONE_MARKER
    try:
        row = json.loads(marker.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(row, dict) or row.get("status") != "done":
        return None
    return {**_row(song, "skipped", 0.0), **{k: row.get(k) for k in SUMMARY_COLUMNS},
            "song": str(song.path), "folder": song.name, "status": "skipped"}


# --------------------------------------------------------------------------- the batch


def _is_summary(path: Path) -> bool:
    """Whether ``path`` is a ``summary.csv`` a batch wrote (its header is the columns)."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            return f.readline().rstrip("\r\n") == ",".join(SUMMARY_COLUMNS)
    except (OSError, UnicodeDecodeError):
        return False


def write_summary(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``summary.csv`` (columns :data:`SUMMARY_COLUMNS`, empty cells for n/a)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in SUMMARY_COLUMNS})
    return atomic_write_text(path, buf.getvalue(), force=True)


def run_batch(songs: Sequence[Song] | Iterable[str | os.PathLike[str]],
              out_dir: str | os.PathLike[str], *, library: str | os.PathLike | None = None,
              graph: Any = None, seed: int = 0, video: bool = False, force: bool = False,
              workers: int = 1, scheduler: str | None = None, fps: float = 30.0,
              options: Mapping[str, Any] | None = None, progress: bool | None = False,
              backend: Backend | None = None) -> BatchResult:
    """Dance every song into ``out_dir/<name>/`` and write ``out_dir/summary.csv``.

    Parameters
    ----------
    songs : sequence of Song, or of paths
        Songs (:func:`find_songs` is applied to paths: files and folders).
    out_dir : path
        The batch's folder (created; an existing one is resumed).
    library : path, optional
        Library folder or graph file (as :func:`dancegraph.pipeline.load_graph`).
    graph : MotionGraph, optional
        An already loaded graph (overrides ``library``).
    seed : int
        The seed of every song (a :class:`Song` may carry its own).
    video : bool
        Also render each ``dance.mp4``.
    force : bool
        Dance finished songs again (and replace folders a batch did not write).
    workers : int
        1: in this process; more: a Dask ``LocalCluster`` of that many processes.
    scheduler : str, optional
        Address of a Dask cluster to use instead.
    fps : float
        Output frame rate.
    options : mapping, optional
        More keyword arguments of :func:`dancegraph.pipeline.run_dance` for every song
        (e.g. ``params=SearchParams(...)``).
    progress : bool or None
        A progress bar over the songs (None: on a terminal only).
    backend : Backend, optional
        An open backend to use (then ``workers``/``scheduler`` are ignored).

    Returns
    -------
    BatchResult

    Raises
    ------
    InputError, LibraryError, ToolMissingError
        Before any song: bad songs, library, options or backend. A song's own failure
        is its ``failed`` row instead.

    Examples
    --------
    >>> from dancegraph.audio.io import save_audio
    >>> from dancegraph.examples import example_graph, example_song
    >>> save_audio("song.wav", *example_song())
    PosixPath('song.wav')
    >>> res = run_batch(["song.wav"], "batch-out", graph=example_graph(), seed=1)
    >>> res.rows[0]["folder"], res.rows[0]["status"], round(res.rows[0]["bpm"])
    ('song', 'done', 120)
    >>> run_batch(["song.wav"], "batch-out", graph=example_graph()).rows[0]["status"]
    'skipped'
    """
    songs = list(songs)
    if not all(isinstance(s, Song) for s in songs):
        songs = find_songs(songs)
    names = [s.name.lower() for s in songs]
    if len(set(names)) != len(names):
        raise InputError("batch: two songs share a folder name")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("the batch output must be a folder", path=out)
    summary = out / "summary.csv"
    if not force and (summary.is_dir() or (summary.exists() and not _is_summary(summary))):
        raise OutputExistsError(f"{summary}: exists and was not written by a batch; use "
                                "--force to replace it")
    out.mkdir(parents=True, exist_ok=True)
    options = dict(options or {})
    for bad in ("graph", "library", "seed", "beats_file", "video", "force", "fps",
                "on_progress"):
        if bad in options:
            raise InputError(f"batch: option {bad!r} is set by the batch itself")

    rows: list[dict[str, Any] | None] = [None] * len(songs)
    todo: list[tuple[int, _Task]] = []
    for i, s in enumerate(songs):
        folder = out / s.name
        finished = None if force else _finished_row(s, folder)
        if finished is not None:
            rows[i] = finished
            continue
        todo.append((i, _Task(song=s, folder=folder, seed=int(s.seed if s.seed is not None
                                                               else seed),
                              video=bool(video), force=bool(force), fps=float(fps),
                              options=options)))
    result = BatchResult(rows=[], summary=summary)
    if todo:
        if graph is None:
            graph = load_graph(library, fps=fps, progress=bool(progress))
        if backend is None:
            with open_backend(workers, scheduler) as b:
                _dance_all(b, graph, todo, rows, summary, progress)
                result.task_workers, result.task_cpu = list(b.task_workers), list(b.task_cpu)
        else:
            start = len(backend.task_workers)
            _dance_all(backend, graph, todo, rows, summary, progress)
            result.task_workers = list(backend.task_workers[start:])
            result.task_cpu = list(backend.task_cpu[start:])
    result.rows = [r for r in rows if r is not None]
    write_summary(summary, result.rows)
    return result


def _dance_all(backend: Backend, graph: Any, todo: list[tuple[int, _Task]],
               rows: list[dict[str, Any] | None], summary: Path,
               progress: bool | None) -> None:
    """Run the tasks; each finished song updates ``rows`` and ``summary.csv``."""
    shared = {"graph": backend.share(graph)}
    tasks = [t for _, t in todo]
    for k, row in backend.run(dance_song, tasks, shared=shared, progress=progress,
                              desc="songs", unit="song"):
        rows[todo[k][0]] = row
        write_summary(summary, [r for r in rows if r is not None])


def with_seed(song: Song, seed: int) -> Song:
    """``song`` with a seed of its own (for catalogues that vary the seed per song)."""
    return replace(song, seed=int(seed))
