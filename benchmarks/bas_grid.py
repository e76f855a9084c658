"""BAS against the reference beats vs a control grid, with why music beats are missed.

Run: /work/venv/bin/python benchmarks/bas_grid.py [--seed S] [--seeds K] [--match A,B]
[--before KEY=VALUE,...] [--after KEY=VALUE,... [KEY=VALUE,... ...]] [--causes]

Issue 12's end-to-end target, measured as ``benchmarks/octave.py`` measures it (its
:func:`control_grid` and :func:`dance_motion_beats` are imported): for every shared
annotated song (``../shared/data/music/annotated`` and ``midi``, each with ``NAME.beats``)
the beats are detected with the automatic tempo octave, a dance is choreographed on the
shared CMU library's graph (30 fps) for seeds S .. S+K-1 (default 0-4), and Bailando's
BAS of the dance's motion beats (speed minima of the written, foot-locked frames) is
measured against the reference beats and against the control grid (as many beats, 0.83 x
the median reference period, half a period after the first reference beat). BAS figures
are means over the seeds; ratio = their quotient; the target is ratio >= 1.5 on every
song.

Per song it also prints, from the output frames, ``hit``: the share of the reference
beats (up to the dance's end) with a motion beat within σ (``BAS_SIGMA`` = 0.05 s), and
``mb/beat``: motion beats per reference beat. With ``--causes`` a second table sorts the
*detected* beats of the ``before`` dances (the beats they were made on) by what the time
map holds at them (from the realisation the rerank kept): a segment boundary (set ends,
on the beat by construction), a kinematic beat of the source pinned there by
:func:`dancegraph.synth.warp.beat_anchors`, or neither (then: a source kinematic beat
within ``anchor_tolerance`` beat intervals on the map, i.e. refused by the σ window or
taken by another beat, or none in reach), each with its hit share, and the share of
motion beats more than 2σ from every detected beat.

Configurations: ``before`` (the defaults, plus ``--before`` overrides) and one or more
``after`` (``--after``: search overrides ``KEY=VALUE``, numbers or true/false, comma
separated; one argument per configuration). Besides search parameters, ``lever=NAME``
applies one of the levers studied for BENCHMARKS.md (``## tempo octave``, ``### BAS
against the control grid raised (basgrid)``), patched in here and not in the library:

* ``fill``: after :func:`beat_anchors`, every beat still without an anchor takes the
  nearest unpinned source kinematic beat within ``fill_reach`` (default 0.5) beat
  intervals when the rates to its neighbouring anchors stay in [0.7, 1.4];
* ``refine``: after the warp, a motion beat of the *played* motion that misses its
  nearest beat by 0.25 frame to 0.12 s is pinned onto it (or a pinned kinematic beat
  there is replaced by it), rates in [0.7, 1.4], and the motion is warped again;
* ``start``: the search's beat-alignment term (``w_beat``,
  :func:`dancegraph.synth.beam.misalignment`) also asks for a kinematic beat at each
  set's first beat, not only at its inner beats.

Prints markdown tables; per-seed ratios go to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))
from dance import songs  # noqa: E402
from octave import CMU, TARGET, control_grid, dance_motion_beats  # noqa: E402

import dancegraph.synth.beam as beam_mod  # noqa: E402
import dancegraph.synth.routes as routes_mod  # noqa: E402
import dancegraph.synth.search as search_mod  # noqa: E402
import dancegraph.synth.warp as warp_mod  # noqa: E402
from dancegraph.audio.beats import read_beats_file  # noqa: E402
from dancegraph.audio.io import load_audio  # noqa: E402
from dancegraph.audio.onset import onset_features  # noqa: E402
from dancegraph.audio.sources import song_beats  # noqa: E402
from dancegraph.metrics.motion import BAS_SIGMA, bas_bailando, motion_beats  # noqa: E402
from dancegraph.motion.kinematics import forward_kinematics  # noqa: E402
from dancegraph.pipeline import load_graph  # noqa: E402
from dancegraph.synth.params import SearchParams  # noqa: E402

LEVERS = ("fill", "refine", "start")
#: Local playback rates allowed around an anchor added by the fill or refine lever.
LEVER_RATES = (0.7, 1.4)
#: Seconds a played motion beat may move (refine lever).
REFINE_REACH = 0.12


def overrides(text: str) -> dict:
    """``KEY=VALUE,...`` as a dict (integers, floats, true/false; ``lever`` as text).

    Examples
    --------
    >>> overrides("w_beat=2,rerank=16,snap=true,lever=fill")
    {'w_beat': 2, 'rerank': 16, 'snap': True, 'lever': 'fill'}
    """
    out: dict = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        key, _, val = (x.strip() for x in item.partition("="))
        low = val.lower()
        if key == "lever":
            out[key] = val
        elif low in ("true", "false"):
            out[key] = low == "true"
        elif val.lstrip("-").isdigit():
            out[key] = int(val)
        else:
            out[key] = float(val)
    return out


def nearest_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each of ``a`` to the nearest of ``b`` (inf when ``b`` is empty).

    Examples
    --------
    >>> nearest_gap(np.array([1.0, 2.0]), np.array([1.01, 2.2])).round(3).tolist()
    [0.01, 0.2]
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.sort(np.asarray(b, dtype=np.float64))
    if len(b) == 0:
        return np.full(len(a), np.inf)
    i = np.clip(np.searchsorted(b, a), 1, max(1, len(b) - 1))
    lo = np.abs(a - b[np.maximum(i - 1, 0)])
    hi = np.abs(b[np.minimum(i, len(b) - 1)] - a)
    return np.minimum(lo, hi)


def hit_share(music: np.ndarray, motion: np.ndarray, sigma: float = BAS_SIGMA) -> float:
    """Share of ``music`` beats with a ``motion`` beat within ``sigma`` seconds.

    Examples
    --------
    >>> hit_share(np.array([1.0, 2.0, 3.0]), np.array([1.01, 2.2]))
    0.3333333333333333
    """
    if len(music) == 0:
        return 0.0
    return float(np.mean(nearest_gap(music, motion) <= sigma + 1e-12))


# --------------------------------------------------------------------------- the levers


def fill_anchors(frames: np.ndarray, times: np.ndarray, kb: np.ndarray, beats: np.ndarray,
                 reach: float, fps: float, rates: tuple[float, float] = LEVER_RATES
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The ``fill`` lever: anchors plus source kinematic beats ``kb`` pinned onto the beats
    that hold no anchor (nearest first), within ``reach`` beat intervals on the map so far,
    rates to the neighbouring anchors within ``rates``.

    Examples
    --------
    >>> f, t = fill_anchors(np.array([0.0, 60.0]), np.array([0.0, 2.0]), np.array([27.0]),
    ...                     np.array([0.0, 1.0, 2.0]), 0.5, 30.0)
    >>> f.tolist(), t.tolist()
    ([0.0, 27.0, 60.0], [0.0, 1.0, 2.0])
    """
    fl, tl = [float(x) for x in frames], [float(x) for x in times]
    inner = beats[(beats > tl[0]) & (beats < tl[-1])]
    if len(inner) == 0 or len(kb) == 0 or len(beats) < 2:
        return np.asarray(fl), np.asarray(tl)
    ibi = float(np.median(np.diff(beats)))
    free = [b for b in inner if np.min(np.abs(np.asarray(tl) - b)) > 1e-9]
    used = set(fl)
    tau = np.interp(kb, fl, tl)
    order = sorted(free, key=lambda b: float(np.min(np.abs(tau - b))))
    lo, hi = rates
    for bt in order:
        cand = np.array([f for f in kb if f not in used])
        if len(cand) == 0:
            break
        tc = np.interp(cand, fl, tl)
        i = int(np.argmin(np.abs(tc - bt)))
        if abs(tc[i] - bt) > reach * ibi:
            continue
        f = float(cand[i])
        k = int(np.searchsorted(fl, f))
        if k == 0 or k >= len(fl) or not tl[k - 1] < bt < tl[k]:
            continue
        r1 = (bt - tl[k - 1]) * fps / (f - fl[k - 1])
        r2 = (tl[k] - bt) * fps / (fl[k] - f)
        if lo <= r1 <= hi and lo <= r2 <= hi:
            fl.insert(k, f)
            tl.insert(k, float(bt))
            used.add(f)
    return np.asarray(fl), np.asarray(tl)


def refine_anchors(motion, frames: np.ndarray, times: np.ndarray, beats: np.ndarray,
                   held: np.ndarray, *, smooth: bool, source_fps: float,
                   reach: float = REFINE_REACH, rates: tuple[float, float] = LEVER_RATES
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The ``refine`` lever: a motion beat of the played ``motion`` and a music beat that
    are each other's nearest, 0.25 frame to ``reach`` s apart, become an anchor (the source
    frame the map plays at the motion beat, shown at the beat); an anchor already at the
    beat is replaced unless its frame is in ``held`` (segment boundaries)."""
    fl, tl = [float(x) for x in frames], [float(x) for x in times]
    fps = motion.fps
    b = beats[(beats > tl[0]) & (beats < tl[-1])]
    mb = motion_beats(forward_kinematics(motion)[:, ~motion.skeleton.end_sites], fps)
    mb = mb[(mb > tl[0]) & (mb < tl[-1])]
    if len(b) == 0 or len(mb) == 0:
        return np.asarray(fl), np.asarray(tl)
    jm = np.abs(b[:, None] - mb[None, :]).argmin(axis=1)
    jb = np.abs(mb[:, None] - b[None, :]).argmin(axis=1)
    pairs = [(i, int(j)) for i, j in enumerate(jm)
             if jb[j] == i and 0.25 / fps <= abs(mb[j] - b[i]) <= reach]
    if not pairs:
        return np.asarray(fl), np.asarray(tl)
    src = warp_mod.warp_frames(np.array([mb[j] for _, j in pairs]), np.asarray(tl),
                               np.asarray(fl), smooth=smooth)
    lo, hi = rates
    for (i, _j), f in zip(pairs, src, strict=True):
        bt = float(b[i])
        k = int(np.searchsorted(tl, bt))
        on = k < len(tl) and abs(tl[k] - bt) <= 1e-9
        if on and (k == 0 or k == len(tl) - 1 or np.any(np.abs(held - fl[k]) <= 1e-6)):
            continue
        a, c = k - 1, (k + 1 if on else k)
        if a < 0 or c >= len(tl) or not (tl[a] < bt < tl[c] and fl[a] < f < fl[c]):
            continue
        r1 = (bt - tl[a]) * source_fps / (f - fl[a])
        r2 = (tl[c] - bt) * source_fps / (fl[c] - f)
        if lo <= r1 <= hi and lo <= r2 <= hi:
            if on:
                fl[k] = float(f)
            else:
                fl.insert(k, float(f))
                tl.insert(k, bt)
    return np.asarray(fl), np.asarray(tl)


@contextlib.contextmanager
def lever(names: str, fill_reach: float = 0.5):
    """Patch the library with the named levers (``+``-joined) for the ``with`` block."""
    chosen = [n for n in names.split("+") if n]
    for n in chosen:
        if n not in LEVERS:
            raise SystemExit(f"unknown lever {n!r} (one of {', '.join(LEVERS)})")
    saved = [(warp_mod, "beat_anchors", warp_mod.beat_anchors),
             (warp_mod, "map_anchors", warp_mod.map_anchors),
             (warp_mod, "time_warp", warp_mod.time_warp),
             (beam_mod, "misalignment", beam_mod.misalignment),
             (routes_mod, "misalignment", routes_mod.misalignment)]
    state: dict = {}
    if "fill" in chosen:
        orig_ba = warp_mod.beat_anchors

        def beat_anchors(source, offsets, bounds, fixed, beats, **kw):
            f, t = orig_ba(source, offsets, bounds, fixed, beats, **kw)
            return fill_anchors(f, t, warp_mod.kinematic_beat_frames(source),
                                np.asarray(beats), fill_reach, source.fps)
        warp_mod.beat_anchors = beat_anchors
    if "refine" in chosen:
        orig_ma, orig_tw = warp_mod.map_anchors, warp_mod.time_warp

        def map_anchors(source, offsets, bounds, fixed, times, params):
            state["held"] = np.asarray(offsets, dtype=np.float64)
            state["beats"] = np.asarray(times, dtype=np.float64)
            return orig_ma(source, offsets, bounds, fixed, times, params)

        def time_warp(source, offsets, bounds, n_frames, fps, *, smooth=False):
            out = orig_tw(source, offsets, bounds, n_frames, fps, smooth=smooth)
            if "held" not in state:
                return out
            f2, t2 = refine_anchors(out, offsets, bounds, state["beats"], state["held"],
                                    smooth=smooth, source_fps=source.fps)
            # knots at every segment boundary are kept, so the report's times hold
            return orig_tw(source, f2, t2, n_frames, fps, smooth=smooth) \
                if len(f2) != len(offsets) or not np.array_equal(f2, offsets) else out
        warp_mod.map_anchors, warp_mod.time_warp = map_anchors, time_warp
    if "start" in chosen:
        orig_mis = beam_mod.misalignment

        def misalignment(chain, frames, minima, sec_per_frame, beats, inner, inv2w):
            return orig_mis(chain, frames, minima, sec_per_frame, beats, tuple(beats[:-1]),
                            inv2w)
        beam_mod.misalignment = routes_mod.misalignment = misalignment
    try:
        yield
    finally:
        for mod, name, val in saved:
            setattr(mod, name, val)


# --------------------------------------------------------------------------- measuring


def causes(graph, real, dance, beats: np.ndarray, mb: np.ndarray, tolerance: float) -> dict:
    """The detected beats by what the time map holds at them, and their hit shares."""
    d = dance.motion.n_frames / dance.motion.fps
    b = beats[(beats <= d) & (beats >= real.anchor_times[0] - 1e-9)]
    bounds = np.asarray(real.bounds)
    src = warp_mod.assemble_source(graph, real.path)[0]
    kb = warp_mod.kinematic_beat_frames(src)
    af, at = real.anchor_frames, real.anchor_times
    kat = at[np.isin(af, kb)]
    is_b = nearest_gap(b, bounds) < 1e-6
    is_k = (nearest_gap(b, kat) < 1e-6) & ~is_b
    is_n = ~is_b & ~is_k
    hit = nearest_gap(b, mb) <= BAS_SIGMA + 1e-12
    ibi = float(np.median(np.diff(beats))) if len(beats) > 1 else 1.0
    reach = nearest_gap(b, np.interp(kb, af, at)) <= tolerance * ibi
    mbd = mb[mb <= d]
    return {"n": len(b), "B": is_b.mean(), "B_hit": hit[is_b].mean() if is_b.any() else 0.0,
            "K": is_k.mean(), "K_hit": hit[is_k].mean() if is_k.any() else 0.0,
            "N": is_n.mean(), "N_hit": hit[is_n].mean() if is_n.any() else 0.0,
            "N_reach": (is_n & reach).mean(), "N_none": (is_n & ~reach).mean(),
            "off": float(np.mean(nearest_gap(mbd, b) > 2 * BAS_SIGMA)) if len(mbd) else 0.0}


def measure(graph, beats, audio: Path, feats, dur: float, ref: np.ndarray, seeds: range,
            conf: dict, with_causes: bool) -> dict:
    """BAS against the reference and the control grid, hit share, motion beats per beat
    (and the causes), per seed, of dances made with configuration ``conf``."""
    ctrl = control_grid(ref)
    conf = dict(conf)
    names = str(conf.pop("lever", ""))
    fill_reach = float(conf.pop("fill_reach", 0.5))
    tol = SearchParams.from_kwargs(None, **conf).anchor_tolerance
    rows = []
    reals: list = []
    orig_realise = search_mod.realise

    def realise(*a, **k):
        r = orig_realise(*a, **k)
        reals.append(r)
        return r
    for seed in seeds:
        reals.clear()
        search_mod.realise = realise
        try:
            with lever(names, fill_reach), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                dance = search_mod.choreograph(beats, graph, rng=np.random.default_rng(seed),
                                               duration=dur, envelope=feats.onset,
                                               music=audio.name, baseline=False, **conf)
        finally:
            search_mod.realise = orig_realise
        mb = dance_motion_beats(dance)
        d = dance.motion.n_frames / dance.motion.fps
        yb = ref[ref <= d]
        m = dance.report["metrics"]
        row = {"ref": bas_bailando(mb, ref, duration=d), "ctl": bas_bailando(mb, ctrl, duration=d),
               "hit": hit_share(yb, mb), "mbpb": len(mb[mb <= d]) / max(1, len(yb)),
               "sigma": m["mean_abs_sigma_minus_1"], "skate": m["foot_skate"],
               "bas_det": m["bas_bailando"]}
        if with_causes:
            real = next(r for r in reals if r.motion is dance.unlocked)
            row.update(causes(graph, real, dance, beats.times, mb, tol))
        rows.append(row)
    out = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    out["ratio"] = out["ref"] / out["ctl"] if out["ctl"] > 0 else float("inf")
    out["per_seed"] = [r["ref"] / r["ctl"] if r["ctl"] > 0 else float("inf") for r in rows]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--match", default="", help="comma-separated words of song names")
    ap.add_argument("--before", default="", help="overrides for 'before'")
    ap.add_argument("--after", default=[], nargs="*",
                    help="one configuration per argument: 'after', 'after2', ...")
    ap.add_argument("--causes", action="store_true", help="the table of missed-beat causes")
    ap.add_argument("--plant-feet", action="store_true",
                    help="the graph built with plant_feet (blends that keep planted feet "
                         "still; off by default)")
    args = ap.parse_args()
    configs = {"before": overrides(args.before)}
    for k, text in enumerate(args.after):
        configs["after" if k == 0 else f"after{k + 1}"] = overrides(text)
    words = [w for w in args.match.split(",") if w]
    t0 = time.perf_counter()
    graph = load_graph(CMU, params={"plant_feet": True} if args.plant_feet else None)
    print(f"graph loaded in {time.perf_counter() - t0:.1f} s; configs {configs}",
          file=sys.stderr)
    seeds = range(args.seed, args.seed + max(1, args.seeds))
    rows = []
    for audio, ref_file in songs():
        if words and not any(w in audio.stem for w in words):
            continue
        ref = read_beats_file(ref_file)
        y, sr = load_audio(audio)
        feats = onset_features(y, sr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            beats = song_beats(y, sr, features=feats, audio_name=audio.name,
                               tempo_octave="auto")
        row = {"song": audio.stem, "bpm": beats.bpm}
        for name, conf in configs.items():
            r = row[name] = measure(graph, beats, audio, feats, len(y) / sr, ref, seeds, conf,
                                    args.causes)
            print(f"{audio.stem} {name}: ratio {r['ratio']:.2f} (per seed "
                  f"{' '.join(f'{x:.2f}' for x in r['per_seed'])}) hit {r['hit']:.2f} "
                  f"mb/beat {r['mbpb']:.2f} |σ-1| {r['sigma']:.3f} skate {r['skate']:.4f}",
                  file=sys.stderr, flush=True)
        rows.append(row)

    last = list(configs)[-1]
    print(f"\nseeds {seeds.start}-{seeds.stop - 1}; "
          + "; ".join(f"{k} {v or 'defaults'}" for k, v in configs.items()) + "\n")
    pair = "" if last == "before" else f" before → {last}"
    print(f"| song | bpm | BAS ref{pair} | BAS control{pair} | ratio{pair} | hit{pair} | "
          f"mb/beat{pair} | per-seed ratios ({last}) |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")

    def both(r, key, fmt):
        b, a = r["before"][key], r[last][key]
        return f"{b:{fmt}}" if last == "before" else f"{b:{fmt}} → {a:{fmt}}"
    for r in rows:
        print(f"| {r['song']} | {r['bpm']:.1f} | {both(r, 'ref', '.3f')} | "
              f"{both(r, 'ctl', '.3f')} | **{both(r, 'ratio', '.2f')}** | "
              f"{both(r, 'hit', '.2f')} | {both(r, 'mbpb', '.2f')} | "
              f"{' '.join(f'{x:.2f}' for x in r[last]['per_seed'])} |")
    if args.causes:
        print("\nCauses (before; detected beats, means over seeds): share of beats at a "
              "segment boundary (B), a pinned kinematic beat (K), neither (N: with a source "
              "kinematic beat in reach / none), with hit shares; off: motion beats > 2σ "
              "from every beat\n")
        print("| song | B (hit) | K (hit) | N (hit) | N in reach / none | off-beat mb |")
        print("|---|---:|---:|---:|---:|---:|")
        for r in rows:
            c = r["before"]
            print(f"| {r['song']} | {c['B']:.2f} ({c['B_hit']:.2f}) | {c['K']:.2f} "
                  f"({c['K_hit']:.2f}) | {c['N']:.2f} ({c['N_hit']:.2f}) | "
                  f"{c['N_reach']:.2f} / {c['N_none']:.2f} | {c['off']:.2f} |")
        c = {k: np.mean([r["before"][k] for r in rows]) for k in rows[0]["before"]
             if k != "per_seed"}
        print(f"| mean | {c['B']:.2f} ({c['B_hit']:.2f}) | {c['K']:.2f} ({c['K_hit']:.2f}) | "
              f"{c['N']:.2f} ({c['N_hit']:.2f}) | {c['N_reach']:.2f} / {c['N_none']:.2f} | "
              f"{c['off']:.2f} |")
    print()
    for name in configs:
        ratios = [r[name]["ratio"] for r in rows]
        ok = sum(x >= TARGET for x in ratios)
        mean = {k: np.mean([r[name][k] for r in rows])
                for k in ("ref", "ctl", "hit", "sigma", "skate", "bas_det")}
        print(f"{name} ({configs[name] or 'defaults'}): {ok}/{len(rows)} songs reach "
              f"BAS(ref) >= {TARGET} x BAS(control); min ratio {min(ratios):.2f}, median "
              f"{np.median(ratios):.2f}, geometric mean {np.exp(np.mean(np.log(ratios))):.3f}; "
              f"mean BAS ref {mean['ref']:.4f}, control {mean['ctl']:.4f}, hit "
              f"{mean['hit']:.3f}; |σ-1| {mean['sigma']:.4f}, skate {mean['skate']:.4f}, "
              f"Bailando (detected beats) {mean['bas_det']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
