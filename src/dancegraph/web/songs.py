"""The songs the web app offers: sample and demo songs, uploads, tempo edits, analysis.

:class:`Song` is one song the page can pick; :class:`SongsMixin` is the song half of
:class:`~dancegraph.web.app.DanceApp` (listing, looking up, uploading with its size,
length and decoding checks, beat analysis, tempo edits, expiry). Every file it writes has
a name the server chose, in a per-song folder under the app's work folder.
"""

from __future__ import annotations

import math
import re
import secrets
import shutil
import threading
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError
from .handler import HTTPError

if TYPE_CHECKING:
    from .app import ServerConfig

__all__ = ["Song", "SongsMixin"]

#: magic bytes -> extension, so a decoder sees a file name of our choosing
_MAGIC = ((b"RIFF", ".wav"), (b"fLaC", ".flac"), (b"OggS", ".ogg"), (b"ID3", ".mp3"),
          (b"\xff\xfb", ".mp3"), (b"\xff\xf3", ".mp3"), (b"\xff\xf2", ".mp3"))


@dataclass
class Song:
    """A song the page can pick. ``path`` is always a name the server chose."""

    id: str
    name: str
    kind: str                      # demo | library | upload | edit
    path: Path                     # the audio as served (16-bit WAV, or a library file)
    duration: float = 0.0
    sr: int = 0
    source: Path | None = None     # original audio when this is a tempo edit
    edits: tuple[str, ...] = ()    # tempo edits of ``source`` (parse_edit text, its seconds)
    timemap: Any = None            # source time <-> this song's time, for an edit
    created: float = field(default_factory=time.time)
    analysis: dict[str, Any] | None = None

    def info(self) -> dict[str, Any]:
        """JSON-ready description (no server paths)."""
        return {"id": self.id, "name": self.name, "kind": self.kind,
                "duration": round(self.duration, 3), "sr": self.sr, "edits": list(self.edits)}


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
    return np.round(np.stack([mins, maxs], axis=1), 4).tolist()


class SongsMixin:
    """Song management of :class:`~dancegraph.web.app.DanceApp` (which sets the attributes).

    Attributes
    ----------
    config : ServerConfig
    work : Path
        The app's work folder (songs go to ``work/songs/<id>/``).
    """

    config: ServerConfig
    work: Path
    _songs: dict[str, Song]
    _lock: threading.Lock

    def _scan_songs_dir(self) -> None:
        from ..audio.io import AUDIO_EXTENSIONS

        d = self.config.songs_dir
        if d is None:
            return
        d = Path(d)
        if not d.is_dir():
            raise InputError("songs folder not found", path=d)
        for p in sorted(d.rglob("*")):
            if p.is_file() and p.suffix.lower() in AUDIO_EXTENSIONS:
                sid = "lib-" + secrets.token_hex(6)
                self._songs[sid] = Song(id=sid, name=_safe_name(p.name), kind="library", path=p)

    def _demo(self) -> Song:
        with self._lock:
            song = self._songs.get("demo")
        if song is not None:
            return song
        from ..audio.io import save_audio
        from ..pipeline import demo_song

        y, sr = demo_song()
        folder = self.work / "songs" / "demo"
        folder.mkdir(exist_ok=True)
        path = save_audio(folder / "audio.wav", y, sr, force=True)
        song = Song(id="demo", name="demo song (synthesised)", kind="demo", path=path,
                    duration=len(y) / sr, sr=sr)
        with self._lock:
            return self._songs.setdefault("demo", song)

    def songs(self) -> list[Song]:
        """Every song offered, demo first."""
        out = []
        if self.config.demo:
            try:
                out.append(self._demo())
            except ImportError:
                pass
        with self._lock:
            out += sorted((s for s in self._songs.values() if s.id != "demo"),
                          key=lambda s: (s.kind != "library", s.created))
        return out

    def song(self, song_id: str) -> Song:
        """The song ``song_id`` (HTTP 404 if unknown or expired)."""
        if song_id == "demo" and self.config.demo:
            return self._demo()
        with self._lock:
            song = self._songs.get(song_id)
        if song is None:
            raise HTTPError(404, f"no such song: {song_id}")
        if not song.sr:
            import soundfile as sf

            try:
                info = sf.info(str(song.path))
            except Exception:
                raise HTTPError(422, f"cannot decode {song.name}") from None
            song.duration, song.sr = float(info.duration), int(info.samplerate)
        return song

    def _new_song_folder(self, prefix: str) -> tuple[str, Path]:
        sid = f"{prefix}-{secrets.token_hex(8)}"
        folder = self.work / "songs" / sid
        folder.mkdir()
        return sid, folder

    def _register(self, song: Song) -> Song:
        with self._lock:
            self._songs[song.id] = song
        self._expire_songs()
        return song

    def _expire_songs(self) -> None:
        """Delete uploaded/edited songs older than ``job_ttl`` or beyond ``max_songs``."""
        with self._lock:
            mine = sorted((s for s in self._songs.values() if s.kind in ("upload", "edit")),
                          key=lambda s: s.created)
            now = time.time()
            drop = [s for s in mine if now - s.created > self.config.job_ttl]
            extra = len(mine) - len(drop) - self.config.max_songs
            if extra > 0:
                drop += [s for s in mine if s not in drop][:extra]
            for s in drop:
                del self._songs[s.id]
        for s in drop:
            shutil.rmtree(s.path.parent, ignore_errors=True)

    def add_upload(self, data: bytes, name: str = "") -> Song:
        """Store an uploaded song after checking it decodes and is short enough.

        Raises
        ------
        HTTPError
            413 if too large or too long, 415 if not a known audio container,
            422 if it does not decode.
        """
        import soundfile as sf

        from ..audio.io import load_audio, save_audio

        limit = int(self.config.max_upload_mb * 1024 * 1024)
        if len(data) > limit:
            raise HTTPError(413, f"upload larger than {self.config.max_upload_mb:g} MiB")
        ext = next((e for magic, e in _MAGIC if data.startswith(magic)), None)
        if ext is None:
            raise HTTPError(415, "not an audio file (expected WAV, FLAC, Ogg or MP3)")
        sid, folder = self._new_song_folder("up")
        try:
            raw = folder / f"upload{ext}"
            raw.write_bytes(data)
            try:
                declared = float(sf.info(str(raw)).duration)
            except Exception:
                raise HTTPError(422, "cannot decode the uploaded audio") from None
            if declared > self.config.max_duration:
                raise HTTPError(413, f"song longer than {self.config.max_duration:g} s "
                                     f"({declared:.1f} s)")
            try:
                y, sr = load_audio(raw)
            except InputError as exc:
                raise HTTPError(422, f"cannot decode the uploaded audio ({exc.reason})") from None
            duration = len(y) / sr
            if duration > self.config.max_duration:
                raise HTTPError(413, f"song longer than {self.config.max_duration:g} s")
            if duration < 1.0:
                raise HTTPError(422, f"song too short ({duration:.2f} s; need at least 1 s)")
            path = save_audio(folder / "audio.wav", y, sr, force=True)
            raw.unlink()
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        return self._register(Song(id=sid, name=_safe_name(name, "upload"), kind="upload",
                                   path=path, duration=duration, sr=sr))

    def analysis(self, song_id: str) -> dict[str, Any]:
        """Waveform peaks and the beat track of a song (computed once)."""
        song = self.song(song_id)
        if song.analysis is not None:
            return song.analysis
        from ..audio.io import load_audio

        y, sr = load_audio(song.path)
        result: dict[str, Any] = {"id": song.id, "duration": len(y) / sr, "sr": sr,
                                  "peaks": _peaks(y), "beats": [], "downbeats": [],
                                  "bpm": None, "beat_method": None}
        try:
            from ..audio.beats import detect_beats
        except ImportError as exc:
            result["beat_error"] = f"beat tracker unavailable ({exc})"
        else:
            b = detect_beats(y, sr)
            result.update(beats=np.round(b.times, 4).tolist(),
                          downbeats=np.round(b.downbeats, 4).tolist(),
                          bpm=float(b.bpm), beat_method=b.method)
        song.analysis = result
        return result

    def tempo(self, song_id: str, start: float, end: float, *, rate: float | None = None,
              bpm: float | None = None) -> Song:
        """A new song: ``song_id`` with ``[start, end)`` (seconds) played at a new tempo.

        Give ``rate`` (tempo factor: 1.25 = 25 % faster) or ``bpm`` (the region's new
        tempo; :func:`dancegraph.audio.tsm.edit_tempo` divides it by the region's
        tracked tempo). WSOLA keeps the pitch. ``end`` is clipped to the song. Edits
        are kept in the original song's seconds (``START-END:RATE``), so editing an
        edited song adds an edit to the original (not overlapping the earlier ones),
        and a dance of it runs :func:`~dancegraph.pipeline.run_dance` with ``edits``.
        """
        from ..audio.io import load_audio, save_audio
        from ..audio.tsm import edit_tempo, parse_edit

        song = self.song(song_id)
        if not (math.isfinite(start) and math.isfinite(end)) or not 0 <= start < end:
            raise HTTPError(400, "the region needs 0 <= start < end (seconds)")
        end = min(end, song.duration)
        if end - start < 0.25:
            raise HTTPError(400, "select a region of at least 0.25 s")
        # an edit of an edited song: its region goes back to the original's seconds, and
        # the new song is the original with every edit applied (as run_dance does it)
        source = song.source or song.path
        o_start, o_end = start, end
        if song.timemap is not None:
            o_start = float(song.timemap.to_original(start))
            o_end = float(song.timemap.to_original(end))
        span = f"{o_start:.3f}-{o_end:.3f}"
        if bpm is not None:
            if not math.isfinite(bpm) or not 20 <= bpm <= 400:
                raise HTTPError(400, "bpm must be between 20 and 400")
            text = f"{span}@{bpm:.2f}"  # edit_tempo tracks the region's own tempo
        else:
            if rate is None or not math.isfinite(rate) or not 0.25 <= rate <= 4.0:
                raise HTTPError(400, "tempo rate must be between 0.25 and 4")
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
        y, sr = load_audio(source)
        try:
            y2, timemap = edit_tempo(y, sr, parsed)
        except InputError as exc:
            raise HTTPError(400, str(exc)) from None
        sid, folder = self._new_song_folder("ed")
        path = save_audio(folder / "audio.wav", y2, sr, force=True)
        change = f"x{rate:.2f}" if bpm is None else f"{bpm:.0f} bpm"
        name = f"{song.name} [{start:.1f}-{end:.1f} s {change}]"
        return self._register(Song(id=sid, name=name[:120], kind="edit", path=path,
                                   duration=len(y2) / sr, sr=sr, source=source, edits=edits,
                                   timemap=timemap))
