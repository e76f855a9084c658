"""Put the web app's three.js assets into ``static/vendor`` (from the npm registry).

The page loads three.js, its ``BVHLoader`` and ``OrbitControls`` from the local
server only (no CDN). They come from the npm package ``three``, pinned to one exact
version by ``package.json`` and ``package-lock.json`` beside this file; ``npm ci``
verifies the lockfile's integrity hash. Run once after installing dancegraph::

    python -m dancegraph.web.assets          # or: dancegraph serve --install-assets
    python -m dancegraph.web.assets --check  # exit 1 if anything is missing

This module uses the standard library only, so it also runs as a plain script
(``python src/dancegraph/web/assets.py``) before the package is installed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["VENDOR_FILES", "vendor_dir", "missing_assets", "install_assets", "three_version"]

HERE = Path(__file__).resolve().parent

#: vendored file name -> path inside the npm package ``three``
VENDOR_FILES: dict[str, str] = {
    "three.module.js": "build/three.module.js",
    "three.core.js": "build/three.core.js",
    "BVHLoader.js": "examples/jsm/loaders/BVHLoader.js",
    "OrbitControls.js": "examples/jsm/controls/OrbitControls.js",
}

INSTALL_HINT = ("run `python -m dancegraph.web.assets` (needs node/npm) "
                "or `dancegraph serve --install-assets`")


def vendor_dir() -> Path:
    """The folder the page's ``/static/vendor/`` URLs are served from.

    ``DANCEGRAPH_WEB_VENDOR`` overrides the default ``web/static/vendor`` (useful when
    the package is installed read-only).
    """
    env = os.environ.get("DANCEGRAPH_WEB_VENDOR")
    return Path(env) if env else HERE / "static" / "vendor"


def three_version() -> str:
    """The exact three.js version pinned in ``package.json`` (e.g. ``"0.187.0"``)."""
    manifest = json.loads((HERE / "package.json").read_text(encoding="utf-8"))
    return str(manifest["dependencies"]["three"])


def missing_assets(dest: Path | None = None) -> list[str]:
    """Names of the vendored files that are absent from ``dest`` (default :func:`vendor_dir`)."""
    d = Path(dest) if dest is not None else vendor_dir()
    return [name for name in VENDOR_FILES if not (d / name).is_file()]


def install_assets(dest: Path | None = None, *, npm: str | None = None, quiet: bool = True) -> Path:
    """Run ``npm ci`` on the pinned manifest in a temporary folder and copy the files.

    Parameters
    ----------
    dest : Path, optional
        Target folder (default :func:`vendor_dir`); created if missing.
    npm : str, optional
        The npm executable (default: found on PATH).
    quiet : bool
        Pass ``--silent`` to npm.

    Returns
    -------
    Path
        The folder holding the vendored files.

    Raises
    ------
    RuntimeError
        npm is missing or fails (its message is included).

    Examples
    --------
    >>> install_assets()  # doctest: +SKIP
    PosixPath('.../dancegraph/web/static/vendor')
    """
    d = Path(dest) if dest is not None else vendor_dir()
    npm = npm or shutil.which("npm")
    if not npm:
        raise RuntimeError("npm not found: install Node.js and npm to fetch the three.js assets")
    with tempfile.TemporaryDirectory(prefix="dancegraph-assets-") as tmp:
        work = Path(tmp)
        for name in ("package.json", "package-lock.json"):
            shutil.copy2(HERE / name, work / name)
        cmd = [npm, "ci", "--ignore-scripts", "--no-audit", "--no-fund"]
        if quiet:
            cmd.append("--silent")
        proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            raise RuntimeError("npm ci failed: " + " | ".join(tail))
        pkg = work / "node_modules" / "three"
        got = json.loads((pkg / "package.json").read_text(encoding="utf-8"))["version"]
        if got != three_version():
            raise RuntimeError(f"npm installed three {got}, expected {three_version()}")
        d.mkdir(parents=True, exist_ok=True)
        for name, rel in VENDOR_FILES.items():
            src = pkg / rel
            if not src.is_file():
                raise RuntimeError(f"three {got} has no {rel}")
            tmp_out = d / f".{name}.part"
            shutil.copyfile(src, tmp_out)
            os.replace(tmp_out, d / name)
        shutil.copyfile(pkg / "LICENSE", d / "LICENSE.three.txt")
        (d / "VERSION").write_text(f"three {got}\n", encoding="utf-8")
    return d


def main(argv: list[str] | None = None) -> int:
    """Command line: install (default) or ``--check`` the vendored assets."""
    parser = argparse.ArgumentParser(prog="python -m dancegraph.web.assets",
                                     description="Install three.js assets for `dancegraph serve`.")
    parser.add_argument("--dest", type=Path, default=None, help="target folder")
    parser.add_argument("--check", action="store_true",
                        help="only report missing files (exit 1 if any)")
    parser.add_argument("--force", action="store_true",
                        help="reinstall even if all files are present")
    args = parser.parse_args(argv)
    dest = args.dest or vendor_dir()
    missing = missing_assets(dest)
    if args.check:
        if missing:
            print(f"missing in {dest}: {', '.join(missing)}; {INSTALL_HINT}", file=sys.stderr)
            return 1
        print(f"three.js assets present in {dest}")
        return 0
    if not missing and not args.force:
        print(f"three.js assets already present in {dest}")
        return 0
    try:
        out = install_assets(dest)
    except RuntimeError as exc:
        print(f"dancegraph: error: {exc}", file=sys.stderr)
        return 2
    print(f"installed three {three_version()} into {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
