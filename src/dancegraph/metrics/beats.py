"""Beat-tracking metrics: the paper's redundant and missing rates, and mir_eval's scores.

Every figure here is computed after mir_eval's standard trimming: beats (reference and
estimate alike) before 5 s are dropped (``mir_eval.beat.trim_beats``), as in the MIREX
beat-tracking evaluation. Outputs say so (``TRIM_NOTE``).

* Paper (Chen & Shen, section 6.1): estimated and reference beats are matched one to
  one within ±70 ms (greedy by distance, each beat used at most once). A *redundant*
  beat is an estimated beat with no reference partner; a *missing* beat is a reference
  beat with no estimated partner. ``redundant_rate = redundant / estimated`` and
  ``missing_rate = missed / reference``.
* mir_eval (``mir_eval.beat``): F-measure (±70 ms), CMLt and AMLt (continuity, allowing
  double/half tempo and off-beat at AMLt), P-score (McKinney et al. 2007).
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["match_beats", "paper_rates", "beat_scores", "downbeat_f_measure", "TRIM_NOTE",
           "TRIM_S", "WINDOW_S"]

TRIM_S = 5.0
WINDOW_S = 0.07
TRIM_NOTE = "beats before 5 s trimmed (mir_eval standard) on both reference and estimate"


def _trim(beats: np.ndarray) -> np.ndarray:
    import mir_eval

    b = np.sort(np.asarray(beats, dtype=float).ravel())
    return mir_eval.beat.trim_beats(b, min_beat_time=TRIM_S)


def match_beats(reference: np.ndarray, estimated: np.ndarray, *,
                window: float = WINDOW_S) -> list[tuple[int, int]]:
    """One-to-one matching of beats within ``±window`` seconds.

    Pairs are taken greedily in order of increasing distance, so each beat is used at
    most once and the closest pairs win.

    Parameters
    ----------
    reference, estimated : array-like
        Beat times (s).
    window : float
        Tolerance (s).

    Returns
    -------
    list of (int, int)
        ``(reference index, estimated index)`` pairs, sorted by reference index.

    Examples
    --------
    >>> match_beats([1.0, 2.0], [1.05, 1.06, 3.0])
    [(0, 0)]
    """
    r = np.asarray(reference, dtype=float).ravel()
    e = np.asarray(estimated, dtype=float).ravel()
    if r.size == 0 or e.size == 0:
        return []
    d = np.abs(r[:, None] - e[None, :])
    ri, ei = np.nonzero(d <= window + 1e-9)
    order = np.argsort(d[ri, ei], kind="stable")
    used_r: set[int] = set()
    used_e: set[int] = set()
    pairs = []
    for k in order:
        a, b = int(ri[k]), int(ei[k])
        if a in used_r or b in used_e:
            continue
        used_r.add(a)
        used_e.add(b)
        pairs.append((a, b))
    return sorted(pairs)


def paper_rates(reference: np.ndarray, estimated: np.ndarray, *, window: float = WINDOW_S,
                trim: bool = True) -> dict[str, float]:
    """The paper's redundant and missing rates.

    Parameters
    ----------
    reference, estimated : array-like
        Beat times (s).
    window : float
        Matching tolerance (s), 70 ms by default.
    trim : bool
        Drop beats before 5 s first (mir_eval's standard trim).

    Returns
    -------
    dict
        ``redundant_rate`` (redundant / estimated; 0 with no estimated beats),
        ``missing_rate`` (missed / reference; NaN with no reference beats), and the counts
        ``n_reference``, ``n_estimated``, ``n_matched``.

    Examples
    --------
    >>> r = paper_rates([6, 7, 8, 9], [6.01, 7.5, 8.02], trim=True)
    >>> round(r["redundant_rate"], 3), r["missing_rate"]
    (0.333, 0.5)
    """
    r = _trim(reference) if trim else np.asarray(reference, dtype=float)
    e = _trim(estimated) if trim else np.asarray(estimated, dtype=float)
    m = len(match_beats(r, e, window=window))
    return {
        "redundant_rate": (len(e) - m) / len(e) if len(e) else 0.0,
        "missing_rate": (len(r) - m) / len(r) if len(r) else float("nan"),
        "n_reference": int(len(r)),
        "n_estimated": int(len(e)),
        "n_matched": int(m),
    }


def beat_scores(reference: np.ndarray, estimated: np.ndarray) -> dict[str, float]:
    """All beat scores for one file (after the standard 5 s trim).

    Parameters
    ----------
    reference, estimated : array-like
        Beat times (s).

    Returns
    -------
    dict
        ``f_measure``, ``cmlt``, ``amlt``, ``p_score`` (mir_eval) and
        ``redundant_rate``, ``missing_rate`` (paper), plus ``n_reference`` and
        ``n_estimated`` after trimming. When the trimmed reference is empty every score
        is NaN (the file cannot be scored).

    Examples
    --------
    >>> ref = np.arange(0, 30, 0.5)
    >>> s = beat_scores(ref, ref + 0.01)
    >>> round(s["f_measure"], 3), round(s["amlt"], 3)
    (1.0, 1.0)
    """
    import mir_eval

    r = _trim(reference)
    e = _trim(estimated)
    nan = float("nan")
    out = {"f_measure": nan, "cmlt": nan, "amlt": nan, "p_score": nan,
           "redundant_rate": nan, "missing_rate": nan,
           "n_reference": int(len(r)), "n_estimated": int(len(e))}
    if len(r) == 0:
        return out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "Estimated beats are empty." etc.
        out["f_measure"] = float(mir_eval.beat.f_measure(r, e, f_measure_threshold=WINDOW_S))
        if len(r) >= 2 and len(e) >= 2:
            _cmlc, cmlt, _amlc, amlt = mir_eval.beat.continuity(r, e)
            out["cmlt"], out["amlt"] = float(cmlt), float(amlt)
        else:
            out["cmlt"] = out["amlt"] = 0.0
        out["p_score"] = float(mir_eval.beat.p_score(r, e)) if len(e) else 0.0
    rates = paper_rates(r, e, trim=False)
    out["redundant_rate"] = rates["redundant_rate"]
    out["missing_rate"] = rates["missing_rate"]
    return out


def downbeat_f_measure(reference: np.ndarray, estimated: np.ndarray) -> float:
    """mir_eval F-measure (±70 ms) of downbeats after the 5 s trim (NaN if no reference)."""
    import mir_eval

    r = _trim(reference)
    e = _trim(estimated)
    if len(r) == 0:
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return float(mir_eval.beat.f_measure(r, e, f_measure_threshold=WINDOW_S))
