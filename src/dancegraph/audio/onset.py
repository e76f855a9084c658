"""Onset strength: a multi-band, log-compressed spectral flux (the default tracker's input).

* :func:`onset_features` → :class:`OnsetFeatures` — spectrogram, flux and envelope from
  one STFT, shared by the tracker, the downbeats and the motion search.
* :func:`onset_envelope` — the envelope alone (``(envelope, fps)``).
* :func:`log_spectrogram`, :func:`spectral_flux`, :func:`envelope_from_flux`,
  :func:`onset_bands`, :func:`log_filterbank` — the stages.
* :func:`chromagram` — a long-window pitch-class profile (for the downbeats).

The envelope follows the "LogFiltSpecFlux" recipe [1]_ with a SuperFlux-style maximum
filter across frequency [2]_:

1. mono audio (rates of 44.1 kHz and above decimated by an integer factor to about
   22 kHz), Hann-windowed STFT of about 46 ms (1024 samples at 22.05 kHz), 50 frames
   per second (the beat tracker's rate; the ±70 ms beat tolerance needs no more);
2. magnitudes grouped by a triangular filterbank with 12 bands per octave between
   30 Hz and 11 kHz (bands narrower than one FFT bin are merged);
3. logarithmic compression ``log10(1 + mul * S)``;
4. half-wave rectified difference to the (frequency-max-filtered) previous frame;
5. the bands are summed in three groups (low < 200 Hz: kick and bass, mid, high), each
   group is normalised by its own robust scale and the low group is weighted up
   (``low_weight``), which keeps the low-frequency emphasis of the paper's method while
   still hearing music without drums;
6. a moving average (``detrend_s``) is subtracted and the result half-wave rectified.

References
----------
.. [1] S. Böck, F. Krebs, M. Schedl, "Evaluating the online capabilities of onset
   detection methods", ISMIR 2012.
.. [2] S. Böck, G. Widmer, "Maximum filter vibrato suppression for onset detection",
   DAFx 2013.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OnsetFeatures", "onset_features", "onset_envelope", "onset_bands",
           "log_spectrogram", "spectral_flux", "envelope_from_flux", "log_filterbank",
           "chromagram", "FPS", "LOW_SPLIT_HZ", "HIGH_SPLIT_HZ"]

ANALYSIS_SR = 22050
#: Frames per second of the onset envelope.
FPS = 50.0
WINDOW_S = 0.046
#: Upper edge (Hz) of the low band group (kick and bass).
LOW_SPLIT_HZ = 200.0
#: Lower edge (Hz) of the high band group.
HIGH_SPLIT_HZ = 2000.0


def log_filterbank(sr: int, n_fft: int, *, bands_per_octave: int = 12,
                   fmin: float = 30.0, fmax: float = 11000.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangular filters with logarithmically spaced centres.

    Parameters
    ----------
    sr : int
        Sample rate (Hz).
    n_fft : int
        FFT size; the filters act on its ``n_fft // 2 + 1`` bins.
    bands_per_octave, fmin, fmax : float
        Spacing and range (Hz) of the centre frequencies.

    Returns
    -------
    fb : ndarray, shape ``[n_bins, n_bands]``
        Filter weights (each filter's peak is 1).
    centres : ndarray, shape ``[n_bands]``
        Centre frequency of each band in Hz.

    Examples
    --------
    >>> fb, fc = log_filterbank(22050, 2048)
    >>> fb.shape[0]
    1025
    """
    freqs = np.fft.rfftfreq(n_fft, 1.0 / sr)
    fmax = min(fmax, sr / 2.0)
    n = int(np.floor(np.log2(fmax / fmin) * bands_per_octave)) + 1
    centres = fmin * 2.0 ** (np.arange(n) / bands_per_octave)
    bins = np.unique(np.round(centres / (sr / n_fft)).astype(int))
    bins = bins[(bins > 0) & (bins < len(freqs) - 1)]
    fb = np.zeros((len(freqs), max(len(bins) - 2, 1)), dtype=np.float32)
    for k in range(1, len(bins) - 1):
        lo, mid, hi = bins[k - 1], bins[k], bins[k + 1]
        fb[lo:mid + 1, k - 1] = np.linspace(0.0, 1.0, mid - lo + 1)
        fb[mid:hi + 1, k - 1] = np.linspace(1.0, 0.0, hi - mid + 1)
    return fb, freqs[bins[1:-1]] if len(bins) > 2 else freqs[bins[:1]]


_FB_CACHE: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _stft_mag(y: np.ndarray, n_fft: int, hop: int) -> np.ndarray:
    """Magnitude STFT ``[frames, bins]`` (float32) with centred frames (zero padding)."""
    import scipy.fft

    pad = n_fft // 2
    yp = np.pad(np.asarray(y, dtype=np.float32), (pad, pad))
    n_frames = 1 + (len(yp) - n_fft) // hop
    if n_frames < 1:
        return np.zeros((0, n_fft // 2 + 1), dtype=np.float32)
    frames = np.lib.stride_tricks.as_strided(
        yp, shape=(n_frames, n_fft), strides=(yp.strides[0] * hop, yp.strides[0]),
        writeable=False)
    win = np.hanning(n_fft + 1)[:-1].astype(np.float32)
    out = np.empty((n_frames, n_fft // 2 + 1), dtype=np.float32)
    step = 1024
    for i in range(0, n_frames, step):
        out[i:i + step] = np.abs(scipy.fft.rfft(frames[i:i + step] * win, axis=1))
    return out


def _prepare(samples: np.ndarray, sr: int) -> tuple[np.ndarray, int]:
    """Mono float32; rates of 44.1 kHz and more are decimated by an integer factor
    (block mean) to about 22 kHz, which keeps everything below 11 kHz that matters."""
    y = np.asarray(samples, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=1)
    q = int(sr) // ANALYSIS_SR
    if q >= 2:
        n = (len(y) // q) * q
        y = y[:n].reshape(-1, q).mean(axis=1)
        return y, int(sr) // q if int(sr) % q == 0 else int(round(sr / q))
    return y, int(sr)


def log_spectrogram(samples: np.ndarray, sr: int, *, fps: float = FPS,
                    mul: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
    """Log-compressed, log-frequency magnitude spectrogram.

    Parameters
    ----------
    samples : ndarray
        Mono ``[N]`` or ``[N, C]`` audio, full scale ±1.
    sr : int
        Sample rate of ``samples`` (Hz).
    fps : float
        Requested frames per second (the hop is rounded to whole samples).
    mul : float
        Compression factor in ``log10(1 + mul * |X|)``.

    Returns
    -------
    spec : ndarray, shape ``[frames, bands]``
        Log magnitudes; frame ``i`` is centred at ``i / fps_out`` seconds.
    centres : ndarray
        Band centre frequencies (Hz).
    fps_out : float
        The exact frame rate.
    """
    y, rate = _prepare(samples, sr)
    n_fft = 1 << int(np.round(np.log2(WINDOW_S * rate)))
    hop = max(1, int(round(rate / fps)))
    key = (rate, n_fft)
    if key not in _FB_CACHE:
        _FB_CACHE[key] = log_filterbank(rate, n_fft)
    fb, centres = _FB_CACHE[key]
    mag = _stft_mag(y, n_fft, hop)
    spec = np.log10(1.0 + mul * (mag @ fb))
    return spec, centres, rate / hop


def chromagram(samples: np.ndarray, sr: int, *, window_s: float = 0.186,
               fmin: float = 100.0, fmax: float = 2000.0) -> tuple[np.ndarray, float]:
    """A simple chromagram: log magnitudes of a long-window STFT folded to 12 classes.

    Parameters
    ----------
    samples : ndarray
        Mono ``[N]`` or ``[N, C]`` audio.
    sr : int
        Sample rate (Hz).
    window_s : float
        STFT window (s); long, so low notes are resolved (4096 samples at 22.05 kHz).
    fmin, fmax : float
        Frequency range (Hz) folded into pitch classes (A = 440 Hz equal temperament).

    Returns
    -------
    chroma : ndarray, shape ``[frames, 12]``
        Non-negative pitch-class energy per frame (hop = a quarter window).
    fps : float
        Frames per second.
    """
    y, rate = _prepare(samples, sr)
    q = max(1, int(rate // (4 * fmax)))            # keep > 2 x fmax after decimation
    if q > 1:
        n = (len(y) // q) * q
        y = y[:n].reshape(-1, q).mean(axis=1)
        rate = rate / q
    n_fft = 1 << int(np.round(np.log2(window_s * rate)))
    hop = n_fft // 4
    mag = _stft_mag(y, n_fft, hop)
    freqs = np.fft.rfftfreq(n_fft, 1.0 / rate)
    sel = (freqs >= fmin) & (freqs < fmax)
    pc = np.round(12 * np.log2(freqs[sel] / 440.0)).astype(int) % 12
    fold = np.zeros((int(sel.sum()), 12), dtype=np.float32)
    fold[np.arange(int(sel.sum())), pc] = 1.0
    return np.log1p(mag[:, sel]) @ fold, rate / hop


def spectral_flux(spec: np.ndarray, *, max_bins: int = 3) -> np.ndarray:
    """Half-wave rectified increase of ``spec`` over the previous frame, per band.

    ``max_bins`` is the width (bands) of the maximum filter applied across frequency to
    the previous frame (SuperFlux vibrato suppression); 1 disables it.
    """
    prev = spec
    if max_bins > 1 and spec.shape[1] >= max_bins:
        from scipy.ndimage import maximum_filter1d

        prev = maximum_filter1d(spec, size=max_bins, axis=1)
    flux = np.zeros_like(spec)
    if len(spec) > 1:
        flux[1:] = np.maximum(spec[1:] - prev[:-1], 0.0)
    return flux


def onset_bands(samples: np.ndarray, sr: int, *, fps: float = FPS, mul: float = 1.0,
                max_bins: int = 3) -> tuple[np.ndarray, np.ndarray, float]:
    """Per-band log spectral flux ``[frames, bands]``, band centres (Hz) and fps.

    See :func:`log_spectrogram` and :func:`spectral_flux` for the parameters.
    """
    spec, centres, fps_out = log_spectrogram(samples, sr, fps=fps, mul=mul)
    return spectral_flux(spec, max_bins=max_bins), centres, fps_out


def envelope_from_flux(flux: np.ndarray, centres: np.ndarray, fps: float, *,
                       low_weight: float = 1.5, detrend_s: float = 1.0) -> np.ndarray:
    """Combine per-band flux into one onset curve (steps 5–6 of the module docstring)."""
    if flux.shape[0] == 0:
        return np.zeros(0, dtype=np.float32)
    groups = [centres < LOW_SPLIT_HZ,
              (centres >= LOW_SPLIT_HZ) & (centres < HIGH_SPLIT_HZ),
              centres >= HIGH_SPLIT_HZ]
    weights = [low_weight, 1.0, 1.0]
    env = np.zeros(flux.shape[0], dtype=np.float64)
    for g, w in zip(groups, weights, strict=True):
        if not np.any(g):
            continue
        band = flux[:, g].sum(axis=1).astype(np.float64)
        scale = _robust_scale(band)
        if scale > 0:
            env += w * band / scale
    if detrend_s > 0 and len(env) > 3:
        from scipy.ndimage import uniform_filter1d

        size = max(3, int(round(detrend_s * fps)) | 1)
        env = np.maximum(env - uniform_filter1d(env, size=size, mode="nearest"), 0.0)
    return env.astype(np.float32)


def onset_envelope(samples: np.ndarray, sr: int, *, low_weight: float = 1.5,
                   detrend_s: float = 1.0, mul: float = 1.0,
                   fps: float = FPS) -> tuple[np.ndarray, float]:
    """The default tracker's onset strength curve.

    Parameters
    ----------
    samples : ndarray
        Mono ``[N]`` or ``[N, C]`` audio, full scale ±1.
    sr : int
        Sample rate of ``samples`` in Hz (resampled internally to 22050 Hz).
    low_weight : float
        Weight of the low band group (< 200 Hz) relative to the mid and high groups.
    detrend_s : float
        Length (s) of the moving average subtracted from the curve; 0 disables it.
    mul : float
        Log compression factor.
    fps : float
        Requested frame rate (frames per second).

    Returns
    -------
    envelope : ndarray of float32, shape ``[frames]``
        Non-negative onset strength, one value per frame (frame ``i`` is centred at
        ``i / fps`` seconds). Units are arbitrary but comparable within a song: it is a
        sum of log-magnitude increases, so louder, sharper attacks give larger values.
    fps : float
        Frames per second of ``envelope`` (``sr / hop``, 50 by default, exact for common rates).

    Examples
    --------
    >>> sr = 22050
    >>> y = np.zeros(sr * 2, dtype=np.float32); y[::sr // 2] = 1.0
    >>> env, fps = onset_envelope(y, sr)
    >>> round(fps)
    50
    """
    flux, centres, fps = onset_bands(samples, sr, fps=fps, mul=mul)
    env = envelope_from_flux(flux, centres, fps, low_weight=low_weight, detrend_s=detrend_s)
    return env, float(fps)


@dataclass(frozen=True, eq=False)
class OnsetFeatures:
    """The onset analysis of one song, computed once and shared.

    The default beat tracker, its downbeat estimate and the motion search all read
    these; :func:`onset_features` computes them from one STFT, and
    :func:`~dancegraph.audio.beats.detect_beats` accepts them (``features=``) instead of
    analysing the audio again.

    Attributes
    ----------
    spec : ndarray, shape ``[frames, bands]``
        Log-compressed, log-frequency magnitudes (:func:`log_spectrogram`).
    centres : ndarray, shape ``[bands]``
        Band centre frequencies (Hz).
    fps : float
        The exact frame rate of ``spec``, ``flux`` and ``envelope``.
    flux : ndarray, shape ``[frames, bands]``
        Per-band spectral flux (:func:`spectral_flux`).
    envelope : ndarray of float32, shape ``[frames]``
        The onset strength curve (:func:`envelope_from_flux`), as
        :func:`onset_envelope` returns it.
    low_weight : float
        The low-band weight the envelope was built with.
    requested_fps : float
        The frame rate asked for (``fps`` is the nearest whole-sample hop's rate).
    n_samples, sr : int
        Length (samples) and sample rate of the audio analysed, so a mismatch with
        the audio given beside the features is caught.
    chroma : (ndarray ``[frames, 12]``, float) or None
        The :func:`chromagram` of the audio and its frame rate, when asked for
        (``onset_features(..., chroma=True)``): the downbeats and the structure analysis
        share it instead of computing it twice.

    Instances compare by identity (the fields are arrays).
    """

    spec: np.ndarray
    centres: np.ndarray
    fps: float
    flux: np.ndarray
    envelope: np.ndarray
    low_weight: float
    requested_fps: float
    n_samples: int
    sr: int
    chroma: tuple[np.ndarray, float] | None = None

    @property
    def onset(self) -> tuple[np.ndarray, float]:
        """``(envelope, fps)``, the pair :func:`onset_envelope` returns."""
        return self.envelope, float(self.fps)


def onset_features(samples: np.ndarray, sr: int, *, fps: float = FPS,
                   low_weight: float = 1.5, chroma: bool = False) -> OnsetFeatures:
    """Spectrogram, flux and onset envelope of ``samples`` from one STFT.

    Parameters
    ----------
    samples : ndarray
        Mono ``[N]`` or ``[N, C]`` audio, full scale ±1.
    sr : int
        Sample rate (Hz).
    fps : float
        Requested frame rate (the default tracker's ``fps``).
    low_weight : float
        Low-band weight of the envelope (the default tracker's ``low_weight``).
    chroma : bool
        Also compute the :func:`chromagram` (a second, long-window STFT).

    Returns
    -------
    OnsetFeatures
        ``features.onset`` equals ``onset_envelope(samples, sr, fps=fps,
        low_weight=low_weight)``.

    Examples
    --------
    >>> sr = 22050
    >>> y = np.zeros(sr * 2, dtype=np.float32); y[::sr // 2] = 1.0
    >>> f = onset_features(y, sr)
    >>> f.spec.shape == f.flux.shape, len(f.envelope) == len(f.spec), round(f.fps)
    (True, True, 50)
    """
    spec, centres, fps_out = log_spectrogram(samples, sr, fps=fps)
    flux = spectral_flux(spec)
    env = envelope_from_flux(flux, centres, fps_out, low_weight=low_weight)
    return OnsetFeatures(spec=spec, centres=centres, fps=fps_out, flux=flux, envelope=env,
                         low_weight=float(low_weight), requested_fps=float(fps),
                         n_samples=int(np.shape(samples)[0]), sr=int(sr),
                         chroma=chromagram(samples, sr) if chroma else None)


def _robust_scale(x: np.ndarray) -> float:
    """A loudness-independent scale: the 95th percentile of the non-zero values."""
    nz = x[x > 0]
    if nz.size < 4:
        return float(x.max()) if x.size else 0.0
    return float(np.percentile(nz, 95))
