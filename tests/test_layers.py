"""One-way layers: which parts of dancegraph may import which.

Every ``import`` of every ``.py`` under ``src/dancegraph`` is read with ``ast`` (those
inside functions and ``if TYPE_CHECKING:`` blocks included) and resolved to the *part*
it names: a sub-package (``audio``, ``motion``, ...) or a top-level module (``errors``,
``data``, ...). An edge from one part to another is allowed only if :data:`LAYERS`
lists it; a part missing from the table fails too, so a new package is placed in the
table when it arrives.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "dancegraph"

BOTTOM = frozenset({"errors", "_util", "_params", "limits"})
"""Helpers everything may use: the exceptions, files and cache, parameter objects, limits."""

LAYERS: dict[str, frozenset[str]] = {
    # the bottom: errors imports nothing of dancegraph
    "errors": frozenset(),
    "_util": frozenset({"errors"}),
    "_params": frozenset({"errors", "_util", "limits"}),
    "limits": frozenset({"errors"}),
    # audio and motion above the bottom; data (library download, file registry) beside
    # motion: motion.library checks clips against data's registry, data never imports motion
    "audio": BOTTOM,
    "data": BOTTOM,
    "motion": BOTTOM | {"data"},
    # analysis on top of them
    "metrics": BOTTOM | {"audio", "motion"},
    # the build runs its blocks on a Dask backend when given one
    "graph": BOTTOM | {"motion", "data", "distributed"},
    # the built-in procedural dancer, its graph, song and beats (for runnable examples)
    "examples": BOTTOM | {"audio", "motion", "graph"},
    "synth": BOTTOM | {"graph", "metrics", "motion", "audio"},
    # the cache folder's contents (``dancegraph cache info|clear``), beside data
    "cache": BOTTOM | {"data"},
    # the applications
    "render": BOTTOM | {"motion", "audio", "metrics", "graph"},
    "pipeline": BOTTOM | {"audio", "data", "cache", "motion", "metrics", "graph", "synth",
                          "render", "examples"},
    "reproduce": BOTTOM | {"audio", "data", "cache", "motion", "metrics", "graph", "synth",
                           "render", "pipeline", "examples"},
    "web": BOTTOM | {"audio", "data", "cache", "motion", "metrics", "graph", "synth", "render",
                     "pipeline", "examples"},
    # where tasks run (in process, or Dask workers): used by the batch and the graph build
    "distributed": BOTTOM,
    # a catalogue of songs, one run_dance task per song
    "batch": BOTTOM | {"audio", "pipeline", "distributed"},
    "cli": BOTTOM | {"audio", "data", "cache", "motion", "metrics", "graph", "synth", "render",
                     "pipeline", "reproduce", "examples", "web", "batch", "distributed"},
    # pytest configuration of the docstring examples: may set up any part
    "conftest": BOTTOM | {"audio", "data", "cache", "motion", "metrics", "graph", "synth",
                          "render", "pipeline", "reproduce", "examples", "web"},
    "__main__": frozenset({"cli"}),
    # the package itself only re-exports lazily (by name, through importlib)
    "dancegraph": BOTTOM,
}
"""Part -> the other parts it may import."""

ROOT_NAMES = frozenset({"__version__"})
"""Names that may be imported from the package root itself by any part."""

ALLOWED_FOR_NOW: set[tuple[str, str]] = {
    # Known violations in files owned by other work in progress, as (file, "a -> b");
    # the lead empties this set after merging. Nothing may be added to it.
}

FUNCTION_LEVEL_ALLOWED_FOR_NOW: set[str] = {
    # Files that still import first-party modules inside functions, being moved to
    # module level by other work in progress (issue 10, section 2); the lead empties this
    # set after merging. Nothing may be added to it.
    # listed ahead of their merge (files of other branches, not on this one yet)
    "dancegraph/conftest.py",        # examples (doctest configuration)
}


def _module_name(path: Path) -> tuple[str, bool]:
    """Dotted module name of ``path`` and whether it is a package ``__init__``."""
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _part(module: str) -> str:
    """The part of dotted ``module`` (``dancegraph.audio.beats`` -> ``audio``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "dancegraph"


def _is_part(name: str) -> bool:
    return (PKG / name).is_dir() or (PKG / f"{name}.py").is_file()


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    package = module if is_package else module.rsplit(".", 1)[0]
    if not node.level:
        return node.module or ""
    base = package.split(".")
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path):
    """Yield ``(line, target_module, in_function)`` for each first-party import."""
    module, is_package = _module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))

    def visit(node: ast.AST, in_function: bool):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                      ast.Lambda))
            if isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name.split(".")[0] == "dancegraph":
                        yield child.lineno, alias.name, in_function
            elif isinstance(child, ast.ImportFrom):
                target = _resolve(child, module, is_package)
                if target.split(".")[0] != "dancegraph":
                    continue
                if target == "dancegraph":  # ``from .. import x``: x is a part or a root name
                    for alias in child.names:
                        if _is_part(alias.name):
                            yield child.lineno, f"dancegraph.{alias.name}", in_function
                        elif alias.name not in ROOT_NAMES:
                            yield child.lineno, f"dancegraph:{alias.name}", in_function
                elif child.module is None:  # ``from . import x``: x is below target
                    for alias in child.names:
                        yield child.lineno, f"{target}.{alias.name}", in_function
                else:
                    yield child.lineno, target, in_function
            yield from visit(child, inner)

    yield from visit(tree, False)


def _sources() -> list[Path]:
    return sorted(PKG.rglob("*.py"))


def _rel(path: Path) -> str:
    return path.relative_to(SRC).as_posix()


def test_the_table_covers_every_part():
    parts = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    parts |= {p.stem for p in PKG.glob("*.py") if p.stem != "__init__"}
    missing = sorted(parts - LAYERS.keys())
    assert not missing, f"parts missing from the import table LAYERS: {missing}"
    for part, allowed in LAYERS.items():
        assert part not in allowed
        assert allowed <= LAYERS.keys(), f"{part}: unknown parts {sorted(allowed - LAYERS.keys())}"


def test_the_table_has_no_cycles():
    state: dict[str, int] = {}

    def visit(part: str, trail: tuple[str, ...]) -> None:
        if state.get(part) == 2:
            return
        assert state.get(part) != 1, "import table cycle: " + " -> ".join(trail + (part,))
        state[part] = 1
        for dep in sorted(LAYERS[part]):
            visit(dep, trail + (part,))
        state[part] = 2

    for part in LAYERS:
        visit(part, ())


def _edges():
    """Every cross-part import: ``(file, line, source part, target, in_function)``."""
    for path in _sources():
        module, _ = _module_name(path)
        src = _part(module)
        for line, target, in_function in _imports(path):
            yield _rel(path), line, src, target, in_function


def _layer_problems(edges) -> tuple[list[str], set[tuple[str, str]]]:
    """Messages for the edges against :data:`LAYERS`, and unused ALLOWED_FOR_NOW entries."""
    bad, stale = [], set(ALLOWED_FOR_NOW)
    for file, line, src, target, _ in edges:
        if target.startswith("dancegraph:"):
            bad.append(f"{file}:{line}: {src} imports {target.split(':')[1]!r} from the "
                       "package root; import it from its module")
            continue
        dst = _part(target)
        if dst == src:
            continue
        edge = f"{src} -> {dst}"
        if src not in LAYERS:
            bad.append(f"{file}:{line}: {edge}: part {src!r} is not in the import table")
        elif dst not in LAYERS[src]:
            if (file, edge) in ALLOWED_FOR_NOW:
                stale.discard((file, edge))
                continue
            bad.append(f"{file}:{line}: {edge} (import of {target}) is not an allowed edge")
    return bad, stale


def test_imports_follow_the_layers():
    bad, stale = _layer_problems(_edges())
    assert not bad, "imports against the layers:\n" + "\n".join(bad)
    assert not stale, f"ALLOWED_FOR_NOW lists edges that are gone, remove them: {sorted(stale)}"


def test_a_forbidden_edge_is_reported_with_its_file_and_line():
    """Companion: the check above fails on an upward edge, a root import, a new part."""
    bad, _ = _layer_problems([
        ("dancegraph/metrics/motion.py", 12, "metrics", "dancegraph.synth.footlock", True),
        ("dancegraph/metrics/motion.py", 13, "metrics", "dancegraph.motion.contacts", False),
        ("dancegraph/graph/build.py", 7, "graph", "dancegraph:choreograph", False),
        ("dancegraph/catalogue/run.py", 3, "catalogue", "dancegraph.pipeline", False),
    ])
    assert bad == [
        "dancegraph/metrics/motion.py:12: metrics -> synth (import of "
        "dancegraph.synth.footlock) is not an allowed edge",
        "dancegraph/graph/build.py:7: graph imports 'choreograph' from the package root; "
        "import it from its module",
        "dancegraph/catalogue/run.py:3: catalogue -> pipeline: part 'catalogue' is not in the "
        "import table",
    ]


def test_first_party_imports_are_at_module_level():
    """Function-level imports hide the layering; only cli/ keeps them (start-up time)."""
    bad, stale = [], set(FUNCTION_LEVEL_ALLOWED_FOR_NOW)
    for file, line, src, target, in_function in _edges():
        if not in_function or src == "cli":
            continue
        if file in FUNCTION_LEVEL_ALLOWED_FOR_NOW:
            stale.discard(file)
            continue
        bad.append(f"{file}:{line}: imports {target} inside a function")
    assert not bad, "function-level first-party imports:\n" + "\n".join(bad)
    stale = {f for f in stale if (SRC / f).is_file()}  # a file not merged yet is not stale
    assert not stale, ("FUNCTION_LEVEL_ALLOWED_FOR_NOW lists files without function-level "
                       f"imports, remove them: {sorted(stale)}")


def _write(tmp_path: Path, rel: str, text: str) -> Path:
    p = tmp_path / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def test_the_scanner_sees_function_level_relative_and_root_imports(tmp_path, monkeypatch):
    """Companion: the checks above would catch a forbidden edge in each spelling."""
    src = tmp_path / "src"
    monkeypatch.setattr(sys.modules[__name__], "SRC", src)
    monkeypatch.setattr(sys.modules[__name__], "PKG", src / "dancegraph")
    _write(src, "dancegraph/__init__.py", "")
    _write(src, "dancegraph/synth/__init__.py", "")
    _write(src, "dancegraph/metrics/__init__.py", "")
    p = _write(src, "dancegraph/metrics/motion.py", (
        "from .. import __version__\n"
        "from ..motion import features\n"
        "import dancegraph.audio.io\n"
        "def f():\n"
        "    from ..synth.footlock import foot_lock\n"
        "    from .. import synth\n"
        "    from dancegraph import choreograph\n"
    ))
    got = list(_imports(p))
    assert got == [
        (2, "dancegraph.motion", False),
        (3, "dancegraph.audio.io", False),
        (5, "dancegraph.synth.footlock", True),
        (6, "dancegraph.synth", True),
        (7, "dancegraph:choreograph", True),
    ]
    assert _module_name(src / "dancegraph/synth/__init__.py") == ("dancegraph.synth", True)
    # ``from . import x`` in a package's __init__ stays inside that package
    q = _write(src, "dancegraph/synth/__init__.py", "from . import search\n")
    assert list(_imports(q)) == [(1, "dancegraph.synth.search", False)]


@pytest.mark.parametrize("module, forbidden", [
    ("dancegraph.metrics.motion", "dancegraph.synth"),
    ("dancegraph.motion.features", "dancegraph.graph"),
    ("dancegraph.graph.segment", "dancegraph.synth"),
])
def test_importing_a_lower_layer_loads_no_higher_one(module, forbidden):
    code = (f"import sys, {module}\n"
            f"bad = sorted(m for m in sys.modules if m == {forbidden!r} "
            f"or m.startswith({forbidden + '.'!r}))\n"
            "print(' '.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(SRC)}, check=True)
    assert out.stdout.strip() == "", f"import {module} loaded {out.stdout.strip()}"
