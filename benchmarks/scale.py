"""Scaling benchmark (issue 15): graph builds of 1x..64x the CMU library, and a batch of
songs on one and two Dask workers.

Run (all figures of BENCHMARKS.md ## scale)::

    /work/venv/bin/python benchmarks/scale.py builds --sizes 1 4 16 64 --exact-up-to 4
    /work/venv/bin/python benchmarks/scale.py recall --sizes 1 4
    /work/venv/bin/python benchmarks/scale.py batch --songs 40

``builds``: each (size, path) runs in a fresh child process under ``/usr/bin/time -v``
with an empty cache folder: the child loads the shared CMU library, makes ``size``
distinct copies of every clip with :func:`dancegraph.motion.augment.augment` (mirrored,
0.9x / 1.1x speed, per-joint rotation noise; each clip resampled to 30 fps first, so the
native-rate clips are released), and builds the graph (no cache), BLAS single-threaded
(on 2 shared cores a threaded BLAS only spins). Reported: the build's CPU time
(process time) and wall time, the child's peak RSS (``Maximum resident set size``), the
peak size of the build's scratch folder (``cache_dir("scratch")``, polled),
and the graph's nodes, pairs compared, candidates (transitions before pruning) and
transitions kept. ``--exact-up-to N`` also runs the exact all-pairs path (``exact=True``,
when the build has that parameter) for sizes up to N.

``recall``: per size, the exact build's candidates (before the jumpy-blend rejection)
and kept transitions (by blend frames) that the default build finds too, both built in
this process with the same parameters (BLAS as the environment sets it).

``batch``: ``--songs`` songs (the shared annotated and MIDI songs, repeated with seeds 0,
1, ...) danced by :func:`dancegraph.batch.run_batch` with the CMU graph, once on a
``LocalCluster`` of one worker and once on two (both clusters, BLAS single-threaded, the
cluster as :class:`dancegraph.distributed.DaskBackend` starts it). Worker CPU is each
worker process's whole CPU time (``getrusage(RUSAGE_SELF)``: the task thread, Dask's
event loop, heartbeats and monitors, unpickling the graph, building its search tables)
from after the warm-up import to the end of the batch; parallel efficiency = worker
CPU(1 worker) / worker CPU(2 workers), the target. Also reported, not counted: the task
threads' own CPU (``time.thread_time`` per task, so the efficiency on it is the
contention between the two busy processes alone), the workers' CPU including their
start-up, the main process's CPU (client, scheduler and the nannies live there: the
same kind of work in both runs), an idle worker's CPU per second after the batch, the
1-minute load average sampled every second and the share of the machine's CPU that was
busy (every process's) or stolen by the hypervisor. The wall-clock speed-up means
little on a loaded machine; read it with the load beside it. ``--repeat R`` alternates
the two runs R times and sums.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
DEFAULT_LIBRARY = SHARED / "mocap" / "cmu"


# --------------------------------------------------------------------------- builds


def _folder_size(folder: Path) -> int:
    total = 0
    for dirpath, _, files in os.walk(folder):
        for f in files:
            try:
                total += os.path.getsize(os.path.join(dirpath, f))
            except OSError:
                pass
    return total


class _Poll(threading.Thread):
    """The largest size a folder reaches while the build runs (polled every 0.2 s)."""

    def __init__(self, folder: Path) -> None:
        super().__init__(daemon=True)
        self.folder, self.peak, self.stop = folder, 0, threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            self.peak = max(self.peak, _folder_size(self.folder))
            self.stop.wait(0.2)


def child_build(library: str, size: int, exact: bool, out: str) -> None:
    """One build in this (fresh) process; writes its figures as JSON to ``out``."""
    import dataclasses

    from dancegraph._util import cache_dir
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.augment import augment
    from dancegraph.motion.library import load_library

    lib = load_library(library)
    clips = list(augment(lib.clips, size, fps=30.0))
    native_frames = int(sum(c.n_frames for c in lib.clips))
    del lib
    params: dict = {}
    has_exact = False
    try:
        from dancegraph.graph.params import BuildParams

        has_exact = "exact" in {f.name for f in dataclasses.fields(BuildParams)}
    except ImportError:
        pass
    if has_exact:
        params["exact"] = bool(exact)
    scratch = cache_dir("scratch")
    poll = _Poll(scratch)
    poll.start()
    c0, t0 = time.process_time(), time.perf_counter()
    graph = build_graph(clips, fps=30.0, cache=False, **params)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    poll.stop.set()
    poll.join()
    s, st = graph.summary(), graph.stats
    res = {"size": size, "path": "exact" if (exact or not has_exact) else "default",
           "exact_parameter": has_exact, "clips": len(clips),
           "frames_30fps": int(sum(c.n_frames for c in clips)),
           "native_frames_x1": native_frames, "build_cpu_s": cpu, "build_wall_s": wall,
           "nodes": int(st.get("nodes_compared", 0)),
           "pairs_compared": int(st.get("pairs_compared", 0)),
           "candidates": int(st.get("transitions_before_pruning", 0)),
           "transitions": int(s["transitions"]), "segments": int(s["segments"]),
           "scratch_peak_mb": poll.peak / 2**20,
           "scratch_left_mb": _folder_size(scratch) / 2**20,
           "distance_s": float(st.get("distance_seconds", float("nan"))),
           "segment_s": float(st.get("segment_seconds", float("nan")))}
    Path(out).write_text(json.dumps(res))


_TIME_FIELDS = {"Maximum resident set size (kbytes)": "peak_rss_mb",
                "User time (seconds)": "user_s", "System time (seconds)": "sys_s",
                "Elapsed (wall clock) time (h:mm:ss or m:ss)": "elapsed"}


def _parse_time_v(text: str) -> dict:
    out: dict = {}
    for line in text.splitlines():
        key, _, value = line.strip().rpartition(": ")
        if key in _TIME_FIELDS:
            name = _TIME_FIELDS[key]
            if name == "peak_rss_mb":
                out[name] = int(value) / 1024.0
            elif name == "elapsed":
                parts = [float(p) for p in value.split(":")]
                out["process_wall_s"] = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
            else:
                out[name] = float(value)
    return out


def run_build(library: str, size: int, exact: bool, timeout: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res.json"
        env = dict(os.environ, DANCEGRAPH_CACHE=str(Path(tmp) / "cache"),
                   DANCEGRAPH_NO_PROGRESS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   MKL_NUM_THREADS="1",
                   PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
        cmd = ["/usr/bin/time", "-v", sys.executable, __file__, "_child", library, str(size),
               "1" if exact else "0", str(out)]
        try:
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"size": size, "path": "exact" if exact else "default",
                    "error": f"timeout after {timeout:g} s"}
        if proc.returncode != 0 or not out.is_file():
            tail = (proc.stderr or "").strip().splitlines()[-25:]
            return {"size": size, "path": "exact" if exact else "default",
                    "error": f"exit {proc.returncode}: " + " | ".join(
                        t for t in tail if not re.match(r"^\s", t))[-600:]}
        res = json.loads(out.read_text())
        res.update(_parse_time_v(proc.stderr))
        return res


def cmd_builds(args: argparse.Namespace) -> list[dict]:
    rows = []
    for size in args.sizes:
        r = run_build(args.library, size, False, args.timeout)
        rows.append(r)
        print(json.dumps(r), flush=True)
        # without an ``exact`` build parameter the default build is the exact one
        if size <= args.exact_up_to and r.get("exact_parameter"):
            r = run_build(args.library, size, True, args.timeout)
            rows.append(r)
            print(json.dumps(r), flush=True)
    return rows


# --------------------------------------------------------------------------- recall


def _pair_set(a, b) -> set[tuple[int, int]]:
    return set(zip(a.tolist(), b.tolist(), strict=True))


def cmd_recall(args: argparse.Namespace) -> list[dict]:
    """Recall of the exact build's candidates and transitions by the default build.

    Per size, in this process: the augmented library (as ``builds`` makes it), the
    candidate stage of both paths on the same segmented library (the default path with
    its float32 positions in a scratch folder, as in a build), and both whole builds
    (``build_graph(..., cache=False)``), whose kept transitions are compared by their
    blend frames ``(a0, b0)``.
    """
    from dancegraph.graph import stages
    from dancegraph.graph.build import build_graph
    from dancegraph.graph.candidates import candidate_transitions
    from dancegraph.graph.params import BuildParams
    from dancegraph.graph.scratch import scratch_folder
    from dancegraph.graph.store import library_inputs
    from dancegraph.motion.augment import augment
    from dancegraph.motion.library import load_library

    lib0 = load_library(args.library)
    rows = []
    for size in args.sizes:
        clips = list(augment(lib0.clips, size, fps=30.0))
        p = BuildParams(fps=30.0)
        sk, clips_in, _ = library_inputs(clips)
        jw = stages.joint_weights(None, sk)
        lib = stages.segment_library(sk, clips_in, p)
        c0 = time.process_time()
        exact = candidate_transitions(*stages.node_windows_of(lib, p, jw), lib.nodes,
                                      p.replace(exact=True))
        exact_cpu = time.process_time() - c0
        del lib
        with scratch_folder() as scratch:
            lib = stages.segment_library(sk, clips_in, p, scratch=scratch)
            windows = stages.node_windows_of(lib, p, jw, scratch=scratch)
            c0 = time.process_time()
            search = stages.neighbour_search(lib, windows, sk, p)
            fast = candidate_transitions(*windows, lib.nodes, p, search=search)
            fast_cpu = time.process_time() - c0
            del lib, windows, search
        ce, cf = _pair_set(exact.src, exact.dst), _pair_set(fast.src, fast.dst)
        g_exact = build_graph(clips, fps=30.0, cache=False, exact=True)
        g_fast = build_graph(clips, fps=30.0, cache=False)
        te = _pair_set(g_exact.blend.a0, g_exact.blend.b0)
        tf = _pair_set(g_fast.blend.a0, g_fast.blend.b0)
        row = {"size": size, "nodes": int(g_exact.stats["nodes_compared"]),
               "threshold_equal": bool(exact.threshold == fast.threshold),
               "exact_candidates": len(ce), "default_candidates": len(cf),
               "candidate_recall": len(ce & cf) / max(1, len(ce)),
               "exact_transitions": len(te), "default_transitions": len(tf),
               "transition_recall": len(te & tf) / max(1, len(te)),
               "candidate_stage_cpu_s": {"exact": exact_cpu, "default": fast_cpu}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


# --------------------------------------------------------------------------- batch


def _rusage() -> float:
    """CPU time of this process since it started (all threads), s."""
    import resource

    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def _warm() -> None:
    """Import what a dance needs, so the workers' CPU counts dances, not imports."""
    import importlib

    for name in ("dancegraph.batch", "dancegraph.audio.beats", "dancegraph.audio.io",
                 "dancegraph.synth.search", "dancegraph.motion.bvh"):
        importlib.import_module(name)


def _songs(n: int):
    import dataclasses

    from dancegraph.batch import find_songs

    base = find_songs([SHARED / "music" / "annotated", SHARED / "music" / "midi"])
    return [dataclasses.replace(base[k % len(base)], seed=k // len(base),
                                name=f"{base[k % len(base)].name}-s{k // len(base)}")
            for k in range(n)]


def _machine_busy() -> tuple[int, int, int]:
    """Busy, stolen (by the hypervisor) and total jiffies of the whole machine
    (``/proc/stat``), every process."""
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0, 0
    f += [0] * (8 - len(f))
    return sum(f[:8]) - f[3] - f[4], f[7], sum(f[:8])


class _LoadPoll(threading.Thread):
    """The 1-minute load average, sampled every second while a run lasts."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.samples: list[float] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self.stop.wait(1.0)


def _one_batch(workers: int, songs, graph, idle_s: float) -> dict:
    from dancegraph.batch import run_batch
    from dancegraph.distributed import open_backend

    with tempfile.TemporaryDirectory() as tmp, open_backend(workers, cluster=True) as b:
        b.client.run(_warm)
        before = b.client.run(_rusage)             # start-up and imports so far
        poll = _LoadPoll()
        busy0, main0 = _machine_busy(), time.process_time()
        poll.start()
        t0 = time.perf_counter()
        res = run_batch(songs, Path(tmp) / "out", graph=graph, backend=b)
        wall = time.perf_counter() - t0
        after = b.client.run(_rusage)
        main_cpu, busy1 = time.process_time() - main0, _machine_busy()
        poll.stop.set()
        poll.join()
        # what an idle worker spends (Dask's own event loop, heartbeats, monitors)
        time.sleep(idle_s)
        idle = b.client.run(_rusage)
    cpu = sum(after[w] - before[w] for w in after)
    share = {w: res.task_workers.count(w) for w in set(res.task_workers)}
    per_worker = {w: [c for c, x in zip(res.task_cpu, res.task_workers, strict=True) if x == w]
                  for w in share}
    # a worker's first song pays its one-offs (the graph's search tables, first calls)
    first_extra = sum(c[0] - statistics.median(c[1:]) for c in per_worker.values()
                      if len(c) > 1)
    loads = poll.samples or [os.getloadavg()[0]]
    total = max(1, busy1[2] - busy0[2])
    busy, steal = (busy1[0] - busy0[0]) / total, (busy1[1] - busy0[1]) / total
    return {"workers": workers, "songs": len(songs), "done": res.count("done"),
            "failed": res.count("failed"), "wall_s": wall,
            "worker_cpu_s": cpu,
            "worker_cpu_with_startup_s": sum(after.values()),
            "task_cpu_s": float(sum(res.task_cpu)),
            "first_task_extra_cpu_s": first_extra,
            "main_process_cpu_s": main_cpu,
            "idle_worker_cpu_ms_per_s": [1000 * (idle[w] - after[w]) / idle_s for w in idle],
            "tasks_per_worker": sorted(share.values()),
            "loadavg_1min": {"before": loads[0], "mean": sum(loads) / len(loads),
                             "max": max(loads), "after": os.getloadavg()[0]},
            "machine_busy_share": busy, "machine_steal_share": steal,
            "errors": sorted({r["error"] for r in res.rows if r["error"]})[:3]}


def cmd_batch(args: argparse.Namespace) -> list[dict]:
    from dancegraph.pipeline import load_graph

    graph = load_graph(args.library)
    songs = _songs(args.songs)
    rows = []
    for _ in range(args.repeat):
        for workers in (1, 2):
            row = _one_batch(workers, songs, graph, args.idle)
            rows.append(row)
            print(json.dumps(row), flush=True)
    one = [r for r in rows if r["workers"] == 1]
    two = [r for r in rows if r["workers"] == 2]

    def ratio(key: str) -> float:
        return sum(r[key] for r in one) / sum(r[key] for r in two)

    summary = {"parallel_efficiency_cpu": ratio("worker_cpu_s"),
               "parallel_efficiency_task_cpu": ratio("task_cpu_s"),
               "parallel_efficiency_cpu_with_startup": ratio("worker_cpu_with_startup_s"),
               "wall_speedup": ratio("wall_s"),
               "loadavg_1min_mean": sum(r["loadavg_1min"]["mean"] for r in rows) / len(rows)}
    print(json.dumps(summary), flush=True)
    print(f"parallel efficiency on worker CPU {summary['parallel_efficiency_cpu']:.3f} "
          f"(target >= 0.85; task threads alone "
          f"{summary['parallel_efficiency_task_cpu']:.3f}, with worker start-up "
          f"{summary['parallel_efficiency_cpu_with_startup']:.3f}), wall-clock speed-up "
          f"{summary['wall_speedup']:.2f}, mean 1-min load average "
          f"{summary['loadavg_1min_mean']:.1f} on {os.cpu_count()} cores (the busy workers "
          f"themselves account for 1 or 2 of it)", flush=True)
    return rows + [summary]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "_child":
        _, library, size, exact, out = argv
        child_build(library, int(size), exact == "1", out)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    b = sub.add_parser("builds", help="graph builds of augmented libraries")
    b.add_argument("--library", default=str(DEFAULT_LIBRARY))
    b.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 16, 64])
    b.add_argument("--exact-up-to", type=int, default=4)
    b.add_argument("--timeout", type=float, default=3600.0, help="per build, seconds")
    b.add_argument("--json", help="also write the rows here")
    r = sub.add_parser("recall", help="recall of the exact build by the default one")
    r.add_argument("--library", default=str(DEFAULT_LIBRARY))
    r.add_argument("--sizes", type=int, nargs="+", default=[1, 4])
    r.add_argument("--json", help="also write the rows here")
    c = sub.add_parser("batch", help="a batch of songs on 1 and 2 Dask workers")
    c.add_argument("--library", default=str(DEFAULT_LIBRARY))
    c.add_argument("--songs", type=int, default=40)
    c.add_argument("--repeat", type=int, default=1,
                   help="run the 1-worker and 2-worker batches this many times (alternating)")
    c.add_argument("--idle", type=float, default=3.0,
                   help="seconds of idle workers measured after each batch")
    c.add_argument("--json", help="also write the rows here")
    args = ap.parse_args(argv)
    rows = {"builds": cmd_builds, "recall": cmd_recall, "batch": cmd_batch}[args.what](args)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
