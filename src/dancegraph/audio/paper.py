"""The paper's beat tracker (Chen & Shen, section 4.1 and 6.1): low-pass volume peaks.

Our reading of each published step, with the parameter that controls it:

1. **Fixed analysis rate.** The audio is mixed to mono and resampled to
   ``analysis_sr`` (22050 Hz), so the frame size, the hop and the filter mean the same
   thing for every input file.
2. **Butterworth low-pass** (eq. 1): ``scipy.signal.butter(order, cutoff_hz)`` in
   second-order sections. The paper's filter is the causal one (``zero_phase=False``,
   ``sosfilt``), which delays the volume peaks by the filter's group delay; with
   ``zero_phase=True`` (the default of :func:`paper_beats` outside the paper preset) it
   runs forwards and backwards (``sosfiltfilt``: no delay, but the magnitude response is
   squared, so order 4 acts as order 8). The paper chose order and cutoff per song; the
   defaults (order 4, 150 Hz) keep kick drum and bass for most genres.
3. **Frame volume in dB** (eq. 2): ``10 * log10(Y)`` with ``Y`` the energy (sum of
   squares) of each frame of ``frame_size`` = 1024 samples; consecutive frames overlap
   by ``overlap`` = 128 samples, i.e. the hop is 896 samples (about 41 ms at 22050 Hz).
   A frame's time is its centre.
4. **Quantisation of the volume and time vectors.** Volumes are rounded to steps of
   ``volume_step_db`` dB and times to a grid of ``time_step`` seconds. Quantising the
   volume flattens tiny ripples, so a plateau counts as one maximum (its first frame).
5. **Local maxima above a threshold** are beats: a frame whose (quantised) volume is
   greater than its left neighbour and not smaller than its right one, and at least
   ``threshold_db`` above the song's median frame volume.
6. **Correction** ("several maxima in one period ... shift beats above a given
   threshold energy", section 6.1). We read "period" as the beat period, estimated from
   the autocorrelation of the volume curve (between ``min_bpm`` and ``max_bpm``), and
   apply the correction to every cluster of maxima whose neighbours are closer than
   ``period_fraction`` of that period, a cluster spanning less than one period from its
   first maximum (so a long run of close maxima, such as sixteenth-note bass under
   quarter-note kicks, gives one beat per period, not one beat in all): the acceptance
   threshold is shifted up to the cluster's strongest energy minus ``shift_db``, and the
   cluster's single beat is shifted to its first maximum above that threshold (the
   attack, rather than a later louder sustain or echo).

The tempo curve is the inverse of the local inter-beat interval; the method gives no
downbeats.
"""

from __future__ import annotations

import numpy as np

from .io import resample_audio

__all__ = ["paper_beats", "paper_volume"]


def paper_volume(samples: np.ndarray, sr: int, *, cutoff_hz: float = 150.0,
                 order: int = 4, frame_size: int = 1024, overlap: int = 128,
                 analysis_sr: int = 22050,
                 zero_phase: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Low-pass frame volume in dB (steps 1–3).

    Parameters
    ----------
    samples : ndarray
        Mono ``[N]`` or ``[N, C]`` audio, full scale ±1.
    sr : int
        Its sample rate (Hz).
    cutoff_hz : float
        Butterworth cutoff frequency (Hz).
    order : int
        Butterworth filter order.
    frame_size, overlap : int
        Frame length and overlap in samples at ``analysis_sr``.
    analysis_sr : int
        Rate (Hz) at which filtering and framing happen.
    zero_phase : bool
        Filter forwards and backwards (no delay, squared magnitude response) instead of
        the paper's causal filter.

    Returns
    -------
    times : ndarray
        Frame centre times (s).
    volume_db : ndarray
        ``10 * log10(energy)`` per frame (energy floored at 1e-10).

    Examples
    --------
    >>> t, v = paper_volume(np.ones(22050, dtype=np.float32), 22050)
    >>> len(t) == len(v)
    True
    """
    from scipy.signal import butter, sosfilt, sosfiltfilt

    y = np.asarray(samples, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=1)
    if int(sr) != int(analysis_sr):
        y = resample_audio(y, int(sr), int(analysis_sr))
    hop = frame_size - overlap
    if hop <= 0:
        raise ValueError("overlap must be smaller than frame_size")
    if not 0 < cutoff_hz < analysis_sr / 2:
        raise ValueError(f"cutoff_hz must be in (0, {analysis_sr / 2}) Hz")
    sos = butter(int(order), float(cutoff_hz), btype="low", fs=float(analysis_sr),
                 output="sos")
    if not zero_phase:
        yl = sosfilt(sos, y.astype(np.float64))
    elif len(y) > 1:
        padlen = min(len(y) - 1, 3 * (2 * len(sos) + 1))
        yl = sosfiltfilt(sos, y.astype(np.float64), padlen=max(padlen, 0))
    else:
        yl = y
    n = 1 + max(0, (len(yl) - frame_size)) // hop if len(yl) >= frame_size else 0
    if n == 0:
        return np.zeros(0), np.zeros(0)
    idx = np.arange(frame_size)[None, :] + hop * np.arange(n)[:, None]
    energy = np.sum(yl[idx] ** 2, axis=1)
    vol = 10.0 * np.log10(np.maximum(energy, 1e-10))
    times = (hop * np.arange(n) + frame_size / 2) / analysis_sr
    return times, vol


def _period(vol: np.ndarray, dt: float, min_bpm: float, max_bpm: float) -> float:
    x = vol - vol.mean()
    n = len(x)
    if n < 4:
        return 60.0 / 120.0
    ac = np.correlate(x, x, mode="full")[n - 1:]
    lo = max(1, int(np.floor(60.0 / max_bpm / dt)))
    hi = min(n - 1, int(np.ceil(60.0 / min_bpm / dt)))
    if hi <= lo:
        return 60.0 / 120.0
    lag = lo + int(np.argmax(ac[lo:hi + 1]))
    return lag * dt


def _correct(cand: np.ndarray, tq: np.ndarray, vol: np.ndarray, win: float, period: float,
             shift_db: float) -> np.ndarray:
    """The correction step: one beat per cluster of maxima (step 6).

    Maxima closer than ``win`` to the previous one join its cluster (several maxima in one
    period), but a cluster spans less than one ``period`` from its first maximum: a run of
    close maxima longer than a period starts a new cluster, so it gives one beat per period.
    Each cluster's beat is its first maximum whose volume is within ``shift_db`` of the
    cluster's strongest (the shifted threshold).
    """
    keep: list[int] = []
    start = 0
    for k in range(1, len(cand) + 1):
        if (k == len(cand) or tq[cand[k]] - tq[cand[k - 1]] >= win
                or tq[cand[k]] - tq[cand[start]] >= period):
            cl = cand[start:k]
            ok = cl[vol[cl] >= vol[cl].max() - shift_db]
            keep.append(int(ok[0]))
            start = k
    return np.asarray(keep, dtype=int)


def paper_beats(samples: np.ndarray, sr: int, *, cutoff_hz: float = 150.0, order: int = 4,
                frame_size: int = 1024, overlap: int = 128, analysis_sr: int = 22050,
                volume_step_db: float = 0.5, time_step: float = 0.01,
                threshold_db: float = 2.0, shift_db: float = 1.0,
                period_fraction: float = 0.4, min_bpm: float = 60.0,
                max_bpm: float = 200.0, zero_phase: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's beat tracker (steps 1–6 of the module docstring).

    Parameters
    ----------
    samples : ndarray
        Mono audio, full scale ±1.
    sr : int
        Sample rate (Hz).
    cutoff_hz, order, frame_size, overlap, analysis_sr
        See :func:`paper_volume`.
    volume_step_db : float
        Quantisation step of the volume vector (dB); 0 disables it.
    time_step : float
        Quantisation step of the time vector (s); 0 disables it.
    threshold_db : float
        A maximum must be this many dB above the median frame volume.
    shift_db : float
        Correction: within a cluster of maxima, the beat goes to the first one whose
        energy is within ``shift_db`` dB of the cluster's strongest.
    period_fraction : float
        Window of the correction, as a fraction of the estimated beat period.
    min_bpm, max_bpm : float
        Range of the beat period estimate (bpm).
    zero_phase : bool
        See :func:`paper_volume`; the paper's filter is causal (``False``).

    Returns
    -------
    times, tempo_curve, strength : ndarray
        Beat times (s), local tempo (bpm) and volume strength in [0, 1] at each beat
        (:func:`~dancegraph.audio.beats.detect_beats` builds the ``Beats``; the
        method gives no downbeats).

    Examples
    --------
    >>> sr = 22050
    >>> y = np.zeros(sr * 6, dtype=np.float32)
    >>> for k in range(12):
    ...     i = int(k * 0.5 * sr); y[i:i + 2000] = np.sin(np.arange(2000) * 0.02)
    >>> len(paper_beats(y, sr)[0]) >= 10
    True
    """
    times, vol = paper_volume(samples, sr, cutoff_hz=cutoff_hz, order=order,
                              frame_size=frame_size, overlap=overlap,
                              analysis_sr=analysis_sr, zero_phase=zero_phase)
    empty = np.zeros(0), np.zeros(0), np.zeros(0)
    if len(vol) < 3:
        return empty
    q = np.round(vol / volume_step_db) * volume_step_db if volume_step_db > 0 else vol
    tq = np.round(times / time_step) * time_step if time_step > 0 else times
    thr = float(np.median(q)) + threshold_db
    left = np.concatenate([[-np.inf], q[:-1]])
    right = np.concatenate([q[1:], [-np.inf]])
    cand = np.nonzero((q > left) & (q >= right) & (q > thr))[0]
    if len(cand) == 0:
        return empty
    dt = (frame_size - overlap) / analysis_sr
    period = _period(vol, dt, min_bpm, max_bpm)
    win = period_fraction * period
    keep_arr = _correct(cand, tq, vol, win, period, shift_db)
    bt = tq[keep_arr]
    if len(bt) > 1:
        ibi = np.diff(bt)
        curve = 60.0 / np.concatenate([ibi[:1], ibi])
    else:
        curve = np.full(len(bt), 60.0 / period)
    vk = vol[keep_arr]
    lo, hi = float(vol.min()), float(vol.max())
    strength = (vk - lo) / (hi - lo) if hi > lo else np.ones(len(vk))
    return bt.astype(float), curve, strength
