"""The web app's three.js files: shipped in ``static/vendor``, refreshed from npm.

The page loads three.js, its ``BVHLoader`` and ``OrbitControls`` from the local
server only (no CDN). The files are part of the package: they are committed under
``static/vendor/`` with three.js's licence and a ``MANIFEST.json`` (each file's
sha256 and size, the three.js version, and the npm tarball's ``integrity`` from
``package-lock.json``), and ship in the wheel and the sdist. Nothing here runs at
install, test or run time except the check; npm is a maintainer's tool::

    python -m dancegraph.web.assets --check       # files match MANIFEST.json (exit 1 if not)
    python -m dancegraph.web.assets --verify-npm  # fetch the pinned tarball again, compare
    python -m dancegraph.web.assets --force       # refresh: npm ci on the lockfile, copy,
                                                  # rewrite MANIFEST.json

To move to another three.js release, change the exact version in ``package.json``,
run ``npm install --package-lock-only`` beside it, then ``--force`` and commit.

This module uses the standard library only, so it also runs as a plain script
(``python src/dancegraph/web/assets.py``) before the package is installed.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

__all__ = ["VENDOR_FILES", "LICENSE_FILE", "MANIFEST_FILE", "vendor_dir", "missing_assets",
           "check_assets", "install_assets", "verify_with_npm", "three_version",
           "lock_integrity", "write_manifest"]

HERE = Path(__file__).resolve().parent

#: vendored file name -> path inside the npm package ``three``
VENDOR_FILES: dict[str, str] = {
    "three.module.js": "build/three.module.js",
    "three.core.js": "build/three.core.js",
    "BVHLoader.js": "examples/jsm/loaders/BVHLoader.js",
    "OrbitControls.js": "examples/jsm/controls/OrbitControls.js",
}
LICENSE_FILE = "LICENSE.three.txt"
"""three.js's licence (MIT), copied from the package's ``LICENSE``."""
MANIFEST_FILE = "MANIFEST.json"

#: every file the manifest lists: the page's files and the licence
_ALL_FILES: dict[str, str] = {**VENDOR_FILES, LICENSE_FILE: "LICENSE"}

INSTALL_HINT = ("the files ship with dancegraph: reinstall it (`pip install --force-reinstall "
                "dancegraph`); maintainers refresh them with `python -m dancegraph.web.assets "
                "--force` (needs npm)")


def vendor_dir() -> Path:
    """The folder the page's ``/static/vendor/`` URLs are served from.

    ``DANCEGRAPH_WEB_VENDOR`` overrides the default ``web/static/vendor`` (the copy
    shipped in the package).
    """
    env = os.environ.get("DANCEGRAPH_WEB_VENDOR")
    return Path(env) if env else HERE / "static" / "vendor"


def three_version() -> str:
    """The exact three.js version pinned in ``package.json`` (e.g. ``"0.187.0"``)."""
    manifest = json.loads((HERE / "package.json").read_text(encoding="utf-8"))
    return str(manifest["dependencies"]["three"])


def lock_integrity() -> str:
    """The npm tarball's ``integrity`` (``sha512-…``) that ``package-lock.json`` pins."""
    lock = json.loads((HERE / "package-lock.json").read_text(encoding="utf-8"))
    entry = lock["packages"]["node_modules/three"]
    if entry["version"] != three_version():
        raise RuntimeError(f"package-lock.json pins three {entry['version']}, package.json "
                           f"{three_version()}: run `npm install --package-lock-only`")
    return str(entry["integrity"])


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def missing_assets(dest: Path | None = None) -> list[str]:
    """Names of the page's files that are absent from ``dest`` (default :func:`vendor_dir`).

    A quick presence check (the server runs it at start); :func:`check_assets` also
    compares the bytes with the manifest.
    """
    d = Path(dest) if dest is not None else vendor_dir()
    return [name for name in VENDOR_FILES if not (d / name).is_file()]


def check_assets(dest: Path | None = None) -> list[str]:
    """Every way the files in ``dest`` differ from their ``MANIFEST.json``.

    Parameters
    ----------
    dest : Path, optional
        The vendor folder (default :func:`vendor_dir`).

    Returns
    -------
    list of str
        One line per problem (a file missing, of another size or sha256, a manifest
        missing or naming another version or tarball than ``package-lock.json``);
        empty when everything matches.

    Examples
    --------
    >>> check_assets()
    []
    """
    d = Path(dest) if dest is not None else vendor_dir()
    path = d / MANIFEST_FILE
    try:
        man = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return [f"{path}: missing"] + [f"{d / n}: missing" for n in missing_assets(d)]
    except (OSError, ValueError) as exc:
        return [f"{path}: unreadable ({exc})"]
    problems = []
    if man.get("version") != three_version():
        problems.append(f"{path}: three {man.get('version')}, package.json pins "
                        f"{three_version()}")
    if man.get("integrity") != lock_integrity():
        problems.append(f"{path}: tarball integrity differs from package-lock.json")
    files = man.get("files", {})
    for name in _ALL_FILES:
        f = d / name
        want = files.get(name)
        if want is None:
            problems.append(f"{path}: does not list {name}")
        elif not f.is_file():
            problems.append(f"{f}: missing")
        elif f.stat().st_size != want["bytes"] or _sha256(f) != want["sha256"]:
            problems.append(f"{f}: differs from the manifest (sha256 {_sha256(f)[:12]}..., "
                            f"expected {want['sha256'][:12]}...)")
    return problems


def write_manifest(dest: Path, version: str, integrity: str) -> Path:
    """Write ``dest/MANIFEST.json`` for the files now in ``dest``."""
    files = {}
    for name, rel in _ALL_FILES.items():
        f = dest / name
        files[name] = {"source": f"three/{rel}", "bytes": f.stat().st_size,
                       "sha256": _sha256(f)}
    doc = {"package": "three", "version": version, "integrity": integrity, "files": files}
    tmp = dest / f".{MANIFEST_FILE}.part"
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, dest / MANIFEST_FILE)
    return dest / MANIFEST_FILE


def _npm(npm: str | None) -> str:
    found = npm or shutil.which("npm")
    if not found:
        raise RuntimeError("npm not found: install Node.js and npm to refresh the three.js "
                           "files (users never need it: the files ship with dancegraph)")
    return found


def install_assets(dest: Path | None = None, *, npm: str | None = None, quiet: bool = True) -> Path:
    """Refresh the vendored files: ``npm ci`` on the pinned lockfile, copy, write the manifest.

    A maintainer's command (the files are committed); ``npm ci`` verifies the tarball
    against the lockfile's integrity hash.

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
    npm = _npm(npm)
    integrity = lock_integrity()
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
        for name, rel in _ALL_FILES.items():
            src = pkg / rel
            if not src.is_file():
                raise RuntimeError(f"three {got} has no {rel}")
            tmp_out = d / f".{name}.part"
            shutil.copyfile(src, tmp_out)
            os.replace(tmp_out, d / name)
        write_manifest(d, got, integrity)
    return d


def verify_with_npm(dest: Path | None = None, *, npm: str | None = None) -> list[str]:
    """Fetch the pinned tarball again (``npm pack three@VERSION``) and compare each file.

    The tarball's sha512 must equal the lockfile's ``integrity``, and every vendored
    file must be byte-identical to its source in the tarball, so a hand edit of a
    committed file (with or without a matching manifest) is found.

    Returns
    -------
    list of str
        One line per difference; empty when the folder holds exactly the release's files.

    Raises
    ------
    RuntimeError
        npm is missing or ``npm pack`` fails.
    """
    d = Path(dest) if dest is not None else vendor_dir()
    npm = _npm(npm)
    version, integrity = three_version(), lock_integrity()
    with tempfile.TemporaryDirectory(prefix="dancegraph-assets-") as tmp:
        proc = subprocess.run([npm, "pack", f"three@{version}", "--silent",
                               "--pack-destination", tmp],
                              cwd=tmp, capture_output=True, text=True)
        tgz = Path(tmp) / f"three-{version}.tgz"
        if proc.returncode != 0 or not tgz.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            raise RuntimeError(f"npm pack three@{version} failed: " + " | ".join(tail))
        data = tgz.read_bytes()
        got = "sha512-" + base64.b64encode(hashlib.sha512(data).digest()).decode("ascii")
        problems = []
        if got != integrity:
            problems.append(f"three-{version}.tgz: integrity {got[:20]}... differs from "
                            f"package-lock.json's {integrity[:20]}...")
        with tarfile.open(tgz, "r:gz") as tar:
            for name, rel in _ALL_FILES.items():
                try:
                    member = tar.extractfile(f"package/{rel}")
                except KeyError:
                    member = None
                if member is None:
                    problems.append(f"three-{version}.tgz has no {rel}")
                    continue
                ref = member.read()
                f = d / name
                if not f.is_file():
                    problems.append(f"{f}: missing")
                elif f.read_bytes() != ref:
                    problems.append(f"{f}: differs from three/{rel} of the npm release "
                                    f"{version}")
    return problems


def main(argv: list[str] | None = None) -> int:
    """Command line: ``--check`` (default), ``--verify-npm``, or ``--force`` to refresh."""
    parser = argparse.ArgumentParser(
        prog="python -m dancegraph.web.assets",
        description="Check the shipped three.js files of `dancegraph serve`, or refresh "
                    "them from npm (maintainers).")
    parser.add_argument("--dest", type=Path, default=None, help="vendor folder")
    parser.add_argument("--check", action="store_true",
                        help="compare the files with MANIFEST.json (the default; exit 1 on "
                             "a difference)")
    parser.add_argument("--verify-npm", action="store_true",
                        help="fetch the pinned npm tarball again and compare every file "
                             "(needs npm; exit 1 on a difference)")
    parser.add_argument("--force", action="store_true",
                        help="refresh: npm ci on the lockfile, copy the files, rewrite "
                             "MANIFEST.json")
    args = parser.parse_args(argv)
    dest = args.dest or vendor_dir()
    try:
        if args.force:
            out = install_assets(dest)
            print(f"installed three {three_version()} into {out} (commit it)")
            return 0
        if args.verify_npm:
            problems = verify_with_npm(dest)
            what = f"identical to the npm release three@{three_version()}"
        else:
            problems = check_assets(dest)
            what = f"match {MANIFEST_FILE} (three {three_version()})"
    except RuntimeError as exc:
        print(f"dancegraph: error: {exc}", file=sys.stderr)
        return 2
    if problems:
        for p in problems:
            print(p, file=sys.stderr)
        print(f"three.js assets in {dest}: {len(problems)} problem(s); {INSTALL_HINT}",
              file=sys.stderr)
        return 1
    print(f"three.js assets in {dest} {what}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
