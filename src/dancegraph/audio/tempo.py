"""Tempo estimation and globally optimal beat decoding (an HMM over beat phase and tempo).

* :func:`tempo_strengths`, :func:`estimate_tempo` — autocorrelation of the onset
  envelope, a comb over the first multiples of each lag (so a lag is supported by its
  own harmonics), weighted by a log-normal prior on tempo (centre 120 bpm, one octave
  standard deviation by default, as in [2]_ and librosa).
* :func:`viterbi_beats` — the beat-tracking state space of [1]_ (as in madmom's
  ``DBNBeatTrackingProcessor``): a state is (tempo ``i``, position ``p``) with
  ``p = 0 .. L_i - 1`` frames inside the beat, ``L_i`` the beat interval in frames.
  Inside a beat the position advances by one frame; at the end of a beat the tempo may
  change with probability ``exp(-lambda * |L_j / L_i - 1|)`` (normalised). The
  observation model rewards onsets in the first ``1 / observation_lambda`` of the beat.
  Decoding is an exact Viterbi pass, vectorised over states, with back-pointers stored
  only for beat-start states (the others have a unique predecessor).

References
----------
.. [1] F. Krebs, S. Böck, G. Widmer, "An efficient state-space model for joint tempo
   and meter tracking", ISMIR 2015.
.. [2] D. P. W. Ellis, "Beat tracking by dynamic programming", Journal of New Music
   Research 36(1), 2007.
"""

from __future__ import annotations

import numpy as np

__all__ = ["estimate_tempo", "viterbi_beats", "tempo_strengths"]


def _autocorr(x: np.ndarray, max_lag: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    x = x - x.mean()
    n = len(x)
    nfft = 1 << int(np.ceil(np.log2(2 * n + 1)))
    f = np.fft.rfft(x, nfft)
    ac = np.fft.irfft(f * np.conj(f), nfft)[: max_lag + 1]
    # unbiased-ish: compensate for the shrinking overlap at long lags
    ac = ac / np.maximum(n - np.arange(len(ac)), 1) * n
    return ac


def tempo_strengths(env: np.ndarray, fps: float, *, min_bpm: float = 30.0,
                    max_bpm: float = 300.0, prior_bpm: float = 120.0,
                    prior_octaves: float = 1.0, harmonics: int = 4
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Tempo salience over a grid of tempi.

    Parameters
    ----------
    env : ndarray
        Onset strength envelope.
    fps : float
        Frames per second of ``env``.
    min_bpm, max_bpm : float
        Tempo range scanned (beats per minute).
    prior_bpm, prior_octaves : float
        Centre and standard deviation (in octaves) of the log-normal tempo prior;
        ``prior_octaves=inf`` switches the prior off.
    harmonics : int
        Number of lag multiples summed by the comb.

    Returns
    -------
    bpm : ndarray
        Tempo grid (bpm), descending.
    strength : ndarray
        Prior-weighted comb salience at each tempo (non-negative).
    """
    min_lag = max(1, int(np.floor(60.0 * fps / max_bpm)))
    max_lag = int(np.ceil(60.0 * fps / min_bpm))
    ac = _autocorr(env, max_lag * harmonics + 2)
    ac = np.maximum(ac, 0.0)
    if ac[0] > 0:
        ac = ac / ac[0]
    lags = np.arange(min_lag, max_lag + 1, 0.25)
    idx = np.arange(len(ac))
    comb = np.zeros(len(lags))
    for k in range(1, harmonics + 1):
        comb += np.interp(k * lags, idx, ac, right=0.0) / k ** 0.5
    bpm = 60.0 * fps / lags
    if np.isfinite(prior_octaves):
        comb = comb * np.exp(-0.5 * (np.log2(bpm / prior_bpm) / prior_octaves) ** 2)
    return bpm, comb


def estimate_tempo(env: np.ndarray, fps: float, **kwargs: float) -> float:
    """The most salient tempo of an onset envelope, in bpm.

    Parameters
    ----------
    env : ndarray
        Onset strength envelope.
    fps : float
        Its frame rate (frames per second).
    **kwargs
        Passed to :func:`tempo_strengths` (``min_bpm``, ``max_bpm``, ``prior_bpm``,
        ``prior_octaves``, ``harmonics``).

    Returns
    -------
    float
        Tempo in beats per minute (0 when the envelope has no periodicity).

    Examples
    --------
    >>> env = np.zeros(1000); env[::50] = 1.0          # a pulse every 0.5 s at 100 fps
    >>> round(estimate_tempo(env, 100.0))
    120
    """
    bpm, s = tempo_strengths(env, fps, **kwargs)
    if not np.any(s > 0):
        return 0.0
    i = int(np.argmax(s))
    # parabolic refinement on the lag grid
    if 0 < i < len(s) - 1:
        a, b, c = s[i - 1], s[i], s[i + 1]
        den = a - 2 * b + c
        if den < 0:
            off = 0.5 * (a - c) / den
            lag = 60.0 * fps / bpm[i] + 0.25 * off
            return float(60.0 * fps / lag)
    return float(bpm[i])


def _intervals(fps: float, min_bpm: float, max_bpm: float, num_tempi: int | None) -> np.ndarray:
    lo = max(2, int(np.floor(60.0 * fps / max_bpm)))
    hi = max(lo + 1, int(np.ceil(60.0 * fps / min_bpm)))
    if num_tempi is None or hi - lo + 1 <= num_tempi:
        return np.arange(lo, hi + 1)
    iv = np.unique(np.round(np.exp(np.linspace(np.log(lo), np.log(hi), num_tempi))).astype(int))
    return iv


def viterbi_beats(activation: np.ndarray, fps: float, *, min_bpm: float = 55.0,
                  max_bpm: float = 215.0, num_tempi: int | None = 80,
                  transition_lambda: float = 100.0, observation_lambda: int = 16,
                  tempo_logprior=None, correct: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Decode the most likely beat sequence (exact Viterbi on the bar-pointer HMM).

    The state space is that of madmom's ``BeatStateSpace``: (tempo ``i``, position
    ``p``), ``p = 0 .. L_i - 1``; the observation is ``log(a_t)`` in the beat region
    (``p < L_i / observation_lambda``) and ``log((1 - a_t) / (observation_lambda - 1))``
    elsewhere. Inside a beat the path is deterministic, so the Viterbi recursion only
    needs the score ``B[t, j]`` of *starting a beat* of tempo ``j`` at frame ``t``::

        B[t, j] = obs_beat[t] + max_i (B[t - L_i, i] + O_i(t - L_i, t) + log A[i, j])

    with ``O_i`` the (cumulative-sum) observation score of the frames in between. Since
    ``L_i >= min L``, a block of ``min L`` frames depends only on earlier blocks and is
    computed at once (numpy over frames x tempi x tempi), which is exact and fast.

    Parameters
    ----------
    activation : ndarray
        Beat activation in (0, 1) per frame (a probability-like onset curve).
    fps : float
        Frames per second.
    min_bpm, max_bpm : float
        Tempo range of the state space.
    num_tempi : int or None
        Number of (log-spaced) beat intervals; ``None`` uses every integer interval.
    transition_lambda : float
        Tempo-change stiffness: higher values make tempo changes less likely.
    observation_lambda : int
        The first ``1 / observation_lambda`` of each beat is the "beat" region.
    tempo_logprior : callable, optional
        ``f(bpm array) -> log weights`` added every time a beat of that tempo starts
        (a soft preference for tempi near a global estimate); default none.
    correct : bool
        Move each beat to the activation maximum within half a beat region around it.

    Returns
    -------
    frames : ndarray of int
        Beat frame indices, increasing.
    intervals : ndarray of int
        The beat interval (frames) of the tempo state at each beat.

    Examples
    --------
    >>> act = np.full(500, 0.05); act[10::50] = 0.9
    >>> f, iv = viterbi_beats(act, 100.0, min_bpm=80, max_bpm=160)
    >>> f[:3].tolist(), int(iv[1])
    ([10, 60, 110], 50)
    """
    act = np.clip(np.asarray(activation, dtype=np.float64), 1e-6, 1 - 1e-6)
    T = len(act)
    iv = _intervals(fps, min_bpm, max_bpm, num_tempi)
    n_t = len(iv)
    if T == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    region = np.maximum(1, np.floor(iv / observation_lambda).astype(int))
    ratio = iv[None, :] / iv[:, None]
    logA = -transition_lambda * np.abs(ratio - 1.0)
    logA = logA - np.log(np.exp(logA).sum(axis=1, keepdims=True))
    if tempo_logprior is not None:
        logA = logA + np.asarray(tempo_logprior(60.0 * fps / iv), dtype=np.float64)[None, :]
    lb = np.log(act)
    ln = np.log((1.0 - act) / (observation_lambda - 1))
    d = lb - ln
    # C[k] = sum of the first k frames
    Cn = np.concatenate([[0.0], np.cumsum(ln)])
    Cd = np.concatenate([[0.0], np.cumsum(d)])
    S = float(iv.sum())
    neg = -np.inf
    B = np.full((T, n_t), neg)
    bp = np.full((T, n_t), -1, dtype=np.int16)
    # a first beat at frame t: the path started mid-beat at frame 0 (uniform prior over
    # the S states), spending frames 0 .. t-1 outside the beat region
    t_all = np.arange(T)
    init = -np.log(S) + Cn[t_all][:, None] + lb[:, None]
    init = np.where(t_all[:, None] < iv[None, :], init, neg)
    # O[t, i]: observation score of frames s+1 .. t-1 of a beat of tempo i that started
    # at s = t - L_i (beat region s+1 .. s+region-1, the rest outside); -inf if s < 0
    sfull = t_all[:, None] - iv[None, :]
    ok = sfull >= 0
    sc = np.where(ok, sfull, 0)
    O = (Cn[t_all][:, None] - Cn[sc + 1]) + (Cd[sc + region[None, :]] - Cd[sc + 1])
    O = np.where(ok, O, neg)
    flat_idx = sc * n_t + np.arange(n_t)[None, :]
    Bf = B.reshape(-1)
    Lmin = int(iv.min())
    for t0 in range(0, T, Lmin):
        t1 = min(T, t0 + Lmin)
        prev = Bf[flat_idx[t0:t1]] + O[t0:t1]                               # [nb, i]
        cand = prev[:, :, None] + logA[None, :, :]                          # [nb, i, j]
        arg = cand.argmax(axis=1)                                           # [nb, j]
        best = cand.max(axis=1) + lb[t0:t1, None]
        ini = init[t0:t1]
        use_init = ini >= best
        B[t0:t1] = np.where(use_init, ini, best)
        bp[t0:t1] = np.where(use_init, -1, arg)
    # the path ends inside a beat that started at s (tempo i), frames s+1 .. T-1 after it
    best_score, best_s, best_i = neg, -1, -1
    for i in range(n_t):
        s0 = max(0, T - int(iv[i]))
        ss = np.arange(s0, T)
        o = (Cn[T] - Cn[ss + 1]) + (Cd[np.minimum(ss + region[i], T)] - Cd[ss + 1])
        v = B[ss, i] + o
        k = int(np.argmax(v))
        if v[k] > best_score:
            best_score, best_s, best_i = float(v[k]), int(ss[k]), i
    if best_s < 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    starts, tempi = [], []
    t, i = best_s, best_i
    while t >= 0 and i >= 0:
        starts.append(t)
        tempi.append(i)
        j = int(bp[t, i])
        if j < 0:
            break
        t, i = t - int(iv[j]), j
    starts_a = np.asarray(starts[::-1], dtype=int)
    ints = iv[np.asarray(tempi[::-1], dtype=int)]
    if correct:
        out = np.empty(len(starts_a), dtype=int)
        for k, (b, L) in enumerate(zip(starts_a, ints, strict=True)):
            w = max(1, int(L // observation_lambda))
            lo, hi = max(0, b - w), min(T, b + w + 1)
            out[k] = lo + int(np.argmax(act[lo:hi]))
        starts_a = np.maximum.accumulate(out)
    return starts_a, ints
