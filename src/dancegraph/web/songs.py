"""The songs the web app offers: sample and demo songs, uploads, tempo edits, analysis.

:class:`Song` is one song the page can pick; :class:`SongStore` holds them (the
:class:`~dancegraph.web.app.DanceApp` owns one): listing and looking up, uploading with
its size, length and decoding checks, beat analysis, tempo edits and expiry. Every file
it writes has a name the server chose, in a per-song folder under its root.

The heavy parts (decoding an upload, analysis, a tempo edit) run on the app's one
:class:`~dancegraph.web.jobs.WorkPool`, identical work in flight shared. A song's
decoded audio is held once (mono float32) in a byte-bounded LRU cache,
:class:`BytesLRU`. An edited song keeps the song it was made from: the two expire
together (an edit's dance re-runs the edit on its source).
"""

from __future__ import annotations

import math
import re
import secrets
import shutil
import threading
import time
import urllib.parse
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np
import soundfile as sf

from ..audio.io import AUDIO_EXTENSIONS, load_audio, save_audio
from ..audio.structure import analyze_structure
from ..audio.tsm import TempoEdit, edit_tempo, parse_edit
from ..errors import InputError
from ..limits import BPM_RANGE, MIN_EDIT_SECONDS, RATE_RANGE, describe, in_range
from ..pipeline import demo_song
from .beats import BeatsChoice, BeatsFiles
from .handler import HTTPError, page_text
from .jobs import WorkPool

if TYPE_CHECKING:
    from .app import ServerConfig

__all__ = ["Song", "SongStore", "BytesLRU"]

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")

#: magic bytes -> extension, so a decoder sees a file name of our choosing
_MAGIC = ((b"RIFF", ".wav"), (b"fLaC", ".flac"), (b"OggS", ".ogg"), (b"ID3", ".mp3"),
          (b"\xff\xfb", ".mp3"), (b"\xff\xf3", ".mp3"), (b"\xff\xf2", ".mp3"))
_FORMATS = "WAV, FLAC, Ogg or MP3"


class BytesLRU(Generic[K, V]):
    """A least-recently-used cache bounded by the bytes of its values.

    Parameters
    ----------
    max_bytes : int
        The total size kept; the least recently used entries go first. A single value
        larger than this is not kept at all.
    size : callable
        ``size(value) -> bytes``.

    Examples
    --------
    >>> c = BytesLRU(10, size=len)
    >>> c.put("a", b"12345"); c.put("b", b"123456"); c.get("a") is None
    True
    >>> c.nbytes
    6
    """

    def __init__(self, max_bytes: int, size: Callable[[V], int]) -> None:
        self.max_bytes = int(max_bytes)
        self._size = size
        self._data: OrderedDict[K, tuple[V, int]] = OrderedDict()
        self._lock = threading.Lock()
        self.nbytes = 0

    def get(self, key: K) -> V | None:
        """The value for ``key`` (now the most recent), or None."""
        with self._lock:
            item = self._data.get(key)
            if item is None:
                return None
            self._data.move_to_end(key)
            return item[0]

    def put(self, key: K, value: V) -> None:
        """Keep ``value`` under ``key``, dropping the least recent beyond the bound."""
        n = int(self._size(value))
        with self._lock:
            self._pop(key)
            if n > self.max_bytes:
                return
            self._data[key] = (value, n)
            self.nbytes += n
            while self.nbytes > self.max_bytes:
                self._pop(next(iter(self._data)))

    def pop(self, key: K) -> None:
        """Forget ``key``."""
        with self._lock:
            self._pop(key)

    def _pop(self, key: K) -> None:
        item = self._data.pop(key, None)
        if item is not None:
            self.nbytes -= item[1]

    def __len__(self) -> int:
        return len(self._data)


@dataclass
class Song:
    """A song the page can pick. ``path`` is always a name the server chose."""

    id: str
    name: str
    kind: str                      # demo | library | upload | edit
    path: Path                     # the audio as served (16-bit WAV, or a library file)
    duration: float = 0.0
    sr: int = 0
    source: Song | None = None     # the song this tempo edit was made from (its root)
    edits: tuple[str, ...] = ()    # tempo edits of ``source`` (parse_edit text, its seconds)
    timemap: Any = None            # source time <-> this song's time, for an edit
    created: float = field(default_factory=time.time)
    used: float = field(default_factory=time.time)
    analyses: dict[tuple, dict[str, Any]] = field(default_factory=dict)  # per beats choice
    peaks: list[list[float]] | None = None

    @property
    def removable(self) -> bool:
        """An upload or an edit (the server made its folder)."""
        return self.kind in ("upload", "edit")

    def info(self) -> dict[str, Any]:
        """JSON-ready description (no server paths)."""
        return {"id": self.id, "name": self.name, "kind": self.kind,
                "duration": round(self.duration, 3), "sr": self.sr, "edits": list(self.edits),
                "source": self.source.id if self.source is not None else None}


def _safe_name(text: str, default: str = "song") -> str:
    """A display name: the last path part, printable, at most 80 characters."""
    text = urllib.parse.unquote(text or "").replace("\\", "/").rsplit("/", 1)[-1]
    text = re.sub(r"[^\w .()+-]", "_", text).strip(" .")[:80]
    return text or default


def _peaks(samples: np.ndarray, n: int = 1200) -> list[list[float]]:
    """Min and max of ``samples`` in ``n`` equal buckets (for drawing the waveform)."""
    if samples.size == 0:
        return []
    n = max(1, min(n, samples.size))
    edges = np.linspace(0, samples.size, n + 1).astype(np.int64)
    mins = np.minimum.reduceat(samples, edges[:-1])
    maxs = np.maximum.reduceat(samples, edges[:-1])
    return np.round(np.stack([mins, maxs], axis=1).astype(np.float64), 4).tolist()


def _edited_length(duration: float, edits: list[TempoEdit]) -> float | None:
    """The length after rate ``edits`` (None when a bpm edit makes it unknown yet)."""
    total = duration
    for e in edits:
        if e.rate is None:
            return None
        span = max(0.0, min(e.end, duration) - e.start)
        total += span / e.rate - span
    return total


class SongStore:
    """The songs of one web app: samples, the demo song, uploads and tempo edits.

    Parameters
    ----------
    config : ServerConfig
        Limits (``max_upload_mb``, ``max_duration``, ``max_songs``, ``job_ttl``,
        ``audio_cache_mb``), the songs folder, whether to offer the demo.
    root : Path
        Folder for song files (one sub-folder per song, created here).
    pool : WorkPool
        Where decoding, analysis and tempo edits run.

    Examples
    --------
    >>> store = SongStore(ServerConfig(), Path("songs"), WorkPool())   # doctest: +SKIP
    >>> store.list()[0].id                                              # doctest: +SKIP
    'demo'
    """

    def __init__(self, config: ServerConfig, root: Path, pool: WorkPool) -> None:
        self.config = config
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.pool = pool
        self.beats_files = BeatsFiles(self.root.parent / "beats", config.max_songs)
        self._songs: dict[str, Song] = {}
        self._lock = threading.Lock()
        self.audio_cache: BytesLRU[str, tuple[np.ndarray, int]] = BytesLRU(
            int(config.audio_cache_mb * 1024 * 1024), size=lambda v: v[0].nbytes)
        #: ``--songs`` files that do not decode: name -> why (listed by ``/api/songs``)
        self.unreadable: dict[str, str] = {}
        self._scan_songs_dir()

    # -- listing ------------------------------------------------------------------------
    def _scan_songs_dir(self) -> None:
        d = self.config.songs_dir
        if d is None:
            return
        d = Path(d)
        if not d.is_dir():
            raise InputError("is a file: --songs takes a folder of songs" if d.is_file()
                             else "songs folder not found", path=d)
        for p in sorted(d.rglob("*")):
            if p.is_file() and p.suffix.lower() in AUDIO_EXTENSIONS:
                sid = "lib-" + secrets.token_hex(6)
                self._songs[sid] = Song(id=sid, name=_safe_name(p.name), kind="library", path=p)

    def _demo(self) -> Song:
        with self._lock:
            song = self._songs.get("demo")
        if song is not None:
            return song
        y, sr = demo_song()
        folder = self.root / "demo"
        folder.mkdir(exist_ok=True)
        path = save_audio(folder / "audio.wav", y, sr, force=True)
        song = Song(id="demo", name="demo song (synthesised)", kind="demo", path=path,
                    duration=len(y) / sr, sr=sr)
        with self._lock:
            return self._songs.setdefault("demo", song)

    def list(self) -> list[Song]:
        """Every song offered, demo first; a ``--songs`` file that does not decode is left
        out of the list and named in :attr:`unreadable` (it made the whole list a 422)."""
        out = [self._demo()] if self.config.demo else []
        with self._lock:
            out += sorted((s for s in self._songs.values() if s.id != "demo"),
                          key=lambda s: (s.kind != "library", s.created))
        kept = []
        for s in out:
            try:
                kept.append(self._describe(s))
            except HTTPError as exc:
                self.unreadable[s.name] = exc.message
        return kept

    def get(self, song_id: str) -> Song:
        """The song ``song_id`` (HTTP 404 if unknown or expired); marks it used."""
        if song_id == "demo" and self.config.demo:
            return self._demo()
        with self._lock:
            song = self._songs.get(song_id)
        if song is None:
            raise HTTPError(404, f"no such song: {song_id}")
        song.used = time.time()
        if song.source is not None:
            song.source.used = song.used
        return self._describe(song)

    def _describe(self, song: Song) -> Song:
        if song.kind == "library" and not song.sr:
            try:
                info = sf.info(str(song.path))
                duration, rate = float(info.duration), int(info.samplerate)
            except Exception:
                duration, rate = 0.0, 0
            if not (duration > 0 and rate > 0):
                # a container whose header does not give its length (some Ogg and MP3
                # files): decode it once (the samples stay in the audio cache)
                try:
                    y, rate = self.audio(song)
                except InputError as exc:
                    raise HTTPError(422, f"cannot decode {song.name} ({exc.reason})") from None
                duration = len(y) / rate
            song.duration, song.sr = duration, rate
        return song

    def audio(self, song: Song) -> tuple[np.ndarray, int]:
        """The song's samples (mono float32, held once in the byte-bounded cache)."""
        hit = self.audio_cache.get(song.id)
        if hit is not None:
            return hit
        y, sr = load_audio(song.path)
        self.audio_cache.put(song.id, (y, sr))
        return y, sr

    # -- folders and expiry -------------------------------------------------------------
    def _new_song_folder(self, prefix: str) -> tuple[str, Path]:
        sid = f"{prefix}-{secrets.token_hex(8)}"
        folder = self.root / sid
        folder.mkdir()
        return sid, folder

    def _register(self, song: Song) -> Song:
        with self._lock:
            self._songs[song.id] = song
        self.expire()
        return song

    def expire(self, now: float | None = None) -> list[str]:
        """Delete uploads and edits unused for ``job_ttl`` s or beyond ``max_songs``.

        An upload and the edits made from it go together (an edit needs its source), as
        a group whose last use is its most recent member's. Returns the removed ids.
        """
        now = time.time() if now is None else now
        with self._lock:
            groups: dict[str, list[Song]] = {}
            for s in self._songs.values():
                if s.removable:
                    root = s.source if s.source is not None else s
                    groups.setdefault(root.id, []).append(s)
            order = sorted(groups.values(), key=lambda g: max(s.used for s in g))
            count = sum(len(g) for g in order)
            drop: list[Song] = []
            for g in order:
                if now - max(s.used for s in g) > self.config.job_ttl or \
                        count > self.config.max_songs:
                    drop += g
                    count -= len(g)
            for s in drop:
                self._songs.pop(s.id, None)
        for s in drop:
            self.audio_cache.pop(s.id)
            if s.removable:
                shutil.rmtree(s.path.parent, ignore_errors=True)
        return [s.id for s in drop]

    # -- uploads ------------------------------------------------------------------------
    def new_upload_file(self) -> tuple[str, Path]:
        """A fresh song folder and the file an upload's bytes are streamed into."""
        sid, folder = self._new_song_folder("up")
        return sid, folder / "upload.bin"

    def add_upload(self, sid: str, raw: Path, name: str = "") -> Song:
        """Check and store an upload already streamed to ``raw`` (see
        :meth:`new_upload_file`); on any failure its folder is removed.

        Raises
        ------
        HTTPError
            413 if too long, 415 if not a known audio container (empty, or e.g. M4A),
            422 if it does not decode or is shorter than 1 s.
        """
        folder = raw.parent
        display = _safe_name(name, "upload")
        try:
            with open(raw, "rb") as f:
                head = f.read(16)
            if not head:
                raise HTTPError(415, f"{display} is empty: choose an audio file "
                                     f"({_FORMATS})")
            ext = next((e for magic, e in _MAGIC if head.startswith(magic)), None)
            if ext is None:
                kind = " (an MP4/M4A/AAC file)" if head[4:8] == b"ftyp" else ""
                raise HTTPError(415, f"{display} is not a format this server reads{kind}: "
                                     f"convert it to {_FORMATS}")
            typed = raw.rename(folder / f"upload{ext}")

            def decode() -> tuple[Path, float, int]:
                # decoding and re-encoding run on the pool: at most ``jobs`` decoded
                # copies exist at once, however many uploads arrive together
                try:
                    declared = float(sf.info(str(typed)).duration)
                except Exception:
                    raise HTTPError(422, f"cannot decode {display}") from None
                if declared > self.config.max_duration:
                    raise HTTPError(413, f"song longer than {self.config.max_duration:g} s "
                                         f"({declared:.1f} s)")
                try:
                    y, sr = load_audio(typed)
                except InputError as exc:
                    raise HTTPError(422, f"cannot decode {display} ({exc.reason})") from None
                duration = len(y) / sr
                if duration > self.config.max_duration:
                    raise HTTPError(413, f"song longer than {self.config.max_duration:g} s")
                if duration < 1.0:
                    raise HTTPError(422, f"song too short ({duration:.2f} s; need at least "
                                         "1 s)")
                path = save_audio(folder / "audio.wav", y, sr, force=True)
                typed.unlink()
                self.audio_cache.put(sid, (y, sr))
                return path, duration, sr

            path, duration, sr = self.pool.run(None, decode)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            self.audio_cache.pop(sid)
            raise
        return self._register(Song(id=sid, name=display, kind="upload", path=path,
                                   duration=duration, sr=sr))

    # -- analysis -----------------------------------------------------------------------
    def analysis(self, song_id: str, choice: BeatsChoice | None = None) -> dict[str, Any]:
        """Waveform peaks, the beats of ``choice`` (the page's Beats control; default:
        detected by the default preset's tracker) and the song's sections, computed once
        per choice on the pool.

        Fewer than two beats is not an error here: ``beat_error`` names the song (by its
        display name) and ``remedy`` is ``"bpm"`` (the page offers its bpm field).
        """
        song = self.get(song_id)
        choice = choice or BeatsChoice()
        key = choice.key()
        if key in song.analyses:
            return song.analyses[key]

        def compute() -> dict[str, Any]:
            if key in song.analyses:
                return song.analyses[key]
            y, sr = self.audio(song)
            if song.peaks is None:
                song.peaks = _peaks(y)
            try:
                b = choice.beats(y, sr, self.beats_files, song.name)
            except InputError as exc:
                reason = page_text(exc.reason)
                raise InputError(reason if reason.startswith(song.name) else
                                 f"{song.name}: {reason}",
                                 remedy=exc.remedy or ("beats_file" if choice.source == "file"
                                                       else "bpm")) from None
            out: dict[str, Any] = {
                "id": song.id, "name": song.name, "duration": len(y) / sr, "sr": sr,
                "peaks": song.peaks, "beats": np.round(b.times, 4).tolist(),
                "downbeats": np.round(b.downbeats, 4).tolist(), "bpm": float(b.bpm),
                "beat_method": b.method, "octave": int(getattr(b, "octave", 0)),
                "meter": int(getattr(b, "meter", 0)), "choice": choice.__dict__,
                "sections": []}
            if len(b.times) < 2:
                out["beat_error"] = (f"{song.name}: no beats detected (silent, too short, or "
                                     "no steady pulse)")
                out["remedy"] = "bpm"
            else:
                try:
                    st = analyze_structure(y, sr, b)
                    out["sections"] = [{"start": round(float(x.start), 3),
                                        "end": round(float(x.end), 3), "label": x.label}
                                       for x in st.sections]
                    out["structure_notes"] = list(st.notes)
                except InputError as exc:
                    out["structure_notes"] = [exc.reason]
            song.analyses[key] = out
            return out

        return self.pool.run(("analysis", song.id, key), compute)

    # -- tempo edits --------------------------------------------------------------------
    def tempo(self, song_id: str, start: float, end: float, *, rate: float | None = None,
              bpm: float | None = None) -> Song:
        """A new song: ``song_id`` with ``[start, end)`` (seconds) played at a new tempo.

        Give ``rate`` (tempo factor: 1.25 = 25 % faster) or ``bpm`` (the region's new
        tempo; :func:`dancegraph.audio.tsm.edit_tempo` divides it by the region's
        tracked tempo). WSOLA keeps the pitch. ``end`` is clipped to the song. Edits
        are kept in the original song's seconds (``START-END:RATE``), so editing an
        edited song adds an edit to the original (not overlapping the earlier ones),
        and a dance of it runs :func:`~dancegraph.pipeline.run_dance` with ``edits``.
        The result may not be longer than ``max_duration`` (HTTP 413).
        """
        song = self.get(song_id)
        if not (math.isfinite(start) and math.isfinite(end)) or not 0 <= start < end:
            raise HTTPError(400, "the region needs 0 <= start < end (seconds)")
        if start >= song.duration:
            raise HTTPError(400, f"the region starts after the song's end "
                                 f"({song.duration:.2f} s)")
        end = min(end, song.duration)
        if end - start < MIN_EDIT_SECONDS:
            raise HTTPError(400, f"select a region of at least {MIN_EDIT_SECONDS:g} s")
        # an edit of an edited song: its region goes back to the original's seconds, and
        # the new song is the original with every edit applied (as run_dance does it)
        source = song.source or song
        o_start, o_end = start, end
        if song.timemap is not None:
            o_start = float(song.timemap.to_original(start))
            o_end = float(song.timemap.to_original(end))
        span = f"{o_start:.3f}-{o_end:.3f}"
        if bpm is not None:
            if not in_range(bpm, BPM_RANGE):
                raise HTTPError(400, f"bpm must be in {describe(BPM_RANGE)}")
            text = f"{span}@{bpm:.2f}"  # edit_tempo tracks the region's own tempo
        else:
            if rate is None or not in_range(rate, RATE_RANGE):
                raise HTTPError(400, f"tempo rate must be in {describe(RATE_RANGE)}")
            text = f"{span}:{rate:.4f}"
        edits = (*song.edits, text)
        try:
            parsed = [parse_edit(e) for e in edits]
        except InputError as exc:
            raise HTTPError(400, str(exc)) from None
        for e in parsed[:-1]:
            if e.start < o_end and o_start < e.end:
                raise HTTPError(400, f"the region overlaps the earlier edit {e.text}; "
                                     "pick another region or start from the original song")
        cap = self.config.max_duration
        predicted = _edited_length(source.duration, parsed)
        if predicted is not None and predicted > cap + 1e-6:
            raise HTTPError(413, f"the edited song would last {predicted:.1f} s, longer "
                                 f"than this server's {cap:g} s")

        def stretch() -> Song:
            # the stretch, the length check and the WAV all happen on the pool, so at
            # most ``jobs`` stretched copies exist at once
            y, sr = self.audio(source)
            try:
                y2, timemap = edit_tempo(y, sr, parsed)
            except InputError as exc:
                raise HTTPError(400, str(exc)) from None
            duration = len(y2) / sr
            if duration > cap + 1e-6:
                raise HTTPError(413, f"the edited song would last {duration:.1f} s, longer "
                                     f"than this server's {cap:g} s")
            sid, folder = self._new_song_folder("ed")
            try:
                path = save_audio(folder / "audio.wav", y2, sr, force=True)
            except BaseException:
                shutil.rmtree(folder, ignore_errors=True)
                raise
            change = f"x{rate:.2f}" if bpm is None else f"{bpm:.0f} bpm"
            name = f"{song.name} [{start:.1f}-{end:.1f} s {change}]"
            return self._register(Song(id=sid, name=name[:120], kind="edit", path=path,
                                       duration=duration, sr=sr, source=source,
                                       edits=edits, timemap=timemap))

        # identical edits in flight are one job and one new song
        return self.pool.run(("tempo", source.id, edits), stretch)
