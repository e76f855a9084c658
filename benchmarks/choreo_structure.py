"""Dance metrics of issue 12 (motif_repeat, energy_corr, big_kept, tiny_changed, style) per
--repeats mode on held-out songs (>= 60 s) of the constructed structure set (a first, short
run: two songs, seed 0). Run: PYTHONPATH=src python benchmarks/choreo_structure.py
"""
import json
import sys

sys.path.insert(0, "src")
from pathlib import Path

from dancegraph.pipeline import load_graph, run_dance

D = Path("/root/.cache/dancegraph/structure-set")
idx = json.loads((D / "index.json").read_text())
g = load_graph("/work/shared/data/mocap/cmu")
songs = [e for e in idx if e["split"] == "heldout" and e["duration"] >= 60][:2]
KEYS = ("motif_repeat", "energy_corr", "big_kept", "tiny_changed",
        "style_switches_within_sections", "style_compliance", "mean_abs_sigma_minus_1",
        "bas_bailando", "foot_skate")
for e in songs:
    for mode in ("same", "vary", "off"):
        for seed in (0,):
            out = Path(f"/tmp/choreo/b/{e['name']}-{mode}-{seed}")
            r = run_dance(D / f"{e['name']}.wav", out, graph=g, seed=seed, force=True,
                          repeats=mode, baseline=False)["report"]
            m = r["metrics"]
            row = {k: round(m[k], 3) if isinstance(m[k], float) else m[k] for k in KEYS}
            print(e["name"], e["form"], mode, seed, row,
                  [s["label"] for s in r["structure"]["sections"]], flush=True)
