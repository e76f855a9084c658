"""Reading and writing audio files (soundfile), with resampling (scipy)."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np

from .._util import atomic_path
from ..errors import InputError

__all__ = ["load_audio", "save_audio", "resample_audio", "check_audio_output",
           "check_audio_extension", "AUDIO_EXTENSIONS", "MP3_RATES", "OGG_MAX_RATE"]

_FORMATS = {".wav": ("WAV", "PCM_16"), ".flac": ("FLAC", "PCM_16"),
            ".ogg": ("OGG", "VORBIS"), ".mp3": ("MP3", "MPEG_LAYER_III")}
AUDIO_EXTENSIONS = tuple(_FORMATS)
"""The audio files :func:`save_audio` writes (soundfile format and subtype each)."""


def check_audio_extension(path: str | os.PathLike[str]) -> Path:
    """Refuse an audio output whose extension :func:`save_audio` does not write.

    Examples
    --------
    >>> check_audio_extension("click.txt")
    Traceback (most recent call last):
    dancegraph.errors.InputError: click.txt: unsupported audio extension '.txt'
    (use .wav, .flac, .ogg, .mp3)
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in _FORMATS:
        raise InputError(f"unsupported audio extension {ext or '(none)'!r} "
                         f"(use {', '.join(AUDIO_EXTENSIONS)})", path=p)
    return p


def resample_audio(samples: np.ndarray, sr_in: int, sr_out: int) -> np.ndarray:
    """Resample along axis 0 with ``scipy.signal.resample_poly`` (float32 out).

    Parameters
    ----------
    samples : ndarray
        Audio ``[N]`` or ``[N, C]``.
    sr_in, sr_out : int
        Sample rates in Hz (the ratio is approximated with denominators up to 10,000).

    Returns
    -------
    ndarray of float32
        About ``N * sr_out / sr_in`` samples, same channel layout.

    Examples
    --------
    >>> resample_audio(np.zeros(8000), 8000, 12000).shape
    (12000,)
    """
    if int(sr_in) == int(sr_out):
        return np.asarray(samples, dtype=np.float32)
    from scipy.signal import resample_poly

    frac = Fraction(int(sr_out), int(sr_in)).limit_denominator(10000)
    out = resample_poly(np.asarray(samples, dtype=np.float64), frac.numerator,
                        frac.denominator, axis=0)
    return out.astype(np.float32)


_STREAMED_SIZES = (0, 0x7FFFFFFF, 0xFFFFFFFF)
"""``data`` chunk sizes a WAV writer leaves when it cannot seek back (not a truncation)."""


def _wav_truncation(p: Path) -> tuple[int, int] | None:
    """(declared, present) bytes of a RIFF WAV's ``data`` chunk when the file ends more
    than 1 KiB before the size its header declares; None otherwise (not RIFF, complete,
    or a streamed file whose size was never written)."""
    with open(p, "rb") as f:
        head = f.read(1 << 16)
    if head[:4] != b"RIFF" or head[8:12] != b"WAVE":
        return None
    i = 12
    while i + 8 <= len(head):
        size = int.from_bytes(head[i + 4:i + 8], "little")
        if head[i:i + 4] == b"data":
            have = p.stat().st_size - (i + 8)
            if size in _STREAMED_SIZES or size - have <= 1024:
                return None
            return size, max(have, 0)
        i += 8 + size + (size & 1)
    return None


_QUIET_RMS = 3e-4
"""The RMS (about -70 dBFS) below which a mono mix counts as silence."""


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x, dtype=np.float64))))


def load_audio(path: str | os.PathLike[str], *, sr: int | None = None,
               mono: bool = True) -> tuple[np.ndarray, int]:
    """Read an audio file.

    Parameters
    ----------
    path : path-like
        A wav, flac, ogg or mp3 file (any bit depth, integer or float, any rate).
    sr : int, optional
        Resample to this rate (``scipy.signal.resample_poly``); default: the file's.
    mono : bool
        Mix channels down to one (mean). If false, the result is ``[N, C]``.

    Returns
    -------
    samples : ndarray of float32
        Shape ``[N]`` (mono) or ``[N, C]``, full scale ±1.
    sr : int
        The sample rate of ``samples``.

    Raises
    ------
    InputError
        The file is missing, not audio, corrupt, holds no samples or NaN/inf samples, is
        a WAV file cut short of the audio its header declares, or (``mono``) its channels
        cancel out in the mix (a channel of inverted polarity).

    Examples
    --------
    >>> from dancegraph.examples import example_song
    >>> path = save_audio("song.flac", *example_song(44100))
    >>> y, sr = load_audio(path, sr=22050)
    >>> y.dtype, sr, round(len(y) / sr, 2)
    (dtype('float32'), 22050, 9.0)
    >>> load_audio("missing.wav")
    Traceback (most recent call last):
    dancegraph.errors.InputError: missing.wav: no such audio file
    """
    import soundfile as sf

    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder, not an audio file", path=p)
    if not p.is_file():
        raise InputError("no such audio file", path=p)
    try:
        data, file_sr = sf.read(str(p), dtype="float32", always_2d=True)
    except Exception as exc:  # soundfile raises LibsndfileError, RuntimeError, TypeError...
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"cannot decode audio ({reason})", path=p) from None
    if data.shape[0] == 0:
        raise InputError("holds no audio samples (an empty or truncated file)", path=p)
    cut = _wav_truncation(p)
    if cut is not None:
        raise InputError(f"truncated WAV file: its header declares {cut[0]} bytes of "
                         f"audio, the file holds {cut[1]} ({cut[1] / cut[0]:.0%})", path=p)
    if data.size and not np.all(np.isfinite(data)):
        raise InputError("audio holds NaN or infinite samples", path=p)
    out = data.mean(axis=1) if mono else data
    if mono and data.shape[1] > 1 and _rms(out) < _QUIET_RMS:
        loud = max(_rms(data[:, c]) for c in range(data.shape[1]))
        if loud > 10 * _QUIET_RMS:
            # a channel of inverted polarity: the mix is silence, the song is not
            raise InputError(f"its channels cancel out when mixed to mono (a channel at "
                             f"{20 * np.log10(loud):.0f} dBFS, the mix below -70 dBFS: one "
                             "channel's polarity is inverted); mix it to mono yourself, "
                             "e.g. ffmpeg -af 'pan=mono|c0=c0-c1'", path=p)
    if sr is not None and int(sr) != int(file_sr):
        if int(sr) <= 0:
            raise InputError(f"sample rate must be positive, got {sr}")
        out = resample_audio(out, int(file_sr), int(sr))
        file_sr = int(sr)
    return np.ascontiguousarray(out, dtype=np.float32), int(file_sr)


_WRITE_BLOCK = 1 << 16
"""Frames per write call of :func:`save_audio`."""


def save_audio(path: str | os.PathLike[str], samples: np.ndarray, sr: int, *,
               force: bool = False) -> Path:
    """Write ``samples`` (``[N]`` or ``[N, C]``, float) atomically.

    The format follows the extension (wav: 16-bit PCM, flac: 16-bit, ogg: vorbis,
    mp3). Samples are clipped to ±1 (full scale); NaN becomes 0.

    Parameters
    ----------
    path : path-like
        Output file; ``.wav``, ``.flac``, ``.ogg`` or ``.mp3``.
    samples : ndarray
        Audio ``[N]`` or ``[N, C]``, float, full scale ±1.
    sr : int
        Sample rate, Hz.
    force : bool
        Overwrite an existing file (the file is always written to a temporary name,
        then renamed).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is false.
    InputError
        Unknown extension, audio the format cannot hold (:func:`check_audio_output`), or
        the encoder failing.

    Examples
    --------
    >>> from dancegraph.examples import example_song
    >>> y, sr = example_song()
    >>> save_audio("out.wav", y, sr).name
    'out.wav'
    >>> save_audio("out.wav", y[:sr], sr, force=True).stat().st_size   # 1 s, 16-bit
    44144
    >>> save_audio("out.wav", y, sr)
    Traceback (most recent call last):
    dancegraph.errors.OutputExistsError: out.wav: already exists (use --force to overwrite)
    """
    import soundfile as sf

    p = Path(path)
    data = np.clip(np.nan_to_num(np.asarray(samples, dtype=np.float32)), -1.0, 1.0)
    check_audio_output(p, int(sr), 1 if data.ndim == 1 else int(data.shape[1]))
    fmt, subtype = _FORMATS[p.suffix.lower()]
    with atomic_path(p, force=force) as tmp:
        try:
            # in blocks: libvorbis copies one write onto the stack (alloca), so an OGG of
            # more than about a minute written in one call crashes the process (SIGSEGV)
            with sf.SoundFile(str(tmp), "w", int(sr), 1 if data.ndim == 1 else
                              int(data.shape[1]), subtype=subtype, format=fmt) as fh:
                for i in range(0, max(len(data), 1), _WRITE_BLOCK):
                    fh.write(data[i:i + _WRITE_BLOCK])
        except (sf.LibsndfileError, RuntimeError, ValueError, TypeError) as exc:
            reason = str(exc).splitlines()[-1] if str(exc) else type(exc).__name__
            raise InputError(f"cannot write audio ({reason})", path=p) from None
    return p


MP3_RATES = (8000, 11025, 12000, 16000, 22050, 24000, 32000, 44100, 48000)
"""The sample rates an MP3 file holds (MPEG-1, 2 and 2.5)."""


OGG_MAX_RATE = 200000
"""The highest sample rate an OGG Vorbis file holds (Hz)."""


def check_audio_output(path: str | os.PathLike[str], sr: int, channels: int = 1) -> Path:
    """Refuse an audio output its format cannot hold, before the work that makes it.

    Parameters
    ----------
    path : path-like
        Output file; the format follows the extension (``.wav``, ``.flac``, ``.ogg``,
        ``.mp3``).
    sr : int
        Sample rate of the audio to write (Hz).
    channels : int
        Its channel count.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        An unknown extension, or an MP3 of more than 2 channels or of a rate not in
        :data:`MP3_RATES`, an OGG of a rate over :data:`OGG_MAX_RATE`, or a FLAC of
        more than 8 channels.

    Examples
    --------
    >>> check_audio_output("song.mp3", 44100, channels=6)
    Traceback (most recent call last):
    dancegraph.errors.InputError: song.mp3: MP3 holds at most 2 channels, the audio has 6;
    write .wav, .flac or .ogg
    """
    p = check_audio_extension(path)
    ext = p.suffix.lower()
    if ext == ".mp3" and channels > 2:
        raise InputError(f"MP3 holds at most 2 channels, the audio has {channels}; write "
                         ".wav, .flac or .ogg", path=p)
    if ext == ".mp3" and int(sr) not in MP3_RATES:
        raise InputError(f"MP3 cannot hold {int(sr)} Hz audio (its rates: "
                         f"{', '.join(map(str, MP3_RATES))}); write .wav, .flac or .ogg",
                         path=p)
    if ext == ".ogg" and int(sr) > OGG_MAX_RATE:
        # libvorbis crashes the process (SIGSEGV) on a higher rate
        raise InputError(f"OGG Vorbis holds at most {OGG_MAX_RATE} Hz, the audio has "
                         f"{int(sr)} Hz; write .wav or .flac", path=p)
    if ext == ".flac" and channels > 8:
        raise InputError(f"FLAC holds at most 8 channels, the audio has {channels}; write "
                         ".wav or .ogg", path=p)
    return p
