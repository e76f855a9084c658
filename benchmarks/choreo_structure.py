"""Dance metrics of issue 12 per --repeats mode on the constructed structure set.

For every held-out song of the constructed set (benchmarks/structure_set.py; its
index.json), detected beats and structure, the shared CMU library's graph (30 fps):

* ``--repeats same|vary|off`` on the plain graph, ``mirror`` on the graph of the library
  doubled with its mirror images (``graph build --mirror``), seeds 0-4:
  motif_repeat (for mirror: after mirroring one side), big_kept, tiny_changed,
  style_switches_within_sections, and sigma (mean |sigma-1|), BAS (Bailando, FACT) and
  foot skating;
* energy_corr on the songs of at least 60 s and 24 bars with quiet and loud sections
  (section means of the bar energy at least 1 z-unit apart), tune and held-out alike;
* ``--style salsa`` (default repeats): style_compliance (share of non-transition
  segments inside beat sets from salsa-tagged clips).

Prints one line per run and a markdown summary.

Run: PYTHONPATH=src python benchmarks/choreo_structure.py [--set DIR] [--seeds 0,1,2,3,4]
         [--modes same,mirror,vary,off] [--mirror-graph FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
SHARED = Path(os.environ.get("DANCEGRAPH_SHARED", ROOT.parent / "shared"))
CMU = SHARED / "data" / "mocap" / "cmu"

KEYS = ("motif_repeat", "big_kept", "tiny_changed", "energy_corr",
        "style_switches_within_sections", "style_compliance", "mean_abs_sigma_minus_1",
        "bas_bailando", "bas_fact", "foot_skate")


def prepared(path: Path):
    """Beats, structure, duration and onset envelope of one song (the pipeline's steps)."""
    from dancegraph.audio.io import load_audio
    from dancegraph.audio.onset import onset_features
    from dancegraph.audio.sources import song_beats
    from dancegraph.audio.structure import analyze_structure

    y, sr = load_audio(path)
    f = onset_features(y, sr)
    b = song_beats(y, sr, features=f)
    return b, analyze_structure(y, sr, b), len(y) / sr, f.onset


def quiet_and_loud(st) -> bool:
    """At least 60 s, 24 bars, and section means of the bar energy >= 1 z-unit apart."""
    bars = np.asarray(st.bars)
    e = np.asarray(st.bar_energy)
    means = []
    for s in st.sections:
        k = (bars >= s.start - 1e-6) & (bars < s.end - 1e-6)
        if k.any():
            means.append(float(e[k].mean()))
    return bool(st.end >= 60 and len(bars) >= 24 and len(means) > 1 and np.ptp(means) >= 1.0)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", default=None, help="the constructed set's folder (index.json)")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--modes", default="same,mirror,vary,off")
    ap.add_argument("--mirror-graph", default=None,
                    help="graph of the CMU library built with --mirror (built if not given)")
    args = ap.parse_args()

    from dancegraph._util import cache_dir
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library, with_mirrors
    from dancegraph.pipeline import load_graph
    from dancegraph.synth.search import choreograph

    folder = Path(args.set) if args.set else cache_dir() / "structure-set"
    index = json.loads((folder / "index.json").read_text())
    seeds = [int(s) for s in args.seeds.split(",")]
    modes = args.modes.split(",")
    graph = load_graph(CMU)
    mgraph = None
    if "mirror" in modes:
        if args.mirror_graph:
            mgraph = load_graph(args.mirror_graph)
        else:
            mgraph = build_graph(with_mirrors(load_library(CMU)), fps=30.0)
    rows: list[dict] = []
    for e in index:
        b, st, dur, env = prepared(folder / f"{e['name']}.wav")
        energy_song = bool(quiet_and_loud(st))
        if e["split"] != "heldout" and not energy_song:
            continue
        runs = [(m, ()) for m in modes] if e["split"] == "heldout" else [("vary", ())]
        if e["split"] == "heldout":
            runs.append(("vary", ("salsa",)))
        for mode, style in runs:
            for seed in seeds:
                t0 = time.perf_counter()
                d = choreograph(b, mgraph if mode == "mirror" else graph,
                                rng=np.random.default_rng(seed), duration=dur, envelope=env,
                                structure=st, baseline=False, repeats=mode, style=style)
                m = d.report["metrics"]
                row = {"song": e["name"], "split": e["split"], "form": e["form"],
                       "labels": "".join(s.label for s in st.sections), "mode": mode,
                       "style": ",".join(style), "seed": seed, "energy_song": energy_song,
                       "seconds": time.perf_counter() - t0}
                row.update({k: m.get(k) for k in KEYS})
                rows.append(row)
                print(json.dumps({k: round(v, 3) if isinstance(v, float) else v
                                  for k, v in row.items()}), flush=True)

    def mean(sel, key):
        vals = [r[key] for r in sel if r[key] is not None]
        return (float(np.mean(vals)), len(vals)) if vals else (float("nan"), 0)

    print("\n| mode | songs x seeds | motif_repeat | big_kept | tiny_changed | style switches "
          "in sections | mean abs(sigma-1) | BAS Bailando | BAS FACT | foot skate |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for mode in modes:
        sel = [r for r in rows if r["split"] == "heldout" and r["mode"] == mode
               and not r["style"]]
        cells = [f"{mean(sel, k)[0]:.3f} (n={mean(sel, k)[1]})" if k in (
            "motif_repeat", "big_kept", "tiny_changed") else f"{mean(sel, k)[0]:.3f}"
            for k in ("motif_repeat", "big_kept", "tiny_changed",
                      "style_switches_within_sections", "mean_abs_sigma_minus_1",
                      "bas_bailando", "bas_fact", "foot_skate")]
        print(f"| {mode} | {len(sel)} | " + " | ".join(cells) + " |")
    sal = [r for r in rows if r["style"] == "salsa"]
    worst = min((r["style_compliance"] for r in sal), default=float("nan"))
    switches = max((r["style_switches_within_sections"] or 0 for r in rows
                    if not r["style"]), default=0)
    print(f"\n--style salsa: style_compliance mean {mean(sal, 'style_compliance')[0]:.3f}, "
          f"min {worst:.3f} over {len(sal)} runs; style switches within sections (runs "
          f"without --style): max {switches}")
    en = [r for r in rows if r["energy_song"] and r["mode"] == "vary" and not r["style"]]
    for name in sorted({r["song"] for r in en}):
        v = [r["energy_corr"] for r in en if r["song"] == name and r["energy_corr"] is not None]
        print(f"energy_corr {name}: mean {np.mean(v):.3f} over seeds {seeds}")
    if en:
        print(f"energy_corr over the {len({r['song'] for r in en})} songs with quiet and loud "
              f"sections: mean {mean(en, 'energy_corr')[0]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
