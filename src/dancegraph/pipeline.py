"""The end-to-end jobs: a song and a library in, a dance out.

The command line (``dancegraph dance``, ``dancegraph demo``) and the web app both
call these functions, so neither holds orchestration of its own::

    song ──► beats (detected, --beats FILE, or a --bpm grid) ──► (tempo edits)
    library ──► motion graph (cached) ──────────────────────────────┤
                                              choreograph (search, warp, foot locking)
                                                                     ▼
                                      OUTDIR/dance.bvh, OUTDIR/report.json (, dance.mp4)

Every output is written atomically and none is overwritten without ``force``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._util import atomic_write_text, check_writable
from .audio.beats import read_beats_file
from .audio.demo import DEMO_SECTIONS, demo_song, demo_song_beats
from .audio.io import load_audio, save_audio
from .audio.onset import onset_features
from .audio.sources import beats_from_times, map_beats, song_beats
from .audio.structure import analyze_structure
from .audio.tsm import edit_tempo
from .data import sha256_file
from .errors import DanceGraphError, InputError, ToolMissingError
from .graph.store import library_report, load_graph
from .motion.bvh import save_bvh
from .render.video import find_ffmpeg, render
from .synth import edit as ed
from .synth.choreography import check_song, load_plan, plan_report, realise_plan, save_plan
from .synth.edit import make_plan
from .synth.params import SearchParams
from .synth.params import preset as preset_named
from .synth.structplan import check_styles

__all__ = [
    "run_dance",
    "check_style_option",
    "run_demo",
    "run_plan",
    "run_edit",
    "load_graph",
    # re-exported from dancegraph.audio (the CLI, the web app and the tests import them
    # from here)
    "demo_song",
    "demo_song_beats",
    "song_beats",
    "DEMO_SECTIONS",
]

Progress = Callable[[float, str], None] | None

#: Old private name of :func:`dancegraph.audio.sources.beats_from_times`
#: (benchmarks/dance.py imports it).
_beats_obj = beats_from_times


# --------------------------------------------------------------------------- jobs


def run_dance(audio_path: str | os.PathLike, out_dir: str | os.PathLike, *,
              library: str | os.PathLike | None = None, graph: Any = None, seed: int = 0,
              beats_file: str | os.PathLike | None = None, bpm: float | None = None,
              edits: Sequence[str] = (), video: bool = False, force: bool = False,
              on_progress: Progress = None, fps: float = 30.0, preset: str = "default",
              tracker: str | None = None, tracker_params: Mapping[str, Any] | None = None,
              foot_lock: bool | None = None, tempo_octave: str | int | None = "auto",
              **params: Any) -> dict[str, Any]:
    """Choreograph a dance to a song and write it.

    Parameters
    ----------
    audio_path : path
        The song (any format :func:`~dancegraph.audio.io.load_audio` reads).
    out_dir : path
        Output folder (created); gets ``dance.bvh`` and ``report.json``, with
        ``edits`` also ``<song>-edited.wav`` (the stretched song the dance follows),
        with ``video`` also ``dance.mp4``.
    library : path, optional
        Library folder or graph file (default: :func:`dancegraph.data.find_library`).
    graph : MotionGraph, optional
        An already loaded graph (overrides ``library``).
    seed : int
        Seed of the ``numpy.random.Generator``: the same inputs and seed give a
        byte-identical ``dance.bvh``.
    beats_file : path, optional
        Beat times instead of detection.
    bpm : float, optional
        A steady grid at this tempo instead of detection.
    edits : sequence of str
        Tempo edits ``START-END:RATE`` or ``START-END@BPM`` (seconds of the original).
        The song is stretched first; the beats (found on the original) go through the
        time map.
    video : bool
        Also render ``dance.mp4`` (needs ffmpeg).
    force : bool
        Overwrite existing outputs.
    on_progress : callable(fraction, message), optional
        Called as stages complete.
    fps : float
        Output frame rate (and the graph's, when building one).
    preset : {"default", "paper"}
        The configuration (:data:`dancegraph.synth.params.PRESETS`): its tracker, search
        parameters and foot locking, each overridden by the arguments below.
    tracker : {"default", "paper"}, optional
        The beat tracker (default: the preset's).
    tracker_params : mapping, optional
        Parameters of the paper tracker (``order``, ``cutoff_hz``, ``zero_phase``; default:
        the preset's when it uses that tracker); an InputError with the default tracker.
    foot_lock : bool, optional
        Lock the feet (default: the preset's: on, off in the paper preset).
    tempo_octave : {"auto", "tracked", "half", "double"} or int
        The dancing tempo octave (:func:`~dancegraph.audio.sources.song_beats`):
        ``"auto"`` chooses it for detected beats, the others override.
    **params
        Search parameters for :func:`dancegraph.synth.search.choreograph`: ``params`` (a
        SearchParams, or a mapping applied over the preset's) and single overrides.

    Returns
    -------
    dict
        ``out_dir``, ``bvh``, ``report_json`` (paths), ``audio`` (the edited song, when
        edited), ``video`` (when rendered), and ``report`` (the report dict).

    Raises
    ------
    InputError, SearchError, LibraryError, OutputExistsError, ToolMissingError

    Examples
    --------
    The demo song danced by the built-in example dancer:

    >>> from dancegraph.audio.demo import demo_song
    >>> from dancegraph.examples import example_graph
    >>> y, sr = demo_song()
    >>> _ = save_audio("song.wav", y, sr)
    >>> out = run_dance("song.wav", "out", graph=example_graph(), seed=1)
    >>> sorted(p.name for p in out["out_dir"].iterdir())
    ['dance.bvh', 'plan.json', 'report.json']
    >>> out["report"]["metrics"]["beat_sets_filled"]
    1.0
    """
    def step(f: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(float(f), msg)

    conf = preset_named(preset)
    tracker = conf.tracker if tracker is None else tracker
    if tracker not in ("default", "paper"):
        raise InputError(f"unknown beat tracker {tracker!r} (use 'default' or 'paper')")
    if tracker_params and tracker != "paper":
        raise InputError("--order, --cutoff and --zero-phase are options of the paper tracker "
                         "(--tracker paper)")
    if tracker_params is None:
        tracker_params = conf.tracker_params if tracker == conf.tracker else {}
    base = params.get("params")
    if base is None or isinstance(base, Mapping):
        params["params"] = SearchParams.from_kwargs(conf.search, **dict(base or {}))
    lock_feet = conf.foot_lock if foot_lock is None else bool(foot_lock)
    audio_path = Path(audio_path)
    out = Path(out_dir)
    bvh_path = out / "dance.bvh"
    report_path = out / "report.json"
    edited_path = out / f"{audio_path.stem}-edited.wav"
    video_path = out / "dance.mp4"
    plan_path = out / "plan.json"
    targets = [bvh_path, report_path, plan_path] + ([edited_path] if edits else []) + (
        [video_path] if video else [])
    for t in targets:
        check_writable(t, force)
    if video:
        find_ffmpeg()     # fail early, before the work
    step(0.02, "reading the song")
    samples, sr = load_audio(audio_path)
    name = audio_path.name
    follow = params.get("structure", params["params"].structure)
    # one onset analysis (and one chromagram) for the beats, the structure and the search
    features = onset_features(samples, sr, chroma=bool(follow) or beats_file is None)
    envelope = features.onset
    step(0.1, "finding the beats")
    beats = song_beats(samples, sr, beats_file=beats_file, bpm=bpm, audio_name=str(audio_path),
                       features=features, tracker=tracker, tracker_params=tracker_params,
                       tempo_octave=tempo_octave)
    music_path = audio_path
    if edits:
        step(0.2, "stretching the song")
        samples, tmap = edit_tempo(samples, sr, list(edits))
        beats = map_beats(beats, tmap)
        # the edited song's own onset analysis, for the search and the structure
        features = onset_features(samples, sr, chroma=bool(follow))
        envelope = features.onset
        out.mkdir(parents=True, exist_ok=True)
        save_audio(edited_path, samples, sr, force=force)
        music_path = edited_path
        name = edited_path.name
    duration = len(samples) / float(sr)
    step(0.3, "loading the motion graph")
    if graph is None:
        graph = load_graph(library, fps=fps)
    # (fewer than two beats: choreograph says why)
    structure = (analyze_structure(samples, sr, beats, features=features)
                 if follow and len(beats.times) >= 2 else None)
    step(0.5, "choreographing")
    song = {"path": str(Path(music_path).resolve()), "sha256": sha256_file(music_path),
            "duration": duration}
    plan, dance = make_plan(beats, graph, seed=int(seed), duration=duration, fps=fps,
                            music=name, envelope=envelope, song=song,
                            beats_source=str(getattr(beats, "method", "")),
                            tempo_edits=tuple(edits), lock_feet=lock_feet, structure=structure,
                            **params)
    step(0.8, "writing the dance")
    out.mkdir(parents=True, exist_ok=True)
    save_bvh(dance.motion, bvh_path, force=force)
    dance.report["library"] = library_report(graph)
    atomic_write_text(report_path, json.dumps(dance.report, indent=1, allow_nan=False) + "\n",
                      force=force)
    save_plan(plan, graph, plan_path, force=force)
    result: dict[str, Any] = {"out_dir": out, "bvh": bvh_path, "report_json": report_path,
                              "plan_json": plan_path, "report": dance.report,
                              "path": list(dance.path)}
    if edits:
        result["audio"] = edited_path
    if video:
        step(0.85, "rendering the video")
        with _video_last(out, music_path):
            render(dance.motion, music_path, video_path,
                   beats=np.asarray(dance.report["beats"]), fps=fps, force=force,
                   sections=(dance.report.get("structure") or {}).get("sections"),
                   on_progress=(lambda f, m="": step(0.85 + 0.15 * float(f), m)))
        result["video"] = video_path
    step(1.0, "done")
    return result


def check_style_option(graph: Any, options: Mapping[str, Any]) -> None:
    """Refuse, before any work, a ``style`` in :func:`run_dance`'s keyword arguments
    (single or in ``params``) that the graph's library does not have (the InputError
    names the library's styles).

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> check_style_option(example_graph(), {"params": {"beam": 8}})   # no style: nothing
    """
    base = options.get("params")
    wanted = options.get("style", base.get("style") if isinstance(base, Mapping)
                         else getattr(base, "style", None))
    if wanted:
        check_styles(graph, (wanted,) if isinstance(wanted, str) else wanted)


def run_demo(music: str | os.PathLike | None = None, *, library: str | os.PathLike | None = None,
             out_dir: str | os.PathLike = "dancegraph-demo", force: bool = False,
             video: bool | None = None, seed: int = 0, on_progress: Progress = None,
             notify: Callable[[str], None] | None = None, **params: Any) -> dict[str, Any]:
    """The README's main job: a dance to the demo song (or ``music``).

    Without ``music`` the synthesised :func:`demo_song` is written to
    ``OUT_DIR/demo-song.wav`` and danced to. The library comes from
    :func:`dancegraph.data.find_library`: ``library``, ``DANCEGRAPH_LIBRARY``,
    the fetched copy, or else the embedded library (no network needed; ``report.json``
    records which; ``notify`` is kept for callers and no longer called). ``video=None``
    renders ``dance.mp4`` when ffmpeg is available and skips it otherwise
    (``result["video_skipped"]`` says why). ``params`` are passed to :func:`run_dance`:
    ``preset``, ``tracker``, ``tracker_params``, ``foot_lock`` and the search parameters.

    Returns
    -------
    dict
        As :func:`run_dance`, plus ``music`` (the song danced to).

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> _ = example_graph().save("example.graph")
    >>> out = run_demo(library="example.graph", out_dir="demo", video=False)
    >>> out["music"].name, out["bvh"].name
    ('demo-song.wav', 'dance.bvh')
    """
    out = Path(out_dir)
    skipped = None
    if video is None:
        try:
            find_ffmpeg()
            video = True
        except (ToolMissingError, ImportError) as exc:
            video, skipped = False, str(exc)
    for t in (out / "dance.bvh", out / "report.json"):
        check_writable(t, force)
    if on_progress is not None:
        on_progress(0.01, "loading the motion graph")
    graph = load_graph(library, progress=on_progress is not None)
    if music is None:
        song = out / "demo-song.wav"
        check_writable(song, force)
        y, sr = demo_song()
        out.mkdir(parents=True, exist_ok=True)
        save_audio(song, y, sr, force=force)
        music = song
    result = run_dance(music, out, graph=graph, seed=seed, video=bool(video), force=force,
                       on_progress=on_progress, **params)
    result["music"] = Path(music)
    if skipped:
        result["video_skipped"] = skipped
    return result


# --------------------------------------------------------------------------- plans


@contextlib.contextmanager
def _video_last(out: Path, music: Path):
    """A failing video render (the last output) says that the dance itself was written
    and how to make the video from it, keeping the error's type and file."""
    try:
        yield
    except DanceGraphError as exc:
        how = (f" (dance.bvh, report.json and plan.json are written in {out}; make the "
               f"video from them with: dancegraph render {out / 'dance.bvh'} --music "
               f"{music} -o {out / 'dance.mp4'})")
        new = type(exc)(exc.reason + how, path=exc.path, line=exc.line)
        if "remedy" in exc.__dict__:
            new.remedy = exc.remedy
        raise new from exc


def _write_plan_outputs(real, graph, out: Path, *, force: bool, video: bool,
                        music_path: Path, step) -> dict[str, Any]:
    """dance.bvh, report.json and plan.json of a realised plan (+ dance.mp4)."""
    report = plan_report(real, graph)
    out.mkdir(parents=True, exist_ok=True)
    save_bvh(real.motion, out / "dance.bvh", force=force)
    atomic_write_text(out / "report.json", json.dumps(report, indent=1, allow_nan=False) + "\n",
                      force=force)
    save_plan(real.plan, graph, out / "plan.json", force=force)
    result: dict[str, Any] = {"out_dir": out, "bvh": out / "dance.bvh",
                              "report_json": out / "report.json", "plan_json": out / "plan.json",
                              "report": report, "plan": real.plan}
    if video:
        step(0.85, "rendering the video")
        with _video_last(out, music_path):
            render(real.motion, music_path, out / "dance.mp4",
                   beats=np.asarray(real.plan.beats), fps=real.plan.fps, force=force)
        result["video"] = out / "dance.mp4"
    return result


def run_plan(plan_path: str | os.PathLike, out_dir: str | os.PathLike, *,
             library: str | os.PathLike | None = None, graph: Any = None, video: bool = False,
             force: bool = False, on_progress: Progress = None) -> dict[str, Any]:
    """Realise a ``plan.json`` without searching: ``dance --plan PLAN -o OUT``.

    The song comes from the plan (a changed song file is an InputError); the graph
    must be the plan's (another is refused). Writes ``dance.bvh``, ``report.json`` and
    ``plan.json`` (with its anchors filled in) to ``out_dir``; a plan ``dance`` wrote
    gives the same ``dance.bvh`` bytes.

    Returns
    -------
    dict
        As :func:`run_dance` (plus ``plan``).
    """
    def step(f: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(float(f), msg)

    out = Path(out_dir)
    for name in ("dance.bvh", "report.json", "plan.json") + (("dance.mp4",) if video else ()):
        check_writable(out / name, force)
    if graph is None:
        graph = load_graph(library, fps=load_plan(plan_path).fps)
    plan = load_plan(plan_path, graph)
    music = check_song(plan)
    step(0.3, "playing the plan")
    real = realise_plan(plan, graph)
    result = _write_plan_outputs(real, graph, out, force=force, video=video, music_path=music,
                                 step=step)
    step(1.0, "done")
    return result


def run_edit(plan_path: str | os.PathLike, out_dir: str | os.PathLike, *,
             library: str | os.PathLike | None = None, graph: Any = None,
             regenerate: Sequence[tuple[float, float]] = (), pin: Sequence[int] = (),
             unpin: Sequence[int] = (), replace: Sequence[tuple[int, int]] = (),
             style: str | None = None, seed: int | None = None,
             beats_file: str | os.PathLike | None = None, edits: Sequence[str] = (),
             video: bool = False, force: bool = False,
             on_progress: Progress = None) -> dict[str, Any]:
    """Edit a plan and write the new plan, dance and report: ``dancegraph edit``.

    Order: the new beats or tempo edits (retime), then pin/unpin (indices of the input
    plan), then each regenerate (seconds of the resulting song), then each replace.
    Nothing is written unless every edit succeeds.

    Raises
    ------
    InputError, SearchError
        A bad argument, or an edit that cannot be satisfied (the message names the two
        segments of the join); nothing is written.
    """

    def step(f: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(float(f), msg)

    out = Path(out_dir)
    names = ["dance.bvh", "report.json", "plan.json"] + (["dance.mp4"] if video else [])
    if beats_file is not None and edits:
        raise InputError("give --beats or --edit, not both")
    if graph is None:
        graph = load_graph(library, fps=load_plan(plan_path).fps)
    plan = load_plan(plan_path, graph)
    music = check_song(plan)
    edited = None
    if edits:
        edited = out / f"{music.stem}-edited.wav"
        names.append(edited.name)
    for name in names:
        check_writable(out / name, force)
    new_seed = int(plan.seed + 1 if seed is None else seed)
    step(0.1, "editing the plan")
    if beats_file is not None:
        times = read_beats_file(beats_file, end=float(plan.song.get("duration") or 0) or None)
        plan = ed.retime(plan, times, graph=graph, seed=new_seed)
    elif edits:
        samples, sr = load_audio(music)
        samples, tmap = edit_tempo(samples, sr, list(edits))
        times = np.atleast_1d(np.asarray(tmap.to_edited(np.asarray(plan.beats)), dtype=np.float64))
        down = np.atleast_1d(np.asarray(tmap.to_edited(np.asarray(plan.downbeats)))) \
            if plan.downbeats else np.zeros(0)
        edited_samples = (samples, sr)
        plan = ed.retime(plan, times, graph=graph, seed=new_seed, downbeats=down,
                         duration=len(samples) / float(sr),
                         song={"path": str(edited.resolve()), "sha256": "", "duration": 0.0},
                         tempo_edits=tuple(plan.tempo_edits) + tuple(edits))
    if pin:
        plan = ed.pin(plan, *pin)
    if unpin:
        plan = ed.unpin(plan, *unpin)
    for k, (t0, t1) in enumerate(regenerate):
        plan = ed.regenerate(plan, float(t0), float(t1), seed=new_seed + k, graph=graph,
                             style=style)
    for i, seg in replace:
        plan = ed.replace(plan, int(i), int(seg), graph=graph)
    step(0.5, "playing the plan")
    real = realise_plan(plan, graph)
    out.mkdir(parents=True, exist_ok=True)
    if edited is not None:
        save_audio(edited, *edited_samples, force=force)
        song = dict(real.plan.song, sha256=sha256_file(edited))
        real = dataclasses.replace(real, plan=real.plan.replace(song=song))
        music = edited
    result = _write_plan_outputs(real, graph, out, force=force, video=video, music_path=music,
                                 step=step)
    if edited is not None:
        result["audio"] = edited
    step(1.0, "done")
    return result
