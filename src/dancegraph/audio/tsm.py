"""Tempo editing: WSOLA time-scale modification of whole songs and of segments.

* :func:`stretch` — a whole song at one rate.
* :func:`edit_tempo`, :func:`parse_edit`, :class:`TempoEdit` — segment edits
  (``START-END:RATE`` or ``START-END@BPM``), rendered in one pass along a
  :class:`~dancegraph.audio.timemap.TimeMap`.
* :func:`wsola` — the core loop shared by both.
* ``MIN_RATE``/``MAX_RATE`` (the accepted rates), ``OVERLAP``, ``NEAR_BIAS``, ``KEEP``,
  ``COARSE_SR`` — the method's constants.

WSOLA (waveform-similarity overlap-add [1]_) changes the tempo of a recording without
changing its pitch. Hann-windowed frames of ``frame_length`` samples are laid down every
``hop = frame_length * (1 - overlap)`` output samples; frame ``k`` is cut from the input
near the time map's position ``to_original(k * hop)``, shifted by up to ``tolerance``
samples to the offset whose waveform best matches the *natural continuation* of the
previous frame (normalised cross-correlation summed over channels: a coarse search on a
copy decimated to about 11 kHz, then a fine one around its winner; ties go to the
offset nearest the time map, ``NEAR_BIAS``; while the natural continuation lies within
``KEEP`` of the tolerance it is taken without a search). Frames are overlap-added and
divided by the window sum. All channels share one offset per frame, so the stereo image
is kept. Segment edits move the analysis positions along a time map whose local rate
jumps at the edit boundaries, so there is no splice and boundaries cannot click.
Known WSOLA limit: when speeding up, a short transient that falls in a skipped stretch
can be attenuated or lost.

The defaults (frame 2048 and tolerance 512 samples at 44.1 kHz, scaled with the sample
rate; overlap 0.5) were chosen by measurement: the study and the comparison with
audiotsm, librosa and rubberband are in BENCHMARKS.md (``## tsm``).

References
----------
.. [1] W. Verhelst, M. Roelands, "An overlap-add technique based on waveform similarity
   (WSOLA) for high quality time-scale modification of speech", ICASSP 1993.
.. [2] J. Driedger, M. Müller, "A review of time-scale modification of music signals",
   Applied Sciences 6(2), 2016.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..limits import RATE_RANGE
from .beats import detect_beats
from .timemap import TimeMap

__all__ = [
    "MIN_RATE",
    "MAX_RATE",
    "TempoEdit",
    "TimeMap",
    "edit_tempo",
    "parse_edit",
    "stretch",
    "wsola",
]

#: The accepted tempo rates (:data:`dancegraph.limits.RATE_RANGE`).
MIN_RATE, MAX_RATE = RATE_RANGE

#: Default frame length and tolerance at 44.1 kHz (scaled with the sample rate).
FRAME_LENGTH_44K = 2048
TOLERANCE_44K = 512
OVERLAP = 0.5
#: Preference for the nominal offset: NEAR_BIAS * (offset / tolerance)**2 is subtracted
#: from the coarse normalised correlation (in [-1, 1]).
NEAR_BIAS = 0.2
#: The natural continuation is kept without a search while it lies within
#: KEEP * tolerance of the nominal position.
KEEP = 0.5
#: Sample rate (Hz) of the coarse search's decimated copy.
COARSE_SR = 11025

_BLOCK = 128  # frames overlap-added per vectorised block


# ---------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------
def _check_samples(samples: np.ndarray) -> np.ndarray:
    x = np.asarray(samples)
    if x.ndim not in (1, 2):
        raise InputError(f"audio must be [N] or [N, channels], got shape {x.shape}")
    if x.ndim == 2 and x.shape[1] < 1:
        raise InputError("audio has no channels")
    if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
        raise InputError(f"audio must be real numbers, got dtype {x.dtype}")
    if x.size and not np.all(np.isfinite(x)):
        raise InputError("audio holds NaN or infinite samples")
    return x


def _check_sr(sr: int) -> int:
    try:
        sr_i = int(sr)
    except (TypeError, ValueError):
        raise InputError(f"sample rate must be a positive integer, got {sr!r}") from None
    if sr_i <= 0 or sr_i != sr:
        raise InputError(f"sample rate must be a positive integer, got {sr!r}")
    return sr_i


def _check_rate(rate: float, what: str = "rate") -> float:
    try:
        r = float(rate)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number, got {rate!r}") from None
    if not np.isfinite(r) or r <= 0:
        raise InputError(f"{what} must be a positive number, got {rate!r}")
    if not MIN_RATE <= r <= MAX_RATE:
        raise InputError(f"{what} {r:g} is outside [{MIN_RATE:g}, {MAX_RATE:g}]")
    return r


def _params(sr: int, frame_length: int | None, overlap: float,
            tolerance: int | None) -> tuple[int, int, int]:
    if frame_length is None:
        frame_length = max(16, int(round(FRAME_LENGTH_44K * sr / 44100 / 2)) * 2)
    if tolerance is None:
        tolerance = int(round(TOLERANCE_44K * sr / 44100))
    frame_length = int(frame_length)
    tolerance = int(tolerance)
    if frame_length < 16:
        raise InputError(f"frame_length must be >= 16 samples, got {frame_length}")
    if not 0.0 <= float(overlap) < 1.0:
        raise InputError(f"overlap must be in [0, 1), got {overlap}")
    hop = max(1, int(round(frame_length * (1.0 - float(overlap)))))
    if tolerance < 0:
        raise InputError(f"tolerance must be >= 0 samples, got {tolerance}")
    return frame_length, hop, tolerance


# ---------------------------------------------------------------------------------------
# the WSOLA core
# ---------------------------------------------------------------------------------------
def wsola(x: np.ndarray, centres: np.ndarray, out_len: int, *, frame_length: int,
          hop: int, tolerance: int, decimation: int | None = None) -> np.ndarray:
    """WSOLA with arbitrary analysis positions (the engine behind :func:`stretch`).

    Parameters
    ----------
    x : ndarray, shape [N, C]
        Input samples (float).
    centres : ndarray, shape [K]
        Nominal analysis centre (input sample, float) of synthesis frame ``k``, whose
        centre is output sample ``k * hop``; ``(K - 1) * hop`` must reach ``out_len``.
    out_len : int
        Number of output samples.
    frame_length, hop, tolerance : int
        Frame length, synthesis hop and maximum shift of an analysis frame (samples).
    decimation : int, optional
        Factor of the coarse search (default: ``round(sr / COARSE_SR)`` is chosen by the
        callers; 1 searches every offset at full rate).

    Returns
    -------
    ndarray, shape [out_len, C]
        The time-scaled signal, same dtype as ``x``.

    Notes
    -----
    The best offset maximises the normalised cross-correlation between the
    candidate frame and the natural continuation of the previous frame, summed over
    channels. The continuation itself is the exact maximiser; while it lies within
    ``KEEP * tolerance`` of the nominal position it is taken without a search (this
    is most frames near rate 1, and keeps the output close to the time map).
    Otherwise the search runs in two whole-array ``np.correlate`` steps: over all
    offsets of the tolerance window on a copy decimated by ``decimation`` (block
    means smoothed by [1, 2, 1] / 4), minus ``NEAR_BIAS * (offset / tolerance)**2``
    so that near-ties go to the nominal position, then at full rate over the
    ``2 * decimation + 1`` offsets around the coarse winner.
    """
    n_in, n_ch = x.shape
    n_frames = int(centres.size)
    N, H, tol = frame_length, hop, tolerance
    D = max(1, int(decimation or 1))
    half = N // 2

    starts = np.rint(centres).astype(np.int64) - half          # nominal frame starts
    margin = tol + 2 * D + N
    pad_left = margin + max(0, -int(starts.min()))
    total = pad_left + max(n_in, int(starts.max()) + H) + margin + N
    total += (-total) % D
    xp = np.zeros((total, n_ch), dtype=x.dtype)
    xp[pad_left:pad_left + n_in] = x
    starts = starts + pad_left

    # Cumulative energy (all channels): the energy of x[p:p+n] is cs[p+n] - cs[p].
    eps = 1e-10 * N * n_ch
    cs = _cumulative_energy(xp)
    chans = [np.ascontiguousarray(xp[:, c]) for c in range(n_ch)]
    if D > 1:
        xd = _decimate(xp, D)
        dchans = [np.ascontiguousarray(xd[:, c]) for c in range(n_ch)]
        Nd = max(1, N // D)
        csd = _cumulative_energy(xd)
        inv_d = (1.0 / np.sqrt(csd[Nd:] - csd[:-Nd] + 1e-10 * Nd * n_ch)).astype(np.float32)
    else:
        dchans, Nd = chans, N
        inv_d = (1.0 / np.sqrt(cs[N:] - cs[:-N] + eps)).astype(np.float32)
    sqrt = np.sqrt

    # Gentle preference for the nominal position (ties, e.g. the periods of a steady
    # tone, go to the offset nearest the time map): NEAR_BIAS * (offset / tol)^2 is
    # subtracted from the coarse normalised correlation (which lies in [-1, 1]).
    lags = np.arange(2 * tol // D + 2) * D - tol
    penalty = NEAR_BIAS * (lags / max(tol, 1)) ** 2
    keep = int(KEEP * tol)
    nominal = starts.tolist()
    positions = list(nominal)
    prev = nominal[0]
    rest = range(1, n_ch)
    ch0, dch0 = chans[0], dchans[0]
    correlate = np.correlate
    if tol > 0:
        for k in range(1, n_frames):
            nat = prev + H                                  # natural continuation
            if cs[nat + N] - cs[nat] <= eps:
                prev = nominal[k]                           # silent template: stay nominal
                positions[k] = prev
                continue
            lo = nominal[k] - tol
            hi = lo + 2 * tol
            if -keep <= nat - nominal[k] <= keep:
                # The continuation maximises the normalised correlation (Cauchy-
                # Schwarz); near the nominal position take it without a search.
                prev = nat
                positions[k] = nat
                continue
            if D > 1:
                ct, phase = divmod(nat, D)
                qlo, qhi = (lo - phase) // D, (hi - phase) // D
                corr = correlate(dch0[qlo:qhi + Nd], dch0[ct:ct + Nd])
                for c in rest:
                    corr += correlate(dchans[c][qlo:qhi + Nd], dchans[c][ct:ct + Nd])
                corr *= inv_d[qlo:qhi + 1]
                corr *= inv_d[ct]
                corr -= penalty[:corr.size]
                guess = (qlo + int(corr.argmax())) * D + phase
                plo, phi = max(lo, guess - D), min(hi, guess + D)
                if phi < plo:
                    plo = phi = min(max(guess, lo), hi)
                corr = correlate(ch0[plo:phi + N], ch0[nat:nat + N])
                for c in rest:
                    corr += correlate(chans[c][plo:phi + N], chans[c][nat:nat + N])
                corr /= sqrt(cs[plo + N:phi + 1 + N] - cs[plo:phi + 1] + eps)
                prev = plo + int(corr.argmax())
            else:                                           # low rates: one full search
                corr = correlate(ch0[lo:hi + N], ch0[nat:nat + N])
                for c in rest:
                    corr += correlate(chans[c][lo:hi + N], chans[c][nat:nat + N])
                corr *= inv_d[lo:hi + 1]
                corr *= inv_d[nat]
                corr -= penalty[:corr.size]
                prev = lo + int(corr.argmax())
            positions[k] = prev

    # Overlap-add, block by block, without a per-frame loop.
    window = (0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(N) / N)).astype(x.dtype)
    buf = np.zeros((n_frames * H + N + H, n_ch), dtype=x.dtype)
    wsum = np.zeros(n_frames * H + N + H, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.int64)
    views = np.lib.stride_tricks.sliding_window_view(xp, N, axis=0)   # [len, C, N]
    for b0 in range(0, n_frames, _BLOCK):
        b1 = min(n_frames, b0 + _BLOCK)
        frames = (views[positions[b0:b1]] * window).transpose(0, 2, 1)  # [B, N, C]
        for m in range(0, N, H):
            w = min(H, N - m)
            s = b0 * H + m
            view = buf[s:s + (b1 - b0) * H].reshape(b1 - b0, H, n_ch)
            view[:, :w] += frames[:, m:m + w]
            wview = wsum[s:s + (b1 - b0) * H].reshape(b1 - b0, H)
            wview[:, :w] += window[m:m + w]
    out = buf[half:half + out_len]
    wnorm = np.maximum(wsum[half:half + out_len], 1e-3).astype(x.dtype)
    return out / wnorm[:, None]


def _cumulative_energy(x: np.ndarray) -> np.ndarray:
    """``cs[i] = sum(x[:i] ** 2)`` over all channels (float64, length ``len(x) + 1``)."""
    sq = np.square(x[:, 0], dtype=np.float64)
    for c in range(1, x.shape[1]):
        sq += np.square(x[:, c], dtype=np.float64)
    cs = np.empty(sq.size + 1)
    cs[0] = 0.0
    np.cumsum(sq, out=cs[1:])
    return cs


def _decimate(x: np.ndarray, d: int) -> np.ndarray:
    """Block means of ``d`` samples smoothed by [1, 2, 1] / 4: a cheap low-pass + decimation.

    The constant delay (about ``d / 2`` samples) does not matter: template and
    candidates are both taken from the decimated signal.
    """
    m = x.shape[0] // d
    v = x[:m * d]
    b = v[0::d].copy()
    for i in range(1, d):
        b += v[i::d]
    b *= 1.0 / d
    out = 0.5 * b
    out[1:] += 0.25 * b[:-1]
    out[:-1] += 0.25 * b[1:]
    return out.astype(x.dtype, copy=False)


def _work_array(samples: np.ndarray) -> tuple[np.ndarray, bool]:
    x = _check_samples(samples)
    mono = x.ndim == 1
    dtype = np.float64 if x.dtype == np.float64 else np.float32
    x2 = np.ascontiguousarray(x[:, None] if mono else x, dtype=dtype)
    return x2, mono


def _render(x2: np.ndarray, mono: bool, sr: int, timemap: TimeMap, out_len: int,
            frame_length: int | None, overlap: float, tolerance: int | None) -> np.ndarray:
    N, H, tol = _params(sr, frame_length, overlap, tolerance)
    if out_len == 0 or x2.shape[0] == 0:
        shape = (out_len,) if mono else (out_len, x2.shape[1])
        return np.zeros(shape, dtype=x2.dtype)
    n_frames = out_len // H + 2
    centres = np.asarray(timemap.to_original(np.arange(n_frames) * (H / sr))) * sr
    decim = max(1, int(round(sr / COARSE_SR))) if tol >= 8 else 1
    y = wsola(x2, centres, out_len, frame_length=N, hop=H, tolerance=tol, decimation=decim)
    return y[:, 0].copy() if mono else y


def stretch(samples: np.ndarray, sr: int, rate: float, *, frame_length: int | None = None,
            overlap: float = OVERLAP, tolerance: int | None = None) -> np.ndarray:
    """Change the tempo of a recording by ``rate`` without changing its pitch (WSOLA).

    Parameters
    ----------
    samples : ndarray
        Audio, shape ``[N]`` (mono) or ``[N, C]``, float (any scale; ints are converted).
    sr : int
        Sample rate (Hz). Any rate works; the defaults below scale with it.
    rate : float
        Tempo factor in ``[0.25, 4]``: 1.25 plays 25 % faster, 0.8 plays slower.
    frame_length : int, optional
        Frame length (samples); default 2048 at 44.1 kHz (46 ms), scaled with ``sr``.
    overlap : float
        Overlap of successive synthesis frames, in ``[0, 1)``; default 0.5.
    tolerance : int, optional
        Maximum shift of an analysis frame (samples); default 512 at 44.1 kHz.

    Returns
    -------
    ndarray
        Exactly ``round(N / rate)`` samples, same channel layout as ``samples``
        (float32, or float64 when the input is float64).

    Raises
    ------
    InputError
        ``rate`` is not a number in ``[0.25, 4]``; ``sr`` is not a positive integer;
        ``samples`` is not 1-D/2-D finite real audio.

    Examples
    --------
    >>> import numpy as np
    >>> sr = 22050
    >>> y = np.sin(2 * np.pi * 440 * np.arange(sr) / sr)
    >>> stretch(y, sr, 1.25).shape
    (17640,)
    """
    x2, mono = _work_array(samples)
    sr_i = _check_sr(sr)
    r = _check_rate(rate)
    n = x2.shape[0]
    out_len = int(round(n / r))
    duration = n / sr_i
    return _render(x2, mono, sr_i, TimeMap.constant(r, duration), out_len,
                   frame_length, overlap, tolerance)


# ---------------------------------------------------------------------------------------
# segment edits
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TempoEdit:
    """One tempo edit of a segment of the original song.

    Attributes
    ----------
    start, end : float
        The segment, in seconds of the original song (``start < end``).
    rate : float or None
        Tempo factor for the segment (``START-END:RATE``), or None for a BPM edit.
    bpm : float or None
        Target tempo (``START-END@BPM``): the rate becomes ``bpm / detected bpm`` of
        the segment (default beat tracker).
    text : str
        The edit as written, used in error messages.
    """

    start: float
    end: float
    rate: float | None = None
    bpm: float | None = None
    text: str = ""

    def __str__(self) -> str:
        if self.text:
            return self.text
        tail = f":{self.rate:g}" if self.rate is not None else f"@{self.bpm:g}"
        return f"{self.start:g}-{self.end:g}{tail}"


_NUM = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_EDIT_RE = re.compile(rf"^\s*({_NUM})\s*-\s*({_NUM})\s*([:@])\s*({_NUM})\s*$")


def parse_edit(text: str) -> TempoEdit:
    """Parse ``START-END:RATE`` or ``START-END@BPM`` (seconds of the original song).

    Examples
    --------
    >>> parse_edit("10-20:1.25")
    TempoEdit(start=10.0, end=20.0, rate=1.25, bpm=None, text='10-20:1.25')
    >>> parse_edit("30.5-45@128").bpm
    128.0

    Raises
    ------
    InputError
        Malformed text, ``start >= end``, a negative start, a rate outside
        ``[0.25, 4]`` or a non-positive BPM.
    """
    s = str(text)
    m = _EDIT_RE.match(s)
    if not m:
        raise InputError(f"tempo edit {s!r}: expected START-END:RATE or START-END@BPM "
                         "(seconds), e.g. 10-20:1.25 or 30-45@128")
    start, end, kind, value = float(m[1]), float(m[2]), m[3], float(m[4])
    if start < 0:
        raise InputError(f"tempo edit {s!r}: start {start:g} s is negative")
    if not end > start:
        raise InputError(f"tempo edit {s!r}: end must be after start")
    if kind == ":":
        try:
            rate = _check_rate(value)
        except InputError as exc:
            raise InputError(f"tempo edit {s!r}: {exc}") from None
        return TempoEdit(start, end, rate=rate, text=s.strip())
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"tempo edit {s!r}: BPM must be positive")
    return TempoEdit(start, end, bpm=value, text=s.strip())


def _segment_rate(edit: TempoEdit, x2: np.ndarray, mono: bool, sr: int) -> float:
    if edit.rate is not None:
        try:
            return _check_rate(edit.rate)
        except InputError as exc:
            raise InputError(f"tempo edit {edit}: {exc}") from None
    a, b = int(round(edit.start * sr)), int(round(edit.end * sr))
    seg = x2[a:b, 0] if mono else x2[a:b].mean(axis=1)
    detected = float(detect_beats(np.ascontiguousarray(seg, dtype=np.float32), sr).bpm)
    if not (np.isfinite(detected) and detected > 0):
        raise InputError(f"tempo edit {edit}: no tempo detected in that segment")
    rate = float(edit.bpm) / detected
    try:
        return _check_rate(rate)
    except InputError:
        raise InputError(f"tempo edit {edit}: the segment's tempo is {detected:.1f} bpm; "
                         f"reaching {edit.bpm:g} bpm needs rate {rate:.3g}, outside "
                         f"[{MIN_RATE:g}, {MAX_RATE:g}]") from None


def edit_tempo(samples: np.ndarray, sr: int, edits: Iterable[TempoEdit | str], *,
               frame_length: int | None = None, overlap: float = OVERLAP,
               tolerance: int | None = None) -> tuple[np.ndarray, TimeMap]:
    """Change the tempo of segments of a song; the rest keeps rate 1.

    Parameters
    ----------
    samples : ndarray
        Audio, ``[N]`` or ``[N, C]``.
    sr : int
        Sample rate (Hz).
    edits : iterable of TempoEdit or str
        ``START-END:RATE`` or ``START-END@BPM`` edits (seconds of the original song),
        in any order, not overlapping (touching is fine), inside the song. ``@BPM``
        sets the segment's rate to ``BPM / detect_beats(segment, sr).bpm``.
    frame_length, overlap, tolerance
        WSOLA parameters, as in :func:`stretch`.

    Returns
    -------
    samples : ndarray
        The edited song, ``round(map.duration_edited * sr)`` samples, same layout.
    timemap : TimeMap
        Original ↔ edited time; ``timemap.to_edited(beats)`` moves beat times.

    Notes
    -----
    The whole song is rendered in one WSOLA pass whose analysis positions follow
    the time map, so there is no splice at the edit boundaries: the rate changes
    between two successive hops and neighbouring frames are cross-faded by the
    Hann overlap-add (no click). Outside the edits WSOLA at rate 1 reproduces the
    input (up to a constant shift of at most ``tolerance`` samples carried over
    from the last edit).

    Raises
    ------
    InputError
        A malformed edit, an edit outside the song, two overlapping edits (the
        message names the edit), or a rate outside ``[0.25, 4]``.

    Examples
    --------
    >>> import numpy as np
    >>> sr = 22050
    >>> y = np.random.default_rng(0).standard_normal(10 * sr).astype(np.float32) * 0.1
    >>> out, tmap = edit_tempo(y, sr, ["2-4:2", "6-8:0.5"])
    >>> round(tmap.duration_edited, 3), float(tmap.to_edited(5.0))
    (11.0, 4.0)
    """
    x2, mono = _work_array(samples)
    sr_i = _check_sr(sr)
    n = x2.shape[0]
    duration = n / sr_i
    parsed = [e if isinstance(e, TempoEdit) else parse_edit(e) for e in edits]
    slack = max(0.5 / sr_i, 0.0005)  # an end written to the ms (as messages show it)
    for e in parsed:
        if e.start < 0 or e.end > duration + slack or e.start >= duration:
            raise InputError(f"tempo edit {e}: outside the song (0-{duration:.3f} s)")
        if not e.end - e.start >= 1.0 / sr_i:
            raise InputError(f"tempo edit {e}: shorter than one sample")
    order = sorted(parsed, key=lambda e: (e.start, e.end))
    for a, b in zip(order, order[1:], strict=False):
        if b.start < a.end:
            raise InputError(f"tempo edit {b}: overlaps edit {a}")
    segs = [(e.start, min(e.end, duration), _segment_rate(e, x2, mono, sr_i)) for e in order]
    if n == 0:
        return _render(x2, mono, sr_i, TimeMap.identity(1.0), 0, frame_length, overlap,
                       tolerance), TimeMap.identity(1.0)
    tmap = TimeMap.from_segments(duration, segs)
    out_len = int(round(tmap.duration_edited * sr_i))
    y = _render(x2, mono, sr_i, tmap, out_len, frame_length, overlap, tolerance)
    return y, tmap
