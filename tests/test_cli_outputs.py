"""Every command checks its outputs and numeric arguments before any work (issue 17).

Each command is run as ``python -m dancegraph ...`` with real inputs, so that without the
checks it would do its work and then fail (or crash with a traceback, as ``dance -o FILE``
did). A refusal is one line on stderr, exit status 2, no traceback, nothing written.

The tests run as root in CI, and root may write in a read-only (``chmod 555``) folder: the
case that fails for root too is an output below an existing regular file (``FILE/out``),
which every command is tested with; the ``chmod`` case runs only when not root.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CMU, require_path

from dancegraph.audio.beats import write_beats_file
from dancegraph.audio.io import save_audio
from dancegraph.examples import example_beats, example_graph, example_motion, example_song
from dancegraph.motion.bvh import save_bvh
from dancegraph.pipeline import run_dance


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, str]:
    """Real inputs for every command: a song, its beats, a graph, a BVH, a dance plan, an
    annotated folder and a small CMU library folder."""
    d = tmp_path_factory.mktemp("inputs")
    song = save_audio(d / "song.wav", *example_song())
    beats = d / "song.beats"
    write_beats_file(beats, example_beats().times)
    graph = example_graph().save(d / "ex.graph")
    bvh = save_bvh(example_motion()[:90], d / "walk.bvh")
    run_dance(song, d / "dance", graph=example_graph(), beats_file=beats)
    annotated = d / "annotated"
    annotated.mkdir()
    shutil.copy(song, annotated / "song.wav")
    shutil.copy(beats, annotated / "song.beats")
    lib = d / "lib"
    lib.mkdir()
    if CMU.is_dir():
        for name in ("05.asf", "05_02.amc"):
            shutil.copy(CMU / name, lib / name)
    return {"song": str(song), "beats": str(beats), "graph": str(graph), "bvh": str(bvh),
            "plan": str(d / "dance" / "plan.json"), "annotated": str(annotated),
            "lib": str(lib), "cmu": str(CMU)}


#: command -> argv writing to OUT (a folder for the folder commands, else a file name);
#: {x} are the inputs above.
FOLDER_COMMANDS: dict[str, list[str]] = {
    "dance": ["dance", "{song}", "--library", "{graph}", "--beats", "{beats}", "-o", "OUT"],
    "demo": ["demo", "--library", "{graph}", "-o", "OUT"],
    "batch": ["batch", "{song}", "--library", "{graph}", "-o", "OUT"],
    "edit": ["edit", "{plan}", "--library", "{graph}", "--pin", "0", "-o", "OUT"],
    "reproduce-paper": ["reproduce-paper", "OUT", "--library", "{graph}", "--sequences", "1"],
    "fetch": ["fetch", "--from-dir", "{cmu}", "--clips", "05_02", "--dest", "OUT"],
}
FILE_COMMANDS: dict[str, list[str]] = {
    "beats": ["beats", "{song}", "-o", "OUT.txt"],
    "beats --plot": ["beats", "{song}", "--plot", "OUT.png"],
    "beats --click": ["beats", "{song}", "--click", "OUT.wav"],
    "eval-beats": ["eval-beats", "{annotated}", "--csv", "OUT.csv"],
    "structure": ["structure", "{song}", "--beats", "{beats}", "--plot", "OUT.png"],
    "stretch": ["stretch", "{song}", "OUT.wav", "--rate", "1.1"],
    "stretch --beats-out": ["stretch", "{song}", "{song}-x.wav", "--rate", "1.1",
                            "--beats-in", "{beats}", "--beats-out", "OUT.beats"],
    "graph build": ["graph", "build", "{lib}", "-o", "OUT.graph", "--no-cache"],
    "graph plot": ["graph", "plot", "{graph}", "-o", "OUT.png"],
    "graph walk": ["graph", "walk", "{graph}", "--seconds", "2", "-o", "OUT.bvh"],
    "render": ["render", "{bvh}", "--music", "{song}", "--size", "128x96", "-o", "OUT.mp4"],
    "convert": ["convert", "{bvh}", "OUT.bvh"],
    "library check": ["library", "check", "{lib}", "--sheet", "OUT.png"],
}
NEEDS_CMU = {"fetch", "graph build", "library check"}

#: command -> (argv with a bad number, the option named in the error)
BAD_NUMBERS: dict[str, tuple[list[str], str]] = {
    "dance --seed": (["dance", "{song}", "--library", "{graph}", "-o", "OUT", "--seed", "-1"],
                     "--seed"),
    "dance --bpm": (["dance", "{song}", "--library", "{graph}", "-o", "OUT", "--bpm", "nan"],
                    "--bpm"),
    "dance --edit": (["dance", "{song}", "--library", "{graph}", "-o", "OUT", "--edit",
                      "1-2:9"], "1-2:9"),
    "demo": (["demo", "--library", "{graph}", "-o", "OUT", "--seed", "4294967296"], "--seed"),
    "beats": (["beats", "{song}", "-o", "OUT.txt", "--tracker", "paper", "--cutoff", "inf"],
              "--cutoff"),
    "beats --order": (["beats", "{song}", "-o", "OUT.txt", "--tracker", "paper", "--order",
                       "0"], "--order"),
    "stretch": (["stretch", "{song}", "OUT.wav", "--rate", "nan"], "--rate"),
    "graph build": (["graph", "build", "{lib}", "-o", "OUT.graph", "--fps", "-30"], "--fps"),
    "graph walk --seed": (["graph", "walk", "{graph}", "-o", "OUT.bvh", "--seed", "-1"],
                          "--seed"),
    "graph walk --seconds": (["graph", "walk", "{graph}", "-o", "OUT.bvh", "--seconds",
                              "1e400"], "--seconds"),
    "render --fps": (["render", "{bvh}", "--music", "{song}", "-o", "OUT.mp4", "--fps", "0"],
                     "--fps"),
    "render --size": (["render", "{bvh}", "--music", "{song}", "-o", "OUT.mp4", "--size",
                       "129x96"], "--size"),
    "render --motion-fps": (["render", "{bvh}", "--music", "{song}", "-o", "OUT.mp4",
                             "--motion-fps", "nan"], "--motion-fps"),
    "convert": (["convert", "{bvh}", "OUT.bvh", "--fps", "-1"], "--fps"),
    "convert --unit": (["convert", "{bvh}", "OUT.bvh", "--unit", "-0.01"], "--unit"),
    "info": (["info", "{bvh}", "--fps", "inf"], "--fps"),
    "fetch": (["fetch", "--from-dir", "{cmu}", "--dest", "OUT", "--timeout", "-1"],
              "--timeout"),
    "batch --seed": (["batch", "{song}", "--library", "{graph}", "-o", "OUT", "--seed", "-2"],
                     "--seed"),
    "batch --fps": (["batch", "{song}", "--library", "{graph}", "-o", "OUT", "--fps", "nan"],
                    "--fps"),
    "batch --workers": (["batch", "{song}", "--library", "{graph}", "-o", "OUT", "--workers",
                         "0"], "--workers"),
    "edit --seed": (["edit", "{plan}", "--library", "{graph}", "-o", "OUT", "--pin", "0",
                     "--seed", "-1"], "--seed"),
    "edit --pin": (["edit", "{plan}", "--library", "{graph}", "-o", "OUT", "--pin", "-1"],
                   "--pin"),
    "edit --regenerate": (["edit", "{plan}", "--library", "{graph}", "-o", "OUT",
                           "--regenerate", "nan-3"], "--regenerate"),
    "plan": (["plan", "{plan}", "--library", "{graph}", "--candidates", "-1"],
             "--candidates"),
    "reproduce-paper": (["reproduce-paper", "OUT", "--library", "{graph}", "--sequences", "0"],
                        "--sequences"),
    "serve --port": (["serve", "--port", "70000", "--no-video"], "--port"),
    "serve --max-duration": (["serve", "--max-duration", "nan", "--no-video"],
                             "--max-duration"),
    "serve --jobs": (["serve", "--jobs", "0", "--no-video"], "--jobs"),
}


def _argv(template: list[str], inputs: dict[str, str], out: Path) -> list[str]:
    return [str(out) + a[3:] if a.startswith("OUT") else a.format(**inputs) for a in template]


def _tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file below ``folder`` with its size and modification time."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*"))}


def _refused(argv: list[str], watch: Path) -> str:
    """Run the command; assert it is refused in one line with exit 2 and that nothing
    below ``watch`` changed; return the line."""
    before = _tree(watch)
    proc = subprocess.run([sys.executable, "-m", "dancegraph", *argv], capture_output=True,
                          text=True, timeout=300, stdin=subprocess.DEVNULL)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (argv, proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr and len(lines) == 1, proc.stderr
    assert _tree(watch) == before, "something was written"
    return lines[0]


def _need(name: str, inputs: dict[str, str]) -> None:
    if name in NEEDS_CMU or "{cmu}" in " ".join(FOLDER_COMMANDS.get(name, [])):
        require_path(CMU / "05_02.amc")


@pytest.mark.parametrize("name", [*FOLDER_COMMANDS, *FILE_COMMANDS])
def test_output_below_a_file_is_refused_before_any_work(name, inputs, tmp_path):
    """``-o FILE/out``: fails for root too (the read-only-folder case root cannot meet)."""
    _need(name, inputs)
    blocker = tmp_path / "blocker"
    blocker.write_text("keep me\n")
    template = FOLDER_COMMANDS.get(name) or FILE_COMMANDS[name]
    line = _refused(_argv(template, inputs, blocker / "out"), tmp_path)
    assert f"{blocker} is a file, not a folder" in line, line
    assert blocker.read_text() == "keep me\n"


@pytest.mark.parametrize("name", list(FOLDER_COMMANDS))
def test_output_folder_that_is_a_file_is_refused(name, inputs, tmp_path):
    """``dance -o FILE`` used to crash with a traceback after the whole choreography."""
    _need(name, inputs)
    existing = tmp_path / "existing"
    existing.write_text("keep me\n")
    line = _refused(_argv(FOLDER_COMMANDS[name], inputs, existing), tmp_path)
    assert f"{existing}: is a file; the output must be a folder" in line, line
    assert existing.read_text() == "keep me\n"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="root writes in a read-only folder: covered by the FILE/out tests")
@pytest.mark.parametrize("name", [*FOLDER_COMMANDS, *FILE_COMMANDS])
def test_read_only_folder_is_refused(name, inputs, tmp_path):
    _need(name, inputs)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        template = FOLDER_COMMANDS.get(name) or FILE_COMMANDS[name]
        line = _refused(_argv(template, inputs, ro / "out"), tmp_path)
        assert f"no permission to write in {ro}" in line, line
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("name", list(BAD_NUMBERS))
def test_bad_number_is_refused_before_any_work(name, inputs, tmp_path):
    template, option = BAD_NUMBERS[name]
    if "{lib}" in template or "{cmu}" in template:
        require_path(CMU / "05_02.amc")
    line = _refused(_argv(template, inputs, tmp_path / "out"), tmp_path)
    assert option in line, line
    assert not (tmp_path / "out").exists() and not list(tmp_path.iterdir())


def test_no_permission_message(tmp_path, monkeypatch):
    """The read-only case in process (root cannot meet it for real): os.access says no."""
    from dancegraph._util import check_output_dir, check_writable
    from dancegraph.errors import InputError

    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: Path(p) != tmp_path
                        and real(p, mode, **kw))
    for check in (check_writable, check_output_dir):
        with pytest.raises(InputError, match=re.escape(f"no permission to write in {tmp_path}")):
            check(tmp_path / "a" / "b")
    assert check_writable(tmp_path.parent / "elsewhere.txt") == tmp_path.parent / "elsewhere.txt"
