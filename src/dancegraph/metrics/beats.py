"""Beat-tracking metrics and the dataset evaluation.

* :func:`match_beats`, :func:`paper_rates` — the paper's one-to-one matching and its
  redundant and missing rates (Chen & Shen, section 6.1).
* :func:`beat_scores`, :func:`downbeat_f_measure` — every score of one file.
* :func:`annotated_files`, :func:`evaluate_beats` — track and score a folder of
  annotated songs (as madmom's ``evaluation/beats.py``); ``dancegraph eval-beats``
  prints and writes the result.

Every figure here is computed after mir_eval's standard trimming: beats (reference and
estimate alike) before 5 s are dropped (``mir_eval.beat.trim_beats``), as in the MIREX
beat-tracking evaluation. Outputs say so (``TRIM_NOTE``).

* Paper: estimated and reference beats are matched one to one within ±70 ms (greedy by
  distance, each beat used at most once). A *redundant* beat is an estimated beat with
  no reference partner; a *missing* beat is a reference beat with no estimated
  partner. ``redundant_rate = redundant / estimated`` and
  ``missing_rate = missed / reference``.
* mir_eval (``mir_eval.beat``): F-measure (±70 ms), CMLt and AMLt (continuity, allowing
  double/half tempo and off-beat at AMLt), P-score.

References
----------
.. [1] M. E. P. Davies, N. Degara, M. D. Plumbley, "Evaluation methods for musical audio
   beat tracking algorithms", Queen Mary University of London, C4DM-TR-09-06, 2009.
.. [2] M. F. McKinney, D. Moelants, M. E. P. Davies, A. Klapuri, "Evaluation of audio
   beat tracking and music tempo extraction algorithms", JNMR 36(1), 2007 (P-score).
.. [3] C. Raffel et al., "mir_eval: a transparent implementation of common MIR
   metrics", ISMIR 2014.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..audio.beats import detect_beats, read_beats_file
from ..audio.io import AUDIO_EXTENSIONS, load_audio
from ..errors import InputError

__all__ = ["match_beats", "paper_rates", "beat_scores", "downbeat_f_measure",
           "annotated_files", "evaluate_beats", "SCORE_KEYS", "TRIM_NOTE", "TRIM_S",
           "WINDOW_S"]

TRIM_S = 5.0
WINDOW_S = 0.07
TRIM_NOTE = "beats before 5 s trimmed (mir_eval standard) on both reference and estimate"
#: The per-file scores averaged by :func:`evaluate_beats`.
SCORE_KEYS = ("f_measure", "cmlt", "amlt", "p_score", "redundant_rate", "missing_rate")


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


def annotated_files(folders: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Audio files with a ``NAME.beats`` file beside them, sorted by folder and name.

    Raises
    ------
    InputError
        A folder that does not exist.
    """
    found: list[Path] = []
    for d in folders:
        p = Path(d)
        if not p.is_dir():
            raise InputError("not a folder", path=p)
        for f in sorted(p.iterdir()):
            if f.suffix.lower() in AUDIO_EXTENSIONS and f.with_suffix(".beats").is_file():
                found.append(f)
    return found


def evaluate_beats(files: Iterable[str | os.PathLike[str]], method: str = "default"
                   ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Track and score each annotated file, and the mean over the files.

    Parameters
    ----------
    files : iterable of path
        Audio files, each with ``NAME.beats`` beside it (and optionally
        ``NAME.downbeats``); see :func:`annotated_files`.
    method : str
        The tracker (:func:`~dancegraph.audio.beats.detect_beats`).

    Returns
    -------
    rows : list of dict
        Per file: ``file``, the :data:`SCORE_KEYS` scores, ``n_reference``,
        ``n_estimated``, ``bpm``, ``seconds`` (to load and track it),
        ``downbeat_f_measure`` (with a ``.downbeats`` file), and ``skipped`` (why the
        file was not scored: no reference beat after the trim, else None).
    mean : dict
        The mean of each score over the scored files, ``seconds_per_file`` (median
        over all files), ``downbeat_f_measure`` (mean where available) and
        ``n_files`` (scored).

    Warnings
    --------
    A tracker's warning for a file is re-issued as a ``UserWarning`` naming the file.
    """
    rows: list[dict[str, Any]] = []
    for f in map(Path, files):
        t0 = time.perf_counter()
        y, sr = load_audio(f)
        # a reference beat after the song's end is another song's annotation (or a typo)
        ref = read_beats_file(f.with_suffix(".beats"), end=len(y) / sr)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            beats = detect_beats(y, sr, method=method)
        seconds = time.perf_counter() - t0
        for w in caught:
            warnings.warn(f"{f}: {w.message}", UserWarning, stacklevel=2)
        s = beat_scores(ref, beats.times)
        row: dict[str, Any] = {"file": str(f), **{k: s[k] for k in SCORE_KEYS},
                               "n_reference": s["n_reference"],
                               "n_estimated": s["n_estimated"],
                               "bpm": round(beats.bpm, 2), "seconds": round(seconds, 4)}
        dbf = f.with_suffix(".downbeats")
        if dbf.is_file():
            row["downbeat_f_measure"] = downbeat_f_measure(
                read_beats_file(dbf, end=len(y) / sr), beats.downbeats)
        row["skipped"] = (None if s["n_reference"] else
                          "no reference beat after the 5 s trim")
        rows.append(row)
    scored = [r for r in rows if not r["skipped"]]
    mean: dict[str, Any] = {k: (float(np.mean([r[k] for r in scored])) if scored
                                else float("nan")) for k in SCORE_KEYS}
    mean["seconds_per_file"] = (float(np.median([r["seconds"] for r in rows])) if rows
                                else float("nan"))
    dvals = [r["downbeat_f_measure"] for r in scored if "downbeat_f_measure" in r
             and not math.isnan(r["downbeat_f_measure"])]
    if dvals:
        mean["downbeat_f_measure"] = float(np.mean(dvals))
    mean["n_files"] = len(scored)
    return rows, mean
